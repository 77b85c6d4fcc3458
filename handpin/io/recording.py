"""Recording both camera streams for replay: ``DIR/left.avi``, ``DIR/right.avi``, ``DIR/timestamps.csv``.

A recording carries what replaying it needs: ``DIR/rig.yaml``, the stereo
calibration the videos were taken with, and ``DIR/registration.yaml`` once the
hand was registered. ``track.py --cams DIR`` replays it (:func:`find_recording`);
``VideoStereoSource("DIR/left.avi", "DIR/right.avi")`` (:mod:`handpin.io.camera_source`)
reads the videos and picks up the timestamps file next to them (:func:`load_camera_timestamps`).
The default codec, HuffYUV, is lossless, so marker colours replay exactly.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Literal

import cv2
import numpy as np

from handpin.checks import is_positive
from handpin.exceptions import InputError
from handpin.io.capture import StereoFrame, opencv_quiet
from handpin.types import FloatArray, PathLike

if TYPE_CHECKING:
    from handpin.registration.similarity import Registration
    from handpin.vision.stereo import StereoRig

LEFT_NAME, RIGHT_NAME = "left.avi", "right.avi"
TIMESTAMPS_NAME = "timestamps.csv"
TIMESTAMP_COLUMNS = ("frame", "t", "t_left", "t_right")  # timestamps.csv; older files have only frame,t
RIG_NAME = "rig.yaml"
REGISTRATION_NAME = "registration.yaml"

# fourcc -> what it is. All three write and read back with OpenCV's FFmpeg backend.
CODECS = {
    "HFYU": "HuffYUV, lossless, fast enough for live recording",
    "FFV1": "FFV1, lossless, smaller than HuffYUV but much slower to write (too slow for live recording)",
    "MJPG": "Motion JPEG, lossy: chroma subsampling changes the colours at marker edges; far smaller files",
}


@dataclass(frozen=True)
class RecordingFolder:
    """The files of a recording folder; ``rig`` and ``registration`` are None when the folder has none."""

    directory: Path
    left: Path
    right: Path
    rig: Path | None
    registration: Path | None


def find_recording(directory: PathLike) -> RecordingFolder:
    """The files of the recording in ``directory``, or an InputError naming what is missing."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(
            f"recording folder {directory} does not exist"
            if not directory.exists()
            else f"{directory} is not a recording folder"
        )
    missing = [name for name in (LEFT_NAME, RIGHT_NAME) if not (directory / name).is_file()]
    if missing:
        raise InputError(
            f"{directory} is not a recording folder: it has no {' and no '.join(missing)} "
            "(track.py --record DIR writes left.avi, right.avi, timestamps.csv and rig.yaml)"
        )

    def optional(name: str) -> Path | None:
        path = directory / name
        return path if path.is_file() else None

    return RecordingFolder(
        directory, directory / LEFT_NAME, directory / RIGHT_NAME, optional(RIG_NAME), optional(REGISTRATION_NAME)
    )


def load_timestamps(path: PathLike) -> FloatArray:
    """The ``t`` column [s] of a timestamps CSV (see :func:`load_camera_timestamps`)."""
    return load_camera_timestamps(path)[:, 0]


def load_camera_timestamps(path: PathLike) -> FloatArray:
    """(N, 3) ``t, t_left, t_right`` [s] of a timestamps CSV.

    The header is ``frame,t,t_left,t_right`` (frames 0, 1, ...; t increasing;
    each camera's own timestamps finite), or ``frame,t`` in files written
    before the cameras had their own: then both cameras' columns are ``t``.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise InputError(f"cannot read timestamps file {path}: {exc.strerror or exc}") from None
    header = [c.strip() for c in rows[0]] if rows else []
    if header not in (list(TIMESTAMP_COLUMNS), list(TIMESTAMP_COLUMNS[:2])):
        raise InputError(
            f"timestamps file {path}: expected the header '{','.join(TIMESTAMP_COLUMNS)}' "
            f"(or 'frame,t'), got {rows[0] if rows else 'nothing'}"
        )
    columns = ",".join(header)
    times: list[tuple[float, float, float]] = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != len(header):
                raise ValueError
            frame, t = int(row[0]), float(row[1])
            t_left, t_right = (float(row[2]), float(row[3])) if len(header) == 4 else (t, t)
        except ValueError:
            raise InputError(f"timestamps file {path}:{line}: expected '{columns}' numbers, got {row}") from None
        if frame != len(times):
            raise InputError(f"timestamps file {path}:{line}: expected frame {len(times)}, got {frame}")
        if not math.isfinite(t) or (times and not t > times[-1][0]):
            raise InputError(f"timestamps file {path}:{line}: t must be finite seconds, increasing; got {t}")
        if not (math.isfinite(t_left) and math.isfinite(t_right)):
            raise InputError(
                f"timestamps file {path}:{line}: t_left and t_right must be finite seconds, got {t_left} and {t_right}"
            )
        times.append((t, t_left, t_right))
    return np.array(times, dtype=np.float64).reshape(-1, 3)


def _checked_settings(fps: float, image_size: tuple[int, int], codec: str) -> tuple[int, int]:
    """``StereoRecorder``'s (width, height) [px]; an InputError for a bad fps, image size or codec."""
    if not is_positive(fps):
        raise InputError(f"recording fps must be a positive number of frames per second, got {fps!r}")
    try:
        width, height = (int(v) for v in image_size)
        ok = width > 0 and height > 0 and tuple(image_size) == (width, height)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"recording image_size must be (width, height) positive pixels, got {image_size!r}")
    if codec not in CODECS:
        raise InputError(f"recording codec must be one of {', '.join(CODECS)}, got {codec!r}")
    return width, height


class StereoRecorder:
    """Writes stereo frames to ``DIR/left.avi``, ``DIR/right.avi`` and ``DIR/timestamps.csv``.

    ``timestamps.csv`` has the header ``frame,t,t_left,t_right``: the frame's
    position in the videos (0, 1, ...), its source timestamp and each camera's
    own (``StereoFrame.t_left``, ``t_right``) [s, 1 us resolution]. It is
    flushed every frame; the videos are complete once :meth:`close` has run
    (use ``with``), which is what replaying needs. The rig, when given, is
    written to ``DIR/rig.yaml`` at once; :meth:`save_registration` adds
    ``DIR/registration.yaml``.

    Args:
        directory: created if missing (with parents).
        fps: frame rate written into the videos [Hz] (replay uses timestamps.csv).
        image_size: (width, height) [px] of both images.
        codec: a key of :data:`CODECS`; the default HuffYUV is lossless.
        overwrite: replace a recording already in ``directory`` (else an InputError).
        rig: the stereo calibration of the cameras recorded, or None.
    """

    def __init__(
        self,
        directory: PathLike,
        fps: float,
        image_size: tuple[int, int],
        codec: str = "HFYU",
        overwrite: bool = False,
        rig: StereoRig | None = None,
    ):
        width, height = _checked_settings(fps, image_size, codec)
        self.directory = Path(directory)
        self.fps = float(fps)
        self.image_size = (width, height)
        self.codec = codec
        self.frames_written = 0
        self.closed = False
        self._last_stamp: str | None = None
        self.paths = (self.directory / LEFT_NAME, self.directory / RIGHT_NAME, self.directory / TIMESTAMPS_NAME)
        self.rig_path = self.directory / RIG_NAME
        self.registration_path = self.directory / REGISTRATION_NAME
        self._writers: list[cv2.VideoWriter] = []
        self._csv: IO[str] | None = None
        self._prepare_directory(overwrite, rig)
        self._open_files()

    def _prepare_directory(self, overwrite: bool, rig: StereoRig | None) -> None:
        """Create the directory, refuse (or, with ``overwrite``, replace) a recording in it, write the rig."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create recording directory {self.directory}: {exc.strerror or exc}") from None
        existing = [p.name for p in (*self.paths, self.rig_path, self.registration_path) if p.exists()]
        if existing and not overwrite:
            raise InputError(
                f"recording directory {self.directory} already holds {', '.join(existing)}; choose another directory"
            )
        try:  # a registration left by an earlier recording would not belong to this one
            self.registration_path.unlink(missing_ok=True)
            if rig is not None:
                rig.save(self.rig_path)
            else:
                self.rig_path.unlink(missing_ok=True)
        except OSError as exc:
            raise InputError(f"cannot write {self.rig_path}: {exc.strerror or exc}") from None

    def _open_files(self) -> None:
        """Open both video writers and the timestamps file (its header written); all closed again on failure."""
        try:
            fourcc = cv2.VideoWriter_fourcc(*self.codec)  # type: ignore[attr-defined]  # missing from OpenCV's stubs
            for path in self.paths[:2]:
                with opencv_quiet():
                    writer = cv2.VideoWriter(str(path), fourcc, self.fps, self.image_size, True)
                if not writer.isOpened():
                    raise InputError(f"cannot write video file {path} with codec {self.codec}")
                self._writers.append(writer)
            self._csv = csv_file = open(self.paths[2], "w", encoding="utf-8", newline="")
            csv_file.write(",".join(TIMESTAMP_COLUMNS) + "\n")
            csv_file.flush()
        except OSError as exc:
            self.close()
            raise InputError(f"cannot write {self.paths[2]}: {exc.strerror or exc}") from None
        except BaseException:
            self.close()
            raise

    def write(self, frame: StereoFrame) -> None:
        """Append one stereo frame (images of ``image_size``, t after the previous frame's)."""
        if self.closed:
            raise ValueError("write to a closed StereoRecorder")
        width, height = self.image_size
        for name, image in (("left", frame.left), ("right", frame.right)):
            if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != (height, width, 3):
                got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
                raise InputError(
                    f"recording {self.directory}: frame {frame.index} {name} image must be "
                    f"BGR uint8 ({height}, {width}, 3), got {got}"
                )
        stamp = f"{frame.t:.6f}"
        if not math.isfinite(frame.t) or (self._last_stamp is not None and not float(stamp) > float(self._last_stamp)):
            raise InputError(
                f"recording {self.directory}: frame {frame.index} has t={frame.t!r} s, which does not "
                f"follow the previous frame's {self._last_stamp} s (timestamps must increase by >= 1 us)"
            )
        if not (math.isfinite(frame.t_left) and math.isfinite(frame.t_right)):
            raise InputError(
                f"recording {self.directory}: frame {frame.index} has camera timestamps "
                f"{frame.t_left!r} and {frame.t_right!r} s; they must be finite"
            )
        cameras = f"{frame.t_left:.6f},{frame.t_right:.6f}"
        for writer, image in zip(self._writers, (frame.left, frame.right), strict=True):
            writer.write(image)
        self._last_stamp = stamp
        assert self._csv is not None  # open from __init__ until close()
        try:
            self._csv.write(f"{self.frames_written},{stamp},{cameras}\n")
            self._csv.flush()
        except OSError as exc:
            raise InputError(f"cannot write {self.paths[2]}: {exc.strerror or exc}") from None
        self.frames_written += 1

    def save_registration(self, registration: Registration) -> None:
        """Write ``DIR/registration.yaml``: the camera -> model registration of the hand recorded."""
        try:
            registration.save(self.registration_path)
        except OSError as exc:
            raise InputError(f"cannot write {self.registration_path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        """Finish both videos and the timestamps file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        for writer in self._writers:
            writer.release()
        if self._csv is not None:
            self._csv.close()

    def __enter__(self) -> StereoRecorder:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    def __repr__(self) -> str:
        return f"StereoRecorder({str(self.directory)!r}, codec={self.codec!r}, frames_written={self.frames_written})"
