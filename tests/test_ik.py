"""CCD inverse kinematics: the 1-D steps, FK -> IK round trips, limits, missing targets, errors."""

import math

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.ik._plan import COUPLED, SINGLE, Step
from handpin.ik._steps import Solve, coupled_step, single_step
from handpin.ik.ccd import solve_ccd
from handpin.ik.config import CCDConfig
from handpin.ik.dls import DLSConfig, solve_dls
from handpin.ik.priors import DIP_PIP_RATIO, Priors, prior_terms
from handpin.model import DIGIT_JOINTS, FINGERS, KEYPOINT_NAMES, TIP_KEYPOINTS
from handpin.synthetic.motions import natural_sequence

DEG = math.pi / 180


def _rot(axis, angle, point, x):
    """Rodrigues by numpy, as the reference for the scalar code."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    r = np.asarray(x, float) - point
    return point + r * math.cos(angle) + np.cross(a, r) * math.sin(angle) + a * a.dot(r) * (1 - math.cos(angle))


def _column(axis, point):
    """A joint's world Jacobian column (v, a) for a unit axis through a point: a x v is the point's
    foot on the plane through 0 normal to a, a point of the same axis line."""
    a = np.asarray(axis, float)
    return [*np.cross(point, a), *a]


def _single(E, G, W, idx, axis, p, lam, b, lo, hi, cap):
    """single_step for one joint at q = 0: the prior (lam / 2)(theta - b)^2, theta in [lo, hi], |theta| <= cap."""
    ctx = Solve(G, W, [lam], [b], [lo], [hi], (0.0,), 0.0, cap)
    return single_step(ctx, Step(SINGLE, 0, -1, tuple(idx), (), "joint"), [_column(axis, p)], E, [0.0])


def _coupled(E, G, W, idx, distal, k, axis, p1, p2, lam, b, lo, hi, cap):
    """coupled_step for a PIP (q index 0) turning its DIP (1) along, both at 0; the DIP's limits are open."""
    ctx = Solve(G, W, [lam, 0.0], [b, 0.0], [lo, -math.inf], [hi, math.inf], (k, k), 0.0, cap)
    step = Step(COUPLED, 0, 1, tuple(idx), tuple(distal), "pip")
    return coupled_step(ctx, step, [_column(axis, p1), _column(axis, p2)], E, [0.0, 0.0])


# -- the 1-D steps against brute force ------------------------------------------------


@pytest.mark.slow
def test_single_step_is_the_exact_weighted_minimiser():
    rng = np.random.default_rng(0)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    p = rng.normal(size=3) * 0.1
    effectors = rng.normal(size=(3, 3)) * 0.1
    goals = rng.normal(size=(3, 3)) * 0.1
    weights = [1.0, 0.3, 2.0]
    grid = np.linspace(-math.pi, math.pi, 20001)
    cost = [
        sum(w * np.sum((_rot(axis, t, p, e) - g) ** 2) for w, e, g in zip(weights, effectors, goals, strict=True))
        for t in grid
    ]
    best = grid[int(np.argmin(cost))]
    E = effectors.tolist()
    th, change = _single(E, goals.tolist(), weights, (0, 1, 2), axis, p, 0.0, 0.0, -10, 10, 10)
    assert th == pytest.approx(best, abs=1e-3)
    assert 2 * change == pytest.approx(min(cost) - cost[10000], rel=1e-6)  # exact objective change
    for e_new, e_old in zip(E, effectors, strict=True):  # the effectors were turned by th
        np.testing.assert_allclose(e_new, _rot(axis, th, p, e_old), atol=1e-12)


def test_single_step_with_a_prior_minimises_the_sum():
    axis, p = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    E, G = [[0.1, 0.0, 0.0]], [[0.0, 0.1, 0.0]]  # data alone: +90 deg
    lam, b = 0.01, 0.0  # [m^2/rad^2] a pull back to 0 as stiff as the data
    th, _ = _single(E, G, [1.0], (0,), axis, p, lam, b, -10, 10, 10)
    grid = np.linspace(-1, 2.5, 35001)
    f = -(0.01 * np.sin(grid)) + 0.5 * lam * grid**2  # -(A cos + B sin) with A = 0, B = 0.01
    assert th == pytest.approx(grid[np.argmin(f)], abs=1e-4)
    assert 0 < th < math.pi / 2


def test_single_step_respects_cap_limits_and_never_worsens():
    axis, p = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
    E, G = [[0.1, 0.0, 0.0]], [[0.0, 0.1, 0.0]]
    assert _single([e[:] for e in E], G, [1.0], (0,), axis, p, 0, 0, -1, 1, 0.2)[0] == pytest.approx(0.2)
    assert _single([e[:] for e in E], G, [1.0], (0,), axis, p, 0, 0, -1, 0.05, 1)[0] == pytest.approx(0.05)
    # the only allowed direction makes things worse: undone (paper, step 4)
    E2 = [e[:] for e in E]
    assert _single(E2, G, [1.0], (0,), axis, p, 0, 0, -1, 0.0, 1) == (0.0, 0.0)
    assert E2 == E


@pytest.mark.slow
def test_coupled_step_minimises_along_the_coupled_path():
    rng = np.random.default_rng(1)
    axis = np.array([0.0, -1.0, 0.0])
    p1, p2 = np.array([0.0, 0.0, 0.0]), np.array([0.05, 0.0, 0.0])
    e = np.array([0.08, 0.0, 0.01])
    g = e + rng.normal(size=3) * 0.01
    k = 2 / 3

    def moved(d):
        return _rot(axis, d, p1, _rot(axis, k * d, p2, e))

    grid = np.linspace(-1.0, 1.0, 20001)
    best = grid[np.argmin([np.sum((moved(d) - g) ** 2) for d in grid])]
    E = [e.tolist()]
    d, _ = _coupled(E, [g.tolist()], [1.0], (0,), (0,), k, axis, p1, p2, 0.0, 0.0, -1, 1, 1)
    assert d == pytest.approx(best, abs=1e-3)
    np.testing.assert_allclose(E[0], moved(d), atol=1e-12)


# -- round trips ------------------------------------------------------------------------


def test_round_trip_from_a_warm_start_near_the_answer(hand):
    rng = np.random.default_rng(2)
    cfg = CCDConfig.paper(max_sweeps=200, stall=0.0)
    for _ in range(5):
        truth = hand.random_q(rng, 0.6)
        q0 = hand.clip(truth + rng.normal(0.0, 3 * DEG, hand.nq))
        res = solve_ccd(hand, hand.marker_positions(truth), q0=q0, config=cfg)
        assert res.converged and res.max_error < 1e-3


def test_round_trip_from_zero_for_moderate_poses(hand):
    rng = np.random.default_rng(3)
    cfg = CCDConfig.paper(max_sweeps=200, stall=0.0)
    for _ in range(5):
        truth = hand.random_q(rng, 0.3)
        res = solve_ccd(hand, hand.marker_positions(truth), config=cfg)
        assert res.max_error < 1e-3


def test_default_priors_track_natural_motion(hand):
    truth = natural_sequence(hand, 3.0, 30.0, rng=4, neutral_hold=0.5, names=["grasp"])
    q = truth[0]
    errors = []
    for qt in truth:
        res = solve_ccd(hand, hand.marker_positions(qt), q0=q)
        q = res.q
        errors.append(res.marker_error)
    # The priors trade a little fit for joint positions (at the peak of a strong grasp by a
    # few millimetres, as damped least squares on the same objective does).
    assert np.median(errors) < 0.5e-3 and np.percentile(errors, 90) < 2e-3


def test_priors_give_better_joint_positions_than_the_paper(hand):
    truth = natural_sequence(hand, 3.5, 30.0, rng=5, neutral_hold=0.5, names=["wrist"])
    kp_error = {}
    for name, cfg in (("priors", CCDConfig()), ("paper", CCDConfig.paper())):
        q, errs = truth[0], []
        for qt in truth:
            q = solve_ccd(hand, hand.marker_positions(qt), q0=q, config=cfg).q
            errs.append(np.linalg.norm(hand.keypoint_positions(q) - hand.keypoint_positions(qt), axis=1).mean())
        kp_error[name] = np.mean(errs)
    assert kp_error["priors"] < 0.7 * kp_error["paper"]


def test_default_matches_damped_least_squares_on_natural_motion(hand):
    """Same priors, same frames: the default CCD's joint positions are as good as DLS's."""
    truth = natural_sequence(hand, 4.0, 30.0, rng=11, neutral_hold=0.5, names=["wrist", "grasp"])
    kp = {}
    for name, solve in (("ccd", solve_ccd), ("dls", solve_dls)):
        q, errs = truth[0], []
        for qt in truth:
            q = solve(hand, hand.marker_positions(qt), q0=q).q
            errs.append(np.linalg.norm(hand.keypoint_positions(q) - hand.keypoint_positions(qt), axis=1).mean())
        kp[name] = np.mean(errs)
    assert kp["ccd"] < 1.1 * kp["dls"] and kp["ccd"] < 2.5e-3


def test_palm_steps_reach_the_optimum_of_the_objective(hand):
    """With the coupling hard in CCD and near-hard in DLS both minimise the same E: CCD's palm
    steps get to DLS's optimum within a few sweeps; the earlier arm steps do not."""
    truth = natural_sequence(hand, 3.0, 30.0, rng=2, neutral_hold=0.5, names=["opposition"])
    q_prev, targets = truth[40], hand.marker_positions(truth[41]) + 0.001
    priors = Priors(coupling_weight=1.0)  # [m/rad]: 1 deg off the ratio costs as much as 17 mm
    terms = prior_terms(hand, priors, q_prev)

    def energy(q):
        return np.sum((hand.marker_positions(q) - targets) ** 2) + terms.cost(q)

    best = solve_dls(hand, targets, q0=q_prev, config=DLSConfig(tol=1e-9, stall=0.0, max_iters=100, priors=priors))
    loose = dict(tol=1e-9, stall=0.0, max_sweeps=5, priors=priors)
    palm = solve_ccd(hand, targets, q0=q_prev, config=CCDConfig(**loose))
    arm = solve_ccd(hand, targets, q0=q_prev, config=CCDConfig(palm_steps=False, **loose))
    assert energy(palm.q) < energy(best.q) * (1 + 1e-4)
    np.testing.assert_allclose(palm.q, best.q, atol=0.05 * DEG)
    assert energy(arm.q) > energy(best.q) * 1.01


def test_skipping_settled_digits_changes_nothing_that_matters(hand):
    """A digit whose block landed where its model said takes no 1-D steps: same poses."""
    truth = natural_sequence(hand, 3.0, 30.0, rng=13, neutral_hold=0.5, names=["tapping"])
    rng = np.random.default_rng(14)
    q = {"skip": truth[0], "all": truth[0]}
    for qt in truth:
        targets = hand.marker_positions(qt) + rng.normal(0.0, 1e-3, (6, 3))
        for name, settled in (("skip", CCDConfig().settled), ("all", 0.0)):
            q[name] = solve_ccd(hand, targets, q0=q[name], config=CCDConfig(settled=settled)).q
        gap = np.linalg.norm(hand.keypoint_positions(q["skip"]) - hand.keypoint_positions(q["all"]), axis=1)
        assert gap.max() < 0.5e-3


def test_hard_coupling_holds_the_dip_at_the_ratio(hand):
    truth = natural_sequence(hand, 3.0, 30.0, rng=12, neutral_hold=0.5, names=["grasp"])
    q = truth[0]
    for qt in truth[::5]:
        q = solve_ccd(hand, hand.marker_positions(qt), q0=q).q
        for f in FINGERS:
            pip, dip = q[hand.q_index[f"{f}_pip"]], q[hand.q_index[f"{f}_dip"]]
            assert dip == pytest.approx(max(DIP_PIP_RATIO * pip, hand.lower[hand.q_index[f"{f}_dip"]]), abs=1e-9)
    soft = solve_ccd(hand, hand.marker_positions(truth[45]) + 0.002, q0=q, config=CCDConfig(hard_coupling=False))
    ratios = [soft.q[hand.q_index[f"{f}_dip"]] / soft.q[hand.q_index[f"{f}_pip"]] for f in FINGERS]
    assert not np.allclose(ratios, DIP_PIP_RATIO)  # soft: the data may move the DIP off the ratio


def test_errors_are_pinocchio_fk_at_the_returned_q(hand):
    truth = hand.random_q(np.random.default_rng(6), 0.3)
    targets = hand.marker_positions(truth) + 0.002
    res = solve_ccd(hand, targets, config=CCDConfig(max_sweeps=3))
    np.testing.assert_allclose(res.marker_error, np.linalg.norm(hand.marker_positions(res.q) - targets, axis=1))
    assert res.iterations <= 3 and res.wall_time > 0
    assert res.frames == tuple(f"{m}_marker" for m in hand.marker_names)


@pytest.mark.parametrize("frames", [TIP_KEYPOINTS, KEYPOINT_NAMES])
def test_other_frames_tips_or_all_keypoints(hand, frames):
    truth = hand.random_q(np.random.default_rng(7), 0.4)
    targets = hand.frame_positions(truth, hand.frame_ids(frames))
    q0 = hand.clip(truth + np.random.default_rng(8).normal(0, 2 * DEG, hand.nq))
    res = solve_ccd(hand, targets, q0=q0, frames=frames, config=CCDConfig.paper(max_sweeps=300, stall=0.0))
    assert res.marker_error.shape == (len(frames),)
    assert res.max_error < 1e-3


# -- limits, wild targets, missing targets -----------------------------------------------


@pytest.mark.parametrize("cfg", [CCDConfig(), CCDConfig.paper()], ids=["priors", "paper"])
def test_q_stays_within_limits_for_wild_targets(hand, cfg):
    rng = np.random.default_rng(9)
    for scale in (0.5, 5.0, 1e3):  # [m]: unreachable, far, absurd
        targets = rng.normal(0.0, scale, (6, 3))
        res = solve_ccd(hand, targets, q0=hand.random_q(rng), config=cfg)
        assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.marker_error))
        assert np.all(res.q >= hand.lower) and np.all(res.q <= hand.upper)
        assert not res.converged


def test_missing_targets_are_ignored(hand):
    rng = np.random.default_rng(10)
    truth = hand.random_q(rng, 0.3)
    q0 = hand.clip(truth + rng.normal(0, 2 * DEG, hand.nq))
    targets = hand.marker_positions(truth)
    targets[3] = np.nan  # middle finger not seen
    targets[5, 1] = np.inf  # little: a broken row counts as not seen
    default = solve_ccd(hand, targets, q0=q0)  # palm steps, digit blocks and the hard coupling too
    for finger in ("middle", "little"):
        idx = hand.joint_indices(DIGIT_JOINTS[finger])
        np.testing.assert_array_equal(default.q[idx], q0[idx])
    res = solve_ccd(hand, targets, q0=q0, config=CCDConfig.paper(max_sweeps=200, stall=0.0))
    assert np.isnan(res.marker_error[3]) and np.isnan(res.marker_error[5])
    assert np.nanmax(res.marker_error) < 1e-3
    for finger in ("middle", "little"):  # nothing drives an unseen finger
        idx = hand.joint_indices(DIGIT_JOINTS[finger])
        np.testing.assert_array_equal(res.q[idx], q0[idx])
    nothing = solve_ccd(hand, np.full((6, 3), np.nan), q0=q0)
    np.testing.assert_array_equal(nothing.q, q0)
    assert nothing.iterations == 0 and np.all(np.isnan(nothing.marker_error))


def _index_ray(markers):
    """The index marker's ray from a camera 0.4 m away: (origin, direction, and both as (6, 3) rows, NaN elsewhere)."""
    origin = markers[2] + np.array([0.05, -0.1, 0.38])
    direction = (markers[2] - origin) / np.linalg.norm(markers[2] - origin)
    origins, directions = np.full((6, 3), np.nan), np.full((6, 3), np.nan)
    origins[2], directions[2] = origin, direction
    return origin, direction, origins, directions


def test_a_ray_target_is_met_anywhere_on_its_ray(hand):
    """A marker seen in one image aims at its ray: the fit ends on the ray, wherever the first guess was."""
    rng = np.random.default_rng(12)
    truth = hand.random_q(rng, 0.4)
    q0 = hand.clip(truth + rng.normal(0, 3 * DEG, hand.nq))
    targets = hand.marker_positions(truth)
    k = 2  # the index marker, seen by a camera 0.4 m away
    origin, direction, origins, directions = _index_ray(targets)
    targets[k] = origin + (np.linalg.norm(targets[k] - origin) - 0.04) * direction  # a first guess 40 mm short
    cfg = CCDConfig.paper(max_sweeps=200, stall=0.0)
    on_ray = solve_ccd(hand, targets, q0=q0, config=cfg, rays=(origins, directions))
    placed = hand.marker_positions(on_ray.q)[k]
    across = np.linalg.norm(np.cross(placed - origin, direction))
    assert on_ray.marker_error[k] == pytest.approx(across, abs=1e-6)  # its error: the distance to the ray
    end = on_ray.targets[k]  # the ray's point it ended at, which that error is measured to
    assert np.linalg.norm(np.cross(end - origin, direction)) < 1e-9
    assert np.linalg.norm(placed - end) == pytest.approx(on_ray.marker_error[k], abs=1e-9)
    assert across < 1e-3 and np.nanmax(on_ray.marker_error) < 1e-3
    assert np.linalg.norm(placed - targets[k]) > 0.005  # it went where the model reaches, not to the guess
    longer = solve_ccd(hand, targets, q0=q0, config=cfg, rays=(origins, 3.0 * directions))  # any length
    np.testing.assert_allclose(longer.q, on_ray.q)
    with pytest.raises(InputError, match=r"rays must be \(origins, directions\) of shape \(6, 3\)"):
        solve_ccd(hand, targets, q0=q0, rays=(origins[:5], directions))


def test_a_ray_targets_depth_settles_where_the_priors_put_it(hand):
    """Along its ray only the priors price a marker's depth: the solve goes on until that depth settles.

    With the other markers 3 mm off the model (a real hand is never the model) their errors dwarf what
    a sweep gains along the ray, so the stall test alone stops the solve near the start's depth. The
    known answer is the objective's minimum, which a solve without the stall test reaches.
    """
    rng = np.random.default_rng(21)
    truth = hand.random_q(rng, 0.4)
    markers = hand.marker_positions(truth)
    k = 2  # the index marker, seen by one camera 0.4 m away
    origin, direction, origins, directions = _index_ray(markers)
    q0 = truth.copy()
    index = hand.joint_indices(DIGIT_JOINTS["index"])
    q0[index] = hand.clip(truth + 0.25)[index]  # the finger flexed otherwise: its marker elsewhere on the ray
    start = hand.marker_positions(q0)[k]
    targets = markers + 0.003 * rng.standard_normal((6, 3))
    targets[k] = origin + ((start - origin) @ direction) * direction  # the first guess: the start's point
    cfg = CCDConfig(priors=Priors(rest_weight=0.0))
    rays = (origins, directions)
    exact = CCDConfig(priors=cfg.priors, stall=0.0, max_sweeps=2000)
    minimum = solve_ccd(hand, targets, q0=q0, config=exact, q_prev=truth, rays=rays)
    result = solve_ccd(hand, targets, q0=q0, config=cfg, q_prev=truth, rays=rays)
    depth = [1e3 * (hand.marker_positions(r.q)[k] - origin) @ direction for r in (minimum, result)]
    assert abs(1e3 * (start - origin) @ direction - depth[0]) > 5.0  # the start was not there
    assert abs(depth[1] - depth[0]) < 2.5  # the depth settled near the minimum's (stopped on the stall: 10 mm short)
    assert result.iterations < cfg.max_sweeps


def test_q0_outside_the_limits_is_clipped(hand):
    q0 = hand.upper + 0.5
    res = solve_ccd(hand, hand.marker_positions(hand.neutral()), q0=q0, config=CCDConfig(max_sweeps=1))
    assert np.all(res.q <= hand.upper)


# -- wrong input -------------------------------------------------------------------------


def test_wrong_shapes_and_names_say_what_is_expected(hand):
    with pytest.raises(InputError, match=r"\(6, 3\)"):
        solve_ccd(hand, np.zeros((5, 3)))
    with pytest.raises(InputError, match=r"\(2, 3\)"):
        solve_ccd(hand, np.zeros(6), frames=["index_tip", "thumb_tip"])
    with pytest.raises(InputError, match="index_tip"):  # lists the valid keypoints
        solve_ccd(hand, np.zeros((1, 3)), frames=["index_nail"])
    with pytest.raises(InputError, match=r"q0.*\(27,\)"):
        solve_ccd(hand, np.zeros((6, 3)), q0=np.zeros(26))
    with pytest.raises(InputError, match="string"):
        solve_ccd(hand, np.zeros((1, 3)), frames="index_tip")
    with pytest.raises(InputError, match=r"\(6,\)"):
        solve_ccd(hand, np.zeros((6, 3)), config=CCDConfig(weights=(1.0, 2.0)))
    with pytest.raises(InputError, match="CCDConfig"):
        solve_ccd(hand, np.zeros((6, 3)), config={"tol": 1e-3})


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"tol": 0}, "tol"),
        ({"max_sweeps": 2.5}, "max_sweeps"),
        ({"max_step": -1}, "max_step"),
        ({"stall": 1.0}, "stall"),
        ({"weights": (1, -1)}, "weights"),
        ({"arm_tip_weight": 2.0}, "arm_tip_weight"),
        ({"priors": "none"}, "priors"),
        ({"palm_passes": 0}, "palm_passes"),
        ({"settled": -1e-3}, "settled"),
        ({"hard_coupling": "yes"}, "hard_coupling"),
        ({"palm_steps": 1}, "palm_steps"),
        ({"digit_blocks": None}, "digit_blocks"),
        ({"every_sweep": "no"}, "every_sweep"),
    ],
)
def test_config_is_checked(kwargs, word):
    with pytest.raises(InputError, match=word):
        CCDConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"rest_weight": -1}, "rest_weight"),
        ({"dip_pip_ratio": 3.0}, "dip_pip_ratio"),
        ({"rest_pose_deg": {"index_knuckle": 3.0}}, "index_knuckle"),
    ],
)
def test_priors_are_checked(kwargs, word):
    with pytest.raises(InputError, match=word):
        Priors(**kwargs)
