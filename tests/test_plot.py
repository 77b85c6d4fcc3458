"""plot.py: a poses file's series (known answers), the PNG and HTML reports, and their errors."""

import base64
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handpin.cli.plot import main
from handpin.exceptions import InputError
from handpin.model import JOINT_LIMITS_DEG, MARKER_NAMES
from handpin.report.series import report_series

ROOT = Path(__file__).resolve().parent.parent
JOINTS = list(JOINT_LIMITS_DEG)
NULLS = dict.fromkeys(MARKER_NAMES)


def _frame(number, t, q=None, errors=None, states=None, ms=None, t_cams=None, skew=None, markers=None):
    if markers is None:
        markers = {m: None if (states or {}).get(m) is None else [0.3, 0.0, 0.0] for m in MARKER_NAMES}
    return {
        "frame": number,
        "t": t,
        "registered": q is not None,
        "q": q,
        "markers": markers,
        "marker_error_mm": errors or dict(NULLS),
        "ms": ms or {},
        "t_cams": t_cams or [t, t],
        "skew_ms": skew,
        "keypoints": None,
        "marker_state": states,
    }


def _records():
    """Header, four frames (0, 1, 2, 5: frames 3 and 4 dropped) and one registration before frame 1."""
    q1 = dict.fromkeys(JOINTS, 0.0) | {"index_pip": -0.5, "thumb_cm_pitch": 0.25}
    q2 = dict(q1) | {"index_pip": None}
    seen = dict.fromkeys(MARKER_NAMES, "seen")
    return [
        {"type": "header", "joint_names": JOINTS, "marker_names": list(MARKER_NAMES), "fps": 30.0},
        _frame(0, 0.0, ms={"detect": 1.0, "total": 1.5, "latency": 3.0}, states=dict(NULLS)),
        {"type": "registration", "frame": 1, "t": 0.0333},
        _frame(
            1,
            0.0333,
            q=q1,
            errors={m: float(k + 1) for k, m in enumerate(MARKER_NAMES)},
            states=seen,
            ms={"detect": 2.0, "triangulate": 0.5, "ik": 1.0, "total": 3.5, "latency": 5.0},
            t_cams=[0.0333, 0.0433],
            skew=9.5,
        ),
        _frame(
            2,
            0.0667,
            q=q2,
            errors=dict(NULLS) | {"wrist": 0.5, "ring": 2.5},
            states=seen | {"thumb": None, "ring": "predicted"},
            ms={"detect": 2.5, "total": 4.0, "latency": 6.0},
            skew=9.0,
        ),
        # written before marker_state existed: two markers measured, how is not known
        _frame(5, 0.1667, q=q1, markers=dict(NULLS) | {"wrist": [0.3, 0, 0], "index": [0.4, 0, 0]}),
    ]


def _write(path, records):
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


@pytest.fixture
def poses_file(tmp_path):
    return _write(tmp_path / "poses.jsonl", _records())


def _series(records):
    frames = [r for r in records if "type" not in r]
    header = next((r for r in records if r.get("type") == "header"), None)
    return report_series(frames, header, [r for r in records if r.get("type") == "registration"])


def test_series_known_answers_with_a_gap_row_where_frames_are_missing():
    s = _series(_records())
    assert s.records == 4 and s.missing_frames == 2
    np.testing.assert_allclose(s.t, [0.0, 0.0333, 0.0667, 0.1167, 0.1667])
    np.testing.assert_array_equal(s.frame, [0, 1, 2, np.nan, 5])
    np.testing.assert_array_equal(s.registered, [False, True, True, False, True])
    pip, cm = JOINTS.index("index_pip"), JOINTS.index("thumb_cm_pitch")
    np.testing.assert_allclose(s.q_deg[:, pip], [np.nan, math.degrees(-0.5), np.nan, np.nan, math.degrees(-0.5)])
    assert np.isnan(s.q_deg[0]).all() and np.isnan(s.q_deg[3]).all()  # not registered; the gap
    assert s.q_deg[2, cm] == pytest.approx(math.degrees(0.25))
    # the Table 1 limits, in degrees
    assert (s.lower_deg[pip], s.upper_deg[pip]) == (-100.0, 0.0)
    assert (s.lower_deg[cm], s.upper_deg[cm]) == (-3.0, 55.0)
    np.testing.assert_allclose(s.residual_mm[1], [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(s.residual_mm[2], [0.5, np.nan, np.nan, np.nan, 2.5, np.nan])


def test_series_counts_markers_by_state_and_says_unknown_where_a_record_has_none():
    s = _series(_records())
    expected = {
        "seen": [0, 6, 4, np.nan, 0],
        "one": [0, 0, 0, np.nan, 0],
        "predicted": [0, 0, 1, np.nan, 0],
        "unknown": [0, 0, 0, np.nan, 2],
        "none": [6, 0, 1, np.nan, 4],
    }
    for state, counts in expected.items():
        np.testing.assert_array_equal(s.state_counts[state], counts, err_msg=state)
    assert s.states_missing  # frame 5
    assert not _series(_records()[:3]).states_missing


def test_series_timing_and_delay():
    s = _series(_records())
    assert s.stage_names == ("detect", "triangulate", "ik")  # total and latency are not stages
    np.testing.assert_allclose(s.stage_ms[:, 0], [1.0, 2.0, 2.5, np.nan, np.nan])
    np.testing.assert_allclose(s.stage_ms[:, 1], [np.nan, 0.5, np.nan, np.nan, np.nan])
    np.testing.assert_allclose(s.total_ms, [1.5, 3.5, 4.0, np.nan, np.nan])
    np.testing.assert_allclose(s.latency_ms, [3.0, 5.0, 6.0, np.nan, np.nan])
    np.testing.assert_allclose(s.delay_ms, [np.nan, 9.5, 9.0, np.nan, np.nan])
    np.testing.assert_allclose(s.stamp_delay_ms, [0.0, 10.0, 0.0, np.nan, 0.0], atol=1e-9)
    assert s.registration_t == (0.0333,)
    summary = dict(s.summary())
    assert summary["registered"].startswith("3 of 4 frames") and "2 frame numbers missing" in summary["frames"]


def test_series_without_a_header_takes_the_names_from_the_records():
    records = _records()[1:]
    s = _series(records)
    assert s.joint_names == tuple(JOINTS) and s.marker_names == MARKER_NAMES
    assert [g for g, _ in s.joint_groups] == ["elbow and wrist", "thumb", "index", "middle", "ring", "little"]
    assert sorted(j for _, joints in s.joint_groups for j in joints) == sorted(JOINTS)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda r: r[3].update(frame=0), "frame 0 does not follow frame 0"),
        (lambda r: r[3]["q"].update(index_pip="bent"), "frame 1: q.index_pip must be a number or null"),
        (lambda r: r[3]["marker_state"].update(thumb="both"), "marker_state.thumb must be one of seen, one"),
        (lambda r: r[3].update(ms=[1, 2]), "frame 1: ms must be an object"),
        (lambda r: r[3].update(t="soon"), "frame 1: t must be a number of seconds"),
        (lambda r: r[3].update(t_cams=[0.1]), "frame 1: t_cams must be \\[left, right\\] seconds"),
    ],
)
def test_series_refuse_a_field_that_is_not_the_format(change, message):
    records = _records()
    change(records)
    with pytest.raises(InputError, match=message):
        _series(records)


def test_series_refuse_a_file_without_frames():
    with pytest.raises(InputError, match="no frame records"):
        report_series([], None)


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


def test_bad_input_is_one_line_and_exit_2(tmp_path, poses_file, capsys):
    assert main([str(tmp_path / "nope.jsonl"), "-o", str(tmp_path / "r.html")]) == 2
    _one_line_error(capsys, "nope.jsonl: no such file")
    assert main([str(poses_file), "-o", str(tmp_path / "r.pdf")]) == 2
    _one_line_error(capsys, "r.pdf", ".html or .png")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"frame": 0, "t": 0}\nnot json\n')
    assert main([str(bad), "-o", str(tmp_path / "r.html")]) == 2
    _one_line_error(capsys, "bad.jsonl:2", "not valid JSON")
    header_only = _write(tmp_path / "header.jsonl", _records()[:1])
    assert main([str(header_only), "-o", str(tmp_path / "r.png")]) == 2
    _one_line_error(capsys, "header.jsonl: the file has no frame records")
    records = _records()
    records[3]["q"]["index_pip"] = "bent"
    assert main([str(_write(tmp_path / "q.jsonl", records)), "-o", str(tmp_path / "r.png")]) == 2
    _one_line_error(capsys, "q.jsonl: frame 1: q.index_pip")
    assert not (tmp_path / "r.html").exists() and not (tmp_path / "r.png").exists()


def test_an_existing_output_is_refused_without_force(tmp_path, poses_file, capsys):
    out = tmp_path / "report.html"
    out.write_text("keep me")
    assert main([str(poses_file), "-o", str(out)]) == 2
    _one_line_error(capsys, "report.html exists", "--force")
    assert out.read_text() == "keep me"


def test_without_matplotlib_it_names_the_extra(tmp_path, poses_file, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert main([str(poses_file), "-o", str(tmp_path / "r.png")]) == 2
    _one_line_error(capsys, "matplotlib", "pip install 'handpin[plot]'")


def test_the_package_imports_without_matplotlib():
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "import handpin.cli.plot, handpin.report.figures, handpin.report.page, handpin.report.series\n"
        "assert 'matplotlib.figure' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """The HTML and PNG reports of the hand-written file (drawing takes seconds: made once)."""
    folder = tmp_path_factory.mktemp("plot")
    poses = _write(folder / "poses.jsonl", _records())
    html, png = folder / "report.html", folder / "report.png"
    assert main([str(poses), "-o", str(html)]) == 0
    assert main([str(poses), "-o", str(png), "--title", "my run"]) == 0
    return html, png


def _decode(data: bytes):
    import cv2

    return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)


@pytest.mark.slow
def test_the_png_report_is_one_decodable_image(reports):
    import cv2

    image = cv2.imread(str(reports[1]))
    assert image is not None and image.shape[1] == 1200 and image.shape[0] > 2000
    assert image.std() > 10  # drawn, not blank


@pytest.mark.slow
def test_the_html_report_is_self_contained_with_every_figure_embedded(reports):
    from handpin.report.figures import SECTIONS

    text = reports[0].read_text()
    assert "http:" not in text and "https:" not in text and "<script" not in text and "<link" not in text
    sources = re.findall(r'<img [^>]*src="([^"]+)"', text)
    assert len(sources) == len(SECTIONS) == len(re.findall(r"<img ", text))
    for source in sources:
        assert source.startswith("data:image/png;base64,")
        image = _decode(base64.b64decode(source.split(",", 1)[1]))
        assert image is not None and image.shape[1] == 1200 and image.std() > 10
    assert [f'id="{s.name}"' in text for s in SECTIONS] == [True] * len(SECTIONS)
    assert "3 of 4 frames" in text  # the summary table
    assert "per-camera counts are not recorded" in text  # the markers figure says what it counts
    assert "records without marker_state: measured or not" in text


@pytest.mark.slow
def test_the_html_report_renders_every_figure_in_chromium(reports):
    from handpin.viz.browser import INSTALL_HINT, Page, find_chromium

    if find_chromium() is None:
        pytest.skip(f"no Chromium: {INSTALL_HINT}")
    with Page(reports[0].resolve().as_uri(), size=(1280, 900)) as page:
        page.wait_for("document.readyState === 'complete'")
        images = page.evaluate("Array.from(document.images, i => [i.complete, i.naturalWidth, i.naturalHeight])")
    assert len(images) == 5
    assert all(complete and width == 1200 and height > 0 for complete, width, height in images), images
