"""scripts/track.py end to end on recorded synthetic video, and its failure behaviour."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import handpin
from handpin.cli.track import main
from handpin.io.capture import StereoFrame
from handpin.io.frame import JSON_KEYS
from handpin.io.poses_file import read_poses
from handpin.io.recording import StereoRecorder
from handpin.synthetic import SyntheticScene
from handpin.synthetic.evaluation import accuracy
from handpin.synthetic.motions import natural_sequence

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "track.py"
FPS = 30.0
HIDDEN = (70, 95)  # frames in which the index marker is covered in the left image
INDEX = handpin.MARKER_NAMES.index("index")


def read_frames(path):
    """The frame records of a poses file (its header and registration records left out)."""
    return read_poses(path).frames


@pytest.fixture(scope="module")
def recording(hand, tmp_path_factory):
    """7 s of natural motions (all five kinds) as two lossless videos, the index marker hidden for a stretch."""
    directory = tmp_path_factory.mktemp("rec")
    scene = SyntheticScene(hand, seed=3)
    q_true = natural_sequence(hand, 7.0, FPS, np.random.default_rng(3), neutral_hold=1.2)
    truths = []
    with StereoRecorder(directory, FPS, scene.rig.image_size) as recorder:
        for index, t, left, right, truth in scene.frames(q_true, FPS):
            if HIDDEN[0] <= index < HIDDEN[1] and truth.visible_left[INDEX]:
                # a patch of background over the marker: it is simply not there
                x, y = np.round(truth.uv_left[INDEX]).astype(int)
                r = 14
                patch = scene.backgrounds[0][max(y - r, 0) : y + r, max(x - r, 0) : x + r]
                left = left.copy()
                left[max(y - r, 0) : y + r, max(x - r, 0) : x + r] = patch
            recorder.write(StereoFrame(index, t, left, right))
            truths.append(truth)
    scene.rig.save(directory / "rig.yaml")
    return directory, q_true, truths


def _track(recording, tmp_path, *extra):
    directory, _, _ = recording
    out = tmp_path / "poses.jsonl"
    argv = [
        "--cams",
        str(directory / "left.avi"),
        str(directory / "right.avi"),
        "--calib",
        str(directory / "rig.yaml"),
        "--no-viz",
        "--out",
        str(out),
        *extra,
    ]
    return out, argv


@pytest.mark.slow
def test_end_to_end_from_video_files(recording, hand, tmp_path):
    directory, q_true, truths = recording
    out, argv = _track(recording, tmp_path)
    proc = subprocess.run([sys.executable, str(SCRIPT), *argv], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "registered from" in proc.stderr and "Traceback" not in proc.stderr
    records = read_frames(out)
    assert [r["frame"] for r in records] == list(range(len(q_true)))  # every frame present
    rec0 = records[-1]
    assert tuple(rec0) == JSON_KEYS
    assert list(rec0["q"]) == list(hand.joint_names)

    tracked = [r for r in records if any(v is not None for v in r["markers"].values())]
    assert len(tracked) > 0.8 * len(records)
    frames = [r["frame"] for r in tracked]
    q_est = np.array([[r["q"][n] for n in hand.joint_names] for r in tracked])
    errors = np.array(
        [
            [np.nan if r["marker_error_mm"][m] is None else r["marker_error_mm"][m] / 1e3 for m in hand.marker_names]
            for r in tracked
        ]
    )
    acc = accuracy(hand, q_est, q_true[frames], np.stack([truths[i].keypoints for i in frames]), errors)
    print(f"\nend to end: {acc}")
    assert acc.keypoint_mm <= 8.0
    assert acc.tip_mm <= 4.0
    # while the index marker was hidden in one camera, it was placed from the other image (on its ray, at the
    # model's depth: "one", or missing where that ray missed its prediction), and the tracker kept going
    hidden = [r for r in records if HIDDEN[0] + 5 <= r["frame"] < HIDDEN[1]]
    assert hidden and all(r["marker_state"]["index"] in ("one", None) for r in hidden)
    assert sum(r["marker_state"]["index"] == "one" for r in hidden) >= 0.8 * len(hidden)
    assert all(r["markers"]["middle"] is not None for r in hidden)


def test_csv_output_and_max_frames(recording, tmp_path, capsys):
    _, argv = _track(recording, tmp_path)
    csv_path = tmp_path / "poses.csv"
    argv[argv.index("--out") + 1] = str(csv_path)
    # 12 frames are too few for the neutral-pose hold: nothing was measured, so the run failed (after writing)
    assert main(argv + ["--max-frames", "12"]) == 1
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 14 and lines[0].startswith('# {"type": "header"') and lines[1].startswith("frame,t,")
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-2] == f"track.py: wrote 12 frames (0 registered) to {csv_path}"
    assert err[-1].startswith("track.py: error: the hand was never registered") and "12 frames" in err[-1]


def _stderr_lines(capsys):
    return capsys.readouterr().err.strip().splitlines()


@pytest.mark.slow
def test_a_video_run_ends_with_what_was_written_where_after_the_last_progress_line(recording, tmp_path, capsys):
    out, argv = _track(recording, tmp_path)
    assert main(argv + ["--max-frames", "60", "--udp", "127.0.0.1:9"]) == 0
    err = _stderr_lines(capsys)
    progress = [i for i, line in enumerate(err) if line.startswith("[")]
    assert progress and err[progress[-1]].startswith("[") and "60/60" in err[progress[-1]]  # --max-frames is the end
    registered = [line for line in err if line.startswith("registered from")]
    assert len(registered) == 1
    closing = err[-1]
    n_registered = sum(r["registered"] for r in read_frames(out))
    assert closing.startswith(f"track.py: wrote 60 frames ({n_registered} registered) to {out} and UDP 127.0.0.1:9")
    assert progress[-1] == len(err) - 2  # nothing between the last progress line and the closing line
    assert 0 < n_registered < 60


def test_a_rig_that_does_not_belong_to_the_videos_is_named_and_exits_1(recording, tmp_path, capsys):
    """Every frame 'markers 0/6' against a chessboard rig of other cameras: say so, do not exit 0."""
    from dataclasses import replace

    directory, _, _ = recording
    rig = handpin.StereoRig.load(directory / "rig.yaml")
    other = replace(rig, T=np.array([0.0, -0.12, 0.0]))  # a camera above, not beside: no epipolar pair fits
    other.save(tmp_path / "other.yaml")
    out, argv = _track(recording, tmp_path)
    argv[argv.index("--calib") + 1] = str(tmp_path / "other.yaml")
    assert main(argv + ["--max-frames", "40"]) == 1
    assert len(read_frames(out)) == 40  # written and flushed all the same
    err = _stderr_lines(capsys)
    assert err[-1].startswith("track.py: error: no marker was ever triangulated in both cameras in 40 frames")
    assert f"the calibration {tmp_path / 'other.yaml'} likely does not belong to these cameras/videos" in err[-1]
    assert "Traceback" not in "\n".join(err)


def test_a_run_that_never_registers_exits_1_with_the_trackers_reason(recording, tmp_path, capsys):
    """A right hand tracked as a left one: refused, and the last line names the fix."""
    out, argv = _track(recording, tmp_path)
    assert main(argv + ["--side", "left", "--max-frames", "60"]) == 1
    records = read_frames(out)
    assert len(records) == 60 and not any(r["registered"] for r in records)
    err = _stderr_lines(capsys)
    assert err[-2] == f"track.py: wrote 60 frames (0 registered) to {out}"
    assert err[-1].startswith("track.py: error: the hand was never registered, no joint angles were measured: ")
    assert err[-1].endswith("use --side right")


@pytest.mark.slow
def test_demo_recording_carries_its_rig_and_registration_and_replays_from_its_folder(hand, tmp_path, capsys):
    rec, first, replay = tmp_path / "rec", tmp_path / "first.jsonl", tmp_path / "replay.jsonl"
    # fixed colours: adaptive ones learn from frame 0 when the registration is known, so the labels would differ
    assert (
        main(
            [
                "--demo",
                "--no-viz",
                "--fast",
                "--seconds",
                "8",
                "--max-frames",
                "90",
                "--record",
                str(rec),
                "--out",
                str(first),
                "--fixed-colors",
            ]
        )
        == 0
    )
    assert (rec / "rig.yaml").is_file() and (rec / "registration.yaml").is_file()
    err = _stderr_lines(capsys)
    assert any(
        line.startswith("track.py: wrote 90 frames (")
        and f"the recording {rec} (videos, timestamps, rig, registration)" in line
        for line in err
    ), err

    # the recorded rig and registration are used: registered from the first frame
    assert main(["--cams", str(rec), "--no-viz", "--out", str(replay), "--fixed-colors"]) == 0
    err = _stderr_lines(capsys)
    assert f"using the recording's stereo calibration {rec / 'rig.yaml'}" in err
    assert f"using the recording's registration {rec / 'registration.yaml'}" in err
    assert err[-1] == f"track.py: wrote 90 frames (90 registered) to {replay}"
    original, replayed = read_frames(first), read_frames(replay)
    assert [r["frame"] for r in replayed] == list(range(90)) and all(r["registered"] for r in replayed)
    assert [r["t"] for r in replayed] == [r["t"] for r in original]  # the recording's timestamps
    # lossless videos, the same rig and registration: the same markers in the model frame
    both = [
        (a["markers"][m], b["markers"][m])
        for a, b in zip(original, replayed, strict=True)
        for m in hand.marker_names
        if a["markers"][m] is not None and b["markers"][m] is not None
    ]
    assert len(both) > 0.4 * 90 * 6
    close = [np.allclose(a, b, atol=1e-5) for a, b in both]
    assert np.mean(close) > 0.9

    # --save-registration estimates it again from the recording's neutral hold, and writes it
    assert (
        main(["--cams", str(rec), "--no-viz", "--save-registration", str(tmp_path / "again.yaml"), "--fixed-colors"])
        == 0
    )
    err = "\n".join(_stderr_lines(capsys))
    assert "registered from" in err and (tmp_path / "again.yaml").is_file()
    np.testing.assert_allclose(
        handpin.Registration.load(tmp_path / "again.yaml").matrix,
        handpin.Registration.load(rec / "registration.yaml").matrix,
        atol=1e-6,
    )

    # another model for the recording: registered again from its neutral hold, said in one line
    assert main(["--cams", str(rec), "--no-viz", "--hand-length", "0.21", "--fixed-colors"]) == 0
    err = _stderr_lines(capsys)
    assert any(
        line.startswith("--hand-length given: registering again from the recording's neutral hold") for line in err
    )
    assert any(line.startswith("registered from") for line in err), err
    # only a --registration given explicitly for another model is an error
    code = main(
        ["--cams", str(rec), "--no-viz", "--registration", str(rec / "registration.yaml"), "--hand-length", "0.21"]
    )
    assert code == 2
    assert "own hand proportions" in _stderr_lines(capsys)[-1]


def test_a_recording_without_its_rig_needs_calib(recording, tmp_path, capsys):
    directory, _, _ = recording
    cap = [cv2.VideoCapture(str(directory / name)) for name in ("left.avi", "right.avi")]
    with StereoRecorder(tmp_path / "old", FPS, (640, 480)) as rec:  # as recorded before rigs were kept
        for i in range(3):
            rec.write(StereoFrame(i, i / FPS, cap[0].read()[1], cap[1].read()[1]))
    for c in cap:
        c.release()
    assert main(["--cams", str(tmp_path / "old"), "--no-viz"]) == 2
    err = _stderr_lines(capsys)
    assert len(err) == 1 and "has no rig.yaml" in err[0] and "--calib" in err[0]
    # with --calib it replays (and, too short to register, says so and exits 1)
    assert main(["--cams", str(tmp_path / "old"), "--calib", str(directory / "rig.yaml"), "--no-viz"]) == 1
    assert "before a neutral-pose hold" in _stderr_lines(capsys)[-1]


def test_missing_calibration_file(recording, tmp_path, capsys):
    _, argv = _track(recording, tmp_path)
    argv[argv.index("--calib") + 1] = str(tmp_path / "nope.yaml")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "nope.yaml" in err and len(err.splitlines()) == 1


def test_malformed_calibration_file(recording, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    _, argv = _track(recording, tmp_path)
    argv[argv.index("--calib") + 1] = str(bad)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.yaml" in err and "image_height" in err and len(err.splitlines()) == 1


def test_images_of_the_wrong_size_for_the_calibration(recording, tmp_path, capsys):
    directory, _, _ = recording
    rig = handpin.StereoRig.load(directory / "rig.yaml")
    from dataclasses import replace

    square = replace(rig, image_size=(320, 320))  # another aspect ratio: refused
    square.save(tmp_path / "square.yaml")
    _, argv = _track(recording, tmp_path)
    argv[argv.index("--calib") + 1] = str(tmp_path / "square.yaml")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "640x480" in err and "320x320" in err and "another aspect ratio" in err and len(err.splitlines()) == 1


def test_a_rig_calibrated_at_another_size_of_the_same_aspect_is_scaled_and_tracks_alike(recording, tmp_path, capsys):
    directory, _, _ = recording
    handpin.StereoRig.load(directory / "rig.yaml").scaled((320, 240)).save(tmp_path / "small.yaml")
    runs = []
    for calib in (directory / "rig.yaml", tmp_path / "small.yaml"):
        out, argv = _track(recording, tmp_path)
        argv[argv.index("--calib") + 1] = str(calib)
        assert main([*argv, "--max-frames", "40", "--force"]) == 0
        runs.append(read_frames(out))
    err = capsys.readouterr().err
    assert "small.yaml was calibrated at 320x240; the videos are 640x480 images, the same aspect ratio" in err
    native, scaled = runs
    assert sum(r["registered"] for r in native) > 0
    assert [r["registered"] for r in native] == [r["registered"] for r in scaled]
    for a, b in zip(native, scaled, strict=True):
        if a["registered"]:
            assert np.allclose(a["keypoints"], b["keypoints"], atol=1e-5)


def test_video_files_of_different_lengths(recording, tmp_path, capsys):
    directory, _, _ = recording
    cap = cv2.VideoCapture(str(directory / "right.avi"))
    with StereoRecorder(tmp_path / "short", FPS, (640, 480)) as rec:
        for i in range(10):
            ok, image = cap.read()
            rec.write(StereoFrame(i, i / FPS, image, image))
    cap.release()
    argv = [
        "--cams",
        str(directory / "left.avi"),
        str(tmp_path / "short" / "right.avi"),
        "--calib",
        str(directory / "rig.yaml"),
        "--no-viz",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "right.avi" in err and len(err.splitlines()) == 1


def test_camera_that_does_not_open(recording, tmp_path, capsys):
    directory, _, _ = recording
    assert main(["--cams", "97", "98", "--calib", str(directory / "rig.yaml"), "--no-viz"]) == 2
    err = capsys.readouterr().err.strip()
    assert "camera 97" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--cams", "0", "1", "--no-viz"], "--cams needs a stereo calibration"),
        (["--no-viz"], "one of the arguments --cams --demo is required"),
        (["--demo", "--max-frames", "0"], "--max-frames"),
        (["--demo", "--out", "poses.txt", "--no-viz"], "valid extensions"),
        (["--demo", "--udp", "nowhere", "--no-viz"], "HOST:PORT"),
        (["--cams", "l.avi", "r.avi", "--seconds", "5", "--no-viz"], "are for --demo"),
        (["--cams", "l.avi", "r.avi", "--fast", "--no-viz"], "are for --demo"),
        (["--demo", "--no-viz", "--save-registration", "no_such_folder/reg.yaml"], "not a writable folder"),
        (["--demo", "--calib", "rig.yaml", "--no-viz"], "--calib is for --cams"),
        (["--demo", "--registration", "a.yaml", "--save-registration", "b.yaml", "--no-viz"], "give one of them"),
        (["--cams", "no_such_recording", "--no-viz"], "recording folder no_such_recording does not exist"),
        (["--cams", ".", "--no-viz"], "is not a recording folder: it has no left.avi and no right.avi"),
        (["--cams", "0", "--no-viz"], "give two camera indices"),
        (["--cams", "0", "1", "2", "--no-viz"], "got 3 sources"),
        (["--demo", "--no-viz", "--debug-images", "no/such/folder"], "cannot write --debug-images no/such/folder"),
        (["--demo", "--no-viz", "--debug-every", "0"], "--debug-every"),
        (["--demo", "--no-viz", "--debug-every", "5"], "--debug-every is for --debug-images DIR"),
        (["--demo", "--no-viz", "--working-range", "1.5", "0.25"], "working_range must be (near, far)"),
        (["--demo", "--no-viz", "--working-range", "0.3"], "--working-range: expected 2 arguments"),
        (
            ["--demo", "--no-viz", "--delay-ms", "nan"],
            "--delay-ms/--skew-ms: expected a delay in milliseconds within +-1000",
        ),
        (["--demo", "--no-viz", "--skew-ms", "fast"], "--delay-ms/--skew-ms: expected a delay in milliseconds"),
    ],
)
def test_bad_arguments(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


class _Unplugged:
    """A stand-in for VideoStereoSource whose camera stops after ``n`` frames (or raises ``error``)."""

    def __init__(self, source_class, recording, n, error):
        directory, _, _ = recording
        self.inner = source_class(directory / "left.avi", directory / "right.avi")
        self.n, self.error = n, error
        self.live, self.frame_count, self.fps, self.image_size = True, None, FPS, self.inner.image_size

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.inner.close()

    def __iter__(self):
        for frame in self.inner:
            if frame.index == self.n:
                raise self.error
            yield frame


@pytest.mark.parametrize(
    "error, code",
    [
        (handpin.exceptions.CaptureError("camera 1 stopped delivering frames after 45 frames"), 1),
        (KeyboardInterrupt(), 130),
    ],
)
def test_camera_lost_or_ctrl_c_mid_run_keeps_every_frame(recording, tmp_path, monkeypatch, capsys, error, code):
    import handpin.io.camera_source

    real = handpin.io.camera_source.VideoStereoSource
    monkeypatch.setattr(
        handpin.io.camera_source, "VideoStereoSource", lambda *a, **k: _Unplugged(real, recording, 45, error)
    )
    out, argv = _track(recording, tmp_path)
    assert main(argv) == code
    assert [r["frame"] for r in read_frames(out)] == list(range(45))
    err = capsys.readouterr().err
    assert "Traceback" not in err and "45 frames" in err


def test_sigterm_flushes_outputs_and_exits_143(tmp_path):
    out = tmp_path / "poses.jsonl"
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), "--demo", "--no-viz", "--realtime", "--seconds", "30", "--out", str(out)]
        + ["--out", str(tmp_path / "poses.bvh")],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        # the header line and ten frames
        while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 11):
            time.sleep(0.2)
        assert out.exists(), "the demo wrote nothing"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "terminated" in err and "Traceback" not in err
    records = read_frames(out)  # complete lines only; every frame processed is there
    assert len(records) >= 10 and [r["frame"] for r in records] == list(range(len(records)))
    bvh = (tmp_path / "poses.bvh").read_text()  # written whole on the way out, a line per frame
    assert f"\nFrames: {len(records)}\n" in bvh and len(bvh.split("MOTION\n")[1].splitlines()) == len(records) + 2


def test_camera_frustums_follow_the_whole_registration(hand):
    """With scale s the right camera sits s * baseline from the left one in the model frame."""
    from scipy.spatial.transform import Rotation

    from handpin.cli.track_run import show_cameras
    from handpin.registration.similarity import Registration

    rig = SyntheticScene(hand, seed=0).rig
    shown = {}

    class Viewer:
        def show_camera(self, name, mMc, K, image_size):
            shown[name] = np.asarray(mMc)

    R = Rotation.from_rotvec([0.1, -0.4, 0.7]).as_matrix()
    for scale in (1.0, 0.8):
        registration = Registration(scale, R, [0.05, -0.02, 0.3])
        show_cameras(Viewer(), registration, rig)
        right_centre_left = -rig.R.T @ rig.T  # p_r = R p_l + T is zero at the right camera's centre
        np.testing.assert_allclose(shown["right"][:3, 3], registration.apply(right_centre_left[None])[0])
        np.testing.assert_allclose(
            np.linalg.norm(shown["right"][:3, 3] - shown["left"][:3, 3]), scale * rig.baseline, rtol=1e-9
        )
        np.testing.assert_allclose(shown["right"][:3, :3], R @ rig.R.T, atol=1e-12)


@pytest.mark.slow
def test_demo_stopped_before_its_final_rest_reports_no_jitter_instead_of_nan(capsys):
    assert main(["--demo", "--no-viz", "--fast", "--seconds", "8", "--max-frames", "90"]) == 0
    report = capsys.readouterr().err.split("demo: ")[-1]
    assert "frames tracked against ground truth" in report and "jitter at rest not measured" in report
    assert "nan" not in report


def test_the_working_range_default_is_the_trackers():
    from handpin.cli import track_options
    from handpin.tracker import TrackerConfig

    assert track_options.WORKING_RANGE == TrackerConfig().working_range


# ---------------------------------------------------------------- issue 12: camera settings, camera times, latency
@pytest.mark.parametrize(
    "extra, match",
    [
        (["--exposure", "100"], "--exposure sets live cameras (--cams 0 1); video files cannot change"),
        (
            ["--white-balance", "4500", "--auto-exposure", "off"],
            "--white-balance, --auto-exposure set live cameras (--cams 0 1)",
        ),
    ],
)
def test_camera_settings_with_video_files_are_a_one_line_error(recording, tmp_path, capsys, extra, match):
    _, argv = _track(recording, tmp_path)
    assert main(argv + extra) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


def test_camera_settings_with_the_demo_or_contradicting_each_other_are_one_line_errors(capsys):
    assert main(["--demo", "--no-viz", "--auto-exposure", "off"]) == 2
    assert "--demo cannot change its exposure" in capsys.readouterr().err
    assert (
        main(["--cams", "0", "1", "--no-viz", "--calib", "rig.yaml", "--exposure", "50", "--auto-exposure", "on"]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert "needs auto exposure off" in err and len(err.splitlines()) == 1


class _SettableCamera:
    """cv2.VideoCapture on a device: grey 64x48 frames at 30 fps; records ``set`` calls, camera 1 refuses WB."""

    calls: list = []

    def __init__(self, index):
        self.index = index

    def isOpened(self):
        return True

    def get(self, prop):
        return 30.0 if prop == cv2.CAP_PROP_FPS else 0.0

    def set(self, prop, value):
        _SettableCamera.calls.append((self.index, prop, value))
        return not (self.index == 1 and prop == cv2.CAP_PROP_WB_TEMPERATURE)

    def grab(self):
        return True

    def retrieve(self):
        return True, np.full((48, 64, 3), 90, np.uint8)

    def release(self):
        pass


def test_cams_set_exposure_and_white_balance_and_warn_of_a_refused_property(tmp_path, monkeypatch, capsys):
    import handpin.io.camera_source as camera_source
    from handpin.vision.stereo import StereoRig

    K = [[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]]
    StereoRig((64, 48), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0.0, 0.0]).save(tmp_path / "rig.yaml")
    monkeypatch.setattr(camera_source.cv2, "VideoCapture", _SettableCamera)
    _SettableCamera.calls = []
    out = tmp_path / "poses.jsonl"
    code = main(
        [
            "--cams",
            "0",
            "1",
            "--calib",
            str(tmp_path / "rig.yaml"),
            "--no-viz",
            "--max-frames",
            "3",
            "--exposure",
            "156",
            "--white-balance",
            "4500",
            "--out",
            str(out),
        ]
    )
    assert code == 1  # grey images: nothing measured, which the run says after the warning
    expected = [
        (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0),
        (cv2.CAP_PROP_EXPOSURE, 156.0),
        (cv2.CAP_PROP_AUTO_WB, 0.0),
        (cv2.CAP_PROP_WB_TEMPERATURE, 4500.0),
    ]
    for index in (0, 1):
        assert [(p, v) for i, p, v in _SettableCamera.calls if i == index] == expected
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if "warning" in line] == [
        "track.py: warning: camera 1 refused CAP_PROP_WB_TEMPERATURE = 4500; it keeps its own setting"
    ]
    records = read_frames(out)
    assert len(records) == 3
    for r in records:  # each camera's grab time: the left one first, both on the clock of t
        t_left, t_right = r["t_cams"]
        assert t_left <= t_right <= r["t"] + 1e-6 and r["skew_ms"] is None and r["ms"]["latency"] > 0


def test_records_from_a_recording_carry_camera_times_and_a_plausible_latency(recording, tmp_path):
    out, argv = _track(recording, tmp_path)
    assert main(argv + ["--max-frames", "40"]) in (0, 1)
    records = read_frames(out)
    assert len(records) == 40
    for r in records:
        assert r["t_cams"] == pytest.approx([r["t"], r["t"]], abs=1e-6)  # recorded from one synthetic clock
        assert r["skew_ms"] is None
        assert r["ms"]["total"] - 0.5 <= r["ms"]["latency"] < 2000.0
    # the frame's time from reading it to its record: its decoding plus the pipeline, not the run's start-up
    assert np.median([r["ms"]["latency"] for r in records]) < 10 * np.median([r["ms"]["total"] for r in records]) + 50


def test_delay_ms_fixes_the_delay_in_the_config_and_every_record(recording, tmp_path):
    from handpin.cli.track import _tracker_config, build_parser

    out, argv = _track(recording, tmp_path)
    assert _tracker_config(build_parser().parse_args(argv + ["--delay-ms", "17"]), False).delay == 17.0
    assert _tracker_config(build_parser().parse_args(argv + ["--skew-ms", "-8.5", "--paper"]), False).delay == -8.5
    assert _tracker_config(build_parser().parse_args(argv), False).delay == "estimate"  # the default: estimated
    assert _tracker_config(build_parser().parse_args(argv + ["--paper"]), False).delay == "off"
    assert main(argv + ["--skew-ms", "17", "--max-frames", "20"]) in (0, 1)
    records = read_frames(out)
    assert len(records) == 20 and all(r["skew_ms"] == 17.0 for r in records)


def test_records_begin_with_a_header_and_each_registration_precedes_the_first_frame_it_applies_to(
    recording, hand, tmp_path, capsys
):
    out, argv = _track(recording, tmp_path)
    csv_path = tmp_path / "poses.csv"
    assert main([*argv, "--out", str(csv_path), "--max-frames", "60"]) == 0
    lines = out.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["type"] == "header" and header["handpin"] == handpin.__version__
    assert header["joint_names"] == list(hand.joint_names) and header["keypoint_names"] == list(handpin.KEYPOINT_NAMES)
    assert header["rig"] == str(recording[0] / "rig.yaml") and header["fps"] == pytest.approx(FPS)
    assert header["hand"]["hand_length"] == 0.2 and header["hand"]["side"] == "right"
    assert header["units"]["q"] == "rad" and header["units"]["keypoints"] == "m, left camera frame"
    objects = [json.loads(line) for line in lines[1:]]
    kinds = [o.get("type") for o in objects]
    assert kinds.count("registration") == 1 and kinds.count("header") == 0
    at = kinds.index("registration")
    registration = objects[at]
    assert not any(o["registered"] for o in objects[:at]) and objects[at + 1]["registered"]
    assert registration["frame"] == objects[at + 1]["frame"] and len(registration["proportions"]) == 6
    assert registration["rms_mm"] > 0 and set(registration["marker_residual_mm"]) == set(hand.marker_names)
    assert all(set(o) == set(JSON_KEYS) for o in objects if "type" not in o)  # frame lines as they were
    # the CSV carries the same records as # comment lines, and reads back to the same frames
    jsonl, csv_poses = read_poses(out), read_poses(csv_path)
    assert csv_poses.header == jsonl.header and csv_poses.registrations == jsonl.registrations
    assert csv_poses.frames == jsonl.frames


def test_an_existing_output_is_refused_unless_forced_and_left_as_it_was(recording, tmp_path, capsys):
    out, argv = _track(recording, tmp_path)
    out.write_text("660 lines of an earlier run\n")
    assert main([*argv, "--max-frames", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"track.py: error: --out {out} exists; give --force to overwrite it, or another name"
    assert out.read_text() == "660 lines of an earlier run\n"
    registration = tmp_path / "reg.yaml"
    registration.write_text("kept\n")
    other = ["--out", str(tmp_path / "new.jsonl"), "--max-frames", "5"]
    assert main([*argv[:-2], *other, "--save-registration", str(registration)]) == 2
    assert "--save-registration" in capsys.readouterr().err and registration.read_text() == "kept\n"
    assert main([*argv[:-2], "--out", str(out), "--out", str(out), "--force", "--max-frames", "5"]) == 2
    assert "also given" in capsys.readouterr().err
    for folder_option in ("--record", "--debug-images"):
        folder = tmp_path / folder_option.strip("-")
        folder.mkdir()
        (folder / "left.avi").write_text("an earlier recording")
        assert main([*argv[:-2], *other, folder_option, str(folder)]) == 2
        assert "is not empty; give --force" in capsys.readouterr().err
    assert not (tmp_path / "new.jsonl").exists()
    # --force: written as asked (the short run fails to register, exit 1, but the file is the new run's)
    assert main([*argv, "--max-frames", "5", "--force"]) == 1
    assert len(read_frames(out)) == 5


def test_dev_null_and_stdout_are_written_as_asked(recording, tmp_path, capsys):
    _, argv = _track(recording, tmp_path)
    argv[argv.index("--out") + 1] = "/dev/null"
    assert main([*argv, "--max-frames", "3", "--registration", str(_identity_registration(tmp_path))]) == 0
    capsys.readouterr()
    argv[argv.index("--out") + 1] = "-"
    assert main([*argv, "--max-frames", "3", "--registration", str(_identity_registration(tmp_path))]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line).get("type") for line in lines] == ["header", "registration", None, None, None]
    assert json.loads(lines[1])["given"] == str(tmp_path / "reg.yaml")


def _identity_registration(tmp_path):
    path = tmp_path / "reg.yaml"
    if not path.exists():
        handpin.Registration.identity().save(path)
    return path
