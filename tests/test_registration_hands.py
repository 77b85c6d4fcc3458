"""The neutral fit with the coarse proportions on populations of hands: registered, mirrored, cameras swapped.

The thresholds (MAX_NEUTRAL_RMS_MM, COST_MARGIN, the priors) were chosen on
random_shape; joint_shape, which perturbs joint placements, segment lengths and
size independently, is the population they are shown on.
"""

import numpy as np
import pytest

import handpin
from handpin.registration.neutral_check import SWAPPED_HINT, check_neutral_fit
from handpin.registration.odd_marker import odd_marker
from handpin.registration.proportions import proportioned, registration_shape
from handpin.stages.triangulation import swapped_points
from handpin.synthetic.population import joint_shape, random_shape
from handpin.synthetic.scene import SyntheticScene

RIGHT = handpin.load_hand()
N = 10  # hands per population (each builds two models: ~2 s a hand)


def _neutral(shape, seed):
    """(20, 6, 3) noisy neutral-pose markers of the hand of ``shape`` [m, camera], the camera centres, the rig."""
    hand = handpin.load_hand(shape=shape)
    scene = SyntheticScene(hand, clutter=False, noise_sigma=0.0, seed=seed)
    _, _, truth = scene.render(np.zeros(27))
    samples = truth.markers_camera + np.random.default_rng(seed).normal(scale=0.0005, size=(20, 6, 3))
    return samples, scene.rig.centres, scene.rig


@pytest.fixture(scope="module", params=["random_shape", "joint_shape"])
def hands(request):
    rng = np.random.default_rng(3)
    draw = (lambda: random_shape(rng, spread=0.2)) if request.param == "random_shape" else (lambda: joint_shape(rng))
    shapes = [draw() for _ in range(N)]
    return [(_neutral(s, i), _neutral(s.mirrored(), i)) for i, s in enumerate(shapes)]


@pytest.mark.slow
def test_hands_within_20_percent_register_and_their_mirror_images_are_refused_with_the_hint(hands):
    registered = 0
    for (samples, centers, rig), (mirrored, m_centers, m_rig) in hands:
        check = check_neutral_fit(
            RIGHT, samples, camera_centers=centers, leave_out_one=True, swapped_cam=swapped_points(rig, samples)
        )
        registered += check.ok
        refused = check_neutral_fit(
            RIGHT, mirrored, camera_centers=m_centers, leave_out_one=True, swapped_cam=swapped_points(m_rig, mirrored)
        )
        assert not refused.ok and refused.message.endswith("use --side left"), refused.message
    assert registered >= 0.95 * len(hands)


def test_swapped_cameras_are_refused_with_the_hint():
    """The markers of a neutral hand triangulated with the images exchanged: the swapped hypothesis fits."""
    samples, centers, rig = _neutral(handpin.HandShape.default(), 0)
    as_given = swapped_points(rig, samples)  # what a tracker given the cameras the wrong way round sees
    keep = np.isfinite(as_given).all(axis=2).all(axis=0)
    assert keep.all()  # these cameras see the swapped points in front of both
    check = check_neutral_fit(RIGHT, as_given, camera_centers=centers, swapped_cam=swapped_points(rig, as_given))
    assert not check.ok and check.message.endswith(SWAPPED_HINT)
    right = check_neutral_fit(RIGHT, samples, camera_centers=centers, swapped_cam=swapped_points(rig, samples))
    assert right.ok


def test_the_proportions_are_what_the_tracker_builds_and_the_file_keeps(tmp_path):
    factors = (1.1, 0.9, 1.05, 0.95, 1.0, 1.08)
    shape = proportioned(handpin.HandShape.default(), factors)
    samples, centers, _ = _neutral(shape, 1)
    check = check_neutral_fit(RIGHT, samples, camera_centers=centers)
    assert check.ok
    found = np.array(check.fit.registration.proportions)
    assert np.abs(found - factors).max() < 0.05  # the reaches and the spacing, found from six markers
    path = tmp_path / "reg.yaml"
    check.fit.registration.save(path)
    loaded = handpin.Registration.load(path)
    assert loaded.proportions == pytest.approx(check.fit.registration.proportions)
    assert registration_shape(loaded) == registration_shape(check.fit.registration)


def test_a_reach_beyond_20_percent_is_fitted_and_no_marker_is_taken_for_off():
    """A middle finger 30 % further out (its MP joint and segments, a +-20 % hand's extreme): the reach takes it
    up, with all six markers; a marker moved along its finger is a longer finger, never a marker off."""
    factors = (1.0, 1.0, 1.3, 1.0, 1.0, 1.0)
    samples, centers, rig = _neutral(proportioned(handpin.HandShape.default(), factors), 2)
    check = check_neutral_fit(RIGHT, samples, camera_centers=centers, leave_out_one=True)
    assert check.ok and check.left_out is None
    assert check.fit.registration.proportions[2] > 1.2  # beyond what +-20 % allowed (the prior pulls toward 1)


def test_the_odd_marker_is_off_across_its_digit_only():
    """odd_marker: a ring marker moved 12 mm along its finger has nothing unexplained, 12 mm across it all of it."""
    samples, centers, _ = _neutral(handpin.HandShape.default(), 3)
    k = handpin.MARKER_NAMES.index("ring")
    q0 = np.zeros(27)
    along = RIGHT.keypoints(q0)["ring_tip"] - RIGHT.keypoints(q0)["ring_mp"]
    fit = check_neutral_fit(RIGHT, samples, camera_centers=centers).fit.registration
    along_cam = fit.rotation.T @ (along / np.linalg.norm(along))
    across_cam = fit.rotation.T @ np.array([0.0, 0.0, 1.0])  # out of the back of the hand
    for direction, unexplained in ((along_cam, 0.0), (across_cam, 12.0)):
        moved = samples.copy()
        moved[:, k] += 0.012 * direction
        odd = odd_marker(RIGHT, moved.mean(axis=0), free=True, size_sigma=0.1)
        assert odd is not None and odd.index == k
        assert odd.unexplained_mm == pytest.approx(unexplained, abs=1.5)
