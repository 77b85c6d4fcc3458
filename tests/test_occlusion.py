"""OcclusionFilter: the paper's previous-centroid fill-in and the default short prediction."""

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.vision.occlusion import OcclusionFilter, OcclusionPolicy

NAN = [np.nan, np.nan]


def feed(filt, frames):
    out, predicted = [], []
    for frame in frames:
        out.append(filt.update(np.array(frame, float)))
        predicted.append(filt.predicted.copy())
    return np.array(out), np.array(predicted)


def test_seen_points_pass_through_unchanged():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 640, (6, 2))
    for policy in OcclusionPolicy:
        filt = OcclusionFilter(policy)
        np.testing.assert_array_equal(filt.update(points), points)
        assert not filt.predicted.any() and filt.predicted.shape == (6,)


def test_predict_extrapolates_at_constant_velocity_for_max_gap_frames_then_reports_missing():
    # row 0 moves +10 px/frame in x and is lost from frame 2 on; row 1 is always seen.
    frames = [[[0, 5], [1, 1]], [[10, 5], [1, 1]]] + [[NAN, [1, 1]]] * 5
    out, predicted = feed(OcclusionFilter("predict", max_gap=3), frames)
    np.testing.assert_allclose(out[2:5, 0], [[20, 5], [30, 5], [40, 5]])
    assert np.isnan(out[5:, 0]).all()
    np.testing.assert_array_equal(predicted[:, 0], [False, False, True, True, True, False, False])
    assert not predicted[:, 1].any()


def test_predict_needs_two_recent_sightings():
    once = [[[3, 4]], [NAN], [NAN]]
    out, predicted = feed(OcclusionFilter(), once)
    assert np.isnan(out[1:]).all() and not predicted.any()
    far_apart = [[[0, 0]], [NAN], [NAN], [NAN], [NAN], [[8, 0]], [NAN]]  # sightings 5 frames apart
    out, predicted = feed(OcclusionFilter(max_gap=3), far_apart)
    assert np.isnan(out[6]).all() and not predicted[6].any()
    flicker = [[[0, 0]], [NAN], [[4, 2]], [NAN]]  # sightings 2 frames apart: 2 px/frame in x
    out, _ = feed(OcclusionFilter(max_gap=3), flicker)
    np.testing.assert_allclose(out[3, 0], [6, 3])


def test_previous_holds_the_last_centroid_like_the_paper():
    frames = [[[0, 0]], [[10, 0]]] + [[NAN]] * 6
    out, predicted = feed(OcclusionFilter("previous", max_gap=None), frames)
    np.testing.assert_array_equal(out[2:, 0], np.tile([10, 0], (6, 1)))
    assert predicted[2:].all()
    out, predicted = feed(OcclusionFilter(OcclusionPolicy.PREVIOUS, max_gap=2), frames)
    np.testing.assert_array_equal(out[2:4, 0], [[10, 0], [10, 0]])
    assert np.isnan(out[4:]).all()


def test_none_reports_only_what_was_seen_and_a_never_seen_point_stays_missing():
    frames = [[[1, 2], NAN], [NAN, NAN]]
    out, predicted = feed(OcclusionFilter("none"), frames)
    assert np.isnan(out[1]).all() and not predicted.any()
    out, predicted = feed(OcclusionFilter("previous", max_gap=None), frames)
    assert np.isnan(out[:, 1]).all() and predicted.tolist() == [[False, False], [True, False]]


def test_works_on_3d_points_and_reset_forgets():
    filt = OcclusionFilter("previous", max_gap=5)
    filt.update(np.array([[0.1, 0.2, 0.3]]))
    assert filt.update(np.full((1, 3), np.nan))[0] == pytest.approx([0.1, 0.2, 0.3])
    filt.reset()
    assert np.isnan(filt.update(np.full((1, 3), np.nan))).all()


def test_bad_arguments_are_input_errors():
    with pytest.raises(InputError, match="policy must be one of predict, previous, none, got 'hold'"):
        OcclusionFilter("hold")
    with pytest.raises(InputError, match="max_gap must be a number of frames for policy 'predict'"):
        OcclusionFilter("predict", max_gap=None)
    with pytest.raises(InputError, match="max_gap must be an integer"):
        OcclusionFilter(max_gap=0)
    filt = OcclusionFilter()
    with pytest.raises(InputError, match=r"got shape \(6,\)"):
        filt.update(np.zeros(6))
    filt.update(np.zeros((6, 2)))
    with pytest.raises(InputError, match=r"keep the shape \(6, 2\) of the first frame, got \(5, 2\)"):
        filt.update(np.zeros((5, 2)))
