"""DelayEstimator: the right camera's delay from the marker tracks, and its compensation."""

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic import rig_for_hand
from handpin.synthetic.camera_effects import interpolate_q
from handpin.synthetic.motions import natural_sequence
from handpin.vision.delay import DelayEstimator
from handpin.vision.delay_compensation import compensate, compensate_candidates
from handpin.vision.occlusion import OcclusionFilter

FPS = 30.0
SPEED = 2.0  # twice the demo's speed
NOISE_PX = 0.3


@pytest.fixture(scope="module")
def setup(hand):
    rig, cMm = rig_for_hand(hand)
    return hand, rig, cMm


def tracks(setup, delay, seconds=2.5, seed=0, still=False):
    """Per frame (t, uv_left, uv_right, markers at the left instant [m, left camera]); index-aligned files."""
    hand, rig, cMm = setup
    rng = np.random.default_rng(seed)
    qs = natural_sequence(hand, max(SPEED * seconds + 1.0, 6.0), FPS, rng, neutral_hold=0.0)
    frames = []
    for i in range(int(round(seconds * FPS))):
        t = i / FPS
        ql = interpolate_q(qs, FPS / SPEED, 0.0 if still else t)
        qr = interpolate_q(qs, FPS / SPEED, 0.0 if still else t + delay)
        p_left = hand.marker_positions(ql) @ cMm.rotation.T + cMm.translation
        p_right = hand.marker_positions(qr) @ cMm.rotation.T + cMm.translation
        uv_l = rig.project_camera(p_left, "left") + rng.normal(0.0, NOISE_PX, (6, 2))
        uv_r = rig.project_camera(p_right, "right") + rng.normal(0.0, NOISE_PX, (6, 2))
        frames.append((t, uv_l, uv_r, p_left))
    return frames


@pytest.mark.parametrize("delay_ms", [0.0, 8.0, 17.0, 33.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_delay_is_estimated_within_3_ms_after_2_s_of_motion(setup, delay_ms, seed):
    estimator = DelayEstimator(setup[1])
    for t, uv_l, uv_r, _ in tracks(setup, delay_ms / 1e3, seconds=2.0, seed=seed):
        estimator.update(uv_l, uv_r, t, t)
    assert estimator.delay_ms is not None
    assert estimator.delay_ms == pytest.approx(delay_ms, abs=3.0)
    assert estimator.last_fit is not None and estimator.last_fit.uncertainty_s < 0.002


def test_a_still_hand_gives_no_estimate_and_keeps_a_previous_one(setup):
    estimator = DelayEstimator(setup[1])
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=2.0, still=True):
        assert estimator.update(uv_l, uv_r, t, t) is None
    assert estimator.delay_ms is None and estimator.last_fit is not None
    assert estimator.last_fit.motion_px_s < estimator.min_motion_px_s
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=2.0):
        estimator.update(uv_l, uv_r, t, t)
    known = estimator.delay_ms
    assert known == pytest.approx(17.0, abs=3.0)
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=2.0, still=True):
        estimator.update(uv_l, uv_r, 10.0 + t, 10.0 + t)
    assert estimator.delay_ms == known


@pytest.mark.parametrize("delay_ms", [0.0, 33.0])
def test_the_first_estimate_comes_within_a_quarter_second_of_the_motion_after_a_long_hold(setup, delay_ms):
    """The still hold does not dilute the first fit's motion: the first fits look at the last 0.3 s only."""
    estimator = DelayEstimator(setup[1])
    hold = tracks(setup, delay_ms / 1e3, seconds=1.95, still=True)
    for t, uv_l, uv_r, _ in hold:
        estimator.update(uv_l, uv_r, t, t)
    assert estimator.delay_ms is None
    motion = tracks(setup, delay_ms / 1e3, seconds=1.0)
    frames = next(
        i for i, (t, uv_l, uv_r, _) in enumerate(motion) if estimator.update(uv_l, uv_r, 2.0 + t, 2.0 + t) is not None
    )
    assert frames <= 0.25 * FPS  # the 2 s history, still for all but these frames, waited for 11
    assert estimator.delay_ms == pytest.approx(delay_ms, abs=3.0)


def test_the_whole_history_is_fitted_too_while_there_is_no_estimate(setup):
    """Fits of the last moments alone never run here (a window as long as the 2 s run): the regular ones still do."""
    estimator = DelayEstimator(setup[1], first_window_s=2.0)
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=2.0):
        estimator.update(uv_l, uv_r, t, t)
    assert estimator.delay_ms == pytest.approx(17.0, abs=3.0)


def test_the_time_stamps_carry_the_coarse_delay(setup):
    """Live cameras: the right frame's time stamp already 25 ms late, the exposure 17 ms: offset -8 ms."""
    estimator = DelayEstimator(setup[1])
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=2.0):
        estimator.update(uv_l, uv_r, 100.0 + t, 100.025 + t)
    assert estimator.delay_ms == pytest.approx(17.0, abs=3.0)
    assert estimator.offset_s == pytest.approx(-0.008, abs=0.003)


def test_a_fixed_delay_is_used_as_given(setup):
    estimator = DelayEstimator(setup[1], fixed_s=0.010)
    for t, uv_l, uv_r, _ in tracks(setup, 0.017, seconds=1.5):
        assert estimator.update(uv_l, uv_r, t, t + 0.004) == 0.010
    assert estimator.fixed and estimator.delay_ms == pytest.approx(10.0) and estimator.last_fit is None


@pytest.mark.parametrize("delay_ms", [17.0, 33.0])
def test_compensation_reduces_the_triangulation_error_of_moving_markers(setup, delay_ms):
    rig = setup[1]
    estimator = DelayEstimator(rig, fixed_s=delay_ms / 1e3)
    raw, fixed = [], []
    for t, uv_l, uv_r, truth in tracks(setup, delay_ms / 1e3, seconds=2.5, seed=2):
        estimator.update(uv_l, uv_r, t, t)
        left, right = estimator.compensate(uv_l, uv_r)
        np.testing.assert_array_equal(left, uv_l)  # the earlier camera is not moved
        raw.append(np.linalg.norm(rig.triangulate(uv_l, uv_r) - truth, axis=1))
        fixed.append(np.linalg.norm(rig.triangulate(left, right) - truth, axis=1))
    raw_mm, fixed_mm = 1e3 * np.mean(raw[1:]), 1e3 * np.mean(fixed[1:])
    assert fixed_mm < 0.6 * raw_mm, (raw_mm, fixed_mm)
    assert estimator.compensated.all()


def test_compensation_with_the_estimate_and_a_negative_delay(setup):
    """The right camera earlier: the left camera's centroids move back to the right one's instant."""
    estimator = DelayEstimator(setup[1])
    for t, uv_l, uv_r, _ in tracks(setup, -0.012, seconds=2.0, seed=1):
        estimator.update(uv_l, uv_r, t, t)
        left, right = estimator.compensate(uv_l, uv_r)
        np.testing.assert_array_equal(right, uv_r)
    assert estimator.delay_ms == pytest.approx(-12.0, abs=3.0)
    assert estimator.compensated.all() and not np.array_equal(left, uv_l)


def test_compensate_interpolates_per_marker_and_leaves_unknown_markers():
    now = np.array([[10.0, 20.0], [5.0, 5.0], [np.nan, np.nan]])
    history = np.array([[[0.0, 20.0], [np.nan, np.nan], [1.0, 1.0]]])
    out, moved = compensate(now, 1.0, history, [0.0], 0.25)
    np.testing.assert_allclose(out[0], [2.5, 20.0])  # a quarter of the way from the earlier sighting
    np.testing.assert_array_equal(out[1], [5.0, 5.0])  # no earlier sighting: as it was
    assert np.isnan(out[2]).all()
    np.testing.assert_array_equal(moved, [True, False, False])
    older = np.array([[[0.0, 0.0]], [[np.nan, np.nan]]])  # the marker was missed in the frame before
    out, moved = compensate([[4.0, 0.0]], 2.0, older, [0.0, 1.0], 1.5)
    np.testing.assert_allclose(out, [[3.0, 0.0]])
    out, moved = compensate([[4.0, 0.0]], 2.0, older, [0.0, 1.0], 1.5, max_horizon_s=1.5)
    np.testing.assert_allclose(out, [[4.0, 0.0]]) and not moved.any()


def _parabola(t):
    """A marker's centroid [px] on a parabola at time ``t`` [s]."""
    return np.array([5.0 - 2.0 * t + 3.0 * t * t, 4.0 + 7.0 * t - t * t])


@pytest.mark.parametrize("times", [(0.0, 1.0, 2.0), (0.0, 2.0, 3.0)])  # consecutive frames, and a dropped one
@pytest.mark.parametrize("back", [0.25, 0.5, 0.75])  # how far back [frame intervals]
def test_compensate_brings_a_marker_on_a_parabola_exactly_to_the_earlier_instant(times, back):
    target = times[2] - back * (times[2] - times[1])
    history = np.stack([[_parabola(times[0])], [_parabola(times[1])]])
    out, moved = compensate([_parabola(times[2])], times[2], history, times[:2], target)
    np.testing.assert_allclose(out, [_parabola(target)], atol=1e-9)
    assert moved.all()
    # at the frame before it is that sighting
    out, _ = compensate([_parabola(times[2])], times[2], history, times[:2], times[1])
    np.testing.assert_allclose(out, [_parabola(times[1])], atol=1e-12)


def test_compensate_is_linear_when_the_oldest_sighting_is_missing_or_too_old():
    t = np.array([0.0, 1.0])
    history = np.stack([[_parabola(0.0), [np.nan, np.nan]], [_parabola(1.0), _parabola(1.0)]])
    now = np.stack([_parabola(2.0), _parabola(2.0)])
    line = _parabola(2.0) + 0.5 * (_parabola(1.0) - _parabola(2.0))  # half-way back to the frame before
    out, moved = compensate(now, 2.0, history, t, 1.5)
    np.testing.assert_allclose(out[0], _parabola(1.5), atol=1e-9)  # three sightings: on the parabola
    np.testing.assert_allclose(out[1], line)  # two: on the line
    out, moved = compensate(now, 2.0, history, t, 1.5, max_horizon_s=1.5)
    np.testing.assert_allclose(out, [line, line])
    assert moved.all()


def test_compensation_keeps_a_still_marker_still():
    history = np.array([[[10.0, 20.0]], [[10.0, 20.0]]])
    for target in (1.2, 1.5, 1.8, 2.0):
        out, _ = compensate([[10.0, 20.0]], 2.0, history, [0.0, 1.0], target)
        np.testing.assert_allclose(out, [[10.0, 20.0]], atol=1e-12)


def test_a_restarted_video_starts_new_tracks(setup):
    estimator = DelayEstimator(setup[1])
    frames = tracks(setup, 0.017, seconds=2.0)
    for t, uv_l, uv_r, _ in frames:
        estimator.update(uv_l, uv_r, t, t)
    known = estimator.delay_ms
    estimator.update(frames[0][1], frames[0][2], 0.0, 0.0)
    assert len(estimator._frames) == 1 and estimator.delay_ms == known


def test_arguments_are_checked(setup):
    rig = setup[1]
    with pytest.raises(InputError, match="fixed camera delay"):
        DelayEstimator(rig, fixed_s=2.0)
    with pytest.raises(InputError, match="update_every"):
        DelayEstimator(rig, update_every=0)
    with pytest.raises(InputError, match="first_window_s must be at most history_s"):
        DelayEstimator(rig, first_window_s=3.0)
    estimator = DelayEstimator(rig)
    with pytest.raises(InputError, match="uv_left"):
        estimator.update(np.zeros((6, 3)), np.zeros((6, 2)), 0.0, 0.0)
    with pytest.raises(InputError, match="time stamps"):
        estimator.update(np.zeros((6, 2)), np.zeros((6, 2)), np.nan, 0.0)


def test_the_occlusion_prediction_uses_real_time_steps():
    """With time stamps, a frame that came late is predicted further along (backwards compatible without)."""
    nan = [np.nan, np.nan]
    timed, counted = OcclusionFilter("predict", max_gap=3), OcclusionFilter("predict", max_gap=3)
    for points, t in (([[0.0, 0.0]], 0.0), ([[1.0, 0.0]], 0.1), ([nan], 0.3)):
        out_t = timed.update(np.array(points), t=t)
        out_c = counted.update(np.array(points))
    np.testing.assert_allclose(out_t, [[3.0, 0.0]])  # 10 px/s for 0.2 s
    np.testing.assert_allclose(out_c, [[2.0, 0.0]])  # one unit per frame
    assert timed.predicted.all() and counted.predicted.all()


def _candidates(*markers):
    """CameraCandidates with the given centroids per marker (the other markers: none)."""
    from handpin.vision.candidate import CameraCandidates, Candidate

    rows = [
        tuple(Candidate(k, (float(u), float(v)), 50, (int(u) - 4, int(v) - 4, 8, 8), 1.0, 1.0, 0.0) for u, v in uvs)
        for k, uvs in enumerate(markers)
    ]
    return CameraCandidates(tuple(rows) + ((),) * (6 - len(rows)), ())


def test_candidates_move_to_the_other_instant_through_their_own_blob_before():
    # marker 0: a fast blob and a static one of its colour; marker 1: a new blob with no blob before it
    before = _candidates([(100.0, 50.0), (300.0, 50.0)], [])
    now = _candidates([(130.0, 50.0), (300.0, 50.0)], [(20.0, 20.0)])
    moved_now, moved = compensate_candidates(now, 1.0, [(before, 0.0)], 0.5, max_step_px=60.0)
    assert moved_now.accepted[0][0].uv == pytest.approx((115.0, 50.0))  # half-way back to its blob before
    assert moved_now.accepted[0][1].uv == (300.0, 50.0)  # static: stays put
    assert moved_now.accepted[1][0].uv == (20.0, 20.0)  # nothing before it: as detected
    assert moved == ((True, True), (False,)) + ((),) * 4
    # a full frame back lands on the blob before, whatever the other camera made of it
    back = compensate_candidates(now, 1.0, [(before, 0.0)], 0.0, 60.0)[0]
    assert back.accepted[0][0].uv == pytest.approx((100.0, 50.0))
    # a step beyond max_step_px is another blob, not the same one moved
    far, moved = compensate_candidates(now, 1.0, [(before, 0.0)], 0.5, max_step_px=20.0)
    assert far.accepted[0][0].uv == (130.0, 50.0) and moved[0] == (False, True)


def test_candidates_on_a_parabola_move_exactly_through_their_two_blobs_before():
    # marker 0: a blob on a parabola and a still one; marker 1: its blob two frames back is too far (another blob)
    frames = [
        _candidates([tuple(_parabola(0.0)), (300.0, 50.0)], [(90.0, 60.0)]),
        _candidates([tuple(_parabola(1.0)), (300.0, 50.0)], [(60.0, 60.0)]),
    ]
    now = _candidates([tuple(_parabola(2.0)), (300.0, 50.0)], [(61.0, 60.0)])
    moved_now, moved = compensate_candidates(now, 2.0, [(frames[1], 1.0), (frames[0], 0.0)], 1.5, max_step_px=20.0)
    assert moved_now.accepted[0][0].uv == pytest.approx(tuple(_parabola(1.5)))
    assert moved_now.accepted[0][1].uv == pytest.approx((300.0, 50.0))
    assert moved_now.accepted[1][0].uv == pytest.approx((60.5, 60.0))  # linear through its blob before
    assert moved == ((True, True), (True,)) + ((),) * 4
    # a full frame back lands on the blob before
    back = compensate_candidates(now, 2.0, [(frames[1], 1.0), (frames[0], 0.0)], 1.0, max_step_px=20.0)[0]
    assert back.accepted[0][0].uv == pytest.approx(tuple(_parabola(1.0)))


def test_known_centroids_replace_the_history_in_the_compensation(setup):
    _, rig, _ = setup
    estimator = DelayEstimator(rig, fixed_s=1.0 / 30.0)
    estimator.update(np.full((6, 2), np.nan), np.full((6, 2), np.nan), 0.0, 0.0)  # not seen in the frame before
    uv = np.full((6, 2), 200.0)
    estimator.update(uv, uv, 1.0 / 30.0, 1.0 / 30.0)
    known = np.full((6, 2), np.nan)
    known[2] = [190.0, 200.0]
    left, right = estimator.compensate(uv, uv, known)
    np.testing.assert_array_equal(left, uv)
    np.testing.assert_array_equal(right[2], [190.0, 200.0])
    np.testing.assert_array_equal(np.delete(right, 2, axis=0), np.delete(uv, 2, axis=0))  # no history: as they were
    np.testing.assert_array_equal(estimator.compensated, np.arange(6) == 2)
