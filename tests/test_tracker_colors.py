"""The tracker's colour models: drift-proof labels per camera, learnt only from confirmed markers, drift named."""

import io

import numpy as np
import pytest

import handpin
from handpin.cli.status import StatusLine
from handpin.io.capture import StereoFrame
from handpin.io.frame import FrameRecord
from handpin.synthetic import SyntheticScene
from handpin.tracker import Tracker, TrackerConfig
from handpin.vision.chroma import ChromaModel
from handpin.vision.colors import default_colors, load_colors, per_camera

# (gain, blue balance, red balance) of a camera's auto exposure and white balance, within the issue's +-25 % and
# +-12 %: the gain's ends, both balances together, and half-way corners (blue and red apart by the whole range
# give the white marker's shaded edge a tint that drops it before it is learnt: see the README)
SWEEP = [
    (0.75, 1.0, 1.0),
    (1.25, 1.0, 1.0),
    (1.0, 0.88, 0.88),
    (1.0, 1.12, 1.12),
    (0.85, 0.94, 1.06),
    (1.15, 1.06, 0.94),
    (0.75, 1.12, 0.88),
    (1.0, 1.0, 1.0),
]


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=3)


@pytest.fixture(scope="module")
def hold(hand, scene):
    """Sixteen frames of the neutral hold (left, right), as rendered (a hold of 10, and room to restart it)."""
    q0 = hand.neutral()
    return [scene.render(q0, i, i / 30.0)[:2] for i in range(16)]


def _adjusted(image, gain, blue, red):
    """The image as a camera with this gain and balance gives it (clipped at 255)."""
    factors = np.array([gain * blue, gain, gain * red], np.float32)
    return np.clip(image.astype(np.float32) * factors + 0.5, 0, 255).astype(np.uint8)


def _track_hold(hand, scene, hold, colors, settings):
    tracker = Tracker(hand, scene.rig, colors, config=TrackerConfig(hold_frames=10))
    seen = []
    for i, (left, right) in enumerate(hold):
        tracker.step(StereoFrame(i, i / 30.0, _adjusted(left, *settings[0]), _adjusted(right, *settings[1])))
        seen.append(int(np.count_nonzero(tracker.stats.triangulated)))
    return tracker, seen


@pytest.mark.parametrize("left", range(len(SWEEP)))
def test_the_default_colours_register_at_every_exposure_and_white_balance_of_the_sweep(hand, scene, hold, left):
    right = (left + 3) % len(SWEEP)  # the two cameras adjusted differently
    tracker, seen = _track_hold(hand, scene, hold, default_colors(), (SWEEP[left], SWEEP[right]))
    assert seen[-8:] == [6] * 8  # (a first frame may lack a marker whose whole disc was not seen yet)
    assert tracker.registered and tracker.registration_fit.rms_mm < 2.0


def test_the_fixed_table_loses_markers_where_the_default_colours_do_not(hand, scene, hold):
    dark = ((0.75, 1.0, 1.0), (0.75, 1.12, 0.88))  # the white marker under the fixed table's brightness floor
    _, fixed = _track_hold(hand, scene, hold, handpin.ColorLUT.default(), dark)
    _, adaptive = _track_hold(hand, scene, hold, default_colors(), dark)
    assert max(fixed) < 6 and adaptive[-8:] == [6] * 8


def test_each_camera_has_its_own_adaptive_model_and_a_table_is_shared(hand, scene):
    model = default_colors()
    tracker = Tracker(hand, scene.rig, model)
    left, right = tracker.colors
    assert isinstance(left, ChromaModel) and left is not right and model not in (left, right)
    lut = handpin.ColorLUT.default()
    assert per_camera(lut) == (lut, lut)
    assert isinstance(load_colors(), ChromaModel) and isinstance(load_colors(fixed=True), handpin.ColorLUT)
    with pytest.raises(handpin.InputError, match="colors must be a ColorLUT or a ChromaModel, got str"):
        Tracker(hand, scene.rig, "lut.npz")


def test_colours_are_learnt_only_once_the_geometry_confirms_the_markers(hand, scene, hold):
    # unregistered (no IK residual yet): nothing is learnt, however clearly the markers are seen
    tracker, _ = _track_hold(hand, scene, hold[:9], default_colors(), (SWEEP[-1], SWEEP[-1]))
    assert not tracker.registered
    for model in tracker.colors:  # (the tint before the white is learnt is the scene's greys', not learnt)
        assert np.all(model.hue_offset == 0.0) and np.isnan(model.white_level)
    # registered: both cameras learn from the markers the assignment chose and the IK fits
    tracker = Tracker(hand, scene.rig, default_colors(), scene.true_registration())
    hues = (0.85, 0.94, 1.06)
    for i, (left, right) in enumerate(hold):
        tracker.step(StereoFrame(i, i / 30.0, _adjusted(left, *hues), _adjusted(right, *hues)))
    for model in tracker.colors:
        assert np.any(model.hue_offset[1:] != 0.0) and np.isfinite(model.white_level)
    # a rig whose images disagree confirms nothing: no marker is triangulated, nothing is learnt (the left
    # image upside down as the right one: the same image twice would meet the epipolar geometry of a verged
    # pair at its convergence depth, where only the markers' size could tell)
    blind = Tracker(hand, scene.rig, default_colors(), scene.true_registration())
    for i, (left, _) in enumerate(hold):
        blind.step(StereoFrame(i, i / 30.0, left, np.ascontiguousarray(left[::-1])))
    assert not blind.ever_triangulated
    for model in blind.colors:
        assert np.all(model.hue_offset == 0.0) and np.isnan(model.white_level)


def test_a_marker_whose_colour_left_its_region_is_named_with_its_camera(hand, scene, hold):
    tracker = Tracker(hand, scene.rig, default_colors(), scene.true_registration())
    left, right = hold[0]
    tracker.step(StereoFrame(0, 0.0, left, right))
    assert tracker.color_drift() == []
    # the index marker's colour as the right camera now sees it: orange, beyond the red window
    patch = np.zeros((8, 8, 3), np.uint8)
    patch[:] = (0, 110, 230)
    tracker.colors[1].adapt(patch, [("index", np.ones((8, 8), bool))])
    assert tracker.color_drift() == ["index R"]

    stream = io.StringIO()
    status = StatusLine(total_frames=None, stream=stream, interval=0.0)
    status.update(
        FrameRecord(
            frame=0,
            t=0.0,
            q=np.zeros(27),
            joint_names=hand.joint_names,
            markers=np.zeros((6, 3)),
            marker_error=np.full(6, 0.001),
            ms={"total": 1.0},
        ),
        drifted=tracker.color_drift(),
    )
    assert "colour off: index R" in stream.getvalue()


def test_a_status_line_with_every_colour_off_still_fits(hand):
    from handpin.cli.status import WIDTH

    stream = io.StringIO()
    status = StatusLine(total_frames=100, stream=stream, interval=0.0)
    drifted = [f"{m} {c}" for m in hand.marker_names for c in ("L", "R")]
    status.update(
        FrameRecord(
            frame=0,
            t=0.0,
            q=np.zeros(27),
            joint_names=hand.joint_names,
            registered=False,
            markers=np.full((6, 3), np.nan),
            marker_error=np.full(6, np.nan),
            ms={"total": 1.0},
        ),
        missing=drifted,
        problem="neutral pose not accepted: " + "a long reason " * 12,
        drifted=drifted,
    )
    line = stream.getvalue().strip().splitlines()[-1]
    assert len(line) <= WIDTH and "colour off" in line, line


def test_fixed_colours_and_a_colour_table_together_are_refused(tmp_path, capsys):
    from handpin.cli.track import main

    handpin.ColorLUT.default().save(tmp_path / "lut.npz")
    assert main(["--demo", "--no-viz", "--colors", str(tmp_path / "lut.npz"), "--fixed-colors"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (
        "track.py: error: --fixed-colors is the fixed default table and --colors your own: give one of them"
    )
