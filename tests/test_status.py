"""The status line: what each camera is missing, the registering state and its problem, within the width."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest

import handpin
import handpin.cli.status as status_module
from handpin.cli.status import WIDTH, StatusLine, format_missing, short_problem
from handpin.io.frame import FrameRecord
from handpin.model import MARKER_NAMES
from handpin.registration.neutral_check import check_neutral_fit
from handpin.registration.neutral_fit import estimate_registration
from handpin.synthetic import SyntheticScene

JOINTS = tuple(f"joint_{i:02d}" for i in range(27))
EVERYTHING_MISSING = tuple(f"{m} {c}" for m in MARKER_NAMES for c in "LR")


@pytest.fixture(autouse=True)
def steady_clock(monkeypatch):
    """30 frames per second, whatever the machine: the fps figure (and so the line's length) is fixed."""
    ticks = iter(np.arange(1_000_000) / 30.0)
    monkeypatch.setattr(status_module, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))


def record(frame: int, registered: bool = True, seen: int = 6) -> FrameRecord:
    error = np.full(6, 0.0012 if registered else np.nan)
    return FrameRecord(
        frame=frame,
        t=frame / 30,
        q=np.zeros(27),
        joint_names=JOINTS,
        markers=np.zeros((6, 3)),
        marker_error=error,
        ms={"detect": 1.2, "triangulate": 0.1, "ik": 3.4, "total": 5.0},
        seen=np.arange(6) < seen,
        registered=registered,
    )


def line_after(frames: int, total: int | None = 300, **update) -> str:
    """The status line after ``frames`` updates with the same arguments."""
    registered = update.pop("registered", True)
    seen = update.pop("seen", 6)
    status = StatusLine(total, stream=io.StringIO(), interval=1e9)
    for i in range(frames):
        status.update(record(i, registered, seen), **update)
    return status.line()


@pytest.fixture(scope="module")
def refusals():
    """Real refusal messages of check_neutral_fit: a left hand against the right model, a displaced marker."""
    right, left = handpin.load_hand(side="right"), handpin.load_hand(side="left")
    scene = SyntheticScene(left, clutter=False, noise_sigma=0.0)
    _, _, truth = scene.render(np.zeros(27))
    samples = truth.markers_camera + np.random.default_rng(0).normal(scale=0.0005, size=(20, 6, 3))
    mirrored = check_neutral_fit(right, samples).message
    displaced = samples.copy()
    back = estimate_registration(left, samples).registration.rotation.T @ [0.0, 0.0, 1.0]
    displaced[:, MARKER_NAMES.index("index")] += 0.015 * back  # off the hand: no proportion explains it
    off = check_neutral_fit(left, displaced).message
    return {"mirrored": mirrored, "marker off": off}


def test_nothing_missing_keeps_the_full_line():
    line = line_after(40)
    assert "40/300" in line and "30.0 fps" in line and "detect 1.20" in line and "ik 3.40" in line
    assert "markers 6/6" in line and line.endswith("residual 1.2 mm") and "missing" not in line


@pytest.mark.parametrize("total", [300, None])
def test_missing_markers_are_named_per_camera(total):
    line = line_after(40, total, seen=4, missing=["thumb L", "index R"])
    assert "markers 4/6 | missing: thumb L, index R | residual 1.2 mm" in line
    assert len(line) <= WIDTH


def test_a_marker_missing_in_both_cameras_is_named_once():
    line = line_after(10, missing=["thumb L", "index L", "index R"])
    assert "missing: thumb L, index L+R" in line and len(line) <= WIDTH


def test_only_the_latest_frames_missing_markers_are_shown():
    status = StatusLine(300, stream=io.StringIO(), interval=1e9)
    status.update(record(0), missing=["ring R"])
    status.update(record(1))
    assert "missing" not in status.line()


@pytest.mark.parametrize("total", [99_999, None])
def test_many_missing_markers_are_shortened_to_stay_within_the_width(total):
    line = line_after(40, total, seen=0, missing=EVERYTHING_MISSING)
    assert len(line) <= WIDTH and "markers 0/6" in line
    assert "missing: wri L+R, thu L+R, ind L+R, mid L+R, rin L+R, lit L+R" in line or "missing 12 (L 6, R 6)" in line


def test_format_missing_levels():
    missing = ["thumb L", "index L", "index R", "little R"]
    assert format_missing(missing) == "missing: thumb L, index L+R, little R"
    assert format_missing(missing, 1) == "missing: thu L, ind L+R, lit R"
    assert format_missing(missing, 2) == "missing 4 (L 2, R 2)"
    assert format_missing(["wrist R", "ring R"], 2) == "missing 2 (R 2)"
    assert format_missing(["both cameras lost"], 0) == "missing: both cameras lost"  # shown as given
    assert format_missing([]) is None


def test_registering_replaces_the_residual_until_registered():
    line = line_after(20, registered=False)
    assert line.endswith("| registering") and "residual" not in line
    assert line_after(20, registered=True).endswith("residual 1.2 mm")


def test_a_mirrored_hand_shows_the_fix_while_waiting(refusals):
    message = refusals["mirrored"]
    line = line_after(60, registered=False, problem=message, seen=6)
    assert line.endswith("| waiting: markers look like a left hand: use --side left")
    assert len(line) <= WIDTH
    line = line_after(60, registered=False, problem=message, seen=4, missing=["thumb L", "index R"])
    assert "missing: thumb L, index R" in line and line.endswith("use --side left") and len(line) <= WIDTH


def test_a_displaced_marker_is_named_while_waiting(refusals):
    line = line_after(60, registered=False, problem=refusals["marker off"], seen=5, missing=["ring R"])
    assert "missing: ring R" in line and "| waiting: index marker is 15 mm off its place" in line
    assert len(line) <= WIDTH and line.endswith("...")  # the rest of the advice is cut, and marked so
    line = line_after(60, registered=False, problem=refusals["marker off"], seen=0, missing=EVERYTHING_MISSING)
    assert "waiting: index marker is 15 mm off its place" in line and len(line) <= WIDTH


def test_the_problem_is_not_shown_once_registered(refusals):
    line = line_after(10, registered=True, problem=refusals["mirrored"])
    assert "waiting" not in line and line.endswith("residual 1.2 mm")


def test_short_problem_keeps_what_is_wrong_and_the_fix(refusals):
    assert short_problem(refusals["mirrored"]) == "markers look like a left hand: use --side left"
    assert short_problem(refusals["marker off"]).startswith(
        "index marker is 15 mm off its place while the others fit a hand: check where"
    )
    assert short_problem("no marker was ever triangulated") == "no marker was ever triangulated"
    assert (
        short_problem("neutral pose not accepted: cannot register the neutral pose: only 2 markers")
        == "cannot register the neutral pose: only 2 markers"
    )


def test_the_status_is_written_as_lines_into_a_file():
    stream = io.StringIO()
    status = StatusLine(3, stream=stream, interval=0.0)
    for i in range(3):
        status.update(record(i, registered=False), missing=["thumb L"])
    status.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 4 and all("missing: thumb L" in ln and ln.endswith("registering") for ln in lines)
