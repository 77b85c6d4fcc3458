"""PyBullet reads the exported URDF with Pinocchio's kinematics, masses and gravity torques.

PyBullet gives a link without ``<inertial>`` 1 kg and unit inertia; the model's fixed
frames (tips, markers) therefore carry a negligible inertial. Checked for the default
proportions and a hand of other proportions, right and left.
"""

import numpy as np
import pinocchio as pin
import pybullet as p  # in the test extra: this check must not be skipped
import pytest

import handpin
from handpin.synthetic.population import random_shape

SHAPES = {
    "default": None,
    "custom": random_shape(np.random.default_rng(23)),
    "custom-left": random_shape(np.random.default_rng(29), 0.18, "left"),
}


@pytest.fixture(scope="module")
def client():
    cid = p.connect(p.DIRECT)
    p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


@pytest.fixture(scope="module", params=list(SHAPES))
def loaded(request, client, tmp_path_factory):
    """(hand, PyBullet body id, [(PyBullet joint index, joint name)] of the 27 revolute joints, all joint infos)."""
    hand = handpin.load_hand(shape=SHAPES[request.param])
    path = tmp_path_factory.mktemp("urdf") / f"{request.param}.urdf"
    path.write_text(hand.urdf_xml)
    body = p.loadURDF(str(path), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    count = p.getNumJoints(body, physicsClientId=client)
    infos = [p.getJointInfo(body, i, physicsClientId=client) for i in range(count)]
    movable = [(i, info[1].decode()) for i, info in enumerate(infos) if info[2] != p.JOINT_FIXED]
    return hand, body, movable, infos


def test_pybullet_sees_the_27_joints_with_their_limits(loaded):
    hand, _, movable, infos = loaded
    assert sorted(name for _, name in movable) == sorted(hand.joint_names)
    for i, name in movable:
        assert infos[i][2] == p.JOINT_REVOLUTE, name
        k = hand.q_index[name]
        assert infos[i][8:10] == pytest.approx((hand.lower[k], hand.upper[k]), abs=1e-12), name


def test_total_mass_equals_pinocchios_and_no_link_got_the_default_kilogram(loaded, client):
    hand, body, _, infos = loaded
    masses = np.array([p.getDynamicsInfo(body, i, physicsClientId=client)[0] for i in range(-1, len(infos))])
    assert masses.sum() == pytest.approx(pin.computeTotalMass(hand.model), rel=1e-12)
    fixed = [i for i, info in enumerate(infos) if info[2] == p.JOINT_FIXED]
    assert len(fixed) == 11  # the tips and markers
    assert np.all(masses[1:][fixed] <= 1e-5)  # not PyBullet's 1 kg for a link without <inertial>


def test_gravity_torques_equal_pinocchios_rnea(loaded, client):
    hand, body, movable, _ = loaded
    rng = np.random.default_rng(8)
    zeros = [0.0] * len(movable)
    for _ in range(5):
        q = hand.random_q(rng)
        q_bullet = [float(q[hand.q_index[name]]) for _, name in movable]  # PyBullet's order of movable joints
        theirs = np.array(p.calculateInverseDynamics(body, q_bullet, zeros, zeros, physicsClientId=client))
        tau = pin.rnea(hand.model, hand.data, q, np.zeros(hand.nq), np.zeros(hand.nq))
        ours = np.array([tau[hand.q_index[name]] for _, name in movable])
        assert np.abs(ours).max() > 0.1  # the elbow holds the arm up: not a trivial comparison
        np.testing.assert_allclose(theirs, ours, atol=1e-9 * np.abs(ours).max())


def test_link_frames_equal_pinocchios_frames(loaded, client):
    hand, body, movable, infos = loaded
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = hand.random_q(rng)
        for i, name in movable:
            p.resetJointState(body, i, float(q[hand.q_index[name]]), physicsClientId=client)
        data = hand.forward(q)
        for i, info in enumerate(infos):
            link = info[12].decode()
            # [4:6] is the URDF link frame; [0:2] would be the centre of mass
            state = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=client)
            np.testing.assert_allclose(
                state[4], data.oMf[hand.model.getFrameId(link)].translation, atol=1e-6, err_msg=link
            )
