"""``calibrate.py hand``: a person's shape from keypoints and from rendered range-of-motion videos, and bad input."""

import re

import numpy as np
import pinocchio as pin
import pytest

from handpin.calibration.protocol import PROTOCOL
from handpin.cli.calibrate import main
from handpin.io.capture import StereoFrame
from handpin.io.recording import StereoRecorder
from handpin.model import FINGERS, load_hand
from handpin.shape.hand import HandShape
from handpin.synthetic.population import natural_motion, range_of_motion
from handpin.synthetic.population import random_shape as population_shape
from handpin.synthetic.scene import SyntheticScene, write_sequence

SPEED = 2.0  # the rendered protocol runs at twice the default pace: 10 s of video


def _exit_code(argv):
    """``main(argv)``'s exit code, whether returned or raised by argparse (its own usage errors)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("calibrate.py hand: error: "), err
    return err[0]


def _reach(shape, finger):
    """Base x plus the finger's length to its marker: what the protocol's neutral pose and knuckle bends show."""
    d = shape.digits[finger]
    return d.base[0] + d.lengths[0] + d.lengths[1] + 0.6 * d.lengths[2]


def _shape_error(shape, truth):
    """Mean error [m] of what the protocol determines best: each finger's reach and its MP joint's place across."""
    reach = [abs(_reach(shape, f) - _reach(truth, f)) for f in FINGERS]
    across = [abs(shape.digits[f].base[1] - truth.digits[f].base[1]) for f in FINGERS]
    return float(np.mean(reach + across))


def test_from_keypoints_recovers_a_known_shape(tmp_path, capsys):
    rng = np.random.default_rng(0)
    truth = population_shape(np.random.default_rng(7))
    hand = load_hand(shape=truth)
    q_rom, _ = range_of_motion(hand, rng=1)
    q = np.concatenate([q_rom, natural_motion(hand, 8.0, 30.0, rng=2)])
    kp = np.array([hand.keypoint_positions(x) for x in q])
    R = pin.exp3(rng.normal(size=3))
    kp = kp @ R.T + np.array([0.2, -0.1, 0.9]) + rng.normal(0.0, 0.002, kp.shape)  # a mocap room, 2 mm noise
    kp[rng.random(kp.shape[:2]) < 0.05] = np.nan
    np.save(tmp_path / "kp.npy", kp)
    out = tmp_path / "my_hand.yaml"
    assert main(["hand", "--from-keypoints", str(tmp_path / "kp.npy"), "--out", str(out)]) == 0
    fitted = HandShape.load(out)
    for name, length in truth.segment_lengths().items():  # the fit_shape goals
        assert abs(fitted.segment_lengths()[name] - length) < 1e-3, name
    for d, digit in truth.digits.items():
        assert np.linalg.norm(np.subtract(fitted.digits[d].base, digit.base)) < 2e-3, d
    printed = capsys.readouterr().out
    for text in (
        "index_proximal",
        "default mm",
        "fitted mm",
        "change %",
        "thumb_cm",
        "DIP/PIP ratio",
        f"wrote {out}",
        f"track.py --cams 0 1 --shape {out}",
        f"export_urdf.py --shape {out}",
    ):
        assert text in printed, text


@pytest.fixture(scope="module")
def person(tmp_path_factory):
    """A hand 15 % off the default proportions following the protocol, rendered to two videos and a rig."""
    truth = population_shape(6)
    hand = load_hand(shape=truth)
    q, phases = range_of_motion(hand, fps=30.0, rng=6, speed=SPEED)
    folder = tmp_path_factory.mktemp("rom")
    write_sequence(folder, SyntheticScene(hand, seed=6), q, fps=30.0, overwrite=True)
    return truth, folder, phases


@pytest.mark.slow
def test_videos_of_the_protocol_give_a_shape_closer_to_the_truth_than_the_default(person, tmp_path, capsys):
    truth, folder, phases = person
    out = tmp_path / "my_hand.yaml"
    seconds = sum(s for _, s, _ in PROTOCOL) / SPEED
    code = main(
        [
            "hand",
            "--cams",
            str(folder / "left.avi"),
            str(folder / "right.avi"),
            "--calib",
            str(folder / "rig.yaml"),
            "--out",
            str(out),
            "--seconds",
            f"{seconds:g}",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    # the prompts: one line per phase with its instruction, in order, and each phase's bar
    prompts = [line for line in captured.err.splitlines() if line.startswith("[")]
    assert [p.split()[1] for p in prompts] == [name for name, _, _ in PROTOCOL]
    for prompt, (_, _, instruction) in zip(prompts, PROTOCOL, strict=True):
        assert prompt.endswith(instruction)
    # the phases ran by the frames' time: each as many frames as the rendered phase
    counts = [int(line.split("] ")[1].split()[0]) for line in captured.err.splitlines() if "all six markers in" in line]
    assert counts == [end - first for _, first, end in phases]
    fitted = HandShape.load(out)
    for default in (HandShape.default(fitted.hand_length), HandShape.default(0.20)):
        assert _shape_error(fitted, truth) < 0.5 * _shape_error(default, truth)
    for text in ("middle_middle", "change %", "residual:", "mm RMS", f"track.py --cams 0 1 --shape {out}"):
        assert text in captured.out, text
    # what the motion could not determine is listed, and marked in the table
    listed = [line for line in captured.out.splitlines() if line.startswith("* not determined by the motion")]
    assert len(listed) == 1
    names = listed[0].split(": ", 1)[1].split(", ")
    rows = {line.split()[0]: line for line in captured.out.splitlines() if line.split()}
    segments = [name for name in names if name in truth.segment_lengths()]
    assert segments and all(rows[name].endswith(" *") for name in segments)
    assert not any(rows[name].endswith(" *") for name in truth.segment_lengths() if name not in names)


def test_a_recording_folder_where_no_marker_is_seen_is_a_failure(tmp_path, capsys):
    """A run that measured nothing exits 1 with the likely cause, and writes no shape."""
    hand = load_hand()
    scene = SyntheticScene(hand)
    grey = np.full((scene.rig.image_size[1], scene.rig.image_size[0], 3), 128, np.uint8)
    with StereoRecorder(tmp_path / "rec", 30.0, scene.rig.image_size, rig=scene.rig) as recorder:
        for i in range(40):
            recorder.write(StereoFrame(i, i / 30.0, grey, grey))
    out = tmp_path / "my_hand.yaml"
    assert main(["hand", "--cams", str(tmp_path / "rec"), "--out", str(out), "--seconds", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("calibrate.py hand: error: no marker was ever triangulated")
    assert not out.exists()


def _bad_npy(tmp_path, kind):
    path = tmp_path / "kp.npy"
    if kind == "missing":
        return tmp_path / "nothing.npy"
    if kind == "not npy":
        path = tmp_path / "kp.txt"
        path.write_text("1 2 3\n")
    elif kind == "not numpy":
        path.write_bytes(b"this is not a numpy file")
    elif kind == "wrong shape":
        np.save(path, np.zeros((10, 6, 3)))
    elif kind == "millimetres":
        np.save(path, np.full((10, 21, 3), 120.0))
    elif kind == "all nan":
        np.save(path, np.full((10, 21, 3), np.nan))
    return path


@pytest.mark.parametrize(
    "kind, match",
    [
        ("missing", "no such file"),
        ("not npy", "not a .npy file"),
        ("not numpy", "not a readable .npy file"),
        ("wrong shape", r"shape \(10, 6, 3\); expected \(F, 21, 3\)"),
        ("millimetres", "expected metres"),
        ("all nan", "no finite value"),
    ],
)
def test_a_bad_keypoints_file_is_a_one_line_error(tmp_path, capsys, kind, match):
    path = _bad_npy(tmp_path, kind)
    assert main(["hand", "--from-keypoints", str(path), "--out", str(tmp_path / "h.yaml")]) == 2
    line = _one_error_line(capsys)
    assert f"--from-keypoints {path}" in line
    assert re.search(match, line), line
    assert not (tmp_path / "h.yaml").exists()


def test_bad_options_are_one_line_errors(tmp_path, capsys):
    kp = tmp_path / "kp.npy"
    np.save(kp, np.zeros((3, 21, 3)))
    out = str(tmp_path / "h.yaml")
    cases = [
        (["--cams", "a.avi", "b.avi", "--from-keypoints", str(kp), "--out", out], "not allowed with"),
        (["--out", out], "one of the arguments --cams --from-keypoints is required"),
        (["--from-keypoints", str(kp), "--out", str(tmp_path / "no" / "h.yaml")], "does not exist"),
        (["--from-keypoints", str(kp), "--out", str(tmp_path)], "is a folder"),
        (["--from-keypoints", str(kp), "--out", out, "--calib", "rig.yaml"], "--calib is for --cams"),
        (["--cams", "0", "--out", out], "give two camera indices"),
        (["--cams", str(tmp_path / "nowhere"), "--out", out], "does not exist"),
        (
            [
                "--cams",
                "l.avi",
                "r.avi",
                "--calib",
                str(tmp_path / "rig.yaml"),
                "--out",
                str(tmp_path / "no" / "h.yaml"),
            ],
            "cannot write --out",
        ),
    ]
    for argv, match in cases:
        assert _exit_code(["hand", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("calibrate.py hand: error: ") and match in err[0], (argv, err)


def _grey_recording(folder, n=40):
    scene = SyntheticScene(load_hand())
    grey = np.full((scene.rig.image_size[1], scene.rig.image_size[0], 3), 128, np.uint8)
    with StereoRecorder(folder, 30.0, scene.rig.image_size, rig=scene.rig) as recorder:
        for i in range(n):
            recorder.write(StereoFrame(i, i / 30.0, grey, grey))


def test_record_keeps_every_frame_for_a_rerun(tmp_path, capsys):
    from handpin.io.recording import find_recording, load_camera_timestamps

    _grey_recording(tmp_path / "rec")
    out, kept = tmp_path / "my_hand.yaml", tmp_path / "kept"
    argv = ["hand", "--cams", str(tmp_path / "rec"), "--out", str(out), "--seconds", "2", "--record", str(kept)]
    assert main(argv) == 1
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(f"(the frames are in {kept})")
    again = find_recording(kept)
    assert again.rig is not None and len(load_camera_timestamps(kept / "timestamps.csv")) == 40


def test_ctrl_c_keeps_the_frames_and_says_how_to_fit_them_again(tmp_path, capsys, monkeypatch):
    import handpin.cli.calibrate_hand as cli

    def interrupted(source, tracker, schedule, guide, start, recorder, got):
        for frame in source:
            recorder.write(frame)
            got.start = 0.5
            got.add(np.zeros((6, 3)), frame.t - 0.5, 0)
            if frame.index == 20:
                raise KeyboardInterrupt

    monkeypatch.setattr(cli, "collect", interrupted)
    _grey_recording(tmp_path / "rec")
    out, kept = tmp_path / "my_hand.yaml", tmp_path / "kept"
    argv = ["hand", "--cams", str(tmp_path / "rec"), "--out", str(out), "--record", str(kept), "--seconds", "10"]
    assert main(argv) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("calibrate.py hand: interrupted 0.2 s into the protocol; the frames are kept in")
    assert f"calibrate.py hand --cams {kept} --start 0.50 --seconds 10 --out {out}" in last
    from handpin.io.recording import load_camera_timestamps

    assert len(load_camera_timestamps(kept / "timestamps.csv")) == 21
