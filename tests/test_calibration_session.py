"""The protocol session of ``calibrate.py hand`` without the command line: collect, the guide, usable frames."""

import io

import numpy as np
import pytest

from handpin.calibration.protocol import PROTOCOL, protocol_schedule
from handpin.calibration.session import Guide, collect, usable_problem
from handpin.exceptions import CaptureError
from handpin.io.capture import MemoryStereoSource, StereoFrame
from handpin.synthetic.scene import SyntheticScene
from handpin.tracker import FrameStats, Tracker, TrackerConfig
from handpin.vision.colors import load_colors

FPS = 30.0


# -- the schedule -------------------------------------------------------------------------


def test_the_protocol_schedule_scales_every_phase():
    default = protocol_schedule()
    assert [p[0] for p in default] == [name for name, _, _ in PROTOCOL]
    assert default[0][1:3] == (0.0, 2.0) and default[-1][2] == pytest.approx(20.0)
    half = protocol_schedule(10.0)
    assert [p[2] for p in half] == pytest.approx([p[2] / 2 for p in default])


# -- usable frames ------------------------------------------------------------------------


def test_markers_missing_in_most_frames_are_named():
    markers = np.zeros((100, 6, 3))
    markers[:70, 1] = np.nan  # the thumb in 30 % of the frames
    markers[:, 4] = np.nan  # the ring finger never
    phases = [("neutral", 0, 20), ("spread", 20, 100)]
    problem = usable_problem(markers, phases)
    assert problem.startswith("too few usable frames") and "thumb 30 %" in problem and "ring 0 %" in problem
    assert "index" not in problem
    assert usable_problem(np.zeros((100, 6, 3)), phases) is None
    assert usable_problem(np.zeros((10, 6, 3)), phases).startswith("too few usable frames: 10")


def test_no_frames_or_no_marker_ever_seen_are_named():
    phases = [("neutral", 0, 20), ("spread", 20, 40)]
    assert usable_problem(np.zeros((0, 6, 3)), phases) == "no frame of the protocol was seen"
    problem = usable_problem(np.full((40, 6, 3), np.nan), phases)
    assert problem.startswith("no marker was ever triangulated in both cameras in 40 frames")


def test_a_neutral_phase_with_too_few_markers_is_named():
    markers = np.zeros((100, 6, 3))
    markers[:20, 1:5] = np.nan  # only the wrist and the little finger in the neutral phase
    problem = usable_problem(markers, [("neutral", 0, 20), ("spread", 20, 100)])
    assert problem.startswith("the neutral phase did not show the markers thumb, index, middle, ring: ")
    markers[:20, 1] = 0.0  # three markers are enough for the registration
    assert usable_problem(markers, [("neutral", 0, 20), ("spread", 20, 100)]) is None


# -- the guide ----------------------------------------------------------------------------


def test_the_guide_prompts_each_phase_and_ends_its_bar_off_a_terminal():
    schedule = protocol_schedule(2.0)
    out = io.StringIO()
    guide = Guide(schedule, out)
    for k, t, seen in [(0, 0.0, 6), (0, 0.1, 5), (2, 0.6, 6)]:  # phase 1 passes without a frame
        guide.frame(k, t, seen)
    guide.say("a note")
    guide.close()
    lines = out.getvalue().splitlines()
    assert lines[0] == f"[1/7] neutral (0.2 s): {PROTOCOL[0][2]}"
    assert lines[1] == "  [########################] 2 frames, all six markers in 50 %"
    assert lines[2] == f"[2/7] spread (0.3 s): {PROTOCOL[1][2]}"
    assert lines[3] == f"[3/7] knuckles (0.3 s): {PROTOCOL[2][2]}"
    assert lines[4:] == ["a note", "  [########################] 1 frames, all six markers in 100 %"]
    assert "\r" not in out.getvalue()  # no bar redrawn in place


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_the_bar_is_redrawn_in_place_and_cleared_for_a_line():
    schedule = protocol_schedule(2.0)
    out = _Terminal()
    guide = Guide(schedule, out)
    guide.frame(0, 0.1, 4)
    drawn = out.getvalue().split("\n")[-1]
    assert drawn.startswith("\r\033[K  [############------------] neutral  0.1 s left, protocol   5 %")
    assert drawn.endswith("markers 4/6")
    guide.say("a note")
    assert out.getvalue().endswith("markers 4/6\r\033[Ka note\n")


# -- collect from live cameras ------------------------------------------------------------


class _Live:
    """A stand-in for two live cameras: frames at 30 fps, then the camera stops."""

    live, fps = True, 30.0

    def __init__(self, n, dt=1 / 30.0):
        self.n, self.dt = n, dt

    def __iter__(self):
        for i in range(self.n):
            yield StereoFrame(i, i * self.dt, None, None)
        raise CaptureError("camera 1 stopped delivering frames")


class _Front:
    """A stand-in for the tracker's front end: the thumb is missing until frame ``hidden``."""

    def __init__(self, hidden):
        self.hidden = hidden
        self.stats = None

    def step(self, frame):
        points = np.arange(18, dtype=float).reshape(6, 3) + frame.index
        valid = np.ones(6, bool)
        valid[1] = frame.index >= self.hidden
        self.stats = FrameStats(triangulated=valid, points_cam=np.where(valid[:, None], points, np.nan))

    def missing(self):
        return [] if self.stats.triangulated.all() else ["thumb L"]


def test_live_the_protocol_starts_once_all_six_markers_are_seen_and_runs_in_real_time(capsys):
    schedule = protocol_schedule(2.0)
    got = collect(_Live(200), _Front(hidden=12), schedule, Guide(schedule))
    assert got.failure is None and got.note is None
    assert len(got.markers) == 60 and got.times[0] == 0.0  # 2 s at 30 fps, from frame 12 on
    assert got.markers[0][0, 0] == 12.0
    assert got.phases(schedule)[0] == ("neutral", 0, 6) and got.phases(schedule)[-1] == ("wrist", 54, 60)
    assert "all six markers in 100 %" in capsys.readouterr().err


def test_live_a_camera_that_stops_or_markers_never_seen():
    schedule = protocol_schedule(4.0)
    got = collect(_Live(90), _Front(hidden=0), schedule, Guide(schedule))
    assert len(got.markers) == 90 and "camera 1 stopped" in got.note and "3.0 s in" in got.note
    got = collect(_Live(70, dt=1.0), _Front(hidden=10**6), schedule, Guide(schedule))
    assert got.markers == [] and "no frame showed all six markers in 60 s" in got.failure and "thumb L" in got.failure


# -- collect from video frames ------------------------------------------------------------


@pytest.fixture(scope="module")
def still_pair(hand):
    """One rendered (left, right) pair of the neutral pose, and the scene's rig."""
    scene = SyntheticScene(hand, seed=4)
    _, _, left, right, _ = next(scene.frames(hand.neutral()[None]))
    return (left, right), scene.rig


def _video(pair, n):
    return MemoryStereoSource([pair] * n, fps=FPS)


def _tracker(hand, rig):
    return Tracker(hand, rig, load_colors(None), None, TrackerConfig(), log=lambda message: None)


def test_video_frames_follow_the_schedule_from_the_start(hand, still_pair):
    pair, rig = still_pair
    schedule = protocol_schedule(2.0)
    out = io.StringIO()
    got = collect(_video(pair, 90), _tracker(hand, rig), schedule, Guide(schedule, out), start=0.5)
    assert got.failure is None
    assert got.note.startswith("the protocol ends 2.5 s into the videos")
    # the frames before the start are skipped; each phase has the frames of its time
    assert len(got.markers) == 60 and got.times[0] == 0.0
    ends = np.cumsum([6, 9, 9, 9, 9, 12, 6])
    assert got.phases(schedule) == [
        (name, int(end - n), int(end))
        for (name, _, _), n, end in zip(PROTOCOL, [6, 9, 9, 9, 9, 12, 6], ends, strict=True)
    ]
    markers = got.marker_array()
    assert markers.shape == (60, 6, 3) and np.isfinite(markers).all()
    assert usable_problem(markers, got.phases(schedule)) is None
    assert out.getvalue().count("all six markers in 100 %") == 7


def test_videos_that_end_early_or_before_the_start(hand, still_pair):
    pair, rig = still_pair
    schedule = protocol_schedule(2.0)
    got = collect(_video(pair, 45), _tracker(hand, rig), schedule, Guide(schedule, io.StringIO()))
    assert len(got.markers) == 45 and got.note == "the videos end 1.5 s into the protocol's 2 s"
    got = collect(_video(pair, 30), _tracker(hand, rig), schedule, Guide(schedule, io.StringIO()), start=5.0)
    assert got.markers == [] and got.failure == "the videos end at 0.97 s, before the protocol's start (--start 5 s)"
