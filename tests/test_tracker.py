"""The Tracker on synthetic frames: registration from the hold, lost and mismatched markers, state."""

import io

import numpy as np
import pytest

import handpin
from handpin.cli.status import StatusLine
from handpin.exceptions import InputError
from handpin.hold import NeutralHold
from handpin.io.capture import StereoFrame
from handpin.synthetic import SyntheticScene
from handpin.synthetic.evaluation import accuracy, jitter_at_rest
from handpin.tracker import SmoothingConfig, Tracker, TrackerConfig


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=5)


@pytest.fixture(scope="module")
def lut():
    return handpin.ColorLUT.default()


def _frame(scene, q, index):
    left, right, truth = scene.render(q, index, index / 30.0)
    return StereoFrame(index, index / 30.0, left, right), truth


def test_registers_from_the_neutral_hold_then_tracks(hand, scene, lut):
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    q0 = hand.neutral()
    for i in range(10):
        record = tracker.step(_frame(scene, q0, i)[0])
        assert np.isnan(record.markers).all() == (i < 9)
    assert tracker.registered and "registering" in messages[0] and "registered from 10 frames" in messages[1]
    # the estimated registration is the scene's true one, to within a millimetre
    truth = scene.true_registration()
    markers = hand.marker_positions(q0) @ scene.cMm.rotation.T + scene.cMm.translation
    np.testing.assert_allclose(tracker.registration.apply(markers), truth.apply(markers), atol=1e-3)
    # a flexed pose is then tracked: markers reached, the pose close to the truth
    q = q0.copy()
    for j in ("index_mp_pitch", "index_pip", "middle_pip", "wrist_pitch"):
        q[hand.q_index[j]] = -0.3
    for i in range(10, 25):
        record = tracker.step(_frame(scene, q * (i - 9) / 15, i)[0])
    assert np.nanmax(record.marker_error) < 2e-3
    acc = accuracy(hand, tracker.q[None], q[None], hand.keypoint_positions(q)[None])
    assert acc.keypoint_mm < 8.0
    assert set(record.ms) == {"detect", "triangulate", "register", "ik", "filter", "total"}


def test_lost_and_one_camera_markers_are_missing_not_errors(hand, scene, lut):
    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
    q = hand.neutral()
    frame, truth = _frame(scene, q, 0)
    tracker.step(frame)
    # the ring marker disappears from the right image for 10 frames
    k = hand.marker_names.index("ring")
    for i in range(1, 11):
        frame, truth = _frame(scene, q, i)
        right = frame.right.copy()
        x, y = np.round(truth.uv_right[k]).astype(int)
        right[y - 14:y + 14, x - 14:x + 14] = scene.backgrounds[1][y - 14:y + 14, x - 14:x + 14]
        record = tracker.step(StereoFrame(i, frame.t, frame.left, right))
        assert not tracker.stats.seen_right[k] and tracker.stats.seen_left[k]
        if i > 3:  # after the short prediction, missing
            assert np.isnan(record.markers[k]).all() and np.isnan(record.marker_error[k])
        others = np.delete(np.arange(6), k)
        assert np.isfinite(record.markers[others]).all()
    # all markers gone (lens covered): the tracker keeps its pose and goes on
    blank = np.zeros_like(frame.left)
    for i in range(11, 16):
        record = tracker.step(StereoFrame(i, i / 30.0, blank, blank))
    assert np.isnan(record.markers).all() and np.all(np.isfinite(record.q))
    # dropped frames (indices jump) are fine
    frame, _ = _frame(scene, q, 40)
    record = tracker.step(frame)
    assert record.frame == 40 and np.isfinite(record.markers).all()


def test_a_mismatched_stereo_pair_is_rejected(hand, scene, lut):
    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
    q = hand.neutral()
    frame, truth = _frame(scene, q, 0)
    tracker.step(frame)
    # move the thumb marker in the right image 40 px up: off its epipolar line
    k = hand.marker_names.index("thumb")
    right = frame.right.copy()
    x, y = np.round(truth.uv_right[k]).astype(int)
    marker = right[y - 9:y + 9, x - 9:x + 9].copy()
    right[y - 9:y + 9, x - 9:x + 9] = scene.backgrounds[1][y - 9:y + 9, x - 9:x + 9]
    right[y - 49:y - 31, x - 9:x + 9] = marker
    record = tracker.step(StereoFrame(1, 1 / 30.0, frame.left, right))
    assert tracker.stats.rejected[k] and np.isnan(record.markers[k]).all()
    assert np.isfinite(np.delete(record.markers, k, axis=0)).all()


def test_paper_configuration_reuses_the_previous_centroid(hand, scene, lut):
    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration(), config=TrackerConfig.paper())
    frame, truth = _frame(scene, hand.neutral(), 0)
    first = tracker.step(frame)
    blank = np.zeros_like(frame.left)
    for i in range(1, 20):
        record = tracker.step(StereoFrame(i, i / 30.0, blank, blank))
    np.testing.assert_allclose(record.markers, first.markers, atol=1e-9)  # frozen, as in the paper


def test_wrong_image_size_is_a_clear_error(hand, scene, lut):
    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
    small = np.zeros((240, 320, 3), np.uint8)
    with pytest.raises(InputError, match="320x240.*640x480"):
        tracker.step(StereoFrame(0, 0.0, small, small))


def test_a_registration_of_another_hand_model_is_refused(hand, scene, lut):
    from dataclasses import replace

    registration = scene.true_registration()
    Tracker(hand, scene.rig, lut, registration=replace(registration, side=hand.side,
                                                        hand_length=hand.hand_length))
    with pytest.raises(InputError, match="left hand.*right hand"):
        Tracker(hand, scene.rig, lut, registration=replace(registration, side="left"))
    with pytest.raises(InputError, match="hand_length 0.190 m.*0.200 m"):
        Tracker(hand, scene.rig, lut, registration=replace(registration, hand_length=0.19))


def test_smoothing_reduces_jitter_at_rest(hand, scene, lut):
    rng = np.random.default_rng(0)
    q_true = np.zeros((60, hand.nq))
    q_raw = q_true + rng.normal(0, np.radians(0.5), q_true.shape)
    t = np.arange(60) / 30.0
    rest = np.ones(len(q_true), bool)  # the hand never moves
    raw, filtered = jitter_at_rest(q_raw, t, rest, SmoothingConfig())
    assert raw == pytest.approx(0.5, rel=0.15) and filtered < 0.5 * raw


def test_smoothing_filters_the_output_not_the_warm_start(hand, scene, lut):
    """With smoothing the second frame's output lies between the previous output and the raw IK
    solution (and differs from it); without smoothing the output is the raw solution."""
    q_moved = hand.neutral()
    for j in ("index_mp_pitch", "index_pip", "middle_pip", "wrist_pitch"):
        q_moved[hand.q_index[j]] = -0.3
    frames = [_frame(scene, hand.neutral(), 0)[0], _frame(scene, q_moved, 1)[0]]
    outputs = {}
    for smoothing in (SmoothingConfig(), None):
        tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration(),
                          config=TrackerConfig(smoothing=smoothing))
        outputs[smoothing is not None] = [(tracker.step(frame).q, tracker.q) for frame in frames]
    (first, raw_first), (second, raw_second) = outputs[True]
    np.testing.assert_array_equal(first, raw_first)  # the first sample passes through the filter
    moved = np.abs(raw_second - first) > 1e-3
    assert moved.sum() >= 4  # the IK followed the flexed joints
    assert np.all(np.abs(second - raw_second)[moved] > 1e-4)  # the output lags the raw solution ...
    lo, hi = np.minimum(first, raw_second), np.maximum(first, raw_second)
    assert np.all((second >= lo - 1e-12) & (second <= hi + 1e-12))  # ... between it and the last output
    assert np.all(np.abs(second - first)[moved] > 1e-4)  # and moves toward it
    # the raw solutions do not depend on the output filter
    np.testing.assert_allclose(raw_second, outputs[False][1][1], atol=1e-12)
    for output, raw in outputs[False]:
        np.testing.assert_array_equal(output, raw)  # no smoothing: the output is the raw solution


def test_neutral_hold_needs_unbroken_still_frames():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(6, 3))
    hold = NeutralHold(frames=5, max_spread=0.004)
    for _ in range(4):
        assert not hold.add(base + rng.normal(0, 1e-4, (6, 3)))
    broken = base.copy()
    broken[2] = np.nan
    assert not hold.add(broken) and hold.collected == 0  # a lost marker restarts the hold
    results = [hold.add(base + rng.normal(0, 1e-4, (6, 3))) for _ in range(5)]
    assert results == [False] * 4 + [True]
    moving = NeutralHold(frames=5)
    assert not any(moving.add(base + 0.01 * i) for i in range(20))  # 1 cm per frame is not a hold
    with pytest.raises(InputError):
        NeutralHold(frames=0)


def test_status_line_reports_fps_stages_markers_and_residual(hand):
    from handpin.io.frame import FrameRecord

    stream = io.StringIO()
    status = StatusLine(total_frames=10, stream=stream, interval=0.0)
    for i in range(10):
        err = np.full(6, 0.0012)
        err[3] = np.nan
        status.update(FrameRecord(frame=i, t=i / 30, q=np.zeros(27), joint_names=hand.joint_names,
                                  markers=np.zeros((6, 3)), marker_error=err,
                                  ms={"detect": 1.0, "triangulate": 0.1, "ik": 0.4, "total": 1.6},
                                  seen=np.arange(6) != 3))
    status.close()
    last = stream.getvalue().strip().splitlines()[-1]
    assert "10/10" in last and "fps" in last and "detect 1.00" in last and "markers 5/6" in last
    assert "residual 1.2 mm" in last
