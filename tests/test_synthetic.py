"""The virtual rig and the synthetic scene: geometry, ground truth, determinism, recordings."""

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.exceptions import InputError
from handpin.io.camera_source import VideoStereoSource
from handpin.synthetic import (
    Lighting,
    SensorNoise,
    SyntheticScene,
    demo_sequence,
    rig_for_hand,
    virtual_rig,
    write_sequence,
)
from handpin.synthetic.camera_effects import AutoAdjust, CameraDrift, CameraEffects, interpolate_q
from handpin.synthetic.rig import DEFAULT_TARGET, look_at
from handpin.vision.stereo import StereoRig

DEG = np.pi / 180


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=0)


def _eye(cMm):
    """The camera's optical centre in the model frame [m]."""
    return cMm.inverse().translation


def test_virtual_rig_has_the_asked_geometry():
    rig, cMm = virtual_rig(baseline=0.12, distance=0.5)
    assert isinstance(rig, StereoRig) and isinstance(cMm, pin.SE3)
    assert rig.image_size == (640, 480)
    assert rig.baseline == pytest.approx(0.12, abs=1e-12)
    assert np.linalg.norm(_eye(cMm) - DEFAULT_TARGET) == pytest.approx(0.5, abs=1e-12)
    # both optical axes go through the target: it projects (undistorted) onto both principal points
    target_c = cMm.act(np.array(DEFAULT_TARGET))
    for K, p in ((rig.K1, target_c), (rig.K2, rig.R @ target_c + rig.T)):
        uv = (K @ p)[:2] / p[2]
        assert np.allclose(uv, K[:2, 2], atol=1e-9)
    assert -0.1 <= rig.D1[0] <= -0.05 and -0.1 <= rig.D2[0] <= -0.05  # mild barrel distortion
    wide, _ = virtual_rig(fov_deg=80.0)
    assert wide.K1[0, 0] == pytest.approx(320.0 / np.tan(40 * DEG))


def test_cameras_look_at_the_back_of_the_hand_from_above_and_in_front(hand):
    rig, cMm = virtual_rig()
    rMm = pin.SE3(rig.R, rig.T) * cMm
    palm = hand.frame_placement(hand.neutral(), "palm")
    for camera in (cMm, rMm):
        eye = _eye(camera)
        assert eye[2] > 0.3 and eye[0] > palm.translation[0]  # above the table, beyond the fingertips' side
        to_eye = eye - palm.translation
        assert palm.rotation[:, 2] @ to_eye / np.linalg.norm(to_eye) > 0.6  # the dorsal side faces it (~40 deg up)
        x_axis = camera.rotation[0]  # the image's x axis in the model frame: horizontal, no roll
        assert abs(x_axis[2]) < 1e-12


def _in_view(hand, rig, cMm, seeds=range(3)) -> bool:
    """Every marker and keypoint of natural motions projects at least 10 px inside both images."""
    points = []
    for seed in seeds:
        for q in demo_sequence(hand, 12.0, fps=10.0, seed=seed):
            points.append(np.vstack([hand.marker_positions(q), hand.keypoint_positions(q)]))
    p_c = np.concatenate(points) @ cMm.rotation.T + cMm.translation
    return all(
        np.all(np.isfinite(uv)) and np.all(uv >= 10) and np.all(uv <= np.array(rig.image_size) - 10)
        for uv in rig.project(p_c)
    )


def test_the_motions_stay_in_view_of_both_cameras(hand):
    assert _in_view(hand, *virtual_rig())


@pytest.mark.parametrize("hand_length, side", [(0.16, "right"), (0.24, "right"), (0.20, "left")])
def test_rig_for_hand_frames_other_hands_alike(hand_length, side):
    other = handpin.load_hand(hand_length=hand_length, side=side)
    rig, cMm = rig_for_hand(other)
    assert rig.baseline == pytest.approx(0.12)
    assert _in_view(other, rig, cMm, seeds=[0])
    if hand_length > 0.2:
        assert not _in_view(other, *virtual_rig(), seeds=[0])  # the default aim is too tight for it


def test_look_at_and_rig_arguments_are_checked():
    with pytest.raises(InputError, match="straight up or down"):
        look_at((0.3, 0.0, 1.0), (0.3, 0.0, 0.0))
    with pytest.raises(InputError, match="baseline"):
        virtual_rig(baseline=0.0)
    with pytest.raises(InputError, match="elevation"):
        virtual_rig(elevation_deg=90.0)
    with pytest.raises(InputError, match="fov_deg"):
        virtual_rig(fov_deg=0.5)


def test_frames_carry_the_ground_truth(hand, scene):
    qs = np.stack([hand.neutral(), hand.random_q(np.random.default_rng(1), scale=0.5)])
    frames = list(scene.frames(qs, fps=25.0))
    assert [(i, t) for i, t, *_ in frames] == [(0, 0.0), (1, 0.04)]
    for (index, t, left, right, truth), q in zip(frames, qs, strict=True):
        assert left.shape == right.shape == (480, 640, 3) and left.dtype == np.uint8
        assert truth.index == index and truth.t == t
        assert np.array_equal(truth.q, q)
        assert np.allclose(truth.markers, hand.marker_positions(q))
        assert np.allclose(truth.keypoints, hand.keypoint_positions(q)) and truth.keypoints.shape == (21, 3)
        assert np.allclose(truth.markers_camera, [scene.cMm.act(p) for p in truth.markers])
        for uv, cover, seen in (
            (truth.uv_left, truth.coverage_left, truth.visible_left),
            (truth.uv_right, truth.coverage_right, truth.visible_right),
        ):
            assert uv.shape == (6, 2) and cover.shape == (6,) and np.array_equal(seen, cover >= 0.5)


def test_triangulating_the_true_centres_gives_the_markers_back(hand, scene):
    q = hand.random_q(np.random.default_rng(2), scale=0.5)
    _, _, truth = scene.render(q)
    points = scene.rig.triangulate(truth.uv_left, truth.uv_right)
    assert np.abs(points - truth.markers_camera).max() < 1e-6


@pytest.mark.parametrize("camera", ["left", "right"])
def test_the_default_lut_finds_the_rendered_markers_at_q0(hand, scene, camera):
    """Clutter, light and noise included: centroids within 0.5 px of the true centres."""
    for index, t in ((0, 0.0), (17, 3.1)):
        left, right, truth = scene.render(hand.neutral(), index, t)
        image, uv = (left, truth.uv_left) if camera == "left" else (right, truth.uv_right)
        found = handpin.ColorLUT.default().detect(image)
        assert np.all(np.linalg.norm(found - uv, axis=1) < 0.5)


def test_rendering_is_deterministic_for_a_seed(hand, scene):
    q = hand.random_q(np.random.default_rng(3), scale=0.5)
    again = SyntheticScene(hand, seed=0)
    for index in (0, 5):
        a, b = scene.render(q, index, 0.2)[:2], again.render(q, index, 0.2)[:2]
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    other = SyntheticScene(hand, seed=1).render(q, 0, 0.2)[0]
    assert not np.array_equal(other, scene.render(q, 0, 0.2)[0])
    assert not np.array_equal(scene.render(q, 1, 0.2)[0], scene.render(q, 2, 0.2)[0])  # fresh noise per frame


def test_light_varies_slowly_in_gain_and_direction():
    lighting = Lighting(gain_amplitude=0.1, gain_period=8.0, swing_deg=20.0, swing_period=10.0)
    lights = [lighting.at(t) for t in np.arange(0.0, 10.0, 1 / 30)]
    gains = np.array([light.gain for light in lights])
    dirs = np.array([light.direction for light in lights])
    assert gains.min() == pytest.approx(0.9, abs=1e-3) and gains.max() == pytest.approx(1.1, abs=1e-3)
    assert np.abs(np.diff(gains)).max() < 0.005  # per frame at 30 Hz
    mean = np.array(lighting.base.direction) / np.linalg.norm(lighting.base.direction)
    assert np.allclose(np.degrees(np.arccos(dirs @ mean)), 20.0)
    assert np.degrees(np.arccos(np.clip(np.sum(dirs[1:] * dirs[:-1], axis=1), -1, 1))).max() < 0.5


def test_sensor_noise_has_the_asked_sigma():
    noise = SensorNoise(np.random.default_rng(0), 3.0, (640, 480))
    grey = np.full((480, 640, 3), 128, np.uint8)
    noisy = noise.apply(grey, np.random.default_rng(1)).astype(float) - 128
    assert noisy.std() == pytest.approx(3.0, rel=0.03) and abs(noisy.mean()) < 0.05
    assert np.abs(np.corrcoef(noisy[:, :-1].ravel(), noisy[:, 1:].ravel())[0, 1]) < 0.01  # pixel to pixel


def test_demo_sequence_starts_with_a_neutral_hold(hand):
    qs = demo_sequence(hand, 8.0, fps=30.0, seed=0)
    assert qs.shape == (240, 27)
    assert np.all(qs[:30] == 0.0)
    assert np.abs(qs[-60:]).max() > 10 * DEG
    assert np.array_equal(qs, demo_sequence(hand, 8.0, fps=30.0, seed=0))


def test_write_sequence_records_videos_truth_and_rig(hand, scene, tmp_path):
    qs = demo_sequence(hand, 8.0, fps=30.0, seed=1)[25:31]
    path = write_sequence(tmp_path / "rec", scene, qs, fps=30.0)
    truth = np.load(path)
    assert truth["q"].shape == (6, 27) and truth["markers"].shape == (6, 6, 3)
    assert truth["uv_left"].shape == (6, 6, 2) and truth["visible_right"].dtype == bool
    assert np.allclose(truth["t"], np.arange(6) / 30.0)
    assert np.allclose(truth["cMm"], scene.cMm.homogeneous)
    assert tuple(truth["marker_names"]) == hand.marker_names
    rig = StereoRig.load(tmp_path / "rec" / "rig.yaml")
    assert np.array_equal(rig.K1, scene.rig.K1) and np.array_equal(rig.T, scene.rig.T)
    with VideoStereoSource(tmp_path / "rec" / "left.avi", tmp_path / "rec" / "right.avi") as source:
        replayed = list(source)
    assert len(replayed) == 6
    for frame, (_, t, left, right, _) in zip(replayed, scene.frames(qs, 30.0), strict=True):
        assert frame.t == pytest.approx(t, abs=1e-6)
        assert np.array_equal(frame.left, left) and np.array_equal(frame.right, right)  # lossless


def test_scene_arguments_are_checked(hand, scene):
    rig, cMm = virtual_rig()
    with pytest.raises(InputError, match="both rig and cMm"):
        SyntheticScene(hand, rig=rig)
    with pytest.raises(InputError, match="q_sequence"):
        next(scene.frames(np.zeros((3, 5))))
    with pytest.raises(InputError, match="noise sigma"):
        SyntheticScene(hand, noise_sigma=-1.0)


# -- cameras that are not synchronised and adjust themselves (handpin.synthetic.camera_effects) ----------


def test_inactive_camera_effects_render_as_the_default_scene(hand, scene):
    q = hand.random_q(np.random.default_rng(4), scale=0.5)
    plain = SyntheticScene(hand, seed=0, effects=CameraEffects())
    for a, b in zip(scene.render(q, 3, 0.4)[:2], plain.render(q, 3, 0.4)[:2], strict=True):
        assert np.array_equal(a, b)
    assert scene.render(q, 3, 0.4)[2].t_right == 0.4


def test_the_delayed_right_image_is_the_scene_at_the_shifted_time(hand, scene):
    delay = 0.017
    delayed = SyntheticScene(hand, seed=0, effects=CameraEffects(right_delay_s=delay))
    qs = demo_sequence(hand, 8.0, fps=30.0, seed=2)[60:64]
    for index, t, left, right, truth in delayed.frames(qs, fps=30.0):
        q_shifted = interpolate_q(qs, 30.0, t + delay)
        assert index == len(qs) - 1 or not np.array_equal(q_shifted, qs[index])  # the hand moves (the last holds)
        left_now, _, truth_now = scene.render(qs[index], index, t)
        _, right_later, truth_later = scene.render(q_shifted, index, t + delay)
        assert np.array_equal(left, left_now) and np.array_equal(right, right_later)
        assert truth.t == t and truth.t_right == pytest.approx(t + delay)
        assert np.array_equal(truth.q, qs[index]) and np.array_equal(truth.keypoints, truth_now.keypoints)
        assert np.array_equal(truth.uv_left, truth_now.uv_left)
        assert np.array_equal(truth.uv_right, truth_later.uv_right)
    np.testing.assert_allclose(interpolate_q(qs, 30.0, 1.5 / 30.0), 0.5 * (qs[1] + qs[2]))
    np.testing.assert_array_equal(interpolate_q(qs, 30.0, 10.0), qs[-1])


def test_exposure_and_white_balance_drift_within_their_ranges_slowly_and_seeded():
    adjust = AutoAdjust(gain=0.25, balance=0.12)
    times = np.arange(0.0, 60.0, 1 / 30)
    drifts = [CameraDrift(adjust, np.random.default_rng(seed)) for seed in (0, 0, 1)]
    factors = [np.array([d.factors(t) for t in times]) for d in drifts]  # (F, 3) B, G, R
    np.testing.assert_array_equal(factors[0], factors[1])
    assert not np.allclose(factors[0], factors[2])
    for f in factors:
        gain = f[:, 1]
        blue, red = f[:, 0] / gain, f[:, 2] / gain
        assert gain.min() >= 0.75 - 1e-12 and gain.max() <= 1.25 + 1e-12
        assert gain.min() < 0.78 and gain.max() > 1.22  # the whole range is swept
        for balance in (blue, red):
            assert balance.min() >= 0.88 - 1e-12 and balance.max() <= 1.12 + 1e-12
            assert balance.min() < 0.9 and balance.max() > 1.1
        assert np.abs(np.diff(f, axis=0)).max() < 0.03  # slowly: under 3 % per frame at 30 Hz
    with pytest.raises(InputError, match="gain"):
        AutoAdjust(gain=1.5)


def test_the_drift_scales_each_cameras_channels(hand):
    effects = CameraEffects(drift=AutoAdjust())
    steady = SyntheticScene(hand, seed=3, clutter=False, noise_sigma=0.0)
    drifting = SyntheticScene(hand, seed=3, clutter=False, noise_sigma=0.0, effects=effects)
    again = SyntheticScene(hand, seed=3, clutter=False, noise_sigma=0.0, effects=effects)
    q = hand.neutral()
    for t in (0.0, 2.5, 7.0):
        plain = steady.render(q, 0, t)[:2]
        drifted = drifting.render(q, 0, t)[:2]
        assert all(np.array_equal(a, b) for a, b in zip(drifted, again.render(q, 0, t)[:2], strict=True))
        for camera, (a, b) in enumerate(zip(plain, drifted, strict=True)):
            expected = drifting.drift[camera].factors(t)
            ok = (a > 40) & (a < 200)
            ratio = np.array([b[..., c][ok[..., c]].mean() / a[..., c][ok[..., c]].mean() for c in range(3)])
            np.testing.assert_allclose(ratio, expected, atol=0.01)
    assert drifting.drift is not None and steady.drift is None
    factors = [d.factors(2.5) for d in drifting.drift]
    assert not np.allclose(factors[0], factors[1])  # each camera wanders on its own
