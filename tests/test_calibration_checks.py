"""calibrate.py hand checks its input (each phase shows its motion) and says what it knows (uncertainty, prior)."""

import dataclasses
import io

import numpy as np
import pinocchio as pin
import pytest

from handpin.calibration.phase_check import MOTION, phase_report, protocol_problem
from handpin.calibration.protocol import PHASES, default_phases
from handpin.calibration.session import FitProgress
from handpin.calibration.shape_fit import PARAMETERS, calibrate_shape
from handpin.exceptions import InputError
from handpin.model import load_hand
from handpin.shape.hand import HandShape
from handpin.synthetic.population import joint_shape, natural_motion, random_shape, range_of_motion


@pytest.fixture(scope="module")
def hands():
    return [load_hand(shape=random_shape(11, spread=0.2)), load_hand(shape=joint_shape(12, spread=0.2))]


def _loose(hand, seed):
    """The protocol done loosely: held joints wandering 4 deg, each phase 0.5 s early or late."""
    rng = np.random.default_rng(seed)
    return range_of_motion(hand, rng=seed, wander=4.0, late=list(rng.choice([-0.5, 0.5], len(PHASES) - 1)))


def test_the_protocol_done_well_or_loosely_shows_every_phase(hands):
    for k, hand in enumerate(hands):
        for q, phases in (range_of_motion(hand, rng=k), _loose(hand, k)):
            assert protocol_problem(q, phases, "right") is None
            for m in phase_report(q, phases):
                _, expected, least = MOTION[m.name]
                assert m.amplitude > 1.5 * least, m  # a margin for what the fit's poses add


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_free_motion_is_not_the_protocol_and_the_phase_is_named(hands, seed):
    q = natural_motion(hands[seed % 2], 20.0, 30.0, rng=seed)
    problem = protocol_problem(q, default_phases(len(q)), "right")
    assert problem is not None and problem.startswith("the ") and "\n" not in problem
    assert any(f"the {name} phase" in problem for name in PHASES)
    assert "--start" in problem and "--seconds" in problem


@pytest.mark.parametrize("phase", ["spread", "knuckles", "hook", "fist", "thumb", "wrist"])
def test_a_phase_left_out_is_named_with_its_motion(hands, phase):
    hand = hands[0]
    q, phases = range_of_motion(hand, rng=5)
    (a, b) = next((a, b) for name, a, b in phases if name == phase)
    q[a:b] = q[a]  # held where the previous phase ended: the motion never done
    problem = protocol_problem(q, phases, "right")
    assert problem is not None and problem.startswith(f"the {phase} phase did not show its motion")
    assert "redo" in problem


def test_held_joints_that_move_are_named_and_a_cut_protocol_too(hands):
    hand = hands[1]
    q, phases = range_of_motion(hand, rng=2)
    a, b = next((a, b) for name, a, b in phases if name == "spread")
    q[a:b, hand.q_index["index_pip"]] = q[a:b, hand.q_index["middle_pip"]] = np.linspace(0, -1.2, b - a)
    q[a:b, hand.q_index["ring_pip"]] = q[a:b, hand.q_index["little_pip"]] = np.linspace(0, -1.2, b - a)
    q[a:b, hand.q_index["index_mp_pitch"]] = np.linspace(0, -1.2, b - a)
    q[a:b, hand.q_index["middle_mp_pitch"]] = np.linspace(0, -1.2, b - a)
    problem = protocol_problem(q, phases, "right")
    assert problem is not None and problem.startswith("the spread phase moved what it holds still")
    cut = protocol_problem(q[: phases[4][2]], phases[:5], "right")
    assert cut is not None and cut.startswith("the thumb phase has no frames")


def test_loose_protocols_are_made_by_range_of_motion_and_checked(hands):
    hand = hands[0]
    q0, phases0 = range_of_motion(hand, rng=1)
    q1, phases1 = range_of_motion(hand, rng=1, late=[0.5] * (len(PHASES) - 1))
    assert phases1 == phases0 and q1.shape == q0.shape  # the schedule asked for is returned
    a = phases0[1][1]  # the spread phase starts 15 frames later than asked
    yaw = hand.q_index["index_mp_yaw"]
    assert np.abs(q1[a : a + 14, yaw]).max() < np.abs(q0[a : a + 14, yaw]).max()
    with pytest.raises(InputError, match="late must give 6"):
        range_of_motion(hand, late=[0.5])
    with pytest.raises(InputError, match="wander"):
        range_of_motion(hand, wander=20.0)


def test_the_fit_progress_off_a_terminal_is_a_line_per_quarter():
    out = io.StringIO()
    bar = FitProgress("fit", out)
    for k in range(101):
        bar(k / 100)
    bar.close()
    lines = out.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == ["0", "25", "50", "75", "100"]


def _own_shape(seed):
    """A hand not from the generator: the default with a pattern of its own (long fingers, short palm ...)."""
    rng = np.random.default_rng(seed)
    shape = HandShape.default(0.19)
    digits = {}
    for k, (d, digit) in enumerate(shape.digits.items()):
        factors = np.array([1.12, 0.92, 1.05]) if k % 2 else np.array([0.9, 1.1, 0.95])
        base = np.add(digit.base, [0.006 * (-1) ** k, 0.0 if d == "middle" else 0.003 * rng.standard_normal(), 0.0])
        digits[d] = dataclasses.replace(
            digit, base=tuple(base), lengths=tuple(np.multiply(digit.lengths, factors)), dip_pip_ratio=0.6
        )
    return shape.replace(digits=digits)


@pytest.mark.slow
def test_the_fit_is_never_worse_than_the_prior_on_what_it_reports_as_determined():
    from handpin.calibration._chain import shape_vector
    from handpin.calibration.shape_fit import _prior_sigma

    truth = _own_shape(4)
    hand = load_hand(shape=truth)
    q, phases = range_of_motion(hand, rng=4)
    rng = np.random.default_rng(4)
    R, t = pin.exp3(rng.normal(size=3) * 0.5), np.array([0.1, -0.05, 0.6])
    markers = (np.array([hand.marker_positions(x) for x in q]) - t) @ R + rng.normal(0, 0.001, (len(q), 6, 3))
    fit = calibrate_shape(markers, "right", phases, hand_length=0.19)
    assert protocol_problem(fit.q, phases, "right", markers) is None
    value, prior, true = shape_vector(fit.shape), fit.prior, shape_vector(truth)
    sigma_all = _prior_sigma(HandShape.default(fit.shape.hand_length))  # the prior's, not of the fitted lengths
    undetermined = np.isin(PARAMETERS, fit.undetermined)
    combined = np.isin(PARAMETERS, fit.combined)
    assert undetermined.any() and combined.any() and (~undetermined & ~combined).sum() > 10
    np.testing.assert_array_equal(value[undetermined], prior[undetermined])  # exactly the prior
    # what is held is exactly the prior's: every held combination of the fitted values (before the palm's roll)
    unrolled = fit.shape
    if fit.palm_roll is not None:
        back = {n: dataclasses.replace(d, base=tuple(fit.palm_roll.T @ d.base)) for n, d in unrolled.digits.items()}
        unrolled = unrolled.replace(digits=back)
    np.testing.assert_allclose(fit.held @ ((shape_vector(unrolled) - prior) / sigma_all), 0.0, atol=1e-9)
    assert [name for name, _ in fit.together] == list(fit.combined) and all(p for _, p in fit.together)
    determined = ~undetermined & ~combined & ~np.isin(PARAMETERS, ("middle_base_y", "middle_base_z"))
    err_fit, err_prior = np.abs(value - true)[determined], np.abs(prior - true)[determined]
    sigma0 = sigma_all[determined]
    assert np.sqrt(np.mean((err_fit / sigma0) ** 2)) < 0.7 * np.sqrt(np.mean((err_prior / sigma0) ** 2))
    # each: better than the prior, or (where the prior happens to be right) within 3 of its reported sd
    assert np.all(err_fit <= np.maximum(err_prior, 3 * fit.std[determined]))
    np.testing.assert_array_equal(fit.std[undetermined], sigma_all[undetermined])
    # what was determined only in combination: those combinations (a finger's reach) closer than the prior's
    free = ~np.isin(PARAMETERS, ("middle_base_y", "middle_base_z"))
    shown = np.diag(free.astype(float)) - fit.held.T @ fit.held  # the projector onto the determined ones
    white_fit, white_prior = (value - true) / sigma_all, (prior - true) / sigma_all
    assert np.linalg.norm(shown @ white_fit) < 0.5 * np.linalg.norm(shown @ white_prior)
    for f in ("index", "middle", "ring", "little"):
        reach = [PARAMETERS.index(f"{f}_{p}") for p in ("base_x", "proximal", "middle", "distal")]
        assert abs(np.sum(value[reach] - true[reach])) < abs(np.sum(prior[reach] - true[reach])), f


@pytest.mark.slow
def test_the_fit_accepts_a_loose_protocol_and_refuses_free_motion():
    hand = load_hand(shape=joint_shape(21, spread=0.2))
    rng = np.random.default_rng(0)
    R, t = pin.exp3(rng.normal(size=3) * 0.5), np.array([0.1, -0.05, 0.6])
    q_loose, phases = _loose(hand, 21)
    q_free = natural_motion(hand, 20.0, 30.0, rng=21)
    results = []
    for q, ph in ((q_loose, phases), (q_free, default_phases(len(q_free)))):
        markers = (np.array([hand.marker_positions(x) for x in q]) - t) @ R + rng.normal(0, 0.001, (len(q), 6, 3))
        results.append(protocol_problem(calibrate_shape(markers, "right", ph, max_frames=150).q, ph, "right", markers))
    assert results[0] is None
    assert results[1] is not None and "phase" in results[1]


def test_a_shape_its_own_neutral_phase_does_not_fit_is_refused_naming_the_neutral_phase():
    from handpin.calibration.phase_check import neutral_problem
    from handpin.registration.proportions import scaled

    shape = HandShape.default(0.19)
    hand = load_hand(shape=shape)
    q = np.zeros((60, hand.nq))
    markers = np.array([hand.marker_positions(x) for x in q]) + np.random.default_rng(3).normal(0, 0.001, (60, 6, 3))
    phases = default_phases(len(q))
    assert neutral_problem(shape, markers, phases) is None
    problem = neutral_problem(scaled(shape, 0.85), markers, phases)  # a shape 15 % small: ~10 mm off at the tips
    assert problem is not None and problem.startswith("the neutral phase") and "mm RMS" in problem
    assert protocol_problem(q, phases, "right", markers, scaled(shape, 0.85)) == problem
