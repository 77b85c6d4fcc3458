"""Stereo frames and the sources that yield them; frames in memory.

Every source yields :class:`StereoFrame` objects from ``read()`` (``None`` at
the end of the stream) and works with ``with`` and ``for``. Images are BGR
``uint8`` arrays ``(height, width, 3)``; ``image_size`` is ``(width, height)``
in pixels, OpenCV's order. Two cameras or two video files are
:class:`~handpin.io.camera_source.VideoStereoSource`; a recording that
:class:`~handpin.io.recording.StereoRecorder` made in ``DIR`` replays with
``VideoStereoSource("DIR/left.avi", "DIR/right.avi")`` (:func:`~handpin.io.recording.find_recording`
names its files, rig and registration included).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterable, Iterator, Sized
from dataclasses import KW_ONLY, dataclass, field
from typing import Any, Literal, TypeVar

import cv2
import numpy as np

from handpin.checks import is_positive
from handpin.exceptions import InputError
from handpin.types import Image

_S = TypeVar("_S", bound="StereoSource")

DROP_GAP = 1.5  # [nominal frame periods] a longer gap between two frames of a camera means frames were lost


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """One pair of images taken together.

    Attributes:
        index: frame number in the source, 0-based.
        t: timestamp [s] from the source's first frame (0 for cameras and video
            files). Cameras: a monotonic clock read when both frames have been
            grabbed. Video files: ``timestamps.csv`` next to the videos if there
            is one (as :class:`~handpin.io.recording.StereoRecorder` writes it),
            else frame index / frame rate -- so videos of variable frame rate
            should carry a timestamps file.
        left: BGR uint8 image, (height, width, 3).
        right: BGR uint8 image, (height, width, 3).
        t_left, t_right: each camera's own timestamp of its image [s], on the
            clock of ``t`` (default: ``t``). Cameras: the monotonic clock read
            right after that camera's grab (so on the first frame they are at or
            just before 0). Video files: the file's position (its presentation
            time, else index / its frame rate). Recordings: the ``t_left`` and
            ``t_right`` columns of ``timestamps.csv``.
        t_capture: ``time.monotonic()`` when the pair was grabbed or read (the
            start of the capture-to-output latency); default: when the frame was made.
        dropped_before: frames the source lost just before this one, from a gap of
            more than :data:`DROP_GAP` nominal frame periods in either camera's timestamps.
    """

    index: int
    t: float
    left: Image
    right: Image
    _: KW_ONLY
    t_left: float = math.nan  # NaN: t (set in __post_init__)
    t_right: float = math.nan
    t_capture: float = field(default_factory=time.monotonic)
    dropped_before: int = 0

    def __post_init__(self) -> None:
        if math.isnan(self.t_left):
            object.__setattr__(self, "t_left", self.t)
        if math.isnan(self.t_right):
            object.__setattr__(self, "t_right", self.t)


class StereoSource:
    """Base of the stereo sources.

    Attributes:
        live: True for cameras (no end; ``read`` may raise CaptureError).
        frame_count: number of frames, or None if unknown (cameras, iterators).
        fps: nominal frame rate [Hz], or None if the source does not say.
        image_size: (width, height) [px] of both images.
        frames_read: frames returned by ``read`` so far.
        dropped: frames lost so far, counted from the timestamps (see
            ``StereoFrame.dropped_before``); needs ``fps`` (the nominal frame period).
    """

    live = False
    frame_count: int | None = None
    fps: float | None = None
    image_size: tuple[int, int]
    frames_read = 0
    dropped = 0
    closed = False
    _t_prev_cams: tuple[float, float] | None = None

    def read(self) -> StereoFrame | None:
        """The next frame, or None at the end of the stream (and on every later call)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the cameras or files (idempotent)."""
        self.closed = True

    def __enter__(self: _S) -> _S:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    def __iter__(self) -> Iterator[StereoFrame]:
        while (frame := self.read()) is not None:
            yield frame

    def _count_dropped(self, t_left: float, t_right: float) -> int:
        """Frames lost before a frame with these camera timestamps: the larger of the two cameras' gaps.

        A gap of more than :data:`DROP_GAP` nominal periods (``1 / fps``) of a
        camera's timestamps counts as ``round(gap / period) - 1`` lost frames.
        Adds them to ``dropped``.
        """
        previous, self._t_prev_cams = self._t_prev_cams, (t_left, t_right)
        if previous is None or not self.fps:
            return 0
        period = 1.0 / self.fps
        lost = 0
        for now, before in zip((t_left, t_right), previous, strict=True):
            gap = now - before
            if gap > DROP_GAP * period:
                lost = max(lost, round(gap / period) - 1)
        self.dropped += lost
        return lost

    def _check_pair(self, index: int, left: object, right: object, names: tuple[str, str]) -> None:
        """Images are BGR uint8 of ``image_size``, or an InputError naming the frame and side."""
        width, height = self.image_size
        for name, image in zip(names, (left, right), strict=True):
            if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != (height, width, 3):
                got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
                raise InputError(
                    f"frame {index} of {name}: expected a BGR uint8 image of shape ({height}, {width}, 3), got {got}"
                )


@contextlib.contextmanager
def opencv_quiet() -> Iterator[None]:
    """Silence OpenCV's own log lines (while a capture or writer opens); the caller reports failures itself."""
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        log.setLogLevel(level)


class MemoryStereoSource(StereoSource):
    """Image pairs from a list or an iterator (tests, benchmarks, the synthetic scene).

    Args:
        frames: (left, right) BGR uint8 image pairs; a list or any iterable.
        fps: frame rate [Hz] for the timestamps index / fps when none are given.
        timestamps: optional t [s] per frame, increasing (a sequence or iterable).
    """

    def __init__(
        self, frames: Iterable[tuple[Image, Image]], fps: float = 30.0, timestamps: Iterable[float] | None = None
    ):
        if not is_positive(fps):
            raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
        self.fps = self._fps = float(fps)
        self.frame_count = len(frames) if isinstance(frames, Sized) else None
        if (
            timestamps is not None
            and isinstance(timestamps, Sized)
            and self.frame_count is not None
            and len(timestamps) != self.frame_count
        ):
            raise InputError(f"got {len(timestamps)} timestamps for {self.frame_count} frames")
        self._frames = iter(frames)
        self._times = None if timestamps is None else iter(timestamps)
        self._t_prev = -math.inf
        self._pending: object = next(self._frames, None)
        if self._pending is None:
            raise InputError("MemoryStereoSource needs at least one (left, right) image pair")
        left = self._pair(0, self._pending)[0]
        if not isinstance(left, np.ndarray) or left.ndim != 3:
            raise InputError(
                f"frame 0 of left: expected a BGR uint8 image (height, width, 3), got "
                f"{getattr(left, 'shape', type(left).__name__)}"
            )
        self.image_size = (left.shape[1], left.shape[0])

    @staticmethod
    def _pair(index: int, item: object) -> tuple[Any, Any]:
        """``item`` as (left, right), or an InputError naming the frame (the images are checked later)."""
        if not isinstance(item, (tuple, list)) or len(item) != 2:
            raise InputError(f"frame {index}: expected a (left, right) image pair, got {type(item).__name__}")
        return item[0], item[1]

    def read(self) -> StereoFrame | None:
        """The next pair as a frame, or None when the frames run out."""
        if self.closed:
            raise ValueError("read from a closed MemoryStereoSource")
        index = self.frames_read
        if self._pending is not None:
            item, self._pending = self._pending, None
        else:
            item = next(self._frames, None)
        if item is None:
            return None
        left, right = self._pair(index, item)
        self._check_pair(index, left, right, ("left", "right"))
        if self._times is None:
            t = index / self._fps
        else:
            given = next(self._times, None)
            if given is None or not math.isfinite(given) or not given > self._t_prev:
                raise InputError(
                    f"frame {index}: timestamps must be finite seconds, increasing, one per frame; "
                    f"got {given!r} after {self._t_prev!r}"
                )
            t = float(given)
        self._t_prev = t
        self.frames_read += 1
        return StereoFrame(index, t, left, right, dropped_before=self._count_dropped(t, t))

    def __repr__(self) -> str:
        return f"MemoryStereoSource(frame_count={self.frame_count}, fps={self.fps}, image_size={self.image_size})"
