"""The hand model: names, limits, kinematics against a second parser, anatomy, mirroring.

The tests of the ``hand`` fixture run for the default proportions and for a hand of other
proportions (every segment up to 15 % off, the MP / CM joints moved by up to 3 mm).
"""

import io

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.exceptions import ModelError
from handpin.model import DIGITS, FINGERS, JOINT_LIMITS_DEG, KEYPOINT_NAMES, MARKER_NAMES, TIP_KEYPOINTS, render_urdf
from handpin.synthetic.population import random_shape

# DESIGN.md's table, written out independently of handpin.model.
TABLE_1 = {
    "elbow_roll": (-60, 10),
    "elbow_pitch": (-50, 5),
    "elbow_yaw": (-100, 60),
    "wrist_pitch": (-90, 50),
    "wrist_yaw": (-30, 30),
    "thumb_cm_roll": (-60, 60),
    "thumb_cm_pitch": (-3, 55),
    "thumb_cm_yaw": (-32, 5),
    "thumb_mp_pitch": (-60, 5),
    "thumb_mp_yaw": (-60, 20),
    "thumb_ip": (-80, 0),
}
for _f in ("index", "middle", "ring", "little"):
    TABLE_1.update(
        {f"{_f}_mp_pitch": (-90, 45), f"{_f}_mp_yaw": (-25, 25), f"{_f}_pip": (-100, 0), f"{_f}_dip": (-80, 0)}
    )

FINGER_PITCH_JOINTS = [j for j in TABLE_1 if j.endswith(("_mp_pitch", "_pip", "_dip", "_ip"))]


CUSTOM = random_shape(np.random.default_rng(11))


@pytest.fixture(scope="module", params=["default", "custom"])
def hand(request):
    """The default right hand (as conftest's), and a right hand of the proportions CUSTOM."""
    return handpin.load_hand() if request.param == "default" else handpin.load_hand(shape=CUSTOM)


@pytest.fixture(scope="module")
def left(hand):
    return handpin.load_hand(side="left") if hand.shape.is_default() else handpin.load_hand(shape=CUSTOM.mirrored())


def test_joint_names_and_limits_are_table_1(hand):
    assert hand.model.nq == 27 and hand.model.nv == 27
    assert set(hand.joint_names) == set(TABLE_1) and len(hand.joint_names) == 27
    assert JOINT_LIMITS_DEG == {k: (float(a), float(b)) for k, (a, b) in TABLE_1.items()}
    for name, (lo, hi) in TABLE_1.items():
        jid = hand.model.getJointId(name)
        assert hand.model.joints[jid].shortname().startswith("JointModelR"), name  # revolute
        i = hand.q_index[name]
        assert np.degrees(hand.model.lowerPositionLimit[i]) == pytest.approx(lo, abs=1e-9)
        assert np.degrees(hand.model.upperPositionLimit[i]) == pytest.approx(hi, abs=1e-9)
        assert np.degrees(hand.lower[i]) == pytest.approx(lo, abs=1e-9)
        assert np.degrees(hand.upper[i]) == pytest.approx(hi, abs=1e-9)


def test_limits_hold_at_both_ends_of_every_range(hand):
    over = hand.upper + np.radians(5)
    under = hand.lower - np.radians(5)
    np.testing.assert_array_equal(hand.clip(over), hand.upper)
    np.testing.assert_array_equal(hand.clip(under), hand.lower)
    # Both ends of each range are reachable configurations of the model, and a value just
    # inside either end is left alone.
    for q in (hand.lower, hand.upper, hand.lower + 1e-6, hand.upper - 1e-6):
        np.testing.assert_array_equal(hand.clip(q), q)
        assert np.all(np.isfinite(hand.marker_positions(q)))
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = hand.random_q(rng)
        assert np.all(q >= hand.lower) and np.all(q <= hand.upper)


@pytest.mark.slow
def test_fk_agrees_with_yourdfpy_at_100_random_configurations(hand):
    yourdfpy = pytest.importorskip("yourdfpy")
    robot = yourdfpy.URDF.load(io.StringIO(hand.urdf_xml))
    frames = [f"{d}_tip" for d in DIGITS] + [f"{m}_marker" for m in MARKER_NAMES]
    ids = hand.frame_ids(frames)
    rng = np.random.default_rng(42)
    worst = 0.0
    for _ in range(100):
        q = hand.random_q(rng)
        robot.update_cfg(dict(zip(hand.joint_names, q, strict=True)))
        ours = hand.frame_positions(q, ids)
        theirs = np.array([robot.get_transform(f, "base")[:3, 3] for f in frames])
        worst = max(worst, np.abs(ours - theirs).max())
    assert worst <= 1e-9


def test_urdf_passes_check_urdf(hand, tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / "check_urdf"
    exe = str(exe) if exe.exists() else shutil.which("check_urdf")
    assert exe, "check_urdf comes with pin (cmeel-urdfdom); it should be next to the Python executable"
    path = tmp_path / "hand.urdf"
    path.write_text(hand.urdf_xml)
    out = subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "Successfully Parsed XML" in out.stdout
    assert "root Link: base" in out.stdout


def test_urdf_loads_in_mujoco_with_all_27_joints(hand):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(hand.urdf_xml)
    names = {m.joint(i).name for i in range(m.njnt)}
    assert m.njnt == 27 and names == set(TABLE_1)
    for i in range(m.njnt):  # limits carried over, in radians
        lo, hi = TABLE_1[m.joint(i).name]
        np.testing.assert_allclose(np.degrees(m.jnt_range[i]), [lo, hi], atol=1e-6)
    assert m.ngeom >= 40  # the skin primitives were kept (discardvisual="false")
    data = mujoco.MjData(m)
    mujoco.mj_step(m, data)  # a physics step works: masses and inertias are valid
    assert np.all(np.isfinite(data.qpos))


def test_mujoco_has_pinocchios_masses_and_gravity_torques(hand):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(hand.urdf_xml)
    # the root is fixed to the world: its (negligible) mass is in MuJoCo's sum, not in Pinocchio's
    moving_mass = m.body_mass.sum() - m.body_mass[m.body("base").id]
    assert moving_mass == pytest.approx(pin.computeTotalMass(hand.model), rel=1e-12)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # gravity alone: no contacts or limits
    data = mujoco.MjData(m)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = hand.random_q(rng)
        for name in hand.joint_names:
            data.qpos[m.joint(name).qposadr[0]] = q[hand.q_index[name]]
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0
        mujoco.mj_inverse(m, data)
        theirs = np.array([data.qfrc_inverse[m.joint(name).dofadr[0]] for name in hand.joint_names])
        ours = pin.rnea(hand.model, hand.data, q, np.zeros(hand.nq), np.zeros(hand.nq))
        ours = np.array([ours[hand.q_index[name]] for name in hand.joint_names])
        np.testing.assert_allclose(theirs, ours, atol=1e-9 * np.abs(ours).max())


def test_every_moving_link_has_visual_collision_and_inertia_and_every_link_a_mass(hand):
    import xml.etree.ElementTree as ET

    root = ET.fromstring(hand.urdf_xml)
    links = {link.get("name"): link for link in root.findall("link")}
    moving = {j.find("child").get("link") for j in root.findall("joint") if j.get("type") == "revolute"}
    assert len(moving) == 27
    for name in moving:
        link = links[name]
        assert link.find("visual") is not None, name
        assert link.find("collision") is not None, name
        mass = float(link.find("inertial/mass").get("value"))
        assert 1e-4 < mass < 2.0, (name, mass)
    # The fixed frames and the root have a negligible mass: a link without <inertial> is 1 kg to PyBullet.
    for name, link in links.items():
        mass = float(link.find("inertial/mass").get("value"))
        assert name in moving or mass <= 1e-5, (name, mass)
    # Link and joint names differ, so every Pinocchio frame name is unambiguous.
    assert not set(links) & {j.get("name") for j in root.findall("joint")}


def _in_palm(hand, q, points):
    """Points (N,3) in the model frame, expressed in the palm frame at q."""
    oMp = hand.frame_placement(q, "palm")
    return (points - oMp.translation) @ oMp.rotation


def test_flat_open_hand_at_zero(hand):
    q = hand.neutral()
    kp = hand.keypoints(q)
    length = np.linalg.norm(kp["middle_tip"] - kp["wrist"])
    middle = hand.shape.digits["middle"]
    assert length == pytest.approx(np.linalg.norm(np.add(middle.base, [sum(middle.lengths), 0, 0])), abs=1e-12)
    if hand.shape.is_default():
        assert length == pytest.approx(hand.hand_length, rel=0.02)
    # flat: every keypoint of a digit lies in the plane of its base parallel to the palm's x-y plane
    pts = _in_palm(hand, q, np.array([kp[k] for k in KEYPOINT_NAMES]))
    base_z = [0.0 if k == "wrist" else hand.shape.digits[k.split("_")[0]].base[2] for k in KEYPOINT_NAMES]
    np.testing.assert_allclose(pts[:, 2], base_z, atol=1e-12)
    # open: along each finger, the keypoints move away from the wrist
    for f in FINGERS:
        d = [np.linalg.norm(kp[f"{f}_{k}"] - kp["wrist"]) for k in ("mp", "pip", "dip", "tip")]
        assert np.all(np.diff(d) > 0), f
    # the thumb is on +y of the palm for a right hand, the little finger on -y
    assert _in_palm(hand, q, kp["thumb_tip"][None])[0, 1] > 0.03
    assert _in_palm(hand, q, kp["little_tip"][None])[0, 1] < 0
    # markers sit on the back of the hand: +z of the palm
    assert np.all(_in_palm(hand, q, hand.marker_positions(q))[:, 2] > 0)


def test_flexing_finger_pitch_joints_brings_tips_to_palm_side(hand):
    q0 = hand.neutral()
    tips0 = hand.keypoints(q0)
    flexed = q0.copy()
    for j in FINGER_PITCH_JOINTS:
        flexed[hand.q_index[j]] = hand.lower[hand.q_index[j]]
    kp = hand.keypoints(flexed)
    for d in DIGITS:
        tip = _in_palm(hand, flexed, kp[f"{d}_tip"][None])[0]
        assert tip[2] < -0.01, d  # palm side
        assert np.linalg.norm(kp[f"{d}_tip"] - kp["wrist"]) < np.linalg.norm(tips0[f"{d}_tip"] - tips0["wrist"]), d
    # and each single pitch joint flexes toward -z on its own
    for j in FINGER_PITCH_JOINTS:
        digit = j.split("_")[0]
        q = q0.copy()
        q[hand.q_index[j]] = np.radians(-30)
        assert _in_palm(hand, q, hand.keypoints(q)[f"{digit}_tip"][None])[0, 2] < -1e-3, j


def test_left_hand_mirrors_every_keypoint_across_the_palm_xz_plane(hand, left):
    assert left.joint_names == hand.joint_names
    np.testing.assert_array_equal(left.lower, hand.lower)
    np.testing.assert_array_equal(left.upper, hand.upper)
    rng = np.random.default_rng(7)
    mirror = np.diag([1.0, -1.0, 1.0])
    for q in [hand.neutral()] + [hand.random_q(rng) for _ in range(10)]:
        names = list(KEYPOINT_NAMES)
        r = _in_palm(hand, q, hand.keypoint_positions(q))
        l_ = _in_palm(left, q, left.keypoint_positions(q))
        np.testing.assert_allclose(l_, r @ mirror, atol=1e-12, err_msg=str(names))
        np.testing.assert_allclose(
            _in_palm(left, q, left.marker_positions(q)),
            _in_palm(hand, q, hand.marker_positions(q)) @ mirror,
            atol=1e-12,
        )
        # in the model frame too: the whole arm is mirrored across the base's x-z plane
        np.testing.assert_allclose(left.keypoint_positions(q), hand.keypoint_positions(q) @ mirror, atol=1e-12)


def test_doubling_hand_length_doubles_every_segment():
    small, big = handpin.load_hand(0.15, marker_offset=0.0), handpin.load_hand(0.30, marker_offset=0.0)
    for i in range(1, small.model.njoints):
        np.testing.assert_allclose(
            big.model.jointPlacements[i].translation, 2 * small.model.jointPlacements[i].translation, atol=1e-12
        )
    for f_small, f_big in zip(small.model.frames, big.model.frames, strict=True):
        np.testing.assert_allclose(f_big.placement.translation, 2 * f_small.placement.translation, atol=1e-12)
    kp_s, kp_b = small.keypoint_positions(small.neutral()), big.keypoint_positions(big.neutral())
    np.testing.assert_allclose(kp_b, 2 * kp_s, atol=1e-12)


def test_forearm_and_marker_offset_arguments():
    hand = handpin.load_hand(0.20, forearm_length=0.30, marker_offset=0.01)
    assert hand.forearm_length == pytest.approx(0.30)
    base = handpin.load_hand(0.20, forearm_length=0.30, marker_offset=0.0)
    q = hand.neutral()
    # each marker moves 1 cm straight off its skin (the thumb's nail faces partly sideways)
    moved = _in_palm(hand, q, hand.marker_positions(q)) - _in_palm(base, q, base.marker_positions(q))
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), 0.01, atol=1e-12)
    assert np.all(moved[:, 2] > 0.005)


def test_keypoints_and_frames(hand):
    kp = hand.keypoints(hand.neutral())
    assert tuple(kp) == KEYPOINT_NAMES and len(kp) == 21
    assert set(TIP_KEYPOINTS) <= set(kp)
    assert hand.marker_names == MARKER_NAMES
    # keypoints of joints are joint origins
    data = hand.forward(hand.neutral())
    np.testing.assert_allclose(kp["index_pip"], data.oMi[hand.model.getJointId("index_pip")].translation)
    with pytest.raises(ModelError, match="neither a keypoint.*index_tip"):
        hand.frame_id("index_nail")
    with pytest.raises(ModelError, match=r"shape \(27,\)"):
        hand.marker_positions(np.zeros(26))
    with pytest.raises(ModelError, match="finite"):
        hand.marker_positions(np.full(27, np.nan))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"hand_length": -0.2}, "hand_length"),
        ({"hand_length": 190}, "millimetres"),
        ({"hand_length": float("nan")}, "hand_length"),
        ({"side": "up"}, "side"),
        ({"forearm_length": 0.0}, "forearm_length"),
        ({"marker_offset": -0.001}, "marker_offset"),
    ],
)
def test_bad_arguments_are_clear_errors(kwargs, match):
    with pytest.raises(ModelError, match=match):
        handpin.load_hand(**kwargs)


def test_rendering_is_cached_per_argument_set():
    handpin.load_hand(0.17)
    before = render_urdf.cache_info()
    handpin.load_hand(0.17)
    handpin.load_hand(np.float64(0.17))
    after = render_urdf.cache_info()
    assert after.hits == before.hits + 2 and after.misses == before.misses


def test_memo_builds_once_per_key_and_per_hand(hand):
    built = []

    def build():
        built.append(1)
        return object()

    first = hand.memo(("test", 1), build)
    assert hand.memo(("test", 1), build) is first and len(built) == 1
    assert hand.memo(("test", 2), build) is not first and len(built) == 2
    other = handpin.load_hand()
    assert other.memo(("test", 1), build) is not first and len(built) == 3  # each hand its own store


def test_hands_die_with_what_was_derived_from_them():
    """Loading, solving with and dropping many hands leaves nothing behind: every cache is the hand's."""
    import gc
    import weakref

    from handpin.ik import CCDConfig, solve_ccd, solve_dls
    from handpin.synthetic.render import renderer_for

    refs = []
    for length in (0.16, 0.18, 0.20, 0.22):
        hand = handpin.load_hand(length)
        targets = hand.marker_positions(hand.random_q(np.random.default_rng(0), 0.3))
        for cfg in (CCDConfig(), CCDConfig.paper(), CCDConfig(palm_steps=False)):
            solve_ccd(hand, targets, q0=hand.neutral(), config=cfg)
        solve_ccd(hand, targets[:5], frames=TIP_KEYPOINTS)
        solve_dls(hand, targets)
        renderer = renderer_for(hand)
        assert renderer_for(hand) is renderer
        refs += [weakref.ref(hand), weakref.ref(renderer)]
        del hand, renderer
    gc.collect()
    assert all(ref() is None for ref in refs)


def test_plain_xacro_command_renders_the_same_model(tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from handpin.model import XACRO_PATH

    exe = Path(sys.executable).parent / "xacro"
    exe = str(exe) if exe.exists() else shutil.which("xacro")
    out = subprocess.run(
        [exe, str(XACRO_PATH), "hand_length:=0.19", "side:=left"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    model = pin.buildModelFromXML(out)
    ours = handpin.load_hand(0.19, "left")
    assert model.nq == 27 and tuple(model.names)[1:] == ours.joint_names
    q = ours.random_q(np.random.default_rng(3))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    np.testing.assert_allclose(
        data.oMf[model.getFrameId("thumb_tip")].translation, ours.keypoints(q)["thumb_tip"], atol=1e-12
    )
    bad = subprocess.run([exe, str(XACRO_PATH), "side:=up"], capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "side must be" in bad.stderr
