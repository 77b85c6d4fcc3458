"""Stereo sources and the recorder: record -> replay round trips, and every refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest

import handpin.io.camera_source as camera_source
from handpin.exceptions import CaptureError, InputError
from handpin.io.camera_source import VideoStereoSource
from handpin.io.capture import MemoryStereoSource, StereoFrame
from handpin.io.recording import StereoRecorder, load_camera_timestamps, load_timestamps

SIZE = (64, 48)  # (width, height) px


def make_pairs(n: int, seed: int = 0, size=SIZE):
    """n (left, right) BGR images: noise plus saturated marker-coloured squares that move."""
    rng = np.random.default_rng(seed)
    width, height = size
    pairs = []
    for i in range(n):
        pair = []
        for side in range(2):
            img = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            x = (4 * i + 10 * side) % (width - 8)
            img[10:18, x : x + 8] = (255, 0, 0)  # blue (thumb)
            img[25:33, x : x + 8] = (0, 0, 255)  # red (index)
            pair.append(img)
        pairs.append(tuple(pair))
    return pairs


def record(directory, pairs, times, fps=30.0, codec="HFYU"):
    source = MemoryStereoSource(pairs, fps=fps, timestamps=times)
    with StereoRecorder(directory, fps, source.image_size, codec=codec) as rec:
        for frame in source:
            rec.write(frame)
    return rec


def jittered_times(n, fps=30.0, seed=1):
    rng = np.random.default_rng(seed)
    return np.cumsum(np.r_[0.0, 1 / fps + rng.uniform(-0.004, 0.004, n - 1)]) + 12.5


@pytest.mark.parametrize("codec", ["HFYU", "FFV1"])
def test_lossless_recording_replays_exactly_with_its_timestamps(tmp_path, codec):
    pairs, times = make_pairs(9), jittered_times(9)
    rec = record(tmp_path / "rec", pairs, times, codec=codec)
    assert rec.frames_written == 9
    with VideoStereoSource(tmp_path / "rec" / "left.avi", str(tmp_path / "rec" / "right.avi")) as src:
        assert (src.frame_count, src.image_size, src.live) == (9, SIZE, False)
        assert src.fps == pytest.approx(30.0)
        frames = list(src)
        assert src.read() is None and src.read() is None  # read after the end
    assert [f.index for f in frames] == list(range(9))
    np.testing.assert_allclose([f.t for f in frames], times, atol=1e-6)
    for f, (left, right) in zip(frames, pairs, strict=True):
        np.testing.assert_array_equal(f.left, left)
        np.testing.assert_array_equal(f.right, right)


def test_mjpg_recording_is_close_and_keeps_marker_colours(tmp_path):
    pairs = make_pairs(4)
    record(tmp_path, pairs, None, codec="MJPG")
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi") as src:
        frames = list(src)
    assert len(frames) == 4
    square = frames[2].left[11:17, 9:15].astype(int)  # inside the blue square of frame 2 (x = 8..16)
    assert square[..., 0].min() > 200 and square[..., 2].max() < 60


def test_without_timestamps_file_time_is_index_over_fps(tmp_path):
    record(tmp_path, make_pairs(5), jittered_times(5), fps=25.0)
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi", timestamps=None) as src:
        np.testing.assert_allclose([f.t for f in src], np.arange(5) / 25.0)
    (tmp_path / "timestamps.csv").unlink()  # "auto" finds nothing -> the same
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi") as src:
        np.testing.assert_allclose([f.t for f in src], np.arange(5) / 25.0)


def test_videos_of_different_lengths_are_refused_naming_both(tmp_path):
    record(tmp_path / "a", make_pairs(6), None)
    record(tmp_path / "b", make_pairs(4), None)
    with pytest.raises(InputError, match=r"a/left.avi has 6 frames, .*b/right.avi has 4"):
        VideoStereoSource(tmp_path / "a" / "left.avi", tmp_path / "b" / "right.avi")


def test_timestamps_file_must_match_the_videos(tmp_path):
    record(tmp_path, make_pairs(5), None)
    (tmp_path / "timestamps.csv").write_text("frame,t\n0,0.0\n1,0.1\n")
    with pytest.raises(InputError, match=r"timestamps.csv has 2 rows but the videos have 5 frames"):
        VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi")
    (tmp_path / "timestamps.csv").write_text("frame,t\n0,0.0\n1,0.0\n")
    with pytest.raises(InputError, match=r"timestamps.csv:3: t must be .* increasing"):
        VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi")


def test_missing_and_undecodable_files_are_input_errors(tmp_path):
    record(tmp_path, make_pairs(2), None)
    missing = tmp_path / "nope.avi"
    with pytest.raises(InputError, match=r"video file .*nope.avi does not exist"):
        VideoStereoSource(tmp_path / "left.avi", missing)
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(b"this is not a video" * 50)
    with pytest.raises(InputError, match=r"cannot decode video file .*garbage.avi"):
        VideoStereoSource(garbage, tmp_path / "right.avi")


def test_images_of_different_sizes_are_refused(tmp_path):
    record(tmp_path / "small", make_pairs(3, size=(32, 24)), None)
    record(tmp_path / "big", make_pairs(3), None)
    with pytest.raises(InputError, match=r"image sizes differ: .*is 64x48, .*is 32x24"):
        VideoStereoSource(tmp_path / "big" / "left.avi", tmp_path / "small" / "right.avi")


def test_a_camera_that_does_not_open_is_bad_input():
    with pytest.raises(InputError, match=r"^camera 99 did not open: no such camera, or another program is using it"):
        VideoStereoSource(99, "98")


def test_source_specs_are_checked(tmp_path):
    with pytest.raises(InputError, match="two cameras or two video files"):
        VideoStereoSource(0, tmp_path / "left.avi")
    with pytest.raises(InputError, match="same camera"):
        VideoStereoSource("1", 1)
    with pytest.raises(InputError, match=">= 0"):
        VideoStereoSource(-1, 2)


class FakeCamera:
    """A stand-in for cv2.VideoCapture on a device: delivers ``frames`` frames, then fails."""

    log: list = []

    def __init__(self, index, frames):
        self.index, self.left = index, frames

    def isOpened(self):
        return True

    def get(self, prop):
        return 30.0 if prop == camera_source.cv2.CAP_PROP_FPS else 0.0

    def grab(self):
        FakeCamera.log.append(("grab", self.index))
        self.left -= 1
        return self.left >= 0

    def retrieve(self):
        FakeCamera.log.append(("retrieve", self.index))
        return True, np.full((48, 64, 3), self.index, np.uint8)

    def release(self):
        pass


def test_live_cameras_grab_both_before_decoding_and_report_a_camera_that_stops(monkeypatch):
    frames = {0: 100, 1: 6}  # camera 1 dies after 6 frames (the first pair is read when opening)
    monkeypatch.setattr(camera_source.cv2, "VideoCapture", lambda index: FakeCamera(index, frames[index]))
    FakeCamera.log = []
    src = VideoStereoSource("0", "1")
    assert (src.live, src.frame_count, src.fps, src.image_size) == (True, None, 30.0, SIZE)
    got = [src.read() for _ in range(6)]
    assert FakeCamera.log[:4] == [("grab", 0), ("grab", 1), ("retrieve", 0), ("retrieve", 1)]
    assert got[0].t == 0.0 and np.all(np.diff([f.t for f in got]) >= 0)
    assert got[3].left[0, 0, 0] == 0 and got[3].right[0, 0, 0] == 1
    with pytest.raises(CaptureError, match=r"^camera 1 stopped delivering frames after 6 frames$"):
        src.read()
    src.close()


def test_memory_source_from_an_iterator_and_its_checks():
    pairs = make_pairs(3)
    src = MemoryStereoSource(iter(pairs), fps=10.0)
    assert (src.frame_count, src.image_size, src.live) == (None, SIZE, False)
    frames = list(src)
    assert [f.t for f in frames] == [0.0, 0.1, 0.2] and src.read() is None
    assert isinstance(frames[0], StereoFrame) and frames[1].left is pairs[1][0]

    bad = [pairs[0], (pairs[1][0], pairs[1][1].astype(np.float32))]
    src = MemoryStereoSource(bad)
    src.read()
    with pytest.raises(InputError, match=r"frame 1 of right: expected a BGR uint8 image of shape \(48, 64, 3\)"):
        src.read()
    with pytest.raises(InputError, match="at least one"):
        MemoryStereoSource([])
    with pytest.raises(InputError, match="3 timestamps for 2 frames"):
        MemoryStereoSource(pairs[:2], timestamps=[0, 1, 2])


def test_recorder_refusals(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match=r"cannot create recording directory .*file/rec"):
        StereoRecorder(blocker / "rec", 30.0, SIZE)
    record(tmp_path / "rec", make_pairs(2), None)
    with pytest.raises(InputError, match=r"already holds left.avi, right.avi, timestamps.csv"):
        StereoRecorder(tmp_path / "rec", 30.0, SIZE)
    with pytest.raises(InputError, match="codec must be one of HFYU, FFV1, MJPG"):
        StereoRecorder(tmp_path / "other", 30.0, SIZE, codec="XVID")
    with StereoRecorder(tmp_path / "rec", 30.0, SIZE, overwrite=True) as rec:
        left, right = make_pairs(1, size=(32, 24))[0]
        expected = r"frame 4 left image must be BGR uint8 \(48, 64, 3\), got uint8 \(24, 32, 3\)"
        with pytest.raises(InputError, match=expected):
            rec.write(StereoFrame(4, 0.0, left, right))
        left, right = make_pairs(1)[0]
        rec.write(StereoFrame(0, 1.0, left, right))
        with pytest.raises(InputError, match="timestamps must increase"):
            rec.write(StereoFrame(1, 1.0, left, right))


# ---------------------------------------------------------------- a recording carries its rig and registration
def _rig(size=SIZE):
    from handpin.vision.stereo import StereoRig

    K = [[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]]
    return StereoRig(size, K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0.0, 0.0])


def test_a_recording_carries_its_rig_and_registration_and_is_found_by_its_folder(tmp_path):
    from handpin.io.recording import find_recording
    from handpin.registration.similarity import Registration
    from handpin.vision.stereo import StereoRig

    rig = _rig()
    source = MemoryStereoSource(make_pairs(3))
    with StereoRecorder(tmp_path / "rec", 30.0, SIZE, rig=rig) as rec:
        assert (tmp_path / "rec" / "rig.yaml").is_file()  # at once: a recording cut short still has it
        for frame in source:
            rec.write(frame)
        found = find_recording(tmp_path / "rec")
        assert found.rig == tmp_path / "rec" / "rig.yaml" and found.registration is None
        registration = Registration(0.9, np.eye(3), [0.01, 0.02, -0.3], hand_length=0.2, side="right")
        rec.save_registration(registration)
    found = find_recording(tmp_path / "rec")
    assert (found.left.name, found.right.name) == ("left.avi", "right.avi")
    loaded = StereoRig.load(found.rig)
    np.testing.assert_allclose(loaded.T, rig.T)
    np.testing.assert_allclose(loaded.K1, rig.K1)
    assert Registration.load(found.registration).scale == pytest.approx(0.9)
    with VideoStereoSource(found.left, found.right) as src:
        assert len(list(src)) == 3


def test_overwriting_a_recording_drops_its_old_registration(tmp_path):
    from handpin.io.recording import find_recording
    from handpin.registration.similarity import Registration

    with StereoRecorder(tmp_path, 30.0, SIZE, rig=_rig()) as rec:
        rec.write(StereoFrame(0, 0.0, *make_pairs(1)[0]))
        rec.save_registration(Registration.identity())
    with pytest.raises(
        InputError, match="already holds left.avi, right.avi, timestamps.csv, rig.yaml, registration.yaml"
    ):
        StereoRecorder(tmp_path, 30.0, SIZE)
    with StereoRecorder(tmp_path, 30.0, SIZE, overwrite=True) as rec:  # no rig given this time
        rec.write(StereoFrame(0, 0.0, *make_pairs(1)[0]))
    found = find_recording(tmp_path)
    assert found.rig is None and found.registration is None


def test_a_folder_that_is_not_a_recording_is_named_with_what_it_lacks(tmp_path):
    from handpin.io.recording import find_recording

    with pytest.raises(InputError, match=r"recording folder .*nope does not exist"):
        find_recording(tmp_path / "nope")
    (tmp_path / "left.avi").write_bytes(b"")
    with pytest.raises(InputError, match=r"is not a recording folder: it has no right.avi"):
        find_recording(tmp_path)
    with pytest.raises(InputError, match=r"left.avi is not a recording folder"):
        find_recording(tmp_path / "left.avi")


# ---------------------------------------------------------------- issue 12: each camera's own timestamps, lost frames
def test_video_files_carry_each_files_own_position(tmp_path):
    """Two files of different frame rates: each frame carries each file's own time."""
    pairs = make_pairs(6)
    for name, fps in (("left", 25.0), ("right", 30.0)):
        with StereoRecorder(tmp_path / name, fps, SIZE) as rec:
            for i, pair in enumerate(pairs):
                rec.write(StereoFrame(i, i / fps, *pair))
    with VideoStereoSource(tmp_path / "left" / "left.avi", tmp_path / "right" / "right.avi") as src:
        frames = list(src)
    np.testing.assert_allclose([f.t for f in frames], np.arange(6) / 25.0)  # the pair's time: the left file's rate
    np.testing.assert_allclose([f.t_left for f in frames], np.arange(6) / 25.0, atol=1e-6)
    np.testing.assert_allclose([f.t_right for f in frames], np.arange(6) / 30.0, atol=1e-6)
    assert src.dropped == 0 and all(f.dropped_before == 0 for f in frames)


def test_a_recording_stores_both_cameras_timestamps_and_replays_them(tmp_path):
    rng = np.random.default_rng(7)
    pairs, times = make_pairs(8), jittered_times(8)
    t_left = times - rng.uniform(0.0, 0.004, 8)
    t_right = times + 0.0123 + rng.uniform(-0.002, 0.002, 8)  # the right camera late, jittering
    with StereoRecorder(tmp_path, 30.0, SIZE) as rec:
        for i, pair in enumerate(pairs):
            rec.write(StereoFrame(i, times[i], *pair, t_left=t_left[i], t_right=t_right[i]))
    lines = (tmp_path / "timestamps.csv").read_text().splitlines()
    assert lines[0] == "frame,t,t_left,t_right" and len(lines) == 9
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi") as src:
        frames = list(src)
    np.testing.assert_allclose([f.t for f in frames], times, atol=1e-6)
    np.testing.assert_allclose([f.t_left for f in frames], t_left, atol=1e-6)
    np.testing.assert_allclose([f.t_right for f in frames], t_right, atol=1e-6)
    assert load_camera_timestamps(tmp_path / "timestamps.csv").shape == (8, 3)


def test_an_old_timestamps_file_with_only_frame_and_t_still_reads(tmp_path):
    record(tmp_path, make_pairs(4), None)
    (tmp_path / "timestamps.csv").write_text("frame,t\n0,1.0\n1,1.04\n2,1.07\n3,1.1\n")
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi") as src:
        frames = list(src)
    np.testing.assert_allclose([f.t for f in frames], [1.0, 1.04, 1.07, 1.1])
    assert all(f.t_left == f.t == f.t_right for f in frames)  # one clock for both cameras, as recorded
    np.testing.assert_allclose(load_timestamps(tmp_path / "timestamps.csv"), [1.0, 1.04, 1.07, 1.1])
    (tmp_path / "timestamps.csv").write_text("frame,t,t_left\n0,1.0,1.0\n")
    with pytest.raises(InputError, match=r"expected the header 'frame,t,t_left,t_right' \(or 'frame,t'\)"):
        VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi")
    (tmp_path / "timestamps.csv").write_text("frame,t,t_left,t_right\n0,1.0,1.0,nan\n")
    with pytest.raises(InputError, match=r"timestamps.csv:2: t_left and t_right must be finite"):
        VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi")


def test_lost_frames_are_counted_from_a_gap_in_the_timestamps(tmp_path):
    record(tmp_path, make_pairs(10), None)  # 30 fps
    period = 1 / 30
    t = np.arange(10) * period
    t[5:] += 2 * period  # two frames lost before frame 5 (both cameras)
    t_right = t.copy()
    t_right[8:] += period  # and the right camera alone lost one before frame 8
    t_left = t.copy()
    t_left[3] += 0.4 * period  # jitter under 1.5 periods is no loss
    rows = "".join(f"{i},{a:.6f},{b:.6f},{c:.6f}\n" for i, (a, b, c) in enumerate(zip(t, t_left, t_right, strict=True)))
    (tmp_path / "timestamps.csv").write_text("frame,t,t_left,t_right\n" + rows)
    with VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi") as src:
        lost = [f.dropped_before for f in src]
    assert lost == [0, 0, 0, 0, 0, 2, 0, 0, 1, 0] and src.dropped == 3

    src = MemoryStereoSource(make_pairs(4), fps=10.0, timestamps=[0.0, 0.1, 0.42, 0.5])
    assert [f.dropped_before for f in src] == [0, 0, 2, 0] and src.dropped == 2


class FakeClock:
    """time.monotonic for the camera source module: advanced by the fake cameras' grabs."""

    def __init__(self, start=100.0):
        self.now = start

    def monotonic(self):
        return self.now


class TimedCamera(FakeCamera):
    """A camera whose grab takes ``grab_s`` of the fake clock; 30 fps."""

    def __init__(self, index, frames, clock, grab_s):
        super().__init__(index, frames)
        self.clock, self.grab_s = clock, grab_s

    def grab(self):
        self.clock.now += self.grab_s
        return super().grab()


def test_live_cameras_carry_each_cameras_grab_time_and_the_capture_time(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(camera_source, "time", clock)
    grab_s = {0: 0.030, 1: 0.004}  # the left grab waits for its frame, the right one has it ready
    monkeypatch.setattr(camera_source.cv2, "VideoCapture", lambda index: TimedCamera(index, 50, clock, grab_s[index]))
    src = VideoStereoSource(0, 1)
    frames = [src.read() for _ in range(4)]
    src.close()
    assert frames[0].t == 0.0
    for k, f in enumerate(frames):
        assert f.t_right == pytest.approx(f.t) and f.t_left == pytest.approx(f.t - 0.004)
        assert f.t == pytest.approx(0.034 * k) and f.t_capture == pytest.approx(100.030 + 0.034 * k)
    assert src.dropped == 0
    grab_s[0] = 0.1  # a pair every ~3 frame periods: the frames in between were lost
    monkeypatch.setattr(camera_source.cv2, "VideoCapture", lambda index: TimedCamera(index, 50, clock, grab_s[index]))
    with VideoStereoSource(0, 1) as src:
        assert [src.read().dropped_before for _ in range(3)] == [0, 2, 2] and src.dropped == 4


class SettableCamera(FakeCamera):
    """A camera that records ``set`` calls and refuses the properties in ``refuse`` (or values in it)."""

    calls: list = []

    def __init__(self, index, refuse=()):
        super().__init__(index, 100)
        self.refuse = refuse

    def set(self, prop, value):
        SettableCamera.calls.append((self.index, prop, value))
        return prop not in self.refuse and (prop, value) not in self.refuse


def test_camera_controls_are_set_on_both_cameras_and_a_refusal_is_a_warning(monkeypatch):
    cv2 = camera_source.cv2
    refuse = {1: {cv2.CAP_PROP_WB_TEMPERATURE, (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0)}}
    monkeypatch.setattr(cv2, "VideoCapture", lambda index: SettableCamera(index, refuse.get(index, ())))
    SettableCamera.calls = []
    logged = []
    controls = camera_source.CameraControls(exposure=156.0, white_balance=4500.0)
    with VideoStereoSource(0, 1, controls=controls, log=logged.append) as src:
        assert src.read() is not None
    for index in (0, 1):
        calls = [(prop, value) for i, prop, value in SettableCamera.calls if i == index]
        expected = [
            (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0),
            (cv2.CAP_PROP_EXPOSURE, 156.0),
            (cv2.CAP_PROP_AUTO_WB, 0.0),
            (cv2.CAP_PROP_WB_TEMPERATURE, 4500.0),
        ]
        if index == 1:  # V4L2's "manual" refused: the older normalised value is tried
            expected.insert(1, (cv2.CAP_PROP_AUTO_EXPOSURE, 0.25))
        assert calls == expected
    assert (
        logged == src.warnings == ["warning: camera 1 refused CAP_PROP_WB_TEMPERATURE = 4500; it keeps its own setting"]
    )

    SettableCamera.calls = []
    with VideoStereoSource(0, 1, controls=camera_source.CameraControls(auto_exposure=True)):
        assert SettableCamera.calls == [(0, cv2.CAP_PROP_AUTO_EXPOSURE, 3.0), (1, cv2.CAP_PROP_AUTO_EXPOSURE, 3.0)]
    with pytest.raises(InputError, match="needs auto exposure off"):
        camera_source.CameraControls(auto_exposure=True, exposure=100.0)


def test_camera_controls_with_video_files_are_an_input_error(tmp_path):
    record(tmp_path, make_pairs(2), None)
    with pytest.raises(InputError, match="video files keep what they recorded"):
        VideoStereoSource(
            tmp_path / "left.avi", tmp_path / "right.avi", controls=camera_source.CameraControls(white_balance=4000.0)
        )


# ---------------------------------------------------------------- issue 18: the capture size and rate
class ModeCamera(FakeCamera):
    """A camera with a few (width, height, fps) modes: it takes the nearest to what is set, as V4L2 drivers do."""

    MODES = ((640, 480, 30.0), (1280, 720, 30.0), (1280, 720, 60.0), (1920, 1080, 30.0))
    calls: list = []

    def __init__(self, index, modes=MODES):
        super().__init__(index, 100)
        self.modes = modes
        self.mode = modes[0]
        self.asked = {}

    def set(self, prop, value):
        ModeCamera.calls.append((self.index, prop, value))
        self.asked[prop] = value
        cv2 = camera_source.cv2
        w = self.asked.get(cv2.CAP_PROP_FRAME_WIDTH, self.mode[0])
        h = self.asked.get(cv2.CAP_PROP_FRAME_HEIGHT, self.mode[1])
        f = self.asked.get(cv2.CAP_PROP_FPS, self.mode[2])
        self.mode = min(self.modes, key=lambda m: (abs(m[0] - w) + abs(m[1] - h), abs(m[2] - f)))
        return True  # drivers say yes and take their nearest mode

    def get(self, prop):
        return self.mode[2] if prop == camera_source.cv2.CAP_PROP_FPS else 0.0

    def retrieve(self):
        return True, np.full((self.mode[1], self.mode[0], 3), self.index, np.uint8)


def test_the_capture_size_and_rate_are_set_first_and_what_each_camera_gives_is_reported(monkeypatch):
    cv2 = camera_source.cv2
    monkeypatch.setattr(cv2, "VideoCapture", lambda index: ModeCamera(index))
    ModeCamera.calls, logged = [], []
    controls = camera_source.CameraControls(size=(1280, 720), fps=60.0, exposure=100.0)
    with VideoStereoSource(0, 1, controls=controls, log=logged.append) as src:
        assert src.image_size == (1280, 720) and src.fps == 60.0 and src.read().left.shape == (720, 1280, 3)
        assert src.modes == [(1280, 720, 60.0), (1280, 720, 60.0)] and src.warnings == []
    assert [p for i, p, _ in ModeCamera.calls if i == 0][:3] == [
        cv2.CAP_PROP_FRAME_WIDTH,
        cv2.CAP_PROP_FRAME_HEIGHT,
        cv2.CAP_PROP_FPS,
    ]  # before the exposure: a new mode may reset it
    assert logged == ["camera 0 gives 1280x720 at 60 fps", "camera 1 gives 1280x720 at 60 fps"]


def test_a_camera_without_the_mode_asked_for_gives_its_nearest_with_a_warning(monkeypatch):
    modes = {0: (*ModeCamera.MODES, (640, 480, 60.0)), 1: ((640, 480, 30.0), (1280, 720, 30.0))}  # 1: never 60
    monkeypatch.setattr(camera_source.cv2, "VideoCapture", lambda index: ModeCamera(index, modes[index]))
    with VideoStereoSource(0, 1, controls=camera_source.CameraControls(fps=60.0)) as src:
        assert src.image_size == (640, 480)  # only the rate asked: the size stays
    assert src.warnings == ["warning: camera 1 gives 640x480 at 30 fps, not the 60 fps asked for (its nearest mode)"]
    with pytest.raises(
        InputError, match="left and right image sizes differ: camera 0 is 1920x1080, camera 1 is 1280x720"
    ):
        VideoStereoSource(0, 1, controls=camera_source.CameraControls(size=(1920, 1080), fps=60.0))
    report = camera_source.CameraControls(size=(1280, 720), fps=60.0).mode_report("camera 2", (1280, 720), 59.94)
    assert report == "camera 2 gives 1280x720 at 59.94 fps"  # the NTSC rate is the rate asked for
    report = camera_source.CameraControls(size=(1280, 720)).mode_report("camera 2", (1280, 720), None)
    assert report == "camera 2 gives 1280x720 at an unreported rate"


def test_capture_size_and_rate_are_checked_and_not_for_video_files(tmp_path):
    with pytest.raises(InputError, match="capture size must be WIDTHxHEIGHT in pixels"):
        camera_source.CameraControls(size=(1280, 0))
    with pytest.raises(InputError, match="capture rate must be frames per second > 0"):
        camera_source.CameraControls(fps=math.nan)
    record(tmp_path, make_pairs(2), None)
    with pytest.raises(InputError, match="capture size and rate, exposure and white balance are set on cameras"):
        VideoStereoSource(tmp_path / "left.avi", tmp_path / "right.avi", controls=camera_source.CameraControls(fps=60))
