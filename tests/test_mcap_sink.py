"""``--out poses.mcap``: read back by mcap's reader and the ROS 2 decoder (mcap-ros2-support), not by our own code."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.io.frame import FrameRecord
from handpin.io.outputs import open_output
from handpin.io.sinks import JsonlSink, MultiSink, read_jsonl
from handpin.model import KEYPOINT_FRAMES, KEYPOINT_NAMES, HandModel, load_hand
from handpin.registration.similarity import Registration

mcap_reader = pytest.importorskip("mcap.reader")
ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "track.py"
CONVERT = SCRIPT.with_name("convert.py")
CAMERA = "camera_left_optical_frame"


@dataclass
class Tracked:
    """What McapSink reads from the tracker: the hand and the registration of now."""

    hand: HandModel
    registration: Registration | None = None


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _run(tmp_path, hand):
    """12 frames: 3 unregistered, 5 registered at scale 1.08, then 4 with another hand and scale 1."""
    rng = np.random.default_rng(7)
    tracked = Tracked(hand)
    other = load_hand(0.18)
    jsonl, mcap = tmp_path / "p.jsonl", tmp_path / "p.mcap"
    with MultiSink([JsonlSink(jsonl), open_output(mcap, tracked=tracked)]) as out:
        for k in range(12):
            if k == 3:
                tracked.registration = Registration(1.08, _rotation(rng), rng.normal(0, 0.3, 3))
            if k == 8:
                tracked.hand = other
                tracked.registration = Registration(1.0, _rotation(rng), rng.normal(0, 0.3, 3))
            reg = tracked.registration
            q = tracked.hand.random_q(rng, 0.6)
            t = 1.5 + k / 30.0
            out.write(
                FrameRecord(
                    frame=k,
                    t=t + 0.004,
                    q=q,
                    joint_names=tracked.hand.joint_names,
                    markers=np.full((6, 3), np.nan),
                    marker_error=np.full(6, np.nan),
                    registered=reg is not None,
                    t_cams=(t, t + 0.002),
                    keypoints=None if reg is None else reg.inverse_apply(tracked.hand.keypoint_positions(q)),
                )
            )
    return read_jsonl(jsonl), mcap


def _messages(path, topic):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[ros2_decoder.DecoderFactory()])
        return [(m.log_time, ros) for _, _, m, ros in reader.iter_decoded_messages([topic])]


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _matrix(tf):
    """A TransformStamped as a 4x4 matrix (our own quaternion formula, not the writer's)."""
    x, y, z, w = (getattr(tf.transform.rotation, a) for a in "xyzw")
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = [getattr(tf.transform.translation, a) for a in "xyz"]
    return M


def _in_camera(transforms):
    """Every frame's 4x4 pose in the camera frame, composed along the TF tree."""
    edges = {tf.child_frame_id: (tf.header.frame_id, _matrix(tf)) for tf in transforms}
    poses = {CAMERA: np.eye(4)}

    def pose(frame):
        if frame not in poses:
            parent, M = edges[frame]
            poses[frame] = pose(parent) @ M
        return poses[frame]

    for frame in edges:
        pose(frame)
    return poses


def _keypoint_links(urdf):
    """Keypoint name -> the URDF link at it: a joint keypoint is its joint's child link, a tip is a link."""
    child = {j.get("name"): j.find("child").get("link") for j in ET.fromstring(urdf).iter("joint")}
    return {k: child.get(KEYPOINT_FRAMES[k], KEYPOINT_FRAMES[k]) for k in KEYPOINT_NAMES}


def test_joint_states_equal_the_jsonl_q_stamped_with_the_left_camera(tmp_path, hand):
    records, mcap = _run(tmp_path, hand)
    states = _messages(mcap, "/hand/joint_states")
    registered = [r for r in records if r["q"] is not None]
    assert len(states) == len(registered) == 9  # none before registration
    for (log_time, msg), record in zip(states, registered, strict=True):
        assert list(msg.name) == list(record["q"]) == list(hand.joint_names)
        np.testing.assert_allclose(msg.position, list(record["q"].values()), atol=1e-6)
        assert log_time == _ns(msg.header.stamp)
        assert abs(log_time - record["t_cams"][0] * 1e9) <= 500  # the JSONL's times are rounded to 1 us
    times = [t for t, _ in states]
    assert times == sorted(times) and len(set(times)) == len(times)


def test_robot_description_is_latched_at_the_start_and_again_when_the_hand_drawn_changes(tmp_path, hand):
    records, mcap = _run(tmp_path, hand)
    descriptions = _messages(mcap, "/robot_description")
    # the start (unregistered), the registration's scale 1.08, the other hand
    times = [records[k]["t_cams"][0] * 1e9 for k in (0, 3, 8)]
    np.testing.assert_allclose([t for t, _ in descriptions], times, atol=500)
    for _, msg in descriptions:
        links = {link.get("name") for link in ET.fromstring(msg.data).iter("link")}
        assert {"base", "forearm", "index_tip", "thumb_tip"} <= links
    assert descriptions[0][1].data == hand.urdf_xml
    with open(mcap, "rb") as f:
        channels = mcap_reader.make_reader(f).get_summary().channels.values()
    latched = next(c for c in channels if c.topic == "/robot_description").metadata["offered_qos_profiles"]
    assert "durability: 1" in latched  # transient local


def test_tf_has_every_link_and_puts_the_keypoints_where_the_records_do(tmp_path, hand):
    records, mcap = _run(tmp_path, hand)
    frames = _messages(mcap, "/tf")
    descriptions = _messages(mcap, "/robot_description")
    registered = [r for r in records if r["q"] is not None]
    assert len(frames) == len(registered)
    for (t, msg), record in zip(frames, registered, strict=True):
        urdf = [d.data for td, d in descriptions if td <= t][-1]  # the description in force
        links = {link.get("name") for link in ET.fromstring(urdf).iter("link")}
        assert {tf.child_frame_id for tf in msg.transforms} == links  # the root under the camera, every other link
        assert all(_ns(tf.header.stamp) == t for tf in msg.transforms)
        poses = _in_camera(msg.transforms)
        measured = np.array([poses[link][:3, 3] for link in _keypoint_links(urdf).values()])
        np.testing.assert_allclose(measured, record["keypoints"], atol=2e-6)


def test_a_negative_timestamp_is_a_one_line_error(tmp_path, hand):
    tracked = Tracked(hand, Registration.identity())
    record = FrameRecord(
        frame=0, t=-1.0, q=hand.neutral(), joint_names=hand.joint_names, markers=np.zeros((6, 3)),
        marker_error=np.zeros(6),
    )  # fmt: skip
    with open_output(tmp_path / "p.mcap", tracked=tracked) as sink:
        with pytest.raises(InputError, match="MCAP times start at 0"):
            sink.write(record)


def test_without_the_extra_the_error_names_it(tmp_path, hand, monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap_ros2._dynamic", None)  # import fails as if not installed
    with pytest.raises(InputError, match=r"pip install 'handpin\[ros\]'"):
        open_output(tmp_path / "p.mcap", tracked=Tracked(hand))
    assert not (tmp_path / "p.mcap").exists()


@pytest.mark.slow
def test_a_demo_run_written_to_mcap_and_jsonl_at_once_agrees_and_converts_alike(tmp_path):
    mcap, jsonl = tmp_path / "p.mcap", tmp_path / "p.jsonl"
    argv = ["--demo", "--no-viz", "--seconds", "8", "--max-frames", "120", "--out", str(mcap), "--out", str(jsonl)]
    proc = subprocess.run([sys.executable, str(SCRIPT), *argv], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"to {mcap} and {jsonl}" in proc.stderr
    registered = [r for r in read_jsonl(jsonl) if "type" not in r and r["q"] is not None]  # frames, not header
    states = _messages(mcap, "/hand/joint_states")
    assert len(registered) > 30 and len(states) == len(registered)
    for (log_time, msg), record in zip(states, registered, strict=True):
        assert list(msg.name) == list(record["q"])
        np.testing.assert_allclose(msg.position, list(record["q"].values()), atol=1e-6)
        assert abs(log_time - record["t_cams"][0] * 1e9) <= 500
    frames = _messages(mcap, "/tf")
    urdf = _messages(mcap, "/robot_description")[-1][1].data  # the proportions the registration fitted
    for (_, msg), record in zip(frames, registered, strict=True):
        poses = _in_camera(msg.transforms)
        measured = np.array([poses[link][:3, 3] for link in _keypoint_links(urdf).values()])
        np.testing.assert_allclose(measured, record["keypoints"], atol=2e-6)
    # the JSONL converted afterwards: its header and registration records give the same hand and TF
    converted = tmp_path / "converted.mcap"
    proc = subprocess.run([sys.executable, str(CONVERT), str(jsonl), str(converted)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert _messages(converted, "/robot_description")[-1][1].data == urdf
    again = _messages(converted, "/tf")
    assert len(again) == len(frames)
    for (t0, a), (t1, b) in zip(frames, again, strict=True):
        assert abs(t0 - t1) <= 500  # the JSONL's 1 us
        pa, pb = _in_camera(a.transforms), _in_camera(b.transforms)
        assert pa.keys() == pb.keys()
        np.testing.assert_allclose([pa[k][:3, 3] for k in pa], [pb[k][:3, 3] for k in pa], atol=1e-5)
