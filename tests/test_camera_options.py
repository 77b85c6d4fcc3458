"""--capture-size / --capture-fps on track.py and calibrate.py, and rigs calibrated at another image size."""

import cv2
import numpy as np
import pytest
from helpers_stereo import make_rig, render_pairs

from handpin.cli import calibrate, track
from handpin.cli.camera_options import fit_rig, size_spec
from handpin.exceptions import InputError
from handpin.vision.calibration import Chessboard
from handpin.vision.stereo import StereoRig

BOARD = Chessboard(9, 6, 0.025)


class ModeCamera:
    """cv2.VideoCapture on a device with a few (width, height, fps) modes; it takes the nearest to what is set.

    ``image(index, frame, size)`` draws each frame (default: grey); ``frames`` frames, then it stops.
    """

    MODES = ((64, 48, 30.0), (128, 96, 30.0), (128, 96, 60.0), (128, 72, 30.0))

    def __init__(self, index, modes=MODES, image=None, frames=10**6):
        self.index, self.modes, self.mode, self.asked = index, modes, modes[0], {}
        self.image = image or (lambda index, frame, size: np.full((size[1], size[0], 3), 90, np.uint8))
        self.frame, self.frames = 0, frames

    def isOpened(self):
        return True

    def set(self, prop, value):
        self.asked[prop] = value
        w = self.asked.get(cv2.CAP_PROP_FRAME_WIDTH, self.mode[0])
        h = self.asked.get(cv2.CAP_PROP_FRAME_HEIGHT, self.mode[1])
        f = self.asked.get(cv2.CAP_PROP_FPS, self.mode[2])
        self.mode = min(self.modes, key=lambda m: (abs(m[0] - w) + abs(m[1] - h), abs(m[2] - f)))
        return True

    def get(self, prop):
        return self.mode[2] if prop == cv2.CAP_PROP_FPS else 0.0

    def grab(self):
        self.frame += 1
        return self.frame <= self.frames

    def retrieve(self):
        return True, self.image(self.index, self.frame - 1, self.mode[:2])

    def read(self):
        return (True, self.retrieve()[1]) if self.grab() else (False, None)

    def release(self):
        pass


def _rig(size, path):
    w, h = size
    K = [[0.9 * w, 0, (w - 1) / 2], [0, 0.9 * w, (h - 1) / 2], [0, 0, 1]]
    StereoRig(size, K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0.0, 0.0]).save(path)
    return str(path)


def test_size_spec():
    assert size_spec("1280x720") == (1280, 720) and size_spec("640X480") == (640, 480)
    for bad in ("1280", "1280x", "x720", "0x720", "1280x-720", "axb"):
        with pytest.raises(Exception, match="expected WIDTHxHEIGHT in pixels, e.g. 1280x720"):
            size_spec(bad)


def test_a_rig_is_kept_scaled_with_a_note_or_refused_in_one_line(capsys):
    rig = make_rig()
    assert fit_rig(rig, (640, 480), "rig.yaml", "track.py", live=True) is rig
    scaled = fit_rig(rig, (1280, 960), "rig.yaml", "track.py", live=True)
    np.testing.assert_allclose(scaled.K1, rig.scaled((1280, 960)).K1)
    (note,) = capsys.readouterr().err.splitlines()
    assert note == (
        "track.py: note: rig.yaml was calibrated at 640x480; the cameras give 1280x960 images, the same aspect "
        "ratio, so its focal lengths and principal points are scaled to them"
    )
    with pytest.raises(InputError) as live:
        fit_rig(rig, (1280, 720), "rig.yaml", "track.py", live=True)
    assert str(live.value) == (
        "the cameras give 1280x720 images but rig.yaml was calibrated at 640x480, another aspect ratio: "
        "--capture-size 640x480, or calibrate at 1280x720 (calibrate.py stereo --capture-size 1280x720)"
    )
    with pytest.raises(InputError, match=r"^the videos are 1280x720 images .* aspect ratio: calibrate at 1280x720 \("):
        fit_rig(rig, (1280, 720), "rig.yaml", "track.py", live=False)


def _track(tmp_path, rig_size, extra=()):
    argv = ["--cams", "0", "1", "--calib", _rig(rig_size, tmp_path / "rig.yaml"), "--no-viz", "--max-frames", "3"]
    return track.main([*argv, "--out", str(tmp_path / "p.jsonl"), *extra])


def test_track_asks_the_cameras_for_the_size_and_rate_and_scales_a_rig_of_the_same_aspect(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(cv2, "VideoCapture", ModeCamera)
    code = _track(tmp_path, (64, 48), ["--capture-size", "128x96", "--capture-fps", "60"])
    err = capsys.readouterr().err
    assert code == 1, err  # grey images: nothing measured; but the rig was taken for the 128x96 images
    assert "track.py: camera 0 gives 128x96 at 60 fps\ntrack.py: camera 1 gives 128x96 at 60 fps\n" in err
    assert "was calibrated at 64x48; the cameras give 128x96 images, the same aspect ratio" in err
    assert err.strip().splitlines()[-1].startswith("track.py: error: no marker was ever triangulated in both cameras")


def test_track_refuses_a_rig_of_another_aspect_ratio_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cv2, "VideoCapture", ModeCamera)
    assert _track(tmp_path, (64, 48), ["--capture-size", "128x72"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        err[-1].startswith("track.py: error: the cameras give 128x72 images but ") and "--capture-size 64x48" in err[-1]
    )
    assert err[:-1] == ["track.py: camera 0 gives 128x72 at 30 fps", "track.py: camera 1 gives 128x72 at 30 fps"]


@pytest.mark.parametrize(
    "argv, match",
    [
        (
            ["--cams", "l.avi", "r.avi"],
            "--capture-size sets live cameras (--cams 0 1); video files cannot change their ",
        ),
        (["--demo"], "--capture-size sets live cameras (--cams 0 1); --demo cannot change its capture size and rate"),
    ],
)
def test_track_capture_options_for_other_sources_are_one_line_errors(argv, match, capsys):
    assert track.main([*argv, "--no-viz", "--capture-size", "1280x720"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


def test_calibrate_stereo_captures_at_the_size_asked_and_calibrates_at_it(tmp_path, monkeypatch, capsys):
    truth = make_rig(distortion=False)
    pairs = render_pairs(truth, BOARD, 8, seed=0)
    modes = ((640, 480, 30.0), (1280, 960, 30.0))

    def image(index, frame, size):  # the sensor's image at the mode's size, as a camera scales it
        return cv2.resize(pairs[frame % len(pairs)][index], size, interpolation=cv2.INTER_LINEAR)

    monkeypatch.setattr(cv2, "VideoCapture", lambda index: ModeCamera(index, modes, image))
    out = tmp_path / "rig.yaml"
    argv = ["stereo", "--cams", "0", "1", "--pairs", "8", "--min-pairs", "6", "--interval", "0.001", "--board", "9x6"]
    code = calibrate.main([*argv, "--square", "0.025", "--out", str(out), "--capture-size", "1280x960"])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert printed.out.startswith("camera 0 gives 1280x960 at 30 fps\ncamera 1 gives 1280x960 at 30 fps\n")
    rig = StereoRig.load(out)
    assert rig.image_size == (1280, 960)
    expected = truth.scaled((1280, 960))
    np.testing.assert_allclose(rig.K1[:2, :2], expected.K1[:2, :2], rtol=0.01)
    np.testing.assert_allclose(rig.K1[:2, 2], expected.K1[:2, 2], atol=4.0)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["stereo", "--left", "l/*.png", "--right", "r/*.png"], "set live cameras (--cams 0 1), not image files"),
        (["stereo", "--cams", "l.avi", "r.avi"], "--capture-fps sets live cameras (--cams 0 1); video files cannot"),
        (["hand", "--from-keypoints", "kp.npy"], "--capture-fps is for --cams; --from-keypoints needs no cameras"),
        (["hand", "--cams", "l.avi", "r.avi", "--calib", "RIG"], "--capture-fps sets live cameras (--cams 0 1)"),
    ],
)
def test_calibrate_capture_options_for_other_sources_are_one_line_errors(argv, match, tmp_path, capsys):
    argv = [a.replace("RIG", _rig((64, 48), tmp_path / "rig.yaml")) for a in argv]
    board = ["--board", "9x6", "--square", "0.025"] if argv[0] == "stereo" else []
    out = str(tmp_path / ("new_rig.yaml" if argv[0] == "stereo" else "h.yaml"))
    assert calibrate.main([*argv, *board, "--out", out, "--capture-fps", "60"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


def test_calibrate_hand_asks_for_the_size_and_refuses_a_rig_of_another_aspect(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cv2, "VideoCapture", ModeCamera)
    rig = _rig((64, 48), tmp_path / "rig.yaml")
    argv = ["hand", "--cams", "0", "1", "--calib", rig, "--out", str(tmp_path / "h.yaml")]
    assert calibrate.main([*argv, "--capture-size", "128x72"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("calibrate.py hand: error: the cameras give 128x72 images but ")
    assert err[:-1] == [
        "calibrate.py hand: camera 0 gives 128x72 at 30 fps",
        "calibrate.py hand: camera 1 gives 128x72 at 30 fps",
    ]
