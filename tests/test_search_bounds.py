"""SearchBounds: the rectangle each camera's detector may find a missed marker in, from the assignment's gates."""

import numpy as np
import pytest

from handpin.stages.prediction import Prediction
from handpin.stages.search_bounds import MARGIN_M, SearchBounds
from handpin.vision.stereo import StereoRig

F = 600.0


@pytest.fixture(scope="module")
def rig():
    K = [[F, 0, 320], [0, F, 240], [0, 0, 1]]
    return StereoRig((640, 480), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0, 0])


def test_a_predicted_marker_is_bounded_by_its_gate_sphere_in_both_images(rig):
    points = np.full((6, 3), np.nan)
    points[2] = 0.0, 0.0, 0.5  # the index in front of the left camera
    bounds = SearchBounds(rig, Prediction(points, np.full(6, 0.04)))
    x0, y0, x1, y1 = bounds.region(0, 2)
    half = F * (0.04 + MARGIN_M) / (0.5 - 0.04 - MARGIN_M)  # the near face of the cube around the sphere
    assert (x0, x1) == pytest.approx((320 - half, 320 + half), abs=1.5)
    assert (y0, y1) == pytest.approx((240 - half, 240 + half), abs=1.5)
    u_right = rig.project(points[2:3])[1][0, 0]  # the right camera sees it shifted by the baseline
    rx0, _, rx1, _ = bounds.for_camera(1)(2)
    assert rx0 < u_right < rx1 and rx0 < x0
    assert bounds.region(0, 0) is None  # no prediction: a free marker, anywhere


def test_a_reach_widens_the_bounds_and_no_prediction_or_a_sphere_behind_the_camera_means_anywhere(rig):
    points = np.full((6, 3), np.nan)
    points[1] = 0.0, 0.0, 0.5
    points[3] = 0.0, 0.0, 0.05  # its gate reaches behind the camera
    centers = np.full((6, 3), np.nan)
    centers[1] = 0.1, 0.0, 0.5
    gated = SearchBounds(rig, Prediction(points, np.full(6, 0.04))).region(0, 1)
    reached = SearchBounds(rig, Prediction(points, np.full(6, 0.04), (centers, np.full(6, 0.08)))).region(0, 1)
    assert reached[2] > gated[2] and reached[0] == gated[0]
    assert SearchBounds(rig, Prediction(points, np.full(6, 0.04))).region(0, 3) is None
    assert SearchBounds(rig, Prediction(None, np.full(6, 0.04))).region(1, 1) is None
