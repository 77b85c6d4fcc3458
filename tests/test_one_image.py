"""A marker seen in one image: its ray, its gate against the prediction, and the IK placing it on the ray."""

import cv2
import numpy as np
import pytest

from handpin.ik.config import CCDConfig
from handpin.model import load_hand
from handpin.stages.one_image import camera_rays, nearest_on_rays, one_image_rays
from handpin.stages.pose import PoseSolver
from handpin.synthetic.rig import virtual_rig
from handpin.vision.white import compact_blobs, compact_part


@pytest.fixture(scope="module")
def rig():
    return virtual_rig()[0]


POINTS = np.array([[0.02, -0.03, 0.45], [0.1, 0.05, 0.6], [-0.08, 0.02, 0.35]])


@pytest.mark.parametrize("camera", ["left", "right"])
def test_the_ray_through_a_points_pixel_passes_through_the_point(rig, camera):
    origin, directions = camera_rays(rig, rig.project_camera(POINTS, camera), camera)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    np.testing.assert_allclose(nearest_on_rays(POINTS, np.tile(origin, (3, 1)), directions), POINTS, atol=1e-9)
    if camera == "right":  # the right camera's centre, in the left camera's frame
        np.testing.assert_allclose(rig.R @ origin + np.ravel(rig.T), 0.0, atol=1e-12)


def test_a_ray_is_kept_only_within_its_gate_of_the_prediction_and_in_front(rig):
    truth = np.vstack([POINTS, POINTS])  # six markers
    uv_l, uv_r = rig.project_camera(truth, "left"), rig.project_camera(truth, "right")
    uv_l[[1, 3]] = np.nan  # markers 1 and 3 only in the right image, the others only in the left
    uv_r[[0, 2, 4, 5]] = np.nan
    predicted = truth.copy()
    predicted[2] += [0.03, 0.0, 0.0]  # 30 mm across the ray: beyond a 20 mm gate
    predicted[4] += [0.0, 0.0, 0.05]  # along the ray: the depth is the prediction's business
    predicted[5] = [0.0, 0.0, -0.5]  # behind the camera
    single = np.array([True, True, True, True, True, False])
    rays = one_image_rays(rig, uv_l, uv_r, single, predicted, np.full(6, 0.02))
    assert rays.valid.tolist() == [True, True, False, True, True, False]
    np.testing.assert_allclose(rays.near[[0, 1, 3]], truth[[0, 1, 3]], atol=1e-9)
    # the prediction's depth, on the true ray (through the left camera's centre, the origin)
    assert np.linalg.norm(np.cross(rays.near[4], truth[4])) / np.linalg.norm(truth[4]) < 1e-9
    direction = truth[4] / np.linalg.norm(truth[4])
    assert rays.near[4] @ direction == pytest.approx(predicted[4] @ direction, abs=1e-12)
    assert np.isnan(rays.origins[~rays.valid]).all() and np.isnan(rays.near[~rays.valid]).all()


def test_the_ik_puts_a_one_image_marker_on_its_ray_where_the_model_reaches():
    hand = load_hand()
    rng = np.random.default_rng(3)
    lo, hi = hand.lower, hand.upper
    q_true = lo + (hi - lo) * rng.uniform(0.3, 0.7, hand.model.nq)
    truth = hand.marker_positions(q_true)
    k = 2  # the index marker, seen along a ray from 0.4 m away
    origin = truth[k] + np.array([0.05, -0.1, 0.38])
    direction = (truth[k] - origin) / np.linalg.norm(truth[k] - origin)
    origins, directions = np.full((6, 3), np.nan), np.full((6, 3), np.nan)
    origins[k], directions[k] = origin, direction
    solver = PoseSolver(hand, CCDConfig(), None)
    solver.q = q_true + rng.normal(0.0, 0.05, hand.model.nq)
    targets = truth.copy()
    targets[k] = [9.0, 9.0, 9.0]  # ignored: the ray decides
    result = solver.solve(targets, (origins, directions, np.full((6, 2), np.nan)))
    placed = hand.marker_positions(result.q)[k]
    across = np.linalg.norm(np.cross(placed - origin, direction))
    assert 1e3 * across < 2.0  # on the ray, to the CCD's tolerance
    assert 1e3 * np.linalg.norm(targets[k] - truth[k]) < 10.0  # its target: the ray's point the model reaches
    np.testing.assert_allclose(targets[k], nearest_on_rays(targets[[k]], origin[None], direction[None])[0])


def test_a_filled_in_marker_the_model_cannot_meet_is_dropped_and_the_frame_fitted_without_it():
    hand = load_hand()
    rng = np.random.default_rng(4)
    q_true = hand.clip(0.3 * (hand.lower + hand.upper) + rng.normal(0.0, 0.05, hand.model.nq))
    truth = hand.marker_positions(q_true)
    run_away = truth.copy()
    out = (truth[4] - truth[0]) / np.linalg.norm(truth[4] - truth[0])
    run_away[4] += 0.05 * out  # the ring's extrapolation, 50 mm further out than the finger reaches
    near = truth.copy()
    near[4] += [0.0, 0.0, 0.002]  # a good guess
    guessed = np.array([False, False, False, False, True, False])
    solutions = {}
    for name, targets, flags in (("off", run_away, guessed), ("kept", run_away, None), ("near", near, guessed)):
        solver = PoseSolver(hand, CCDConfig(), None)
        solver.q = q_true.copy()
        targets = targets.copy()
        solutions[name] = (solver.solve(targets, guessed=flags), targets)
    result, targets = solutions["off"]
    assert np.isnan(targets[4]).all() and np.isnan(result.marker_error[4])  # dropped
    assert 1e3 * np.nanmax(result.marker_error) < 1.0  # and the measured ones fitted without its pull
    assert 1e3 * np.nanmax(solutions["kept"][0].marker_error[[0, 1, 2, 3, 5]]) > 1.0  # measured: it pulls them
    assert np.isfinite(solutions["near"][1][4]).all()  # a guess the model meets stays


def test_compact_part_drops_a_thin_structure_touching_the_disc_and_keeps_its_centroid():
    disc = np.zeros((80, 120), np.uint8)
    cv2.circle(disc, (40, 40), 9, 255, -1)
    touching = disc.copy()
    cv2.line(touching, (49, 40), (115, 30), 255, 3)  # a 3 px pipe from the disc's rim
    kept = compact_part(touching, 9)
    assert np.all(kept[disc > 0] == 255) and not np.any(kept[touching == 0])  # the disc whole, nothing added
    assert not kept[:, 52:].any()  # of the pipe, at most the pixel next to the rim

    def centroid(mask):
        m = cv2.moments(mask, binaryImage=True)
        return np.array([m["m10"], m["m01"]]) / m["m00"]

    assert np.linalg.norm(centroid(touching) - 40.0) > 10.0  # the pipe pulls the whole blob's centroid away ...
    assert np.linalg.norm(centroid(kept) - 40.0) < 0.5  # ... the compact part's stays within half a pixel
    assert compact_part(touching, 2) is touching  # too small a disc to tell: unchanged


def _centroid(mask):
    m = cv2.moments(mask, binaryImage=True)
    return np.array([m["m10"], m["m01"]]) / m["m00"]


def test_compact_blobs_cuts_only_blobs_with_something_attached_at_their_own_scale():
    image = np.zeros((120, 200), np.uint8)
    cv2.circle(image, (30, 30), 4, 255, -1)  # a far marker and a near one: lone discs, left as they are
    cv2.circle(image, (80, 30), 14, 255, -1)
    assert compact_blobs(image) is image
    pipe = image.copy()
    cv2.circle(pipe, (40, 90), 9, 255, -1)
    cv2.line(pipe, (49, 90), (190, 80), 255, 3)  # a marker with a pipe attached
    cut = compact_blobs(pipe)
    assert not cut[60:, 52:].any() and np.array_equal(cut[:60], image[:60])  # the pipe gone, the discs untouched
    assert np.linalg.norm(_centroid(cut[60:]) - (40.0, 30.0)) < 0.5
    # a motion-blurred marker, an ellipse of aspect 3 along the diagonal: cut at most at its tips, centroid kept
    blurred = np.zeros((120, 120), np.uint8)
    cv2.ellipse(blurred, (60, 60), (24, 8), 45, 0, 360, 255, -1)
    kept = compact_blobs(blurred)
    assert np.count_nonzero(kept) > 0.6 * np.count_nonzero(blurred)
    assert np.linalg.norm(_centroid(kept) - _centroid(blurred)) < 0.3
