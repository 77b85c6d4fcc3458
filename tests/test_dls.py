"""Damped least squares: round trips, limits, missing targets, the shared objective, errors."""

import math

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.ik.dls import DLSConfig, solve_dls
from handpin.ik.priors import Priors, prior_terms
from handpin.model import DIGIT_JOINTS, KEYPOINT_NAMES
from handpin.synthetic.motions import natural_sequence

DEG = math.pi / 180


def test_round_trips_warm_and_cold(hand):
    rng = np.random.default_rng(0)
    for _ in range(5):
        truth = hand.random_q(rng, 0.6)
        q0 = hand.clip(truth + rng.normal(0.0, 3 * DEG, hand.nq))
        assert solve_dls(hand, hand.marker_positions(truth), q0=q0, config=DLSConfig.plain()).max_error < 1e-3
        moderate = hand.random_q(rng, 0.3)
        res = solve_dls(hand, hand.marker_positions(moderate), config=DLSConfig.plain())
        assert res.converged and res.max_error < 1e-3


def test_all_keypoints_as_targets(hand):
    truth = hand.random_q(np.random.default_rng(1), 0.5)
    res = solve_dls(
        hand,
        hand.keypoint_positions(truth),
        q0=hand.clip(truth + 0.05),
        frames=KEYPOINT_NAMES,
        config=DLSConfig.plain(),
    )
    assert res.max_error < 1e-3
    np.testing.assert_allclose(res.q, truth, atol=2 * DEG)  # 21 keypoints pin the pose down


def test_default_priors_track_natural_motion(hand):
    truth = natural_sequence(hand, 3.0, 30.0, rng=4, neutral_hold=0.5, names=["grasp"])
    q, errors, kp = truth[0], [], []
    for qt in truth:
        res = solve_dls(hand, hand.marker_positions(qt), q0=q)
        q = res.q
        errors.append(res.marker_error)
        kp.append(np.linalg.norm(hand.keypoint_positions(q) - hand.keypoint_positions(qt), axis=1).mean())
    assert np.median(errors) < 0.5e-3 and np.max(errors) < 5e-3  # the priors cost fit at the grasp's peak
    assert np.mean(kp) < 4e-3


def test_it_minimises_the_objective_of_the_priors(hand):
    """At the solution the gradient of E (data + priors.cost) vanishes for the free joints."""
    truth = natural_sequence(hand, 3.0, 30.0, rng=2, neutral_hold=0.5, names=["opposition"])
    q_prev, targets = truth[40], hand.marker_positions(truth[41]) + 0.001
    priors = Priors()
    terms = prior_terms(hand, priors, q_prev)

    def energy(q):
        return np.sum((hand.marker_positions(q) - targets) ** 2) + terms.cost(q)

    res = solve_dls(hand, targets, q0=q_prev, config=DLSConfig(tol=1e-9, stall=0.0, max_iters=100))
    free = (res.q > hand.lower + 1e-6) & (res.q < hand.upper - 1e-6)
    eye = np.eye(hand.nq) * 1e-6
    grad = np.array([(energy(res.q + eye[i]) - energy(res.q - eye[i])) / 2e-6 for i in np.flatnonzero(free)])
    assert np.abs(grad).max() < 1e-8
    assert energy(res.q) < energy(q_prev)


@pytest.mark.parametrize("cfg", [DLSConfig(), DLSConfig.plain()], ids=["priors", "plain"])
def test_q_stays_within_limits_for_wild_targets(hand, cfg):
    rng = np.random.default_rng(3)
    for scale in (0.5, 5.0, 1e3):
        res = solve_dls(hand, rng.normal(0.0, scale, (6, 3)), q0=hand.random_q(rng), config=cfg)
        assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.marker_error))
        assert np.all(res.q >= hand.lower) and np.all(res.q <= hand.upper)
        assert not res.converged


def test_missing_targets_are_ignored(hand):
    rng = np.random.default_rng(4)
    truth = hand.random_q(rng, 0.3)
    q0 = hand.clip(truth + rng.normal(0, 2 * DEG, hand.nq))
    targets = hand.marker_positions(truth)
    targets[2] = np.nan
    res = solve_dls(hand, targets, q0=q0, config=DLSConfig.plain())
    assert np.isnan(res.marker_error[2]) and np.nanmax(res.marker_error) < 1e-3
    idx = hand.joint_indices(DIGIT_JOINTS["index"])
    np.testing.assert_allclose(res.q[idx], q0[idx], atol=1e-9)  # nothing pulls the unseen finger
    nothing = solve_dls(hand, np.full((6, 3), np.nan), q0=q0)
    assert nothing.iterations == 0 and np.all(np.isnan(nothing.marker_error))


def test_wrong_input_says_what_is_expected(hand):
    with pytest.raises(InputError, match=r"\(6, 3\)"):
        solve_dls(hand, np.zeros((6, 2)))
    with pytest.raises(InputError, match="wrist"):
        solve_dls(hand, np.zeros((1, 3)), frames=["elbow_tip"])
    with pytest.raises(InputError, match="DLSConfig"):
        solve_dls(hand, np.zeros((6, 3)), config=object())


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"damping": 0}, "damping"),
        ({"max_iters": 0}, "max_iters"),
        ({"tol": float("nan")}, "tol"),
        ({"stall": -0.1}, "stall"),
        ({"weights": ("a",)}, "weights"),
    ],
)
def test_config_is_checked(kwargs, word):
    with pytest.raises(InputError, match=word):
        DLSConfig(**kwargs)
