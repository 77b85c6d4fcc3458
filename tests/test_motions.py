"""Natural motions: within the limits, smooth, seeded, and anatomically shaped."""

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.model import FINGERS
from handpin.synthetic import motions

DEG = np.pi / 180


def _col(hand, q, joint):
    return q[:, hand.q_index[joint]]


@pytest.mark.parametrize("name", motions.MOTIONS)
def test_each_motion_is_within_limits_smooth_and_seeded(hand, name):
    q = motions.motion(hand, name, seconds=4.0, fps=30.0, rng=7)
    assert q.shape == (120, hand.nq)
    assert np.all(np.isfinite(q))
    assert np.all(q >= hand.lower) and np.all(q <= hand.upper)
    # C1 at 30 fps: no jump in angle, and the per-frame velocity changes gradually.
    assert np.abs(np.diff(q, axis=0)).max() < 12 * DEG
    assert np.abs(np.diff(q, n=2, axis=0)).max() < 8 * DEG
    # Something moves by a natural amount (tens of degrees) ...
    assert (q.max(0) - q.min(0)).max() > 20 * DEG
    # ... and the seed decides it.
    assert np.array_equal(q, motions.motion(hand, name, seconds=4.0, rng=7))
    assert not np.allclose(q, motions.motion(hand, name, seconds=4.0, rng=8))


def test_grasp_couples_dip_to_pip_with_a_deviation_and_mp_with_pip(hand):
    q = motions.motion(hand, "grasp", seconds=6.0, rng=np.random.default_rng(3))
    for f in FINGERS:
        pip, dip, mp = (_col(hand, q, f"{f}_{j}") for j in ("pip", "dip", "mp_pitch"))
        flexed = pip < -60 * DEG
        assert flexed.sum() > 10
        dev = np.abs(dip - 2 / 3 * pip)[flexed]
        assert dev.max() < 16 * DEG  # DIP ~ 2/3 PIP ...
        assert dev.mean() > 1 * DEG  # ... but not exactly
        assert np.corrcoef(mp, pip)[0, 1] > 0.8


def test_fingers_converge_when_flexing(hand):
    q = motions.motion(hand, "grasp", seconds=4.0, rng=5)
    spread = _col(hand, q, "index_mp_yaw") - _col(hand, q, "little_mp_yaw")
    flex = _col(hand, q, "middle_mp_pitch")
    assert spread[np.argmin(flex)] < 0.6 * spread[0]


def test_opposition_brings_the_thumb_tip_to_each_fingertip(hand):
    q = motions.motion(hand, "opposition", seconds=6.0, rng=11)
    ids = hand.frame_ids(["thumb_tip"] + [f"{f}_tip" for f in FINGERS])
    tips = np.array([hand.frame_positions(qk, ids) for qk in q])
    for j, f in enumerate(FINGERS, start=1):
        gap = np.linalg.norm(tips[:, 0] - tips[:, j], axis=1)
        assert gap.min() < 0.025, f  # pads touch: tip frames ~ two pad radii apart
        assert gap[0] > 0.04, f


def test_opposition_pose_solves_the_pinch(hand):
    q = motions.opposition_pose(hand, "little", rng=0)
    thumb, little = hand.frame_positions(q, hand.frame_ids(["thumb_tip", "little_tip"]))
    assert abs(np.linalg.norm(thumb - little) - motions.PAD_GAP) < 0.003
    assert np.all(q >= hand.lower) and np.all(q <= hand.upper)


def test_natural_sequence_starts_with_the_neutral_hold_and_is_smooth(hand):
    q = motions.natural_sequence(hand, seconds=12.0, fps=30.0, rng=2, neutral_hold=1.0)
    assert q.shape == (360, hand.nq)
    assert np.all(q[:30] == 0.0)
    assert np.abs(q[60]).max() > 5 * DEG  # left the neutral pose after the transition
    assert np.all(q >= hand.lower) and np.all(q <= hand.upper)
    assert np.abs(np.diff(q, n=2, axis=0)).max() < 8 * DEG
    for joint in ("wrist_pitch", "elbow_roll", "thumb_mp_yaw", "index_pip"):
        assert np.ptp(_col(hand, q, joint)) > 10 * DEG, joint  # every kind of motion is in


def test_bad_arguments_name_what_is_valid(hand):
    with pytest.raises(InputError, match="grasp, tapping"):
        motions.motion(hand, "juggling")
    with pytest.raises(InputError, match="seconds"):
        motions.motion(hand, "grasp", seconds=0.2)
    with pytest.raises(InputError, match="fps"):
        motions.motion(hand, "grasp", fps=-1)
    with pytest.raises(InputError, match="at least"):
        motions.natural_sequence(hand, seconds=3.0)
    with pytest.raises(InputError, match="finger"):
        motions.opposition_pose(hand, "thumb")
    with pytest.raises(InputError, match="rng"):
        motions.motion(hand, "grasp", rng="seed")
