"""A person's hand shape from keypoints (fit_shape) and from a range of motion of the markers (calibrate_shape)."""

import numpy as np
import pinocchio as pin
import pytest

from handpin.calibration._chain import PARAMETERS, ShapeChain, shape_vector
from handpin.calibration.keypoint_fit import fit_shape
from handpin.calibration.protocol import PROTOCOL, default_phases
from handpin.calibration.shape_fit import calibrate_shape
from handpin.exceptions import InputError
from handpin.ik.ccd import solve_ccd
from handpin.model import FINGERS, load_hand
from handpin.registration.neutral_fit import estimate_registration
from handpin.registration.similarity import Registration
from handpin.shape.hand import HandShape
from handpin.synthetic.population import joint_shape, natural_motion, population, random_shape, range_of_motion


@pytest.fixture(scope="module")
def person():
    """A hand 15 % off the default proportions, its model and a range of motion."""
    shape = random_shape(3)
    hand = load_hand(shape=shape)
    q, phases = range_of_motion(hand, rng=3)
    return shape, hand, q, phases


def _reach(shape, finger):
    """Base x plus the finger's length to its marker: what the neutral pose and the knuckle bends show."""
    d = shape.digits[finger]
    return d.base[0] + d.lengths[0] + d.lengths[1] + 0.6 * d.lengths[2]


def test_population_is_seeded_and_within_the_spread():
    a, b = population(3, seed=4), population(3, seed=4)
    assert a == b and a[0] != a[1]
    default = HandShape.default(0.20)
    for shape in a:
        for name, length in shape.segment_lengths().items():
            assert 0.85 - 1e-9 <= length / default.segment_lengths()[name] <= 1.15 + 1e-9
        assert shape.digits["middle"].base[1:] == (0.0, 0.0)  # the palm frame's x axis


def test_joint_shape_perturbs_size_joints_and_segments_independently_within_the_spread():
    assert joint_shape(4) == joint_shape(4) and joint_shape(4) != joint_shape(5)
    shapes = [joint_shape(np.random.default_rng(k), spread=0.2) for k in range(12)]
    lengths = [s.hand_length for s in shapes]
    assert all(0.17 - 1e-9 <= v <= 0.23 + 1e-9 for v in lengths) and np.std(lengths) > 0.01
    factors = []
    for shape in shapes:
        default = HandShape.default(shape.hand_length)
        for name, length in shape.segment_lengths().items():
            factors.append(length / default.segment_lengths()[name])
        for d, digit in shape.digits.items():
            shift = np.abs(np.subtract(digit.base, default.digits[d].base)) / shape.hand_length
            assert np.all(shift <= np.array([0.02, 0.02, 0.01]) + 1e-9), d
    assert 0.8 - 1e-9 <= min(factors) and max(factors) <= 1.2 + 1e-9
    assert min(factors) < 0.85 and max(factors) > 1.15  # each segment drawn on its own, over the whole spread
    assert sum(s.digits["middle"].base[1] != 0.0 for s in shapes) == len(shapes)  # every joint moves, the middle's too
    flat = joint_shape(6, spread=0.0)
    default = HandShape.default(flat.hand_length)
    assert all(flat.digits[d].lengths == pytest.approx(default.digits[d].lengths) for d in default.digits)
    with pytest.raises(InputError, match="spread"):
        joint_shape(1, spread=0.5)


def test_shape_chain_is_the_model_of_the_shape():
    """Shape parameters written into a default model's placements give the shape's own model."""
    shape = random_shape(1)
    chain = ShapeChain(load_hand())
    chain.set(shape_vector(shape))
    custom = load_hand(shape=shape)
    for q in (custom.neutral(), custom.random_q(np.random.default_rng(0), 0.6)):
        np.testing.assert_allclose(chain.markers(q), custom.marker_positions(q), atol=1e-12)
    pos, Jq, Js = chain.marker_jacobians(q)
    eps = 1e-7
    for i in (0, 4, PARAMETERS.index("index_distal"), PARAMETERS.index("forearm_length")):
        theta = shape_vector(shape)
        theta[i] += eps
        chain.set(theta)
        np.testing.assert_allclose((chain.markers(q) - pos) / eps, Js[:, :, i], atol=1e-5)


def test_the_ik_takes_each_fingers_dip_pip_ratio_from_the_shape():
    shape = HandShape.default(0.20).with_digit("index", dip_pip_ratio=0.5).with_digit("ring", dip_pip_ratio=0.8)
    hand = load_hand(shape=shape)
    q = hand.neutral()
    for f in FINGERS:
        q[hand.q_index[f"{f}_pip"]] = -0.9
    targets = hand.marker_positions(q)
    res = solve_ccd(hand, targets)
    for f, ratio in (("index", 0.5), ("middle", 2 / 3), ("ring", 0.8)):
        pip, dip = res.q[hand.q_index[f"{f}_pip"]], res.q[hand.q_index[f"{f}_dip"]]
        assert pip < -0.3 and dip == pytest.approx(ratio * pip, abs=1e-9)


def test_fit_shape_recovers_a_known_shape_from_noisy_keypoints_in_any_frame(person):
    shape, hand, q_rom, _ = person
    rng = np.random.default_rng(0)
    q = np.concatenate([q_rom, natural_motion(hand, 8.0, 30.0, rng=1)])
    kp = np.array([hand.keypoint_positions(x) for x in q])
    R = pin.exp3(rng.normal(size=3))
    kp = kp @ R.T + np.array([0.3, -0.2, 1.1]) + rng.normal(0.0, 0.002, kp.shape)
    kp[rng.random(kp.shape[:2]) < 0.05] = np.nan  # keypoints not seen
    kp[rng.choice(len(kp), 8, replace=False)] = rng.uniform(-0.3, 0.3, (8, 21, 3))  # frames that are wrong
    fitted = fit_shape(kp, "right")
    for name, length in shape.segment_lengths().items():
        assert abs(fitted.segment_lengths()[name] - length) < 1e-3, name
    for d, digit in shape.digits.items():
        assert np.linalg.norm(np.subtract(fitted.digits[d].base, digit.base)) < 2e-3, d
    for f in FINGERS:
        assert fitted.digits[f].dip_pip_ratio == pytest.approx(shape.digits[f].dip_pip_ratio, abs=0.1)
    load_hand(shape=fitted)  # a valid shape


def test_fit_shape_of_a_left_hand():
    shape = random_shape(2, side="left")
    hand = load_hand(shape=shape)
    q = natural_motion(hand, 8.0, 30.0, rng=2)
    kp = np.array([hand.keypoint_positions(x) for x in q])
    fitted = fit_shape(kp, "left")
    assert fitted.side == "left"
    for d, digit in shape.digits.items():
        assert np.allclose(fitted.digits[d].base, digit.base, atol=1e-6)
        assert np.allclose(fitted.digits[d].lengths, digit.lengths, atol=1e-6)


@pytest.mark.slow
def test_calibrate_shape_recovers_a_known_shape_from_range_of_motion_markers(person):
    shape, hand, q, phases = person
    rng = np.random.default_rng(1)
    R, t = pin.exp3(rng.normal(size=3) * 0.5), np.array([0.1, -0.05, 0.6])  # p_model = R p_cam + t
    markers_cam = (np.array([hand.marker_positions(x) for x in q]) - t) @ R
    markers_cam += rng.normal(0.0, 0.001, markers_cam.shape)
    markers_cam[rng.random(markers_cam.shape[:2]) < 0.03] = np.nan
    fit = calibrate_shape(markers_cam, "right", phases)
    assert fit.q.shape == (len(q), 27) and np.all(fit.q >= hand.lower) and np.all(fit.q <= hand.upper)
    assert fit.residual_mm < 2.5
    assert np.abs(fit.registration.rotation - R).max() < 0.05  # 3 deg: turning about the elbow is nearly free
    default = HandShape.default(fit.shape.hand_length)
    for f in FINGERS:  # what the protocol shows: each finger's MP joint and reach
        assert abs(_reach(fit.shape, f) - _reach(shape, f)) < 4.5e-3, f
        # across the palm the protocol shows an MP joint through the finger's spread only: to 9 mm
        assert abs(fit.shape.digits[f].base[1] - shape.digits[f].base[1]) < 9e-3, f
    err_fit = np.mean([abs(_reach(fit.shape, f) - _reach(shape, f)) for f in FINGERS])
    err_default = np.mean([abs(_reach(default, f) - _reach(shape, f)) for f in FINGERS])
    assert err_fit < 0.3 * err_default
    assert "middle_base_y" not in fit.undetermined + fit.combined
    assert "thumb_metacarpal" in fit.undetermined + fit.combined
    # tracking another motion of the person: the fitted hand places the joints better than the default
    q_new = natural_motion(hand, 8.0, 30.0, rng=9, names=["grasp", "opposition"])
    new_cam = (np.array([hand.marker_positions(x) for x in q_new]) - t) @ R
    new_cam += rng.normal(0.0, 0.001, new_cam.shape)
    kp_true = (np.array([hand.keypoint_positions(x) for x in q_new]) - t) @ R  # camera frame
    plain = load_hand(hand_length=fit.shape.hand_length)
    errors = []
    for model, reg in (
        (load_hand(shape=fit.shape), fit.registration),
        (plain, estimate_registration(plain, new_cam[:30], with_scale=False).registration),
        (hand, Registration(1.0, R, t)),
    ):
        qf, err = model.neutral(), []
        for frame, truth in zip(new_cam[30:], kp_true[30:], strict=True):
            qf = solve_ccd(model, reg.apply(frame), q0=qf).q
            err.append(np.linalg.norm(reg.inverse_apply(model.keypoint_positions(qf)) - truth, axis=1).mean())
        errors.append(np.mean(err))
    assert errors[2] < errors[0] < 0.85 * errors[1]


def test_protocol_and_default_phases():
    assert [p[0] for p in PROTOCOL] == ["neutral", "spread", "knuckles", "hook", "fist", "thumb", "wrist"]
    phases = default_phases()
    assert phases[0] == ("neutral", 0, 60) and phases[-1][2] == 600
    assert default_phases(100)[-1] == ("spread", 60, 100)


@pytest.mark.parametrize(
    "keypoints, match",
    [
        (np.zeros((5, 20, 3)), "shape"),
        (np.zeros((0, 21, 3)), "shape"),
        ("not numbers", "array"),
        (np.full((4, 21, 3), np.nan), "palm frame"),
    ],
)
def test_fit_shape_bad_input(keypoints, match):
    with pytest.raises(InputError, match=match):
        fit_shape(keypoints)


def test_fit_shape_wrong_side_and_millimetres():
    hand = load_hand()
    kp = hand.keypoint_positions(hand.neutral())[None]
    with pytest.raises(InputError, match="side"):
        fit_shape(kp, "both")
    with pytest.raises(InputError, match="millimetres"):
        fit_shape(kp * 1000.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"markers_cam": np.zeros((10, 5, 3))}, "shape"),
        ({"markers_cam": np.full((10, 6, 3), np.nan)}, "no finite marker"),
        ({"markers_cam": np.zeros((10, 6, 3)), "side": "middle"}, "side"),
        ({"markers_cam": np.zeros((10, 6, 3)), "phases": [("jump", 0, 5)]}, "unknown phase"),
        ({"markers_cam": np.zeros((10, 6, 3)), "phases": [("neutral", 0, 50)]}, "frames"),
        ({"markers_cam": np.zeros((10, 6, 3)), "phases": "neutral"}, "phases"),
        ({"markers_cam": np.zeros((10, 6, 3)), "hand_length": 190}, "hand_length"),
    ],
)
def test_calibrate_shape_bad_input(kwargs, match):
    with pytest.raises(InputError, match=match):
        calibrate_shape(**kwargs)


def test_a_palm_rolled_about_its_x_axis_is_turned_back():
    """Six markers cannot tell a roll of the palm about the wrist -> middle MP axis (the elbow's roll undoes it):
    a fitted shape rolled 20 degrees comes back to the prior's palm, with the rotation that does it; a shape that
    is not rolled, or whose heights are mostly something else (an arch), is left alone."""
    from handpin.calibration.shape_fit import _without_palm_roll

    prior = HandShape.default(0.2)
    person = random_shape(np.random.default_rng(4), 0.2)
    angle = np.radians(20.0)
    rx = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    rolled = person.replace(
        digits={
            n: type(d)(tuple(rx @ np.asarray(d.base)), d.lengths, d.dip_pip_ratio) for n, d in person.digits.items()
        }
    )
    back, roll = _without_palm_roll(rolled, prior)
    direct, direct_roll = _without_palm_roll(person, prior)
    # the same palm whatever roll the fit left in it (to the roll below which one is left alone, half a degree),
    # and the rotation that got it there
    np.testing.assert_allclose(roll @ rx, np.eye(3) if direct_roll is None else direct_roll, atol=0.01)
    for name in person.digits:
        np.testing.assert_allclose(back.digits[name].base, direct.digits[name].base, atol=5e-4)
        assert back.digits[name].lengths == person.digits[name].lengths
    assert _without_palm_roll(prior, prior) == (prior, None)
    # an arch: the index and little MP joints 8 mm below the palm's plane, the ring 4 mm, and a slight roll
    heights = {"index": -0.008, "ring": -0.004, "little": -0.008, "thumb": 0.002}
    arched = prior.replace(
        digits={
            n: type(d)((d.base[0], d.base[1], d.base[2] + heights.get(n, 0.0)), d.lengths, d.dip_pip_ratio)
            for n, d in prior.digits.items()
        }  # fmt: skip
    )
    assert _without_palm_roll(arched, prior) == (arched, None)


@pytest.mark.slow
def test_calibrate_shape_starts_from_the_size_the_neutral_phase_shows():
    """A small hand (0.17 m) starts, and ends, at its own size: once a 0.20 m hand's scale was applied backwards."""
    hand = load_hand(hand_length=0.17)
    q, phases = range_of_motion(hand, rng=5, speed=2.0)
    markers = np.array([hand.marker_positions(x) for x in q]) + np.random.default_rng(5).normal(0, 5e-4, (len(q), 6, 3))
    fit = calibrate_shape(markers, "right", phases, max_frames=40)
    assert fit.prior[PARAMETERS.index("middle_proximal")] == pytest.approx(0.17 * 0.266, rel=0.03)
    assert fit.shape.hand_length == pytest.approx(0.17, rel=0.03)
    assert fit.residual_mm < 2.0


def test_calibrate_shape_starts_from_the_coarse_proportions_of_the_neutral_phase_and_keeps_the_default_prior():
    """A long index and a short little finger: the start has their reaches, the prior stays the default's."""
    from dataclasses import replace

    from handpin.calibration.shape_fit import _start

    default = HandShape.default(0.20)
    digits = dict(default.digits)
    for name, factor in (("index", 1.2), ("little", 0.85)):
        digits[name] = replace(digits[name], lengths=tuple(factor * v for v in digits[name].lengths))
    person = load_hand(shape=default.replace(digits=digits))
    cMm = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 1.1), np.array([0.05, -0.02, 0.45]))
    neutral = person.marker_positions(person.neutral()) @ cMm.rotation.T + cMm.translation
    markers = np.repeat(neutral[None], 60, axis=0) + np.random.default_rng(2).normal(0, 3e-4, (60, 6, 3))
    hand, start, R, t = _start(markers, "right", None, default_phases(60))
    assert hand.shape == HandShape.default(hand.hand_length)  # the prior's centre
    for name, factor in (("index", 1.2), ("little", 0.85)):  # most of the way there (the fit's prior pulls toward 1)
        ratio = np.divide(start.digits[name].lengths, hand.shape.digits[name].lengths)
        assert np.all(np.abs(ratio - factor) < 0.4 * abs(factor - 1.0)), name
    assert start.digits["middle"].lengths == pytest.approx(hand.shape.digits["middle"].lengths, rel=0.04)
    start_hand = load_hand(shape=start)
    placed = markers.mean(axis=0) @ R.T + t  # the start's registration maps the hold onto its q = 0 markers
    assert np.abs(placed - start_hand.marker_positions(start_hand.neutral())).max() < 2e-3
