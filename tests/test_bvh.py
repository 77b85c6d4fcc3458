"""The BVH output: its joint positions are the model's forward kinematics, read by bvhio and by our own FK."""

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import handpin
from handpin.cli.convert import main as convert_main
from handpin.io.bvh import BvhSink, BvhSkeleton, write_bvh
from handpin.io.frame import FrameRecord
from handpin.io.metadata import header_record, registration_record
from handpin.io.poses_file import read_poses
from handpin.io.sinks import JsonlSink
from handpin.model import KEYPOINT_NAMES
from handpin.registration.proportions import registration_shape
from handpin.registration.similarity import Registration

TOLERANCE = 0.5e-3  # [m] the bar; the convention is exact, so the test would see far less
SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "track.py"


# ---------------------------------------------------------------- our own BVH reader and FK
def _rot(axis: str, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def parse_bvh(text: str):
    """(joints, frames, frame_time): joints as [name, parent, offset, channels, end_site_offset]."""
    tokens = text.split()
    joints, stack, k = [], [], 0
    while tokens[k] != "MOTION":
        tok = tokens[k]
        if tok in ("ROOT", "JOINT"):
            joints.append([tokens[k + 1], stack[-1] if stack else None, None, [], None])
            k += 2
        elif tok == "End":
            stack.append("end")
            k += 2
        elif tok == "{":
            if stack[-1:] != ["end"] or tokens[k - 1] != "Site":
                stack.append(len(joints) - 1)
            k += 1
        elif tok == "}":
            stack.pop()
            k += 1
        elif tok == "OFFSET":
            offset = np.array([float(v) for v in tokens[k + 1 : k + 4]])
            if stack[-1] == "end":
                joints[stack[-2]][4] = offset
            else:
                joints[stack[-1]][2] = offset
            k += 4
        elif tok == "CHANNELS":
            n = int(tokens[k + 1])
            joints[stack[-1]][3] = tokens[k + 2 : k + 2 + n]
            k += 2 + n
        else:
            k += 1
    assert tokens[k + 1] == "Frames:" and tokens[k + 3] == "Frame" and tokens[k + 4] == "Time:"
    count, frame_time = int(tokens[k + 2]), float(tokens[k + 5])
    values = np.array([float(v) for v in tokens[k + 6 :]])
    width = sum(len(j[3]) for j in joints)
    assert values.size == count * width, "the Frames: count does not match the motion lines"
    return joints, values.reshape(count, width), frame_time


def bvh_positions(joints, row) -> dict[str, np.ndarray]:
    """World positions of every joint (and ``<joint>.end``) of one motion line."""
    out, world, c = {}, {}, 0
    for k, (name, parent, offset, channels, end) in enumerate(joints):
        local_t, local_R = offset.copy(), np.eye(3)
        for ch in channels:
            if ch.endswith("position"):
                local_t = local_t + np.eye(3)["XYZ".index(ch[0])] * row[c]
            else:
                local_R = local_R @ _rot(ch[0], row[c])
            c += 1
        if parent is None:
            R, p = local_R, local_t
        else:
            Rp, pp = world[parent]
            R, p = Rp @ local_R, pp + Rp @ local_t
        world[k] = (R, p)
        out[name] = p
        if end is not None:
            out[f"{name}.end"] = p + R @ end
    return out


def expected_names(name: str) -> str:
    """The keypoint a BVH joint (or end site) stands for."""
    return name.replace("_dip.end", "_tip").replace("thumb_ip.end", "thumb_tip")


def assert_fk_equal(text: str, hand, qs) -> None:
    """Our FK of the BVH and bvhio's: every keypoint of ``hand.keypoints(q)`` within TOLERANCE at every frame."""
    joints, frames, _ = parse_bvh(text)
    assert len(frames) == len(qs)
    worst = 0.0
    for row, q in zip(frames, qs, strict=True):
        kp = hand.keypoints(q)
        positions = bvh_positions(joints, row)
        named = {expected_names(n): p for n, p in positions.items()}
        assert set(KEYPOINT_NAMES) <= set(named), set(KEYPOINT_NAMES) - set(named)
        worst = max(worst, max(np.linalg.norm(named[n] - kp[n]) for n in KEYPOINT_NAMES))
        assert np.linalg.norm(positions["elbow"]) < 1e-9  # the model's root stays at its origin
    assert worst < TOLERANCE, f"our FK of the BVH is {worst * 1000:.3f} mm from the model's"


def assert_bvhio_equal(path: Path, hand, qs) -> None:
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    worst = 0.0
    for f, q in enumerate(qs):
        root.loadPose(f)
        kp = hand.keypoints(q)
        seen = 0
        for joint, *_ in root.layout():
            if joint.Name in kp:
                worst = max(worst, float(np.linalg.norm(np.array(joint.PositionWorld) - kp[joint.Name])))
                seen += 1
        assert seen == len(KEYPOINT_NAMES) - 5  # every joint keypoint (the tips are End Sites)
    assert worst < TOLERANCE, f"bvhio's joint positions are {worst * 1000:.3f} mm from the model's"


def random_q(hand, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(hand.lower, hand.upper, size=(n, hand.nq))


# ---------------------------------------------------------------- the skeleton
def test_the_skeleton_is_the_models_joints_named_as_keypoints_with_an_end_site_per_tip(hand):
    skeleton = BvhSkeleton(hand)
    names = [j.name for j in skeleton.joints]
    assert names[0] == "elbow" and set(names[1:]) == {n for n in KEYPOINT_NAMES if not n.endswith("_tip")}
    assert sum(j.end_site is not None for j in skeleton.joints) == 5
    assert sum(len(j.joints) for j in skeleton.joints) == hand.nq  # every URDF joint in exactly one BVH joint
    assert skeleton.channel_count == 3 + 3 * len(names)


@pytest.mark.parametrize(
    "make",
    [
        lambda: handpin.load_hand(),
        lambda: handpin.load_hand(0.17, "left"),
        lambda: handpin.load_hand(
            shape=registration_shape(
                Registration(1.0, np.eye(3), np.zeros(3), 0.21, "right", (1.1, 0.9, 1.05, 0.95, 1.15, 0.9))
            )
        ),
    ],
    ids=["default", "left-0.17", "coarse-proportions"],
)
def test_joint_positions_from_the_bvh_are_the_models_forward_kinematics(make, tmp_path):
    hand = make()
    qs = random_q(hand, 25, seed=1)
    qs[0] = 0.0
    qs[1] = hand.upper  # every joint at a limit: the thumb's tilted axes, negative axes, the elbow's unaligned ones
    qs[2] = hand.lower
    skeleton = BvhSkeleton(hand)
    path = tmp_path / "hand.bvh"
    with open(path, "w") as file:
        write_bvh(file, skeleton, skeleton.channels(qs), 1 / 30)
    assert_fk_equal(path.read_text(), hand, qs)
    assert_bvhio_equal(path, hand, qs)


def test_rest_pose_is_all_zero_channels_and_finger_channels_are_the_angles(hand):
    skeleton = BvhSkeleton(hand)
    assert np.abs(skeleton.channels(np.zeros((1, hand.nq)))).max() < 1e-9
    q = np.zeros(hand.nq)
    q[hand.q_index["index_pip"]] = -0.5
    channels = skeleton.channels(q[None])[0]
    moved = np.flatnonzero(np.abs(channels) > 1e-9)
    assert len(moved) == 1 and abs(abs(channels[moved[0]]) - math.degrees(0.5)) < 1e-6  # one channel, the angle


# ---------------------------------------------------------------- the sink
def _record(hand, k, q, registered):
    return FrameRecord(
        frame=k,
        t=k / 60.0,
        q=q,
        joint_names=hand.joint_names,
        markers=np.full((6, 3), np.nan),
        marker_error=np.full(6, np.nan),
        registered=registered,
    )


def test_frames_without_angles_repeat_the_last_pose_rest_before_registration(hand, tmp_path):
    qs = random_q(hand, 6, seed=2)
    registered = [False, False, True, False, True, True]
    qs[5, 3] = np.nan  # a frame with a NaN angle has no angles either
    path = tmp_path / "p.bvh"
    with BvhSink(path) as sink:
        sink.start(header_record(hand, fps=60.0))
        for k, (q, r) in enumerate(zip(qs, registered, strict=True)):
            sink.write(_record(hand, k, q, r))
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed
    expected = [np.zeros(hand.nq), np.zeros(hand.nq), qs[2], qs[2], qs[4], qs[4]]
    joints, frames, frame_time = parse_bvh(path.read_text())
    assert len(frames) == 6 and frame_time == pytest.approx(1 / 60.0, abs=1e-9)
    assert_fk_equal(path.read_text(), hand, expected)


def test_live_bvh_uses_the_registrations_coarse_proportions(hand, tmp_path):
    registration = Registration(1.0, np.eye(3), np.zeros(3), 0.2, "right", (1.1, 0.9, 1.05, 0.95, 1.15, 0.9))
    tracked = handpin.load_hand(shape=registration_shape(registration))
    qs = random_q(tracked, 4, seed=3)
    path = tmp_path / "p.bvh"
    with BvhSink(path) as sink:
        sink.start(header_record(hand, fps=30.0))
        sink.write(_record(hand, 0, qs[0], False))
        sink.registered(registration_record(registration, frame=1, t=1 / 30))
        for k in range(1, 4):
            sink.write(_record(tracked, k, qs[k], True))
    assert_fk_equal(path.read_text(), tracked, [np.zeros(hand.nq), *qs[1:]])


def test_convert_jsonl_to_bvh_at_the_files_rate_and_old_files_without_a_header(hand, tmp_path, capsys):
    qs = random_q(hand, 8, seed=4)
    with JsonlSink(tmp_path / "p.jsonl") as sink:
        sink.start(header_record(hand, fps=25.0))
        for k, q in enumerate(qs):
            sink.write(_record(hand, k, q, True))
    assert convert_main([str(tmp_path / "p.jsonl"), str(tmp_path / "p.bvh")]) == 0
    text = (tmp_path / "p.bvh").read_text()
    assert parse_bvh(text)[2] == pytest.approx(1 / 25.0)
    assert_fk_equal(text, hand, qs)
    # through CSV (its # comment lines carry the header): the same BVH
    assert convert_main([str(tmp_path / "p.jsonl"), str(tmp_path / "p.csv")]) == 0
    assert convert_main([str(tmp_path / "p.csv"), str(tmp_path / "via_csv.bvh")]) == 0
    assert (tmp_path / "via_csv.bvh").read_text() == text
    # a file written before headers: the default model, the rate of its timestamps (60 Hz here)
    lines = (tmp_path / "p.jsonl").read_text().splitlines()[1:]
    (tmp_path / "old.jsonl").write_text("\n".join(lines) + "\n")
    assert read_poses(tmp_path / "old.jsonl").header is None
    assert convert_main([str(tmp_path / "old.jsonl"), str(tmp_path / "old.bvh")]) == 0
    old = (tmp_path / "old.bvh").read_text()
    assert parse_bvh(old)[2] == pytest.approx(1 / 60.0)
    assert_fk_equal(old, hand, qs)
    # an existing output is refused, and left as it was
    assert convert_main([str(tmp_path / "old.jsonl"), str(tmp_path / "p.bvh")]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    assert (tmp_path / "p.bvh").read_text() == text


@pytest.mark.slow
def test_a_demo_run_stopped_by_sigterm_leaves_a_whole_bvh_with_every_frame(tmp_path):
    out, bvh = tmp_path / "p.jsonl", tmp_path / "p.bvh"
    argv = [sys.executable, str(SCRIPT), "--demo", "--no-viz", "--seconds", "60", "--realtime"]
    proc = subprocess.Popen([*argv, "--out", str(out), "--out", str(bvh)], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        # frame lines only: the registration line has a "frame" too, but no "registered"
        while time.monotonic() < deadline and (not out.exists() or out.read_text().count('"registered"') < 90):
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    poses = read_poses(out)
    assert poses.registrations and len(poses.frames) >= 90
    tracked = handpin.load_hand(shape=registration_shape(Registration(**_reg_args(poses.registrations[-1]))))
    qs, last = [], np.zeros(tracked.nq)
    for frame in poses.frames:
        if frame["q"] is not None:
            last = np.array([frame["q"][n] for n in tracked.joint_names])
        qs.append(last)
    assert_fk_equal(bvh.read_text(), tracked, qs)  # Frames: counts every frame tracked, each one whole


def _reg_args(record):
    from handpin.registration.proportions import PROPORTION_NAMES

    p = record["proportions"]
    return {
        "scale": record["scale"],
        "rotation": np.array(record["rotation"]),
        "translation": np.array(record["translation"]),
        "hand_length": record["hand_length"],
        "side": record["side"],
        "proportions": None if p is None else tuple(p[n] for n in PROPORTION_NAMES),
    }
