"""Camera -> model registration: Umeyama, the Registration file, neutral-pose fits and their checks."""

import re

import cv2
import numpy as np
import pytest

import handpin
from handpin.exceptions import CalibrationError, InputError
from handpin.registration.hand_length import fit_hand_length
from handpin.registration.neutral_check import MAX_NEUTRAL_RMS_MM, check_neutral_fit
from handpin.registration.neutral_fit import estimate_registration
from handpin.registration.similarity import Registration, umeyama
from handpin.synthetic import SyntheticScene


def random_similarity(rng):
    R, _ = cv2.Rodrigues(rng.normal(size=3))
    return float(rng.uniform(0.5, 2.0)), R, rng.normal(scale=0.5, size=3)


# ---------------------------------------------------------------- Umeyama
@pytest.mark.parametrize("seed", range(5))
def test_umeyama_recovers_a_random_similarity_from_noise_free_points(seed):
    rng = np.random.default_rng(seed)
    s, R, t = random_similarity(rng)
    src = rng.normal(scale=0.1, size=(6, 3))
    s_est, R_est, t_est = umeyama(src, s * src @ R.T + t)
    assert abs(s_est - s) < 1e-6 and np.abs(R_est - R).max() < 1e-6 and np.abs(t_est - t).max() < 1e-6


def test_umeyama_rigid_keeps_unit_scale_and_handles_coplanar_points():
    rng = np.random.default_rng(10)
    _, R, t = random_similarity(rng)
    src = np.column_stack([rng.normal(size=(5, 2)), np.zeros(5)])  # all in z = 0, like a flat hand
    s_est, R_est, t_est = umeyama(src, src @ R.T + t, with_scale=False)
    assert s_est == 1.0
    assert np.abs(R_est - R).max() < 1e-9 and np.abs(t_est - t).max() < 1e-9


def test_umeyama_ignores_nan_rows_in_either_array():
    rng = np.random.default_rng(11)
    s, R, t = random_similarity(rng)
    src = rng.normal(size=(6, 3))
    dst = s * src @ R.T + t
    src[1] = np.nan
    dst[4, 2] = np.nan
    s_est, R_est, _ = umeyama(src, dst)
    assert abs(s_est - s) < 1e-9 and np.abs(R_est - R).max() < 1e-9


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(12)
    src = rng.normal(size=(8, 3))
    _, R_est, _ = umeyama(src, src * [1.0, 1.0, -1.0])  # a mirror image: best proper rotation instead
    assert np.linalg.det(R_est) == pytest.approx(1.0)


def test_umeyama_needs_three_non_collinear_points():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="src points are collinear"):
        umeyama(line, line + 1.0)
    points = np.random.default_rng(13).normal(size=(4, 3))
    points[[0, 1]] = np.nan
    with pytest.raises(InputError, match="at least 3 points finite in both src and dst, got 2"):
        umeyama(points, points)
    with pytest.raises(InputError, match=r"src must be \(N, 3\) metres, got \(4, 2\)"):
        umeyama(np.zeros((4, 2)), np.zeros((4, 3)))


# ---------------------------------------------------------------- Registration
def test_registration_applies_and_inverts_and_keeps_nan_rows():
    rng = np.random.default_rng(20)
    reg = Registration(*random_similarity(rng))
    points = rng.normal(size=(6, 3))
    points[2] = np.nan
    model = reg.apply(points)
    assert np.isnan(model[2]).all()
    assert np.allclose(model[[0, 1]], reg.scale * points[[0, 1]] @ reg.rotation.T + reg.translation)
    assert np.allclose(reg.inverse_apply(model)[[0, 1, 3]], points[[0, 1, 3]])
    assert np.allclose(reg.matrix @ np.append(points[0], 1.0), np.append(model[0], 1.0))


def test_registration_save_then_load_is_exact(tmp_path):
    reg = Registration(*random_similarity(np.random.default_rng(21)), hand_length=0.183, side="left")
    path = tmp_path / "reg.yaml"
    reg.save(path)
    loaded = Registration.load(path)
    assert loaded.scale == reg.scale and loaded.hand_length == 0.183 and loaded.side == "left"
    assert np.array_equal(loaded.rotation, reg.rotation) and np.array_equal(loaded.translation, reg.translation)
    Registration.identity().save(path)
    assert Registration.load(path).hand_length is None


def test_malformed_registration_files_are_named(tmp_path):
    path = tmp_path / "reg.yaml"
    Registration.identity().save(path)
    text = path.read_text()
    path.write_text(text.replace("\nt:", "\ntranslation:"))
    with pytest.raises(CalibrationError, match=r"reg\.yaml: node 't' is missing \(expected a 3x1 matrix in metres\)"):
        Registration.load(path)
    path.write_text(text.replace("scale: 1.", "scale: -2."))
    with pytest.raises(CalibrationError, match=r"reg\.yaml: scale must be a positive number"):
        Registration.load(path)
    path.write_text("scale: [1\n")
    with pytest.raises(CalibrationError, match=r"reg\.yaml: not a readable OpenCV YAML registration file"):
        Registration.load(path)
    with pytest.raises(CalibrationError, match=r"missing\.yaml: no such registration file"):
        Registration.load(tmp_path / "missing.yaml")


# ---------------------------------------------------------------- neutral-pose fits
def neutral_samples(hand, cMm_R, cMm_t, frames=20, noise=0.0005, seed=0):
    """(frames, 6, 3) camera-frame markers of ``hand`` at q = 0, with noise (m) and a few lost markers."""
    rng = np.random.default_rng(seed)
    markers_cam = hand.marker_positions(np.zeros(hand.model.nq)) @ cMm_R.T + cMm_t
    samples = markers_cam + rng.normal(scale=noise, size=(frames, 6, 3))
    samples[rng.integers(frames, size=4), rng.integers(6, size=4)] = np.nan
    return samples


CAMERA_R, _ = cv2.Rodrigues(np.array([2.1, 0.4, -0.3]))  # cMm: model frame placed in the camera frame
CAMERA_T = np.array([0.03, -0.06, 0.55])


def test_estimate_registration_recovers_a_known_camera_placement():
    hand = handpin.load_hand(hand_length=0.20)
    fit = estimate_registration(hand, neutral_samples(hand, CAMERA_R, CAMERA_T, noise=0.0))
    mMc = fit.registration
    assert mMc.scale == pytest.approx(1.0, abs=1e-9)
    assert np.abs(mMc.rotation - CAMERA_R.T).max() < 1e-9
    assert np.abs(mMc.translation - (-CAMERA_R.T @ CAMERA_T)).max() < 1e-9
    assert fit.rms_mm < 1e-6 and mMc.hand_length == 0.20 and mMc.side == "right"

    noisy = estimate_registration(hand, neutral_samples(hand, CAMERA_R, CAMERA_T, noise=0.001, seed=1))
    assert noisy.marker_residual_mm.shape == (6,) and noisy.rms_mm < 1.5
    angle = np.degrees(np.arccos((np.trace(noisy.registration.rotation @ CAMERA_R) - 1) / 2))
    assert angle < 1.0


def test_estimated_scale_absorbs_a_hand_of_another_size():
    user, model = handpin.load_hand(hand_length=0.18), handpin.load_hand(hand_length=0.20)
    fit = estimate_registration(model, neutral_samples(user, CAMERA_R, CAMERA_T, noise=0.0))
    assert fit.registration.scale == pytest.approx(0.20 / 0.18, rel=0.02)  # markers ride ~5 mm off the bones


def test_estimate_registration_needs_three_markers():
    hand = handpin.load_hand()
    samples = neutral_samples(hand, CAMERA_R, CAMERA_T)
    samples[:, 2:] = np.nan
    with pytest.raises(InputError, match="cannot register the neutral pose: .* got 2"):
        estimate_registration(hand, samples)
    with pytest.raises(InputError, match=r"samples_cam must be \(F, 6, 3\) metres"):
        estimate_registration(hand, np.zeros((10, 5, 3)))


@pytest.mark.slow
def test_fit_hand_length_recovers_the_users_hand_length():
    user = handpin.load_hand(hand_length=0.18)
    fit = fit_hand_length(neutral_samples(user, CAMERA_R, CAMERA_T, noise=0.0005, seed=2), side="right")
    assert fit.hand_length == pytest.approx(0.18, abs=0.002)
    assert fit.registration.scale == 1.0 and fit.registration.hand_length == fit.hand_length
    assert fit.rms_mm < 1.5


def test_fit_hand_length_refuses_a_best_fit_at_the_edge_of_the_range():
    user = handpin.load_hand(hand_length=0.18)
    with pytest.raises(CalibrationError, match="at the edge of the search range 0.2..0.24 m"):
        fit_hand_length(neutral_samples(user, CAMERA_R, CAMERA_T), bounds=(0.20, 0.24), tolerance=0.002)


# ---------------------------------------------------------------- checking a neutral-pose fit
HANDS = {side: handpin.load_hand(side=side) for side in ("right", "left")}


def synthetic_neutral(side, frames=20, noise=0.0005, seed=0):
    """(frames, 6, 3) neutral-pose markers of the synthetic world's ``side`` hand, noisy, and its camera centres."""
    scene = SyntheticScene(HANDS[side], clutter=False, noise_sigma=0.0)
    _, _, truth = scene.render(np.zeros(27))
    rng = np.random.default_rng(seed)
    samples = truth.markers_camera + rng.normal(scale=noise, size=(frames, 6, 3))
    centers = np.stack([np.zeros(3), -scene.rig.R.T @ scene.rig.T])
    return samples, centers


@pytest.fixture(scope="module")
def neutral():
    return {side: synthetic_neutral(side) for side in HANDS}


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("with_cameras", [True, False])
def test_neutral_check_accepts_the_right_side(neutral, side, with_cameras):
    samples, centers = neutral[side]
    check = check_neutral_fit(HANDS[side], samples, camera_centers=centers if with_cameras else None)
    assert check.ok and check.message.startswith("neutral pose accepted: residual")
    assert check.fit.rms_mm < 1.0 and check.per_marker_mm.shape == (6,) and np.nanmax(check.per_marker_mm) < 1.5
    assert check.faces_cameras is (True if with_cameras else None)
    assert check.mirror_rms_mm > 3.0  # the mirror image does not fit the true side
    assert check.mirror_cost > check.fit.cost + 9.0
    # the model's own proportions, and the registration estimate_registration gives
    np.testing.assert_allclose(check.fit.registration.proportions, 1.0, atol=0.03)
    points = samples[0]
    plain = estimate_registration(HANDS[side], samples).registration
    np.testing.assert_allclose(check.fit.registration.apply(points), plain.apply(points), atol=1e-3)


@pytest.mark.parametrize(("true_side", "model_side"), [("left", "right"), ("right", "left")])
@pytest.mark.parametrize("with_cameras", [True, False])
def test_neutral_check_refuses_a_mirrored_hand_and_names_the_side(neutral, true_side, model_side, with_cameras):
    samples, centers = neutral[true_side]
    check = check_neutral_fit(HANDS[model_side], samples, camera_centers=centers if with_cameras else None)
    assert not check.ok and "\n" not in check.message
    assert check.message.startswith("neutral pose not accepted")
    assert check.message.endswith(f"the markers look like a {true_side} hand: use --side {true_side}")
    assert check.mirror_rms_mm < 1.0
    if with_cameras:  # the mirror image fits as the hand turned over: its back faces away
        assert check.faces_cameras is False


def flat_markers(side):
    """The model's neutral markers pressed into one plane (z = mean), placed as the synthetic scene places them.

    A planar marker set and its mirror image are congruent, so the residual
    cannot tell the sides apart: only which way the hand's back faces can.
    """
    hand = HANDS[side]
    scene = SyntheticScene(hand, clutter=False, noise_sigma=0.0)
    model = hand.marker_positions(np.zeros(27))
    model[:, 2] = model[:, 2].mean()
    centers = np.stack([np.zeros(3), -scene.rig.R.T @ scene.rig.T])
    return model @ scene.cMm.rotation.T + scene.cMm.translation, centers


def test_neutral_check_tells_a_mirrored_flat_hand_by_where_its_back_faces():
    for true_side, model_side in (("left", "right"), ("right", "left"), ("right", "right")):
        markers, centers = flat_markers(true_side)
        check = check_neutral_fit(HANDS[model_side], markers, max_rms_mm=20.0, camera_centers=centers)
        assert check.mirror_rms_mm == pytest.approx(check.fit.rms_mm, abs=0.5)  # the residual cannot tell
        if true_side == model_side:
            assert check.ok and check.faces_cameras is True
        else:
            assert not check.ok and check.faces_cameras is False
            assert "back, where the markers sit, would face away from the cameras" in check.message
            assert check.message.endswith(f"use --side {true_side}")
        assert check_neutral_fit(HANDS[model_side], markers, max_rms_mm=20.0).ok  # no cameras: cannot tell


def _back_normal(samples):
    """The back of the hand's normal in the camera frame (a marker moved along it is off the hand)."""
    fit = estimate_registration(HANDS["right"], samples).registration
    return fit.rotation.T @ np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("marker", ["index", "middle", "ring", "little"])
def test_neutral_check_refuses_a_displaced_marker_and_names_it(neutral, marker):
    samples, centers = neutral["right"]
    displaced = samples.copy()
    displaced[:, handpin.MARKER_NAMES.index(marker)] += 0.015 * _back_normal(samples)
    check = check_neutral_fit(HANDS["right"], displaced, camera_centers=centers)
    assert not check.ok and check.fit.rms_mm > MAX_NEUTRAL_RMS_MM
    match = re.search(r"the (\w+) marker is (\d+) mm off its place", check.message)
    assert match and match[1] == marker and 12 <= int(match[2]) <= 18
    assert check.message.startswith("neutral pose not accepted (residual ")
    assert f"limit {MAX_NEUTRAL_RMS_MM:.1f} mm" in check.message and "\n" not in check.message


def test_neutral_check_fits_the_size_of_a_smaller_or_larger_hand(neutral):
    """Without a length the scale is fitted; a given --hand-length is a prior the fit moves away from."""
    samples, centers = neutral["right"]
    center = samples.reshape(-1, 3).mean(axis=0)
    for factor in (0.85, 1.15):
        scaled = center + factor * (samples - center)
        check = check_neutral_fit(HANDS["right"], scaled, camera_centers=centers)
        assert check.ok and check.fit.registration.scale == pytest.approx(1 / factor, rel=0.02)
        rigid = check_neutral_fit(HANDS["right"], scaled, camera_centers=centers, with_scale=False)
        assert rigid.ok and rigid.fit.registration.scale == 1.0
        length = rigid.fit.registration.hand_length
        assert abs(length - 0.20 * factor) < abs(0.20 - 0.20 * factor)  # toward the true size


def test_neutral_check_limit_and_arguments(neutral):
    samples, centers = neutral["right"]
    check = check_neutral_fit(HANDS["right"], samples, max_rms_mm=0.1)
    assert not check.ok and "limit 0.1 mm" in check.message
    with pytest.raises(InputError, match=r"camera_centers must be \(2, 3\)"):
        check_neutral_fit(HANDS["right"], samples, camera_centers=np.zeros(3))
    with pytest.raises(InputError, match="max_rms_mm must be a positive number"):
        check_neutral_fit(HANDS["right"], samples, max_rms_mm=0.0)
    few = samples.copy()
    few[:, 2:] = np.nan
    with pytest.raises(InputError, match="cannot register the neutral pose"):
        check_neutral_fit(HANDS["right"], few)


# ---------------------------------------------------------------- a fit without one marker (leave_out_one)
def _displace(samples, markers, seed):
    """The samples with each named marker moved 15 mm off the hand (along the back's normal, in a seeded
    direction within 30 degrees of it: no proportion explains it), in every frame."""
    out = samples.copy()
    rng = np.random.default_rng(seed)
    normal = _back_normal(samples)
    for i, marker in enumerate(markers):
        direction = normal * (-1) ** i + 0.5 * rng.uniform(-1, 1, 3)
        out[:, handpin.MARKER_NAMES.index(marker)] += 0.015 * direction / np.linalg.norm(direction)
    return out


@pytest.mark.parametrize(("marker", "seed"), [("ring", 1), ("index", 2), ("middle", 3), ("little", 4)])
def test_neutral_check_registers_without_one_displaced_marker(neutral, marker, seed):
    """A marker 15 mm off in every frame (a same-coloured blob behind it): refused with six, accepted from five."""
    samples, centers = neutral["right"]
    displaced = _displace(samples, [marker], seed)
    k = handpin.MARKER_NAMES.index(marker)
    assert not check_neutral_fit(HANDS["right"], displaced, camera_centers=centers).ok  # as before by default
    check = check_neutral_fit(HANDS["right"], displaced, camera_centers=centers, leave_out_one=True)
    assert check.ok and check.left_out == k and 12 <= check.left_out_mm <= 18
    assert check.message.startswith(f"neutral pose accepted without the {marker} marker (")
    assert (
        "mm off): residual" in check.message and f"of the other 5 (limit {MAX_NEUTRAL_RMS_MM:.1f} mm)" in check.message
    )
    assert check.fit.rms_mm < 1.0 and np.isnan(check.fit.marker_residual_mm[k])
    assert check.per_marker_mm[k] == pytest.approx(check.left_out_mm)
    assert check.faces_cameras is True and check.mirror_rms_mm > check.fit.rms_mm  # the five tell the side
    # the registration of the other five is the one of the undisplaced markers
    clean = estimate_registration(HANDS["right"], samples).registration
    points = samples[0]
    np.testing.assert_allclose(check.fit.registration.apply(points), clean.apply(points), atol=1e-3)


@pytest.mark.parametrize(
    ("markers", "seed"),
    [
        (("thumb", "ring"), 5),
        pytest.param(
            ("index", "little"),
            6,
            marks=pytest.mark.xfail(
                reason="index and little off to either side of the hand roll it: the other five then fit "
                "within what real hands leave on five (known limit of the coarse fit, docs/tracking.md)",
                strict=True,
            ),
        ),
        (("wrist", "middle"), 7),
        (("thumb", "index"), 8),
    ],
)
def test_neutral_check_refuses_two_displaced_markers(neutral, markers, seed):
    samples, centers = neutral["right"]
    check = check_neutral_fit(
        HANDS["right"], _displace(samples, markers, seed), camera_centers=centers, leave_out_one=True
    )
    assert not check.ok and check.left_out is None
    assert (
        check.message.startswith("neutral pose not accepted (residual ")
        and f"limit {MAX_NEUTRAL_RMS_MM:.1f} mm" in check.message
    )
    match = re.search(r"the (\w+) marker is (\d+) mm off", check.message)
    assert (match and match[1] in markers) or check.message.endswith("calibrate.py hand) and give --shape")


@pytest.mark.parametrize(("true_side", "model_side"), [("left", "right"), ("right", "left")])
@pytest.mark.parametrize("marker", ["wrist", "thumb", "index", "ring"])
def test_neutral_check_refuses_a_mirrored_hand_with_one_marker_off(neutral, true_side, model_side, marker):
    """Leaving a marker out never lets a mirrored hand through (without the wrist, five markers of a flat hand
    nearly match their mirror image; where the back faces still tells)."""
    samples, centers = neutral[true_side]
    for seed in range(3):
        check = check_neutral_fit(
            HANDS[model_side], _displace(samples, [marker], seed), camera_centers=centers, leave_out_one=True
        )
        assert not check.ok and check.left_out is None
        assert check.message.startswith("neutral pose not accepted")
        assert check.message.endswith(f"the markers look like a {true_side} hand: use --side {true_side}")


def test_neutral_check_with_one_marker_never_seen(neutral):
    samples, centers = neutral["right"]
    k = handpin.MARKER_NAMES.index("ring")
    five = samples.copy()
    five[:, k] = np.nan
    check = check_neutral_fit(HANDS["right"], five, camera_centers=centers, leave_out_one=True)
    assert check.ok and check.left_out == k and np.isnan(check.left_out_mm)
    four = five.copy()
    four[:, handpin.MARKER_NAMES.index("thumb")] = np.nan
    check = check_neutral_fit(HANDS["right"], four, camera_centers=centers, leave_out_one=True)
    assert not check.ok  # never from fewer than five
    assert check.message == (
        "neutral pose not accepted (the thumb and ring markers not seen: at least 5 of the 6 "
        "are needed); keep all the markers in view of both cameras"
    )
    # a mirrored hand seen with five markers is still refused with the fix
    mirrored = neutral["left"][0].copy()
    mirrored[:, k] = np.nan
    check = check_neutral_fit(HANDS["right"], mirrored, camera_centers=centers, leave_out_one=True)
    assert not check.ok and check.message.endswith("use --side left")
