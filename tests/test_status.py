"""The status line: what each camera is missing, the registering state and its problem, within the width."""

from __future__ import annotations

import io
import os
from types import SimpleNamespace

import numpy as np
import pytest

import handpin
import handpin.cli.status as status_module
from handpin.cli.status import LOG_INTERVAL, WIDTH, StatusLine, format_missing, short_problem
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
    assert "3-D markers 6/6" in line and line.endswith("residual 1.2 mm") and "missing" not in line


@pytest.mark.parametrize("total", [300, None])
def test_missing_markers_are_named_per_camera(total):
    line = line_after(40, total, seen=4, missing=["thumb L", "index R"])
    assert "3-D markers 4/6 | missing: thumb L, index R | residual 1.2 mm" in line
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
    assert len(line) <= WIDTH and "3-D markers 0/6" in line
    assert (
        "missing: wri L+R, thu L+R, ind L+R, mid L+R, rin L+R, lit L+R" in line or "missing 12 views (L 6, R 6)" in line
    )


def test_format_missing_levels():
    missing = ["thumb L", "index L", "index R", "little R"]
    assert format_missing(missing) == "missing: thumb L, index L+R, little R"
    assert format_missing(missing, 1) == "missing: thu L, ind L+R, lit R"
    assert format_missing(missing, 2) == "missing 4 views (L 2, R 2)"
    assert format_missing(["wrist R", "ring R"], 2) == "missing 2 views (R 2)"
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


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("columns", [100, 64])
def test_on_a_terminal_the_line_fits_its_width(monkeypatch, refusals, columns):
    size = os.terminal_size((columns, 24))
    monkeypatch.setattr(status_module.shutil, "get_terminal_size", lambda fallback=None: size)
    status = StatusLine(300, stream=_Terminal(), interval=1e9)
    assert status.width == columns - 1
    for i in range(40):
        status.update(record(i, registered=False, seen=0), missing=EVERYTHING_MISSING, problem=refusals["mirrored"])
    line = status.line()
    assert len(line) <= status.width and line.startswith(" 40/300 |   30.0 fps | 3-D markers 0/6 | missing 1")
    if columns == 100:  # room for the start of the problem; a narrower terminal cuts the line's end, marked "..."
        assert "| missing 12 views (L 6, R 6) | waiting: markers look" in line
    status.update(record(40))  # nothing missing: the full line is too long, the stage times go first
    assert len(status.line()) <= status.width and status.line().endswith("residual 1.2 mm")


def test_a_very_narrow_terminal_still_gets_the_narrowest_line():
    narrow = StatusLine(None, stream=_Terminal(), interval=1e9, width=10)
    narrow.update(record(0))
    assert narrow.width == status_module.MIN_WIDTH and len(narrow.line()) <= status_module.MIN_WIDTH


@pytest.mark.parametrize("total", [300, None])
def test_the_fields_keep_their_places_from_frame_to_frame(total):
    status = StatusLine(total, stream=io.StringIO(), interval=1e9)
    layouts = set()
    for i in range(150):
        status.update(record(i))
        if i >= 2:  # from the second frame on the fps is measured
            line = status.line()
            layouts.add(tuple(k for k, c in enumerate(line) if c == "|"))
    assert len(layouts) == 1  # frame 9 -> 10 -> 100 moves nothing


def test_into_a_file_one_plain_line_per_second():
    stream = io.StringIO()
    status = StatusLine(300, stream=stream)  # 30 frames per second (steady_clock), 10 s
    assert status.interval == LOG_INTERVAL == 1.0
    for i in range(300):
        status.update(record(i))
    lines = stream.getvalue().splitlines()
    assert len(lines) in (9, 10) and not any("\r" in line or "\x1b" in line for line in lines)


def test_the_progress_bar_ends_at_max_frames(capsys):
    from handpin.cli.track import main

    assert main(["--demo", "--no-viz", "--fast", "--seconds", "8", "--max-frames", "4"]) == 1  # too short to register
    progress = [line for line in capsys.readouterr().err.splitlines() if line.startswith("[")]
    assert progress and progress[-1].startswith("[####################] 4/4 ")


def test_a_flickering_marker_does_not_reflow_the_line():
    status = StatusLine(300, stream=io.StringIO(), interval=1e9)
    status.update(record(0), missing=EVERYTHING_MISSING)  # too long with every name: the bar and stages go
    short = status.line()
    assert not short.startswith("[")
    status.update(record(1))  # found again at once: the layout stays for a while ...
    assert not status.line().startswith("[")
    for i in range(2, 2 + int(30 * status_module.STICKY_SECONDS) + 1):
        status.update(record(i))
    assert status.line().startswith("[") and "detect 1.20" in status.line()  # ... then the detail comes back
