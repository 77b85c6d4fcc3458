"""The Tracker on synthetic frames: registration from the hold, lost and mismatched markers, state."""

import io

import cv2
import numpy as np
import pytest

import handpin
from handpin.cli.status import StatusLine
from handpin.exceptions import InputError
from handpin.io.capture import StereoFrame
from handpin.stages.camera_delay import DELAY_MIN_S
from handpin.synthetic import SyntheticScene
from handpin.synthetic.camera_effects import CameraEffects
from handpin.synthetic.evaluation import accuracy, jitter_at_rest
from handpin.synthetic.motions import natural_sequence
from handpin.tracker import SmoothingConfig, Tracker, TrackerConfig
from handpin.vision.candidates import MAX_PER_MARKER


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=5)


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
    assert set(record.ms) == {"detect", "triangulate", "register", "ik", "filter", "total", "latency"}


def test_one_camera_markers_are_placed_on_their_ray_and_lost_ones_missing(hand, scene, lut):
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
        right[y - 14 : y + 14, x - 14 : x + 14] = scene.backgrounds[1][y - 14 : y + 14, x - 14 : x + 14]
        record = tracker.step(StereoFrame(i, frame.t, frame.left, right))
        assert not tracker.stats.seen_right[k] and tracker.stats.seen_left[k]
        # from the left image alone: on its ray (to a mm), at the model's depth (to a cm); the right's view lacking
        assert record.marker_state[k] == "one" and tracker.stats.one[k] and tracker.missing() == ["ring R"]
        placed, true = tracker.stats.points_cam[k], truth.markers_camera[k]
        across = np.linalg.norm(np.cross(placed, true)) / np.linalg.norm(true)  # off the left camera's true ray
        assert 1e3 * across < 1.0 and 1e3 * np.linalg.norm(placed - true) < 10.0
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
    marker = right[y - 9 : y + 9, x - 9 : x + 9].copy()
    right[y - 9 : y + 9, x - 9 : x + 9] = scene.backgrounds[1][y - 9 : y + 9, x - 9 : x + 9]
    right[y - 49 : y - 31, x - 9 : x + 9] = marker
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
    Tracker(hand, scene.rig, lut, registration=replace(registration, side=hand.side, hand_length=hand.hand_length))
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
        tracker = Tracker(
            hand, scene.rig, lut, registration=scene.true_registration(), config=TrackerConfig(smoothing=smoothing)
        )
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


def test_status_line_reports_fps_stages_markers_and_residual(hand):
    from handpin.io.frame import FrameRecord

    stream = io.StringIO()
    status = StatusLine(total_frames=10, stream=stream, interval=0.0)
    for i in range(10):
        err = np.full(6, 0.0012)
        err[3] = np.nan
        status.update(
            FrameRecord(
                frame=i,
                t=i / 30,
                q=np.zeros(27),
                joint_names=hand.joint_names,
                markers=np.zeros((6, 3)),
                marker_error=err,
                ms={"detect": 1.0, "triangulate": 0.1, "ik": 0.4, "total": 1.6},
                seen=np.arange(6) != 3,
            )
        )
    status.close()
    last = stream.getvalue().strip().splitlines()[-1]
    assert "10/10" in last and "fps" in last and "detect 1.00" in last and "3-D markers 5/6" in last
    assert "residual 1.2 mm" in last


# ---------------------------------------------------------------- issue 10: clutter, refusals, diagnostics
def _disc(image, uv, color, radius=6):
    out = image.copy()
    cv2.circle(out, tuple(int(round(v)) for v in uv), radius, color, -1, lineType=cv2.LINE_AA)
    return out


def _marker_color(image, uv):
    """The mean BGR of the 3x3 pixels at a marker's centre (the renderer's shading of its colour)."""
    x, y = (int(round(v)) for v in uv)
    return tuple(int(c) for c in image[y - 1 : y + 2, x - 1 : x + 2].reshape(-1, 3).mean(axis=0))


def _hide(image, background, uv, r=14):
    out = image.copy()
    x, y = (int(round(v)) for v in uv)
    out[y - r : y + r, x - r : x + r] = background[y - r : y + r, x - r : x + r]
    return out


def test_registers_beside_a_look_alike_and_keeps_a_hidden_marker_missing(hand, scene, lut):
    """A disc of the index marker's colour, 12 cm from the hand and seen by both cameras (a consistent stereo
    pair in the working volume), stands in for no marker: not during registration, not when the index is hidden."""
    k = hand.marker_names.index("index")
    q0 = hand.neutral()
    first, _, truth0 = scene.render(q0, 0, 0.0)
    color = _marker_color(first, truth0.uv_left[k])
    look_alike = truth0.markers_camera[k] + (0.12, 0.04, 0.02)
    uv_l, uv_r = scene.rig.project(look_alike[None])
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)

    def step(i, hide=False):
        left, right, truth = scene.render(q0, i, i / 30.0)
        left, right = _disc(left, uv_l[0], color), _disc(right, uv_r[0], color)
        if hide:
            left = _hide(left, scene.backgrounds[0], truth.uv_left[k])
            right = _hide(right, scene.backgrounds[1], truth.uv_right[k])
        return tracker.step(StereoFrame(i, i / 30.0, left, right))

    def is_candidate():
        cands = tracker.stats.candidates
        return any(np.hypot(*(np.array(c.uv) - uv_l[0])) < 1.5 for c in cands[0].accepted[k]) and any(
            np.hypot(*(np.array(c.uv) - uv_r[0])) < 1.5 for c in cands[1].accepted[k]
        )

    records = [step(0)]
    assert is_candidate()  # the look-alike passes the marker gate in both images
    records += [step(i) for i in range(1, 12)]
    assert tracker.registered and tracker.registration_problem is None, messages
    assert [r.registered for r in records[:9]] == [False] * 9 and records[-1].registered
    np.testing.assert_allclose(tracker.stats.uv_left[k], truth0.uv_left[k], atol=1.0)  # the hand does not move
    truth = scene.true_registration()
    markers = hand.marker_positions(q0) @ scene.cMm.rotation.T + scene.cMm.translation
    np.testing.assert_allclose(tracker.registration.apply(markers), truth.apply(markers), atol=1e-3)
    # the index marker hidden in both images: missing for as long as it is hidden, the look-alike never used
    searched = False
    for i in range(12, 40):
        record = step(i, hide=True)
        searched |= is_candidate()
        assert np.isnan(record.markers[k]).all() or i < 12 + 4, i  # at most the short occlusion fill-in
        assert not np.isclose(tracker.stats.uv_left[k], uv_l[0], atol=1.5).all()
        assert not np.isclose(tracker.stats.uv_right[k], uv_r[0], atol=1.5).all()
    assert searched and tracker.stats.assignment_reasons[k] == "far from the prediction"
    assert set(tracker.missing()) == {"index L", "index R"}
    assert np.isfinite(np.delete(record.markers, k, axis=0)).all()
    # and found again when it comes back
    record = step(40)
    assert np.isfinite(record.markers[k]).all() and tracker.missing() == []


def test_registers_when_larger_look_alikes_crowd_out_the_marker(hand, scene, lut):
    """More discs of the thumb's colour than the detector keeps before any size is known (twice its cap), each
    larger than the thumb marker looks, in both images: it keeps only the largest few candidates of a colour, so
    the thumb is first found where the other markers say it should be (the neutral hand placed on them), and the
    hand is registered as on a plain background."""
    k = hand.marker_names.index("thumb")
    rng = np.random.default_rng(4)
    q0 = hand.neutral()
    first, _, truth0 = scene.render(q0, 0, 0.0)
    color = _marker_color(first, truth0.uv_left[k])
    spots = [[], []]
    for side, uv in enumerate((truth0.uv_left, truth0.uv_right)):
        while len(spots[side]) < 2 * MAX_PER_MARKER + 1:
            spot = rng.uniform((20, 20), (620, 460))
            if np.min(np.linalg.norm(uv - spot, axis=1)) > 60:  # away from the hand's markers
                spots[side].append(spot)
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    for i in range(14):
        left, right, truth = scene.render(q0, i, i / 30.0)
        for spot_l, spot_r in zip(*spots, strict=True):
            left, right = _disc(left, spot_l, color, radius=9), _disc(right, spot_r, color, radius=9)
        tracker.step(StereoFrame(i, i / 30.0, left, right))
        if i == 0:  # the thumb is not among the candidates kept, at first
            kept = tracker.stats.candidates[0].accepted[k]
            assert not any(np.hypot(*(np.array(c.uv) - truth.uv_left[k])) < 2 for c in kept)
    assert tracker.registered, tracker.registration_problem
    np.testing.assert_allclose(tracker.stats.uv_left[k], truth.uv_left[k], atol=1.0)
    np.testing.assert_allclose(tracker.stats.uv_right[k], truth.uv_right[k], atol=1.0)


def test_a_mirrored_hand_is_refused_with_the_fix(hand, lut):
    """The markers of a left hand against the right-hand model: never registered, never a joint angle, and told."""
    left_hand = handpin.load_hand(side="left")
    scene = SyntheticScene(left_hand, seed=5)
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    for i in range(45):
        left, right, _ = scene.render(left_hand.neutral(), i, i / 30.0)
        record = tracker.step(StereoFrame(i, i / 30.0, left, right))
        assert not record.registered and record.to_dict()["q"] is None
    assert not tracker.registered and tracker.ever_triangulated
    assert "use --side left" in tracker.registration_problem
    assert sum("use --side left" in m for m in messages) == 1  # said once, not every hold
    assert tracker.stats.triangulated.all()  # the markers themselves were fine


def test_swapped_cameras_are_named(hand, scene, lut):
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    for i in range(20):
        left, right, _ = scene.render(hand.neutral(), i, i / 30.0)
        record = tracker.step(StereoFrame(i, i / 30.0, right, left))  # the images in the wrong order
    assert not tracker.registered and not record.registered
    assert tracker.registration_problem is not None and "--cams RIGHT LEFT" in tracker.registration_problem
    assert "swapped" in messages[-1]
    # the right order: registered, and the problem is gone
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    for i in range(12):
        left, right, _ = scene.render(hand.neutral(), i, i / 30.0)
        tracker.step(StereoFrame(i, i / 30.0, left, right))
    assert tracker.registered and tracker.registration_problem is None and tracker.ever_triangulated


def test_missing_names_the_marker_and_camera(hand, scene, lut):
    tracker = Tracker(
        hand, scene.rig, lut, registration=scene.true_registration(), config=TrackerConfig(occlusion="none")
    )
    q = hand.neutral()
    left, right, truth = scene.render(q, 0, 0.0)
    tracker.step(StereoFrame(0, 0.0, left, right))
    assert tracker.missing() == [] and tracker.stats.assignment_reasons == (None,) * 6
    thumb, ring = hand.marker_names.index("thumb"), hand.marker_names.index("ring")
    left, right, truth = scene.render(q, 1, 1 / 30.0)
    left = _hide(left, scene.backgrounds[0], truth.uv_left[thumb])
    right = _hide(right, scene.backgrounds[1], truth.uv_right[ring])
    tracker.step(StereoFrame(1, 1 / 30.0, left, right))
    assert tracker.missing() == ["thumb L", "ring R"]
    # each still has the other image's ray: placed on it at the model's depth (one image), reasons kept
    assert tracker.stats.one[[thumb, ring]].all() and not np.delete(tracker.stats.one, [thumb, ring]).any()
    np.testing.assert_allclose(tracker.stats.points_cam[[thumb, ring]], truth.markers_camera[[thumb, ring]], atol=2e-3)
    assert np.isfinite(tracker.stats.points_cam).all()
    assert tracker.stats.assignment_reasons[thumb] == "not in the left image"
    assert tracker.stats.assignment_reasons[ring] == "not in the right image"
    # the thumb's right blob and the ring's left one were still taken (for a short fill-in)
    assert tracker.stats.seen_right[thumb] and tracker.stats.seen_left[ring]
    blank = np.zeros_like(left)
    tracker.step(StereoFrame(2, 2 / 30.0, blank, blank))
    assert tracker.missing() == [f"{name} {c}" for name in hand.marker_names for c in ("L", "R")]
    assert not tracker.stats.triangulated.any() and tracker.ever_triangulated


def test_a_rig_that_does_not_fit_the_images_never_triangulates(hand, scene, lut):
    """The chessboard rig of another camera pair: no consistent pair, so nothing is registered or triangulated."""
    from dataclasses import replace

    wrong = replace(scene.rig, T=np.array([0.0, 0.12, 0.0]))  # a vertical baseline instead of a horizontal one
    tracker = Tracker(hand, wrong, lut, config=TrackerConfig(hold_frames=10))
    for i in range(15):
        left, right, _ = scene.render(hand.neutral(), i, i / 30.0)
        record = tracker.step(StereoFrame(i, i / 30.0, left, right))
    assert not tracker.ever_triangulated and not tracker.registered and not record.registered


# ---------------------------------------------------------------- issue 12: camera times, delay, latency, time steps
def test_records_carry_the_cameras_times_the_trackers_delay_and_the_latency(hand, scene, lut):
    import time

    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
    assert tracker.delay_ms is None  # no estimate until the delay estimator has one
    frame, _ = _frame(scene, hand.neutral(), 0)
    record = tracker.step(frame)
    assert record.t_cams == (0.0, 0.0) and record.skew_ms is None  # a frame without camera times: both at t
    assert 0.0 < record.ms["latency"] < 1000.0
    assert record.ms["latency"] >= record.ms["total"] - 0.5  # capture to output covers the whole pipeline

    left, right, _ = scene.render(hand.neutral(), 1, 1 / 30.0)
    grabbed = time.monotonic() - 0.020  # grabbed 20 ms before it reached the tracker
    frame = StereoFrame(1, 1 / 30.0, left, right, t_left=1 / 30.0 - 0.002, t_right=1 / 30.0 + 0.011, t_capture=grabbed)
    tracker = Tracker(
        hand, scene.rig, lut, registration=scene.true_registration(), config=TrackerConfig(delay=13.0)
    )  # a known delay (--delay-ms 13)
    record = tracker.step(frame)
    assert record.t_cams == pytest.approx((1 / 30.0 - 0.002, 1 / 30.0 + 0.011)) and record.skew_ms == 13.0
    assert 20.0 + record.ms["total"] - 0.5 <= record.ms["latency"] < 20.0 + record.ms["total"] + 200.0
    obj = record.to_dict()
    assert obj["skew_ms"] == 13.0 and obj["t_cams"] == pytest.approx([1 / 30.0 - 0.002, 1 / 30.0 + 0.011], abs=1e-6)


def test_the_output_filter_uses_the_real_time_step_after_lost_frames(hand, scene, lut):
    """The same two images with lost frames between them: the One Euro filter follows farther."""
    q_moved = hand.neutral()
    for j in ("index_mp_pitch", "index_pip", "middle_pip", "wrist_pitch"):
        q_moved[hand.q_index[j]] = -0.3
    first = _frame(scene, hand.neutral(), 0)[0]
    moved = _frame(scene, q_moved, 1)[0]
    lag = {}
    for lost in (0, 3):
        tracker = Tracker(
            hand,
            scene.rig,
            lut,
            registration=scene.true_registration(),
            config=TrackerConfig(smoothing=SmoothingConfig()),
        )
        tracker.step(first)
        t = (1 + lost) / 30.0
        out = tracker.step(StereoFrame(1 + lost, t, moved.left, moved.right, dropped_before=lost)).q
        lag[lost] = np.abs(out - tracker.q).sum()
    assert lag[3] < 0.8 * lag[0]


def test_status_line_shows_the_latency_and_once_known_the_delay(hand):
    from handpin.io.frame import FrameRecord

    status = StatusLine(total_frames=None, stream=io.StringIO(), interval=1e9)
    for i in range(5):
        status.update(
            FrameRecord(
                frame=i,
                t=i / 30,
                q=np.zeros(27),
                joint_names=hand.joint_names,
                markers=np.zeros((6, 3)),
                marker_error=np.full(6, 0.001),
                ms={"detect": 1.0, "total": 2.0, "latency": 3.0 + 0.1 * i},
                skew_ms=None if i < 4 else 12.25,
            )
        )
    assert "| lat  3.2 ms |" in status.line() and "delay 12.2 ms" in status.line()  # fixed widths
    status = StatusLine(total_frames=None, stream=io.StringIO(), interval=1e9)
    status.update(
        FrameRecord(
            frame=0,
            t=0.0,
            q=np.zeros(27),
            joint_names=hand.joint_names,
            markers=np.zeros((6, 3)),
            marker_error=np.full(6, 0.001),
            ms={"total": 2.0},
        )
    )
    assert "lat" not in status.line() and "delay" not in status.line()  # records of before: nothing invented


# ---------------------------------------------------------------- registration without one marker
def _behind(image, uv, color, radius):
    """A disc of a marker's colour partly behind it (to its right): the marker's blob merges with it."""
    return _disc(image, uv + (0.9 * radius, 0.0), color, radius=int(round(1.3 * radius)))


def test_registers_without_a_marker_that_merges_with_a_same_colour_object(hand, scene, lut):
    """In the right image the thumb marker merges with a disc of its colour behind it for the whole hold: the
    blob is larger than a still marker can be there (no motion smears it), so the thumb is not triangulated;
    the hand is registered from the other five after half a hold more, and the log says so."""
    k = hand.marker_names.index("thumb")
    q0 = hand.neutral()
    first, _, truth0 = scene.render(q0, 0, 0.0)
    color = _marker_color(first, truth0.uv_left[k])
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    registered = []
    for i in range(18):
        left, right, truth = scene.render(q0, i, i / 30.0)
        right = _behind(right, truth.uv_right[k], color, truth.radius_right[k])
        record = tracker.step(StereoFrame(i, i / 30.0, left, right))
        registered.append(record.registered)
    assert tracker.registered and tracker.registration_problem is None, messages
    assert registered.index(True) == 14, messages  # 10 frames still, then 5 more waiting for the sixth marker
    line = next(m for m in messages if m.startswith("registered"))
    assert line.startswith(
        "registered without the thumb marker (not triangulated in 10 of the 10 frames of the hold: "
        "blob too large for its distance) from 10 frames: residual "
    ), line
    truth_reg = scene.true_registration()
    markers = hand.marker_positions(q0) @ scene.cMm.rotation.T + scene.cMm.translation
    np.testing.assert_allclose(tracker.registration.apply(markers), truth_reg.apply(markers), atol=1e-3)
    # the merged blob is never the thumb's: it is placed on the left image's ray; once the object is gone it is
    # a marker again
    assert record.marker_state[k] == "one" and tracker.stats.assignment_reasons[k] == "blob too large for its distance"
    assert np.isfinite(np.delete(record.markers, k, axis=0)).all()
    for i in range(18, 21):
        record = tracker.step(_frame(scene, q0, i)[0])
    assert np.isfinite(record.markers).all() and np.nanmax(record.marker_error) < 2e-3


def test_registers_without_a_marker_hidden_for_the_whole_hold(hand, scene, lut):
    """The thumb never in the right image: the hold waits half a hold more for it, then registers from five."""
    k = hand.marker_names.index("thumb")
    q0 = hand.neutral()
    messages = []
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    registered = []
    for i in range(22):
        left, right, truth = scene.render(q0, i, i / 30.0)
        right = _hide(right, scene.backgrounds[1], truth.uv_right[k])
        registered.append(tracker.step(StereoFrame(i, i / 30.0, left, right)).registered)
    assert registered.index(True) == 14  # 10 frames still, then 5 more waiting for the sixth marker
    assert messages[1].startswith(
        "registered without the thumb marker (not triangulated in 10 of the 10 frames "
        "of the hold: not in the right image) from 10 frames: residual "
    ), messages
    truth_reg = scene.true_registration()
    markers = hand.marker_positions(q0) @ scene.cMm.rotation.T + scene.cMm.translation
    np.testing.assert_allclose(tracker.registration.apply(markers), truth_reg.apply(markers), atol=1e-3)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="thumb and little off to either side of the hand roll the coarse fit: the other markers then fit within "
    "what real hands leave (known limit of the coarse proportions, docs/tracking.md)",
)
def test_two_markers_off_are_refused(hand, scene, lut):
    """Five markers are the fewest a registration rests on."""
    q0 = hand.neutral()
    thumb, little = hand.marker_names.index("thumb"), hand.marker_names.index("little")
    first, _, truth0 = scene.render(q0, 0, 0.0)
    colors = {k: _marker_color(first, truth0.uv_left[k]) for k in (thumb, little)}
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    for i in range(25):
        left, right, truth = scene.render(q0, i, i / 30.0)
        for k in (thumb, little):
            right = _behind(right, truth.uv_right[k], colors[k], truth.radius_right[k])
        assert not tracker.step(StereoFrame(i, i / 30.0, left, right)).registered
    assert tracker.registration_problem is not None


@pytest.mark.slow
def test_a_mirrored_hand_with_one_marker_off_is_refused_with_the_hint(hand, scene, lut):
    """Leaving one marker out never admits a mirrored hand."""
    thumb = hand.marker_names.index("thumb")
    left_hand = handpin.load_hand(side="left")
    mirrored = SyntheticScene(left_hand, seed=5)
    first, _, truth0 = mirrored.render(left_hand.neutral(), 0, 0.0)
    color = _marker_color(first, truth0.uv_left[thumb])
    messages = []
    tracker = Tracker(hand, mirrored.rig, lut, config=TrackerConfig(hold_frames=10), log=messages.append)
    for i in range(25):
        left, right, truth = mirrored.render(left_hand.neutral(), i, i / 30.0)
        right = _behind(right, truth.uv_right[thumb], color, truth.radius_right[thumb])
        assert not tracker.step(StereoFrame(i, i / 30.0, left, right)).registered
    assert tracker.registration_problem.endswith("use --side left"), messages


def test_a_marker_lost_after_dropped_frames_is_predicted_over_the_real_time_step(hand, scene, lut):
    """Frames 10 and 11 lost, and the index marker hidden from the left camera in frame 12: its filled-in
    centroid is extrapolated over the three frame periods that really passed, not over one."""
    k = hand.marker_names.index("index")

    def q_at(i):
        q = hand.neutral()
        q[hand.q_index["elbow_yaw"]] = 0.012 * i  # the whole hand swings sideways at constant speed
        return q

    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
    for i in range(10):
        tracker.step(_frame(scene, q_at(i), i)[0])
    left, right, truth = scene.render(q_at(12), 12, 12 / 30.0)
    left = _hide(left, scene.backgrounds[0], truth.uv_left[k])
    tracker.step(StereoFrame(12, 12 / 30.0, left, right, dropped_before=2))
    assert not tracker.stats.seen_left[k] and tracker.stats.triangulated[k]  # filled in, then triangulated
    error = np.linalg.norm(tracker.stats.points_cam[k] - truth.markers_camera[k])
    _, _, truth_10 = scene.render(q_at(10), 10, 10 / 30.0)
    stride = np.linalg.norm(truth.markers_camera[k] - truth_10.markers_camera[k])  # two frames of motion
    print(f"\nprediction error {1e3 * error:.2f} mm over a two-frame stride of {1e3 * stride:.2f} mm")
    assert stride > 0.01 and error < 0.25 * stride


# ---------------------------------------------------------------- the delay between the cameras, in the tracker
SPEED = 2.0  # twice the demo's speed


def _fast_motion(hand, seconds, seed=0):
    """Natural motion at twice the demo's speed from the neutral pose (the tracker's start): (F, 27) at 30 fps."""
    q = natural_sequence(hand, max(SPEED * seconds, 7.0), 30.0, np.random.default_rng(seed), neutral_hold=1.0)
    return q[:: int(SPEED)][: int(round(seconds * 30.0))]


def _run(hand, scene, frames, lut, delay):
    """Track the frames with ``TrackerConfig(delay=delay)``: the records and the (unfiltered) solutions."""
    tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration(), config=TrackerConfig(delay=delay))
    records, qs = [], []
    for frame in frames:
        records.append(tracker.step(frame))
        qs.append(tracker.q)
    return tracker, records, np.stack(qs)


@pytest.fixture(scope="module")
def late_right_camera(hand):
    """4 s of fast natural motion with the right camera exposing 17 ms after the left one (index-aligned files)."""
    scene = SyntheticScene(hand, seed=0, effects=CameraEffects(right_delay_s=0.017))
    frames, truths = [], []
    for index, t, left, right, truth in scene.frames(_fast_motion(hand, 4.0)):
        frames.append(StereoFrame(index, t, left, right))
        truths.append(truth)
    return scene, frames, truths


@pytest.mark.slow
def test_a_late_right_camera_is_estimated_and_compensated(hand, lut, late_right_camera):
    scene, frames, truths = late_right_camera
    q_true, keypoints = np.stack([t.q for t in truths]), np.stack([t.keypoints for t in truths])
    error = {}
    for delay in ("off", "estimate", 17.0):
        tracker, records, qs = _run(hand, scene, frames, lut, delay)
        delays = [r.skew_ms for r in records]
        if delay == "off":
            assert tracker.delay_ms is None and all(s is None for s in delays)
            assert all(r.to_dict()["skew_ms"] is None for r in records)
        elif delay == "estimate":
            assert all(s is not None and s == pytest.approx(17.0, abs=3.0) for s in delays[60:])  # after 2 s
        else:
            assert all(s == 17.0 for s in delays)  # a known delay from the first frame on
        error[delay] = accuracy(hand, qs, q_true, keypoints, np.stack([r.marker_error for r in records]))
    print(
        "\nkeypoint / tip error [mm]: "
        + ", ".join(f"{k} {a.keypoint_mm:.1f} / {a.tip_mm:.1f}" for k, a in error.items())
    )
    for compensated in ("estimate", 17.0):
        assert error[compensated].keypoint_mm < 0.8 * error["off"].keypoint_mm
        assert error[compensated].tip_mm < 0.8 * error["off"].tip_mm


@pytest.mark.slow
def test_synchronised_cameras_track_as_without_the_estimator(hand, scene, lut):
    """The estimate comes out near 0; under DELAY_MIN_S nothing is compensated: the very same solutions."""
    frames = [StereoFrame(index, t, left, right) for index, t, left, right, _ in scene.frames(_fast_motion(hand, 3.0))]
    _, off, q_off = _run(hand, scene, frames, lut, "off")
    tracker, estimated, q_estimated = _run(hand, scene, frames, lut, "estimate")
    assert tracker.delay_ms is not None and abs(tracker.delay_ms) < 1e3 * DELAY_MIN_S
    np.testing.assert_array_equal(q_estimated, q_off)
    np.testing.assert_array_equal(np.stack([r.markers for r in estimated]), np.stack([r.markers for r in off]))


def test_the_skew_setting_is_checked_and_the_paper_leaves_the_delay_alone():
    assert TrackerConfig().delay == "estimate" and TrackerConfig.paper().delay == "off"
    assert TrackerConfig.paper(delay=8.0).delay == 8.0
    for bad in ("auto", float("nan"), 1500.0, True, None):
        with pytest.raises(InputError, match="delay"):
            TrackerConfig(delay=bad)


@pytest.mark.slow
def test_a_full_frame_late_camera_keeps_fast_markers_paired(hand, lut):
    """One frame late, the right image of the frame before shows the left one's instant: a fast marker is paired
    there through its own blob of that frame, even where its pair failed then, as often as with synchronised cameras."""
    motion = _fast_motion(hand, 4.0)
    counts, tips = {}, {}
    for delay in (0.0, 1.0 / 30.0):
        scene = SyntheticScene(hand, seed=0, clutter=False, effects=CameraEffects(right_delay_s=delay))
        frames, truths = [], []
        for index, t, left, right, truth in scene.frames(motion):
            frames.append(StereoFrame(index, t, left, right))
            truths.append(truth)
        _, records, qs = _run(hand, scene, frames, lut, 1e3 * delay if delay else "off")
        counts[delay] = int(np.stack([r.seen for r in records]).sum())
        tips[delay] = accuracy(
            hand, qs, np.stack([t.q for t in truths]), np.stack([t.keypoints for t in truths])
        ).tip_mm
    print(f"\nmarkers triangulated: {counts}; tip error [mm]: {tips}")
    assert counts[1.0 / 30.0] >= 0.97 * counts[0.0]
    assert tips[1.0 / 30.0] < 1.15 * tips[0.0]
