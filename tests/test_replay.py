"""The replay of a poses file: the animation clip's contents (known answers) and view.py's input errors.

The browser side (the hand visible, moving with the time slider) is in test_browser_view.py.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.cli.view import frame_range, main, read_recording, select_frames
from handpin.io.frame import FrameRecord
from handpin.io.metadata import header_record, registration_record
from handpin.io.sinks import JsonlSink
from handpin.registration.similarity import Registration
from handpin.synthetic.population import random_shape
from handpin.viz.drawing import NodePlacer, segment_matrix
from handpin.viz.replay import DISCRETE, FLOAT32_EXT, build_clip, decompose, filled_poses, quaternions_xyzw
from handpin.viz.server import server_pids


def random_q(hand, rng, n):
    lo, hi = hand.model.lowerPositionLimit, hand.model.upperPositionLimit
    return lo + (hi - lo) * rng.random((n, hand.model.nq))


def rotation(quaternion_xyzw):
    x, y, z, w = quaternion_xyzw
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def test_quaternions_are_pinocchios_for_any_rotation():
    rng = np.random.default_rng(0)
    R = np.array([pin.exp3(rng.normal(size=3) * 2.0) for _ in range(300)] + [np.diag([1.0, -1.0, -1.0])])
    q = quaternions_xyzw(R)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0) and np.all(q[:, 3] >= 0)
    for quaternion, matrix in zip(q, R, strict=True):
        assert np.allclose(rotation(quaternion), matrix, atol=1e-12)


def test_a_residual_cylinder_decomposes_into_its_rotation_and_its_length():
    start, end = np.array([0.1, 0.2, 0.0]), np.array([0.1, 0.23, 0.04])  # 50 mm apart
    M = segment_matrix(start, end)
    position, quaternion, scale = decompose(M)
    assert np.allclose(position[0], (start + end) / 2) and np.allclose(scale[0], [1.0, 0.05, 1.0])
    assert np.allclose(rotation(quaternion[0]) @ [0, 0.05, 0], end - start)  # the unit cylinder's y axis


def test_poses_without_angles_keep_the_last_pose_and_the_rest_pose_before_the_first(hand):
    q = random_q(hand, np.random.default_rng(1), 6)
    q[[0, 1, 3, 4]] = np.nan
    q[4, 7] = 0.1  # one NaN is enough to mean "no angles"
    shown = filled_poses(hand, q)
    assert np.array_equal(shown[0], hand.neutral()) and np.array_equal(shown[1], hand.neutral())
    assert np.array_equal(shown[3], q[2]) and np.array_equal(shown[4], q[2]) and np.array_equal(shown[5], q[5])


def test_every_link_at_frame_k_is_the_forward_kinematics_of_q_k(hand):
    rng = np.random.default_rng(2)
    q = random_q(hand, rng, 8)
    q[[0, 5]] = np.nan  # not registered yet; lost again
    markers = np.array([hand.marker_positions(row) for row in filled_poses(hand, q)]) + rng.normal(0, 0.005, (8, 6, 3))
    clip = build_clip(hand, q, markers, fps=30.0)
    assert clip.frames == 8 and clip.duration == pytest.approx(7 / 30)
    placer, data = NodePlacer(hand), hand.model.createData()
    expected_q = [hand.neutral(), *q[1:5], q[4], *q[6:]]
    for k, qk in enumerate(expected_q):
        pin.forwardKinematics(hand.model, data, qk)
        for joint_id, path in zip(placer.joint_ids, placer.joint_paths, strict=False):
            track = clip.tracks[path]
            assert np.allclose(track["position"][k], data.oMi[joint_id].translation, atol=1e-12)
            assert np.allclose(rotation(track["quaternion"][k]), data.oMi[joint_id].rotation, atol=1e-12)
            assert np.allclose(track["scale"][k], 1.0)
    # and the links do move from one frame to the next
    pip = clip.tracks["hand/visuals/index_pip"]["position"]
    assert not np.allclose(pip[1], pip[2])


def test_markers_and_residuals_are_drawn_as_measured_and_hidden_where_not(hand):
    q = np.tile(hand.neutral(), (3, 1))
    model = hand.marker_positions(hand.neutral())
    markers = np.stack([model + [0, 0, 0.02]] * 3)
    markers[1, 2] = np.nan  # the index marker not measured in frame 1
    clip = build_clip(hand, q, markers, fps=25.0)
    for k in range(3):
        for i, name in enumerate(handpin.MARKER_NAMES):
            target, residual = clip.tracks[f"targets/{name}"], clip.tracks[f"residuals/{name}"]
            if k == 1 and name == "index":
                assert np.all(target["scale"][k] < 1e-6) and np.all(residual["scale"][k] < 1e-6)
                continue
            assert np.allclose(target["position"][k], markers[k, i]) and np.allclose(target["scale"][k], 1.0)
            assert np.allclose(residual["position"][k], model[i] + [0, 0, 0.01], atol=1e-9)
            assert np.allclose(residual["scale"][k], [1.0, 0.02, 1.0], atol=1e-9)  # 20 mm long


def test_the_clip_is_sent_as_stepped_float32_tracks_at_its_rate(hand):
    import umsgpack

    q = random_q(hand, np.random.default_rng(3), 4)
    clip = build_clip(hand, q, np.full((4, 6, 3), np.nan), fps=60.0)
    payload = umsgpack.unpackb(umsgpack.packb(clip.lower("/meshcat/handpin")))
    assert len(payload) == len(clip.tracks) == len(NodePlacer(hand).paths)
    node = next(a for a in payload if a["path"] == "/meshcat/handpin/hand/visuals/wrist_pitch")
    assert node["clip"]["fps"] == 60.0
    tracks = {t["name"]: t for t in node["clip"]["tracks"]}
    assert sorted(tracks) == [".position", ".quaternion", ".scale"]
    for name, width in ((".position", 3), (".quaternion", 4), (".scale", 3)):
        track = tracks[name]
        assert track["interpolation"] == DISCRETE and track["times"].type == FLOAT32_EXT
        assert np.array_equal(np.frombuffer(track["times"].data, "<f4"), [0, 1, 2, 3])  # frames; fps makes seconds
        values = np.frombuffer(track["values"].data, "<f4").reshape(4, width)
        assert np.allclose(values, clip.tracks["hand/visuals/wrist_pitch"][name[1:]], atol=1e-6)


def test_bad_clip_input_is_an_input_error(hand):
    with pytest.raises(handpin.InputError, match=r"q must be \(frames, 27\)"):
        build_clip(hand, np.zeros((3, 26)), np.zeros((3, 6, 3)), 30.0)
    with pytest.raises(handpin.InputError, match=r"markers must be \(3, 6, 3\)"):
        build_clip(hand, np.zeros((3, 27)), np.zeros((3, 5, 3)), 30.0)
    with pytest.raises(handpin.InputError, match="fps"):
        build_clip(hand, np.zeros((3, 27)), np.zeros((3, 6, 3)), 0.0)


# -- view.py: reading the file ---------------------------------------------------------------------------------


def write_poses(path, hand, q, registration=None, fps=30.0):
    """A poses JSONL file of ``q`` (F, 27), NaN rows not registered; markers at the model's, 10 mm above."""
    with JsonlSink(path) as sink:
        sink.start(header_record(hand, fps=fps))
        if registration is not None:
            sink.registered(registration_record(registration, frame=0, t=0.0))
        for k, row in enumerate(q):
            registered = bool(np.all(np.isfinite(row)))
            shown = row if registered else hand.neutral()
            markers = hand.marker_positions(shown) + [0, 0, 0.01] if registered else np.full((6, 3), np.nan)
            sink.write(
                FrameRecord(
                    frame=k,
                    t=k / fps,
                    q=shown,
                    joint_names=hand.joint_names,
                    markers=markers,
                    marker_error=np.where(registered, 0.01, np.nan) * np.ones(6),
                    registered=registered,
                )
            )
    return path


def test_a_poses_file_is_read_back_with_its_hand_and_its_frames(tmp_path):
    hand = handpin.load_hand(shape=random_shape(np.random.default_rng(5), side="left"))
    q = random_q(hand, np.random.default_rng(6), 5)
    q[0] = np.nan
    recording = read_recording(write_poses(tmp_path / "p.jsonl", hand, q, fps=25.0))
    assert recording.hand.shape == hand.shape and recording.fps == 25.0
    assert list(recording.numbers) == [0, 1, 2, 3, 4] and np.all(np.isnan(recording.q[0]))
    assert np.allclose(recording.q[1:], q[1:], atol=1e-6)
    assert np.all(np.isnan(recording.markers[0]))
    assert np.allclose(recording.markers[2], hand.marker_positions(q[2]) + [0, 0, 0.01], atol=1e-6)


def test_the_model_is_the_shapes_given_or_the_registrations_proportions(tmp_path, hand):
    q = random_q(hand, np.random.default_rng(7), 2)
    reg = Registration(1.0, np.eye(3), np.zeros(3), 0.2, "right", (1.1, 0.95, 1.0, 1.05, 0.9, 1.0))
    path = write_poses(tmp_path / "p.jsonl", hand, q, registration=reg)
    assert not read_recording(path).hand.shape.is_default()  # the registration's coarse proportions
    own = random_shape(np.random.default_rng(8), side="right")
    own.save(tmp_path / "me.yaml")
    assert read_recording(path, tmp_path / "me.yaml").hand.shape == own


def test_a_frame_range_carries_the_last_pose_into_it(tmp_path, hand):
    q = random_q(hand, np.random.default_rng(9), 6)
    q[[3, 4]] = np.nan  # lost at frames 3 and 4
    recording = read_recording(write_poses(tmp_path / "p.jsonl", hand, q))
    shown, markers = select_frames(recording, (4, None))
    assert len(shown) == 2 and np.allclose(shown[0], q[2], atol=1e-6) and np.allclose(shown[1], q[5], atol=1e-6)
    assert np.all(np.isnan(markers[0])) and len(select_frames(recording, (None, 2))[0]) == 2


@pytest.mark.parametrize(
    "text,expected", [("100:400", (100, 400)), ("100:", (100, None)), (":40", (None, 40)), (":", (None, None))]
)
def test_frame_ranges(text, expected):
    assert frame_range(text) == expected


def one_line_error(capsys, argv, match):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors: one line too (handpin.cli.ArgumentParser)
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    assert match in err, err
    return err


def test_bad_input_is_a_one_line_error_and_exit_2(tmp_path, capsys, hand):
    good = write_poses(tmp_path / "p.jsonl", hand, random_q(hand, np.random.default_rng(10), 3))
    one_line_error(capsys, [str(tmp_path / "missing.jsonl")], "missing.jsonl: no such file")
    (tmp_path / "empty.jsonl").write_text("")
    one_line_error(capsys, [str(tmp_path / "empty.jsonl")], "empty.jsonl is empty")
    (tmp_path / "other.jsonl").write_text('{"name": "not a pose"}\n')
    one_line_error(capsys, [str(tmp_path / "other.jsonl")], "record 1 is not a poses frame")
    (tmp_path / "text.jsonl").write_text("hello\n")
    one_line_error(capsys, [str(tmp_path / "text.jsonl")], "text.jsonl:1: not valid JSON")
    (tmp_path / "header.jsonl").write_text(good.read_text().splitlines()[0] + "\n")
    one_line_error(capsys, [str(tmp_path / "header.jsonl")], "has no frames")
    one_line_error(capsys, [str(good), "--shape", str(tmp_path / "no.yaml")], "--shape")
    one_line_error(capsys, [str(good), "--frames", "10:20"], "selects no frame; the file has frames 0..2")
    one_line_error(capsys, [str(good), "--frames", "20:10"], "--frames")
    one_line_error(capsys, [str(good), "--frames", "x"], "expected frame numbers A:B")
    one_line_error(capsys, [str(good), "--speed", "0"], "--speed")
    one_line_error(capsys, [str(good), "--screenshot", str(tmp_path / "a.jpg")], "give a .png path")
    (tmp_path / "shot.png").write_bytes(b"")
    one_line_error(capsys, [str(good), "--screenshot", str(tmp_path / "shot.png")], "give --force")


def test_view_model_takes_a_shape(tmp_path, capsys):
    from handpin.cli.view_model import build_parser, model_for
    from handpin.cli.view_model import main as view_model

    own = random_shape(np.random.default_rng(11), side="left")
    own.save(tmp_path / "me.yaml")
    assert model_for(build_parser().parse_args(["--shape", str(tmp_path / "me.yaml")])).shape == own
    assert model_for(build_parser().parse_args([])).shape == handpin.load_hand().shape
    assert view_model(["--shape", str(tmp_path / "no.yaml")]) == 2
    assert "no.yaml" in capsys.readouterr().err
    assert view_model(["--shape", str(tmp_path / "me.yaml"), "--side", "right"]) == 2
    assert "disagrees" in capsys.readouterr().err


@pytest.mark.slow  # a meshcat server
@pytest.mark.parametrize(
    "signum, code, note", [(signal.SIGINT, 0, "view.py: closed"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_the_command_serves_until_ctrl_c_and_leaves_nothing_running(tmp_path, hand, signum, code, note):
    path = write_poses(tmp_path / "p.jsonl", hand, random_q(hand, np.random.default_rng(12), 4))
    script = Path(__file__).resolve().parent.parent / "scripts" / "view.py"
    proc = subprocess.Popen([sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline(), proc.stdout.readline()]
        assert lines[0].startswith("viewer: http://127.0.0.1:"), lines
        assert "replaying 4 frames" in lines[1] and "Ctrl-C" in lines[1], lines
        servers = server_pids(parent=proc.pid)
        assert len(servers) == 1
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code and note in out
    assert not Path(f"/proc/{servers[0]}").exists() or "zombie" in Path(f"/proc/{servers[0]}/status").read_text()
