"""StereoRig: projection / triangulation round trips, consistency checks, rig files."""

import cv2
import numpy as np
import pytest
from helpers_stereo import make_rig

from handpin.exceptions import CalibrationError, InputError
from handpin.vision.stereo import StereoRig


def points_in_view(rng, n):
    """n points in front of both cameras of make_rig(), 0.35-0.9 m away (left frame, m)."""
    return np.column_stack([rng.uniform(-0.2, 0.3, n), rng.uniform(-0.18, 0.18, n), rng.uniform(0.35, 0.9, n)])


@pytest.fixture(scope="module")
def rig():
    return make_rig(distortion=True)


def test_noise_free_projections_triangulate_back_to_the_points(rig):
    X = points_in_view(np.random.default_rng(0), 200)
    uv_l, uv_r = rig.project(X)
    assert np.isfinite(uv_l).all() and np.isfinite(uv_r).all()
    assert np.abs(rig.triangulate(uv_l, uv_r) - X).max() < 1e-6


def test_distortion_is_applied_by_project_and_removed_by_triangulate(rig):
    X = np.array([[0.25, 0.17, 0.5]])  # towards an image corner, where distortion is large
    uv_l, _ = rig.project(X)
    pinhole = rig.P1 @ np.append(X[0], 1.0)
    assert np.linalg.norm(uv_l[0] - pinhole[:2] / pinhole[2]) > 5.0  # px
    assert np.abs(rig.undistort(uv_l, "left") - pinhole[:2] / pinhole[2]).max() < 1e-6


def test_a_point_unseen_in_either_camera_gives_a_nan_row_and_leaves_the_others(rig):
    X = points_in_view(np.random.default_rng(1), 6)
    uv_l, uv_r = rig.project(X)
    uv_l[1] = np.nan
    uv_r[4, 0] = np.nan
    out = rig.triangulate(uv_l, uv_r)
    assert out.shape == (6, 3)
    assert np.isnan(out[[1, 4]]).all()
    assert np.abs(out[[0, 2, 3, 5]] - X[[0, 2, 3, 5]]).max() < 1e-6
    assert np.isnan(rig.triangulate(np.full((6, 2), np.nan), uv_r)).all()


def test_points_behind_a_camera_project_to_nan(rig):
    uv_l, uv_r = rig.project(np.array([[0.0, 0.0, -0.5], [np.nan, 0.0, 1.0], [0.0, 0.0, 0.6]]))
    assert np.isnan(uv_l[:2]).all() and np.isnan(uv_r[:2]).all()
    assert np.isfinite(uv_l[2]).all() and np.isfinite(uv_r[2]).all()


def test_the_fundamental_matrix_relates_undistorted_projections(rig):
    X = points_in_view(np.random.default_rng(2), 20)
    uv_l, uv_r = rig.project(X)
    hl = np.column_stack([rig.undistort(uv_l, "left"), np.ones(20)])
    hr = np.column_stack([rig.undistort(uv_r, "right"), np.ones(20)])
    assert np.abs(np.sum(hr * (hl @ rig.F.T), axis=1)).max() < 1e-9
    assert rig.baseline == pytest.approx(np.linalg.norm([0.12, 0.003, 0.005]))


def test_checked_triangulation_accepts_consistent_noisy_pairs(rig):
    rng = np.random.default_rng(3)
    X = points_in_view(rng, 6)
    uv_l, uv_r = rig.project(X)
    result = rig.triangulate_checked(uv_l + rng.normal(0, 0.3, (6, 2)), uv_r + rng.normal(0, 0.3, (6, 2)))
    assert result.valid.all()
    assert (result.epipolar_px < 2.0).all() and (result.reprojection_px < 1.5).all()
    assert np.abs(result.points - X).max() < 0.015  # m; depth error ~ z^2 / (f * baseline) * 0.4 px


def test_checked_triangulation_rejects_a_mismatched_pair(rig):
    X = np.array([[0.0, -0.08, 0.6], [0.05, 0.0, 0.6], [0.1, 0.08, 0.6], [0.0, 0.0, 0.5]])
    uv_l, uv_r = rig.project(X)
    uv_r[[0, 2]] = uv_r[[2, 0]]  # two markers' right-image blobs swapped
    result = rig.triangulate_checked(uv_l, uv_r, max_epipolar_px=3.0)
    assert result.valid.tolist() == [False, True, False, True]
    assert (result.epipolar_px[[0, 2]] > 50).all()  # px, ~ the vertical offset of the two rows
    assert np.isnan(result.points[[0, 2]]).all()
    assert np.abs(result.points[[1, 3]] - X[[1, 3]]).max() < 1e-6


def test_checked_triangulation_keeps_diagnostics_and_nan_for_unseen_points(rig):
    X = points_in_view(np.random.default_rng(4), 3)
    uv_l, uv_r = rig.project(X)
    uv_l[2] = np.nan
    result = rig.triangulate_checked(uv_l, uv_r)
    assert result.valid.tolist() == [True, True, False]
    assert np.isnan(result.epipolar_px[2]) and np.isnan(result.reprojection_px[2])
    assert np.isnan(result.points[2]).all()


def test_checked_triangulation_of_all_seen_pairs_is_the_same_as_among_unseen_ones(rig):
    # all rows seen takes a shorter path (no copies in and out of the seen rows): the same numbers, bit for bit
    rng = np.random.default_rng(7)
    uv_l, uv_r = (uv + rng.normal(0, 0.5, uv.shape) for uv in rig.project(points_in_view(rng, 12)))
    uv_l[3], uv_r[3] = (250.0, 200.0), (300.0, 200.0)  # disparity of the wrong sign: behind the cameras
    uv_r[5] += (0.0, 25.0)  # off its epipolar line
    alone = rig.triangulate_checked(uv_l, uv_r)
    among = rig.triangulate_checked(np.vstack([uv_l, [np.nan, np.nan]]), np.vstack([uv_r, [1.0, 2.0]]))
    assert alone.valid.tolist() == among.valid[:-1].tolist() and alone.valid.sum() == 10
    assert not alone.valid[3] and not alone.valid[5]
    for field in ("points", "reprojection_px", "epipolar_px"):
        a, b = getattr(alone, field), getattr(among, field)[:-1]
        assert np.array_equal(a, b, equal_nan=True), field
    in_front = points_in_view(rng, 5)
    for camera in ("left", "right"):
        assert np.array_equal(
            rig.project_camera(in_front, camera),
            rig.project_camera(np.vstack([in_front, [0.0, 0.0, -1.0]]), camera)[:-1],
        )


def test_shapes_are_checked_at_the_door(rig):
    with pytest.raises(InputError, match=r"uv_left must be \(N, 2\) pixels, got \(3, 3\)"):
        rig.triangulate(np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(InputError, match="same number of rows, got 3 and 2"):
        rig.triangulate(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"points must be \(N, 3\) metres, got \(3,\)"):
        rig.project(np.zeros(3))
    with pytest.raises(InputError, match="K1 must be a finite 3x3"):
        StereoRig((640, 480), np.eye(2), np.zeros(5), rig.K2, rig.D2, rig.R, rig.T)


def test_image_of_the_wrong_size_is_reported(rig):
    rig.check_image_size(np.zeros((480, 640, 3), np.uint8), "left")
    with pytest.raises(InputError, match="left image is 320x240 but the rig was calibrated at 640x480"):
        rig.check_image_size(np.zeros((240, 320, 3), np.uint8), "left")
    with pytest.raises(InputError, match="right image is 480x640"):
        rig.check_image_size(np.zeros((640, 480), np.uint8), "right")


# ---------------------------------------------------------------- rig files
def test_save_then_load_is_an_exact_round_trip(rig, tmp_path):
    rig8 = StereoRig(rig.image_size, rig.K1, np.arange(1, 9) * 1e-3 / 7, rig.K2, rig.D2, rig.R, rig.T)
    for original in (rig, rig8):
        path = tmp_path / "rig.yaml"
        original.save(path)
        loaded = StereoRig.load(path)
        assert loaded.image_size == original.image_size
        for name in ("K1", "D1", "K2", "D2", "R", "T"):
            assert getattr(loaded, name).dtype == np.float64
            assert np.array_equal(getattr(loaded, name), getattr(original, name)), name


def _edit_rig_file(rig, tmp_path, old, new):
    path = tmp_path / "rig.yaml"
    rig.save(path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_missing_node_is_named(rig, tmp_path):
    path = _edit_rig_file(rig, tmp_path, "K2:", "K3:")
    with pytest.raises(CalibrationError, match=r"rig\.yaml: node 'K2' is missing \(expected a 3x3 matrix\)"):
        StereoRig.load(path)


def test_a_matrix_of_the_wrong_shape_is_named(rig, tmp_path):
    path = _edit_rig_file(
        rig, tmp_path, "R: !!opencv-matrix\n   rows: 3\n   cols: 3", "R: !!opencv-matrix\n   rows: 1\n   cols: 9"
    )
    with pytest.raises(CalibrationError, match=r"rig\.yaml: node 'R' is 1x9 \(expected a 3x3 rotation matrix\)"):
        StereoRig.load(path)


def test_a_non_integer_image_size_and_a_bad_rotation_are_named(rig, tmp_path):
    path = _edit_rig_file(rig, tmp_path, "image_width: 640", "image_width: 640.5")
    with pytest.raises(CalibrationError, match="node 'image_width' is not an integer"):
        StereoRig.load(path)
    path = tmp_path / "scaled.yaml"
    StereoRig(rig.image_size, rig.K1, rig.D1, rig.K2, rig.D2, np.eye(3), rig.T).save(path)
    text = path.read_text()
    identity = "data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]"
    assert text.count(identity) == 1
    path.write_text(text.replace(identity, "data: [ 2., 0., 0., 0., 2., 0., 0., 0., 2. ]"))
    with pytest.raises(CalibrationError, match=r"scaled\.yaml: R must be a rotation matrix"):
        StereoRig.load(path)


@pytest.mark.parametrize("text", ["this is not yaml: [1, 2\n", "just some words\n", "- 1\n- 2\n", ""])
def test_garbage_files_are_rejected_naming_the_file(tmp_path, text):
    path = tmp_path / "garbage.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=r"garbage\.yaml: .*(OpenCV YAML|missing)"):
        StereoRig.load(path)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(CalibrationError, match=r"nope\.yaml: no such stereo rig file"):
        StereoRig.load(tmp_path / "nope.yaml")


# ---------------------------------------------------------------- issue 18: a rig for another capture size
@pytest.mark.parametrize("size", [(1280, 960), (320, 240), (800, 600)])
def test_a_scaled_rig_sees_each_point_where_the_resized_image_shows_it(rig, size):
    X = points_in_view(np.random.default_rng(7), 50)
    scaled = rig.scaled(size)
    assert scaled.image_size == size
    s = np.array(size) / np.array(rig.image_size)
    for before, after in zip(rig.project(X), scaled.project(X), strict=True):
        np.testing.assert_allclose(after, (before + 0.5) * s - 0.5, atol=1e-9)  # pixel centres at integers
    np.testing.assert_allclose(scaled.triangulate(*scaled.project(X)), X, atol=1e-6)
    for name in ("D1", "D2", "R", "T"):
        assert np.array_equal(getattr(scaled, name), getattr(rig, name)), name  # the distortion stays


def test_the_scaled_pixels_are_opencvs_resize_of_the_image():
    """A blob at a known sub-pixel centre, resized as a camera mode scales its sensor, lands where scaled() says."""
    u, v = 200.3, 150.7
    yy, xx = np.mgrid[0:480, 0:640]
    image = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 4.0**2))
    for size, interpolation in (((1280, 960), cv2.INTER_LINEAR), ((320, 240), cv2.INTER_AREA)):
        resized = cv2.resize(image, size, interpolation=interpolation)
        ys, xs = np.mgrid[0 : size[1], 0 : size[0]]
        centre = np.array([(xs * resized).sum(), (ys * resized).sum()]) / resized.sum()
        s = size[0] / 640
        np.testing.assert_allclose(centre, (np.array([u, v]) + 0.5) * s - 0.5, atol=0.02)


def test_a_rig_of_another_aspect_ratio_is_not_scaled(rig):
    with pytest.raises(
        InputError, match=r"calibrated at 640x480 cannot be scaled to 1280x720 \(another aspect ratio\)"
    ):
        rig.scaled((1280, 720))
    hd = StereoRig((1280, 720), rig.K1, rig.D1, rig.K2, rig.D2, rig.R, rig.T)
    assert hd.scaled((1920, 1080)).image_size == (1920, 1080)
    assert hd.scaled((1366, 768)).image_size == (1366, 768)  # within a pixel of 16:9: scaled per axis


def test_depth_is_along_each_cameras_optical_axis():
    """A known answer: the left frame's z, and the right camera's z of R p + T."""
    rig = make_rig(distortion=False)
    points = np.array([[0.0, 0.0, 0.5], [0.1, -0.05, 0.7]])
    np.testing.assert_allclose(rig.depth(points, "left"), [0.5, 0.7])
    np.testing.assert_allclose(rig.depth(points, "right"), (points @ rig.R.T + np.ravel(rig.T))[:, 2], atol=1e-12)
