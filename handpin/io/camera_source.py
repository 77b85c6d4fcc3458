"""Two cameras or two video files as a stereo source, read through OpenCV by the same code.

:class:`VideoStereoSource` grabs both, then decodes both, and carries each camera's own
timestamp; :class:`CameraControls` is what ``--cams`` sets on live cameras (capture size and
rate, exposure, white balance). Video files pick up the timestamps file of a recording next to them
(:mod:`handpin.io.recording`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Union

import cv2
import numpy as np

from handpin.exceptions import CaptureError, InputError
from handpin.io.capture import StereoFrame, StereoSource, opencv_quiet
from handpin.io.recording import TIMESTAMPS_NAME, load_camera_timestamps
from handpin.types import FloatArray, Image, PathLike

FPS_TOLERANCE = 0.02  # a camera's reported rate this close to the one asked for is that rate (59.94 for 60)
SourceSpec = Union[int, str, Path]
"""A camera device index (an int, or a string of digits such as ``"0"``) or a video file path."""


@dataclass(frozen=True)
class CameraControls:
    """What ``--cams`` sets on live cameras when they open (None = leave the camera's own setting).

    Attributes:
        size: the capture size (width, height) [px]; the camera takes its nearest mode.
        fps: the capture rate [frames/s]; likewise.
        auto_exposure: turn auto exposure on or off.
        exposure: a fixed exposure, in the backend's own units (V4L2: steps of
            100 us; DirectShow / Media Foundation: log2 seconds, e.g. -6); it
            turns auto exposure off.
        white_balance: a fixed white balance [K]; it turns auto white balance off.
    """

    auto_exposure: bool | None = None
    exposure: float | None = None
    white_balance: float | None = None
    size: tuple[int, int] | None = None
    fps: float | None = None

    def __post_init__(self) -> None:
        if self.size is not None:
            size = tuple(self.size)
            if len(size) != 2 or not all(isinstance(v, (int, np.integer)) and v > 0 for v in size):
                raise InputError(f"capture size must be WIDTHxHEIGHT in pixels, e.g. 1280x720, got {self.size!r}")
            object.__setattr__(self, "size", (int(size[0]), int(size[1])))
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"capture rate must be frames per second > 0, e.g. 60, got {self.fps!r}")
        if self.exposure is not None and self.auto_exposure:
            raise InputError(
                "a fixed exposure needs auto exposure off; give --exposure or --auto-exposure on, not both"
            )
        if self.exposure is not None and not math.isfinite(self.exposure):
            raise InputError(f"exposure must be a finite number in the camera driver's units, got {self.exposure!r}")
        if self.white_balance is not None and not (math.isfinite(self.white_balance) and self.white_balance > 0):
            raise InputError(f"white balance must be a colour temperature in K (e.g. 4500), got {self.white_balance!r}")

    @property
    def empty(self) -> bool:
        """Nothing to set."""
        return self.auto_exposure is None and self.exposure is None and self.white_balance is None and not self.mode

    @property
    def mode(self) -> bool:
        """A capture size or rate is asked for."""
        return self.size is not None or self.fps is not None

    def asked(self) -> str:
        """The capture mode asked for, as text: ``1280x720 at 60 fps``, ``1280x720`` or ``60 fps``."""
        size = None if self.size is None else f"{self.size[0]}x{self.size[1]}"
        fps = None if self.fps is None else f"{self.fps:g} fps"
        return " at ".join(v for v in (size, fps) if v is not None)

    def mode_settings(self) -> list[tuple[int, float]]:
        """(OpenCV property id, value) of the capture size and rate, set before the other controls."""
        out: list[tuple[int, float]] = []
        if self.size is not None:
            out += [(cv2.CAP_PROP_FRAME_WIDTH, float(self.size[0])), (cv2.CAP_PROP_FRAME_HEIGHT, float(self.size[1]))]
        if self.fps is not None:
            out.append((cv2.CAP_PROP_FPS, float(self.fps)))
        return out

    def mode_report(self, name: str, size: tuple[int, int], fps: float | None) -> str:
        """One line: what camera ``name`` gives (``size`` [px], ``fps`` or None unknown), and if not what was asked."""
        rate = "an unreported rate" if fps is None else f"{fps:g} fps"
        got = f"{size[0]}x{size[1]} at {rate}"
        size_ok = self.size is None or tuple(size) == self.size
        fps_ok = self.fps is None or (fps is not None and abs(fps - self.fps) <= FPS_TOLERANCE * self.fps)
        if size_ok and fps_ok:
            return f"{name} gives {got}"
        return f"warning: {name} gives {got}, not the {self.asked()} asked for (its nearest mode)"

    def settings(self) -> list[tuple[str, int, tuple[float, ...]]]:
        """(property name, OpenCV property id, values to try in turn) in the order they are set.

        Auto exposure: V4L2's menu values (1 manual, 3 auto) first, then the
        normalised 0.25 / 0.75 older backends take. Auto modes go off before a
        fixed value is set.
        """
        out: list[tuple[str, int, tuple[float, ...]]] = []
        auto = False if self.exposure is not None else self.auto_exposure
        if auto is not None:
            out.append(("CAP_PROP_AUTO_EXPOSURE", cv2.CAP_PROP_AUTO_EXPOSURE, (3.0, 0.75) if auto else (1.0, 0.25)))
        if self.exposure is not None:
            out.append(("CAP_PROP_EXPOSURE", cv2.CAP_PROP_EXPOSURE, (float(self.exposure),)))
        if self.white_balance is not None:
            out.append(("CAP_PROP_AUTO_WB", cv2.CAP_PROP_AUTO_WB, (0.0,)))
            out.append(("CAP_PROP_WB_TEMPERATURE", cv2.CAP_PROP_WB_TEMPERATURE, (float(self.white_balance),)))
        return out


def apply_controls(cap: cv2.VideoCapture, controls: CameraControls, name: str) -> list[str]:
    """Set ``controls`` on one opened camera; one warning line per property it refuses (none: all taken).

    The capture size and rate go first (a new mode may reset the others); what the camera
    makes of them is read back once it delivers (:meth:`CameraControls.mode_report`).
    """
    for prop, value in controls.mode_settings():
        cap.set(prop, value)
    warnings = []
    for prop_name, prop, values in controls.settings():
        if not any(cap.set(prop, value) for value in values):
            warnings.append(f"warning: {name} refused {prop_name} = {values[0]:g}; it keeps its own setting")
    return warnings


def parse_source(spec: SourceSpec) -> int | Path:
    """A source spec as a camera device index (int, or a string of digits) or a video file Path."""
    if isinstance(spec, bool):
        raise InputError(f"a source must be a camera index or a video file path, got {spec!r}")
    if isinstance(spec, (int, np.integer)):
        if spec < 0:
            raise InputError(f"a camera index must be >= 0, got {spec}")
        return int(spec)
    if isinstance(spec, str) and spec.strip().isdigit():
        return int(spec.strip())
    if isinstance(spec, (str, Path)) and str(spec):
        return Path(spec)
    raise InputError(f"a source must be a camera index or a video file path, got {spec!r}")


def camera_not_open(index: int | str) -> str:
    """What every command says when camera ``index`` does not open (bad input: exit 2)."""
    return (
        f"camera {index} did not open: no such camera, or another program is using it (check --cams, e.g. --cams 0 1)"
    )


def _describe(spec: int | Path) -> str:
    """How errors name a source: ``camera 0`` or the file path."""
    return f"camera {spec}" if isinstance(spec, int) else str(spec)


def _open(spec: int | Path) -> cv2.VideoCapture:
    """An opened VideoCapture for a camera index or a video file, or the error saying why not."""
    if isinstance(spec, Path) and not spec.is_file():
        raise InputError(
            f"video file {spec} does not exist" if not spec.exists() else f"video source {spec} is not a file"
        )
    with opencv_quiet():
        cap = cv2.VideoCapture(spec if isinstance(spec, int) else str(spec))
    if not cap.isOpened():
        cap.release()
        if isinstance(spec, int):
            raise InputError(camera_not_open(spec))
        raise InputError(f"cannot decode video file {spec} (not a video, or a codec this OpenCV build lacks)")
    return cap


class VideoStereoSource(StereoSource):
    """Two cameras or two video files, read through ``cv2.VideoCapture`` by the same code.

    Each frame grabs both sources first and only then decodes both, so two
    live cameras are sampled as close in time as they allow.

    Args:
        left, right: each a camera device index (int or a string of digits,
            e.g. ``"0"``) or a video file path; both cameras or both files.
        timestamps: for video files, ``"auto"`` (use ``timestamps.csv`` next to
            the videos if both are in one directory and it exists), a path to a
            timestamps CSV, or None (frame index / fps). Must be "auto" for cameras.
        controls: capture size and rate, exposure and white balance set on both cameras
            when they open (cameras only); a property a camera refuses is a warning, not
            an error. With a size or rate, what each camera gives is reported once it
            delivers (``modes``), a warning where that is not what was asked.
        log: called with each such warning and report (default: warnings are only kept in
            ``warnings``).

    Each frame carries both cameras' own timestamps (``t_left``, ``t_right``)
    and the frames lost before it (``dropped_before``, in total ``dropped``).

    Raises:
        CaptureError: a camera delivers no first frame.
        InputError: a camera that does not open (:func:`camera_not_open`), a missing or
            undecodable file, files of different lengths, images of different sizes, a
            malformed timestamps file.

    ``read`` returns None at the end of a video file, and raises CaptureError
    if a camera stops delivering frames (the caller flushes its outputs).
    """

    def __init__(
        self,
        left: SourceSpec,
        right: SourceSpec,
        timestamps: PathLike | None = "auto",
        controls: CameraControls | None = None,
        log: Callable[[str], None] | None = None,
    ):
        specs = (parse_source(left), parse_source(right))
        kinds = {isinstance(s, int) for s in specs}
        if len(kinds) != 1:
            raise InputError(
                f"give two cameras or two video files, got {_describe(specs[0])} and {_describe(specs[1])}"
            )
        self.specs = specs
        self.names = (_describe(specs[0]), _describe(specs[1]))
        self.live = isinstance(specs[0], int)
        if self.live and specs[0] == specs[1]:
            raise InputError(f"left and right are the same camera ({specs[0]}); give two device indices")
        if controls is not None and not controls.empty and not self.live:
            raise InputError(
                "capture size and rate, exposure and white balance are set on cameras; "
                "video files keep what they recorded"
            )
        self.warnings: list[str] = []
        self.modes: list[tuple[int, int, float | None]] = []  # what each camera gives, with a size or rate asked
        self._caps: list[cv2.VideoCapture] = []
        self._ended = False
        try:
            for spec, name in zip(specs, self.names, strict=True):
                cap = _open(spec)
                self._caps.append(cap)
                if controls is not None:
                    for warning in apply_controls(cap, controls, name):
                        self._say(warning, log)
            self._setup(timestamps)
            if controls is not None and controls.mode:
                self._report_modes(controls, log)
        except BaseException:
            self.close()
            raise

    def _say(self, line: str, log: Callable[[str], None] | None) -> None:
        """A warning or report line: to ``log``, and kept in ``warnings`` if it is a warning."""
        if line.startswith("warning:"):
            self.warnings.append(line)
        if log is not None:
            log(line)

    def _report_modes(self, controls: CameraControls, log: Callable[[str], None] | None) -> None:
        """Each camera's size (of its first image) and rate (as it reports it) against what was asked."""
        for cap, name in zip(self._caps, self.names, strict=True):
            rate = cap.get(cv2.CAP_PROP_FPS)
            fps = float(rate) if math.isfinite(rate) and rate > 0 else None
            self.modes.append((*self.image_size, fps))
            self._say(controls.mode_report(name, self.image_size, fps), log)

    def _setup(self, timestamps: PathLike | None) -> None:
        """Frame rate, length and timestamps of the sources; reads the first pair to learn the image size."""
        rates = [cap.get(cv2.CAP_PROP_FPS) for cap in self._caps]
        self._rates = [float(r) if math.isfinite(r) and r > 0 else None for r in rates]  # per file (positions)
        self.fps = self._rates[0]
        self._use_position = [not self.live, not self.live]  # a file's own position, until it gives a bad one
        self._position_prev = [-math.inf, -math.inf]
        self.frame_count = None
        self._timestamps: FloatArray | None = None
        self._timestamps_path: Path | None = None
        if not self.live:
            counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) for c in self._caps]
            if counts[0] > 0 and counts[1] > 0 and counts[0] != counts[1]:
                raise InputError(
                    f"the video files differ in length: {self.names[0]} has {counts[0]} frames, "
                    f"{self.names[1]} has {counts[1]}"
                )
            self.frame_count = counts[0] if counts[0] > 0 and counts[1] > 0 else None
            self._timestamps_path = self._find_timestamps(timestamps)
            if self._timestamps_path is not None:
                self._timestamps = load_camera_timestamps(self._timestamps_path)
                if self.frame_count is not None and len(self._timestamps) != self.frame_count:
                    raise InputError(
                        f"timestamps file {self._timestamps_path} has {len(self._timestamps)} rows but "
                        f"the videos have {self.frame_count} frames (fix or remove it)"
                    )
            elif self.fps is None:
                raise InputError(f"{self.names[0]} has no frame rate; give a timestamps file (frame,t)")
        elif timestamps != "auto":
            raise InputError("a timestamps file applies to video files only, not to cameras")
        # The first pair now: it proves both sources deliver and gives the true image size.
        self._t0: float | None = None
        first = self._next(first=True)
        assert first is not None  # _next(first=True) raises rather than return None
        self._pending: StereoFrame | None = first
        self.image_size = (first.left.shape[1], first.left.shape[0])
        if first.right.shape != first.left.shape:
            (hl, wl), (hr, wr) = first.left.shape[:2], first.right.shape[:2]
            raise InputError(
                f"left and right image sizes differ: {self.names[0]} is {wl}x{hl}, {self.names[1]} is {wr}x{hr}"
            )

    def _find_timestamps(self, timestamps: PathLike | None) -> Path | None:
        """The timestamps CSV of two video files, or None to use frame index / fps."""
        if timestamps is None:
            return None
        if isinstance(timestamps, str) and timestamps == "auto":
            left, right = self.specs
            if not (isinstance(left, Path) and isinstance(right, Path)):
                return None  # cameras: their clock is read live
            candidate = left.parent / TIMESTAMPS_NAME
            return candidate if left.parent.resolve() == right.parent.resolve() and candidate.is_file() else None
        if isinstance(timestamps, (str, Path)):
            if not Path(timestamps).is_file():
                raise InputError(f"timestamps file {timestamps} does not exist")
            return Path(timestamps)
        raise InputError(f"timestamps must be 'auto', a CSV path or None, got {timestamps!r}")

    def _stopped(self, failed: list[bool], why: str = "") -> CaptureError:
        """The error for a source that fails mid-stream (``failed``: per side)."""
        names = " and ".join(n for n, bad in zip(self.names, failed, strict=True) if bad)
        kind = "" if self.live else "video file "
        return CaptureError(f"{kind}{names} stopped delivering frames after {self.frames_read} frames{why}")

    def _next(self, first: bool = False) -> StereoFrame | None:
        """Grab both sources, then decode both: the next pair, None at the end of the files."""
        index = self.frames_read
        grabbed, grab_times = [], []
        for cap in self._caps:  # both grabs before any decoding, each camera's time right after its grab
            grabbed.append(cap.grab())
            grab_times.append(time.monotonic())
        now = grab_times[-1]
        if not all(grabbed):
            if self.live:
                if first:
                    raise CaptureError(
                        f"{' and '.join(n for n, g in zip(self.names, grabbed, strict=True) if not g)} "
                        "opened but delivered no frame"
                    )
                raise self._stopped([not g for g in grabbed])
            if any(grabbed):
                ended, going = (0, 1) if not grabbed[0] else (1, 0)
                raise InputError(
                    f"the video files differ in length: {self.names[ended]} ended after "
                    f"{index} frames, {self.names[going]} has more"
                )
            if first:
                raise InputError(f"no frame could be decoded from {self.names[0]}")
            return None
        images = [cap.retrieve() for cap in self._caps]
        if not all(ok for ok, _ in images):
            raise self._stopped([not ok for ok, _ in images], f" (frame {index} could not be decoded)")
        if self.live:
            if self._t0 is None:
                self._t0 = now
            t = now - self._t0
            t_left, t_right = grab_times[0] - self._t0, grab_times[1] - self._t0
        elif self._timestamps is not None:
            if index >= len(self._timestamps):
                raise InputError(
                    f"timestamps file {self._timestamps_path} has {len(self._timestamps)} rows "
                    "but the videos have more frames"
                )
            t, t_left, t_right = (float(v) for v in self._timestamps[index])
        else:
            assert self.fps is not None  # _setup refuses video files with neither timestamps nor a frame rate
            t = index / self.fps
            t_left, t_right = self._position(0, index), self._position(1, index)
        # OpenCV's stubs type a decoded frame as any numeric array; 8-bit BGR is checked by read().
        left: Image = images[0][1]  # type: ignore[assignment]
        right: Image = images[1][1]  # type: ignore[assignment]
        return StereoFrame(
            index,
            t,
            left,
            right,
            t_left=t_left,
            t_right=t_right,
            t_capture=grab_times[0],
            dropped_before=self._count_dropped(t_left, t_right),
        )

    def _position(self, side: int, index: int) -> float:
        """Where the frame just grabbed sits in its file [s]: its presentation time, else index / the file's fps.

        A file that once gives no usable position (none, or not after the
        previous frame's) is timed by index / fps from then on.
        """
        if self._use_position[side]:
            position = self._caps[side].get(cv2.CAP_PROP_POS_MSEC) / 1e3
            if math.isfinite(position) and position >= 0 and position > self._position_prev[side]:
                self._position_prev[side] = position
                return position
            self._use_position[side] = False
        rate = self._rates[side] or self.fps
        assert rate is not None  # _setup refuses video files with neither timestamps nor a frame rate
        return index / rate

    def read(self) -> StereoFrame | None:
        """The next frame; None at the end of the videos; CaptureError if a camera stops delivering."""
        if self.closed:
            raise ValueError("read from a closed VideoStereoSource")
        if self._ended:
            return None
        frame: StereoFrame | None
        if self._pending is not None:
            frame, self._pending = self._pending, None
            if not self.live:  # read when the source opened: a file's frame is "captured" when it is asked for
                frame = replace(frame, t_capture=time.monotonic())
        else:
            frame = self._next()
        if frame is None:
            self._ended = True
            return None
        self._check_pair(frame.index, frame.left, frame.right, self.names)
        self.frames_read += 1
        return frame

    def close(self) -> None:
        """Release both captures (idempotent)."""
        for cap in self._caps:
            cap.release()
        self._caps = []
        self.closed = True

    def __repr__(self) -> str:
        return (
            f"VideoStereoSource({self.names[0]!r}, {self.names[1]!r}, live={self.live}, "
            f"frame_count={self.frame_count}, fps={self.fps})"
        )
