"""Stereo calibration from chessboard image pairs (OpenCV's method), producing a :class:`StereoRig`.

Each pair is searched for the board's inner corners, each camera is calibrated on its own, then the cameras'
relative pose is fitted with the intrinsics held fixed; pairs whose pose disagrees with the others are
rejected and reported. A board is ``cols x rows`` *inner* corners, its square in metres, so the rig's ``T`` is
in metres. How to take the pictures is in ``docs/vision.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable, Sequence

import cv2
import numpy as np
import numpy.typing as npt

from handpin.checks import is_positive
from handpin.exceptions import CalibrationError, InputError
from handpin.types import BoolArray, FloatArray, Image
from handpin.vision.stereo import StereoRig

if TYPE_CHECKING:
    from cv2.typing import MatLike

MIN_PAIRS = 3
MAX_POSE_DISAGREEMENT_DEG = 5.0  # relative rotation of one pair vs the consensus
_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
_STEREO_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-7)
Corners = list[npt.NDArray[np.float32]]  # per pair: (cols*rows, 1, 2) float32 px


@dataclass(frozen=True)
class Chessboard:
    """A planar chessboard target.

    Attributes:
        cols: inner corners along a row (the board's x axis).
        rows: inner corners along a column (the board's y axis).
        square: side of one square (m).
    """

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        if not (isinstance(self.cols, int) and isinstance(self.rows, int) and self.cols >= 2 and self.rows >= 2):
            raise InputError(f"a chessboard needs at least 2x2 inner corners, got {self.cols}x{self.rows}")
        if not is_positive(self.square):
            raise InputError(f"the chessboard square must be a positive size in metres, got {self.square!r}")

    @classmethod
    def parse(cls, spec: str, square: float) -> Chessboard:
        """``"9x6"`` (inner corners, COLSxROWS) and a square size in metres."""
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", spec)
        if match is None:
            raise InputError(f"board must be COLSxROWS inner corners, e.g. 9x6, got {spec!r}")
        return cls(int(match.group(1)), int(match.group(2)), float(square))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows), as OpenCV's ``patternSize``."""
        return (self.cols, self.rows)

    def object_points(self) -> npt.NDArray[np.float32]:
        """(cols*rows, 1, 3) float32 corner positions (m) in the board frame, OpenCV's order (row by row)."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        xyz = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.square
        return xyz.astype(np.float32).reshape(-1, 1, 3)


def find_corners(image: Image, board: Chessboard) -> npt.NDArray[np.float32] | None:
    """The board's inner corners in ``image`` (BGR or grey), (cols*rows, 1, 2) float32 px, or None."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found, corners = cv2.findChessboardCorners(grey, board.pattern_size, None, _FIND_FLAGS)
    if not found:
        return None
    # Search window: under half the smallest corner spacing, so it never reaches a neighbour.
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(), np.linalg.norm(np.diff(grid, axis=1), axis=2).min()
    )
    half = int(np.clip(spacing * 0.4, 2, 11))
    return np.asarray(cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA), np.float32)


@dataclass
class CalibrationReport:
    """What :func:`calibrate_stereo` used and how well it fitted.

    Attributes:
        used: labels of the pairs used.
        rejected: (label, reason) of each pair left out.
        rms_left, rms_right: per-camera RMS reprojection error (px).
        rms_stereo: RMS reprojection error of the stereo fit (px).
        baseline: distance between the optical centres (m).
        image_size: (width, height) px.
        pair_rms: per used pair, its RMS error in the stereo fit (px).
    """

    used: list[str] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    rms_left: float = float("nan")
    rms_right: float = float("nan")
    rms_stereo: float = float("nan")
    baseline: float = float("nan")
    image_size: tuple[int, int] = (0, 0)
    pair_rms: list[float] = field(default_factory=list)

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [f"pairs used: {len(self.used)}, rejected: {len(self.rejected)}"]
        lines += [f"  rejected {label}: {reason}" for label, reason in self.rejected]
        lines += [
            f"image size: {self.image_size[0]}x{self.image_size[1]} px",
            f"RMS reprojection error: left {self.rms_left:.3f} px, right {self.rms_right:.3f} px, "
            f"stereo {self.rms_stereo:.3f} px",
            f"baseline: {self.baseline * 1000:.1f} mm",
        ]
        return "\n".join(lines)


def calibrate_stereo(
    pairs: Iterable[tuple[Image, Image]],
    board: Chessboard,
    *,
    labels: Sequence[str] | None = None,
    min_pairs: int = MIN_PAIRS,
    fix_k3: bool = True,
) -> tuple[StereoRig, CalibrationReport]:
    """Calibrate a stereo rig from chessboard image pairs.

    Args:
        pairs: (left, right) images (BGR or grey arrays), taken at the same
            instant; may be a generator, images are not kept.
        board: the chessboard, its square in metres.
        labels: a name per pair for the report (default ``pair 0``, ...).
        min_pairs: fewest pairs with the board found in both images.
        fix_k3: hold the 6th-order radial coefficient at 0 (a common guard
            against over-fitting ordinary lenses with few views).

    Returns:
        The rig (``T`` in metres, left camera = world) and a report.

    Raises:
        CalibrationError: images of different sizes, the board found in fewer
            than ``min_pairs`` pairs, or a fit that fails.
    """
    report = CalibrationReport()
    corners_l, corners_r, size = _collect_corners(pairs, board, labels, report)
    _require_pairs(report, board, min_pairs)

    objects = [board.object_points()] * len(corners_l)
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    report.rms_left, K1, D1, rvecs_l = _calibrate_camera(objects, corners_l, size, flags, "left")
    report.rms_right, K2, D2, rvecs_r = _calibrate_camera(objects, corners_r, size, flags, "right")

    keep = _consistent_pairs(rvecs_l, rvecs_r)
    report.rejected += [
        (
            label,
            f"camera pose disagrees with the other pairs by more than "
            f"{MAX_POSE_DISAGREEMENT_DEG:g} degrees (corner order flipped, "
            "or the board moved between the two shots?)",
        )
        for label, ok in zip(report.used, keep, strict=True)
        if not ok
    ]
    kept = np.flatnonzero(keep).tolist()
    report.used = [report.used[i] for i in kept]
    corners_l, corners_r, objects = ([items[i] for i in kept] for items in (corners_l, corners_r, objects))
    _require_pairs(report, board, min_pairs)

    rig = _fit_pose(objects, corners_l, corners_r, (K1, D1, K2, D2), size, report)
    report.baseline = rig.baseline
    return rig, report


def _collect_corners(
    pairs: Iterable[tuple[Image, Image]], board: Chessboard, labels: Sequence[str] | None, report: CalibrationReport
) -> tuple[Corners, Corners, tuple[int, int]]:
    """The board's corners in both images of every pair that shows it, and the image size.

    Fills ``report``'s ``used``, ``rejected`` (a pair without the board in both images) and ``image_size``.
    """
    corners_l: Corners = []
    corners_r: Corners = []
    size: tuple[int, int] | None = None
    for index, (left, right) in enumerate(pairs):
        if labels is not None and index >= len(labels):
            raise InputError(f"got more image pairs than labels ({len(labels)})")
        label = labels[index] if labels is not None else f"pair {index}"
        for which, image in (("left", left), ("right", right)):
            h, w = image.shape[:2]
            if size is None:
                size = (w, h)
            elif (w, h) != size:
                raise CalibrationError(
                    f"{label}: {which} image is {w}x{h} but earlier images are "
                    f"{size[0]}x{size[1]}; all images must have the same size"
                )
        found_l, found_r = find_corners(left, board), find_corners(right, board)
        if found_l is None or found_r is None:
            where = (
                "either image"
                if found_l is None and found_r is None
                else "the left image"
                if found_l is None
                else "the right image"
            )
            report.rejected.append((label, f"no {board.cols}x{board.rows} board found in {where}"))
            continue
        report.used.append(label)
        corners_l.append(found_l)
        corners_r.append(found_r)
    if size is None:
        raise CalibrationError("no image pairs to calibrate from")
    report.image_size = size
    return corners_l, corners_r, size


def _calibrate_camera(
    objects: Sequence[npt.NDArray[np.float32]],
    corners: Sequence[npt.NDArray[np.float32]],
    size: tuple[int, int],
    flags: int,
    which: str,
) -> tuple[float, FloatArray, FloatArray, Sequence[MatLike]]:
    """(RMS reprojection error [px], K, D as a vector, rotation vector of the board per view) of one camera."""
    try:
        rms, K, D, rvecs, _ = cv2.calibrateCamera(objects, corners, size, None, None, flags=flags)
    except cv2.error as exc:
        raise CalibrationError(f"{which} camera calibration failed: {' '.join(str(exc).split())}") from None
    return float(rms), np.asarray(K, np.float64), np.asarray(D, np.float64).ravel(), rvecs


def _fit_pose(
    objects: Sequence[npt.NDArray[np.float32]],
    corners_l: Corners,
    corners_r: Corners,
    intrinsics: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    size: tuple[int, int],
    report: CalibrationReport,
) -> StereoRig:
    """The rig of the cameras' relative pose fitted to the pairs, the intrinsics ``(K1, D1, K2, D2)`` held fixed.

    Fills ``report``'s ``rms_stereo`` and ``pair_rms``.
    """
    K1, D1, K2, D2 = intrinsics
    try:
        # CALIB_FIX_INTRINSIC: the intrinsics come back as they went in; R, T are fitted
        rms, K1_out, D1_out, K2_out, D2_out, R, T, _, _, per_view = cv2.stereoCalibrate(
            objects,
            corners_l,
            corners_r,
            K1,
            D1,
            K2,
            D2,
            size,
            np.eye(3),
            np.zeros((3, 1)),
            perViewErrors=None,
            flags=cv2.CALIB_FIX_INTRINSIC,
            criteria=_STEREO_CRITERIA,
        )
    except cv2.error as exc:
        raise CalibrationError(f"stereo calibration failed: {' '.join(str(exc).split())}") from None
    report.rms_stereo = float(rms)
    report.pair_rms = [float(np.sqrt(np.mean(np.square(e)))) for e in np.asarray(per_view).reshape(len(objects), -1)]
    K1, D1, K2, D2 = (np.asarray(m, np.float64) for m in (K1_out, D1_out, K2_out, D2_out))
    return StereoRig(size, K1, D1, K2, D2, np.asarray(R, np.float64), np.asarray(T, np.float64))


def _require_pairs(report: CalibrationReport, board: Chessboard, min_pairs: int) -> None:
    """CalibrationError unless at least ``min_pairs`` pairs are still used."""
    if len(report.used) < min_pairs:
        total = len(report.used) + len(report.rejected)
        raise CalibrationError(
            f"the {board.cols}x{board.rows} chessboard was usable in {len(report.used)} of {total} image pairs; "
            f"at least {min_pairs} are needed (is --board the number of inner corners, COLSxROWS?)"
        )


def _consistent_pairs(rvecs_l: Sequence[MatLike], rvecs_r: Sequence[MatLike]) -> BoolArray:
    """Mask of pairs whose right-from-left rotation agrees with the consensus.

    The consensus is the pair's rotation closest, in total angle, to all the
    others (a medoid: robust without averaging rotations).
    """
    relative = [
        cv2.Rodrigues(right)[0] @ cv2.Rodrigues(left)[0].T for left, right in zip(rvecs_l, rvecs_r, strict=True)
    ]
    n = len(relative)
    angle = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1, n):
            cos = (np.trace(relative[a].T @ relative[b]) - 1.0) / 2.0
            angle[a, b] = angle[b, a] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    medoid = int(np.argmin(angle.sum(axis=1)))
    return angle[medoid] <= MAX_POSE_DISAGREEMENT_DEG
