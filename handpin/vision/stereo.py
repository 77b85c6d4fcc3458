"""A calibrated stereo pair: projection, triangulation and its checks.

Camera model and frames (OpenCV's): each camera has an intrinsic matrix ``K``
(pixels) and distortion coefficients ``D``; ``R, T`` map left-camera
coordinates to right-camera coordinates, ``p_r = R @ p_l + T`` (``T`` in
metres). The left camera frame is the stereo world frame: every 3-D point here
is ``(N, 3)`` metres in it. Image points are ``(N, 2)`` pixels, NaN rows for
points that were not seen; a NaN row in gives a NaN row out.

The rig file is OpenCV FileStorage YAML with the nodes ``image_width``,
``image_height`` (pixels), ``K1``, ``D1``, ``K2``, ``D2``, ``R`` and ``T``
(a 3x1 matrix, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from handpin.exceptions import CalibrationError, InputError
from handpin.opencv_yaml import YamlReader, write_yaml
from handpin.types import ArrayLike, BoolArray, FloatArray, PathLike

DISTORTION_LENGTHS = (4, 5, 8, 12, 14)  # the distortion models OpenCV knows
CAMERAS = ("left", "right")

# Undistortion is a fixed-point iteration whose OpenCV default stops early near the image corners of a
# strongly distorted lens; iterate to convergence (docs/vision.md).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)


@dataclass(frozen=True, eq=False)
class Triangulation:
    """The result of :meth:`StereoRig.triangulate_checked`, row i for point i.

    Attributes:
        points: (N, 3) metres, left-camera frame; NaN where not ``valid``.
        reprojection_px: (N,) the larger of the two cameras' distances between
            the observed pixel and the reprojected point (px); NaN if unseen,
            inf if the triangulated point is behind a camera.
        epipolar_px: (N,) the larger of the two distances between an
            undistorted point and the epipolar line of its partner (px);
            NaN if unseen.
        valid: (N,) seen in both cameras, in front of both cameras and within
            both thresholds.
    """

    points: FloatArray
    reprojection_px: FloatArray
    epipolar_px: FloatArray
    valid: BoolArray


@dataclass(frozen=True)
class _Derived:
    """What the per-frame calls of a :class:`StereoRig` need, computed once; per camera keyed by name."""

    P1: FloatArray
    P2: FloatArray
    E: FloatArray
    F: FloatArray
    rvec: dict[str, FloatArray]
    tvec: dict[str, FloatArray]
    K: dict[str, FloatArray]
    D: dict[str, FloatArray]


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Intrinsics and extrinsics of a calibrated camera pair.

    Attributes:
        image_size: (width, height) pixels both cameras were calibrated at.
        K1, K2: (3, 3) intrinsic matrices of the left and right camera (px).
        D1, D2: (k,) OpenCV distortion coefficients, k in 4, 5, 8, 12, 14.
        R: (3, 3) rotation, left-camera to right-camera coordinates.
        T: (3,) translation (m), ``p_right = R @ p_left + T``.

    The arrays may be given as any array-like; they are checked and stored as
    read-only float64 copies, so the matrices cached for triangulation can
    never go stale.
    """

    image_size: tuple[int, int]
    K1: FloatArray
    D1: FloatArray
    K2: FloatArray
    D2: FloatArray
    R: FloatArray
    T: FloatArray
    _cache: _Derived = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            size = tuple(self.image_size)
            ok = len(size) == 2 and all(float(v).is_integer() and v > 0 for v in size)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"image_size must be (width, height) positive pixels, got {self.image_size!r}")
        _set(self, "image_size", (int(size[0]), int(size[1])))
        for name in ("K1", "K2"):
            _set(self, name, _intrinsics(getattr(self, name), name))
        for name in ("D1", "D2"):
            _set(self, name, _distortion(getattr(self, name), name))
        _set(self, "R", _rotation(self.R))
        _set(self, "T", _vector3(self.T, "T"))
        _set(self, "_cache", self._build_cache())

    def _build_cache(self) -> _Derived:
        """Everything per-frame calls need, computed once."""
        P1 = self.K1 @ np.hstack([np.eye(3), np.zeros((3, 1))])
        P2 = self.K2 @ np.hstack([self.R, self.T.reshape(3, 1)])
        tx, ty, tz = self.T
        T_cross = np.array([[0.0, -tz, ty], [tz, 0.0, -tx], [-ty, tx, 0.0]])
        E = T_cross @ self.R
        F = np.linalg.inv(self.K2).T @ E @ np.linalg.inv(self.K1)
        rvec_right, _ = cv2.Rodrigues(self.R)
        return _Derived(
            P1=_frozen(P1),
            P2=_frozen(P2),
            E=_frozen(E),
            F=_frozen(F / np.linalg.norm(F)),
            rvec={"left": np.zeros(3), "right": np.asarray(rvec_right, np.float64).ravel()},
            tvec={"left": np.zeros(3), "right": self.T.copy()},
            K={"left": self.K1, "right": self.K2},
            D={"left": self.D1, "right": self.D2},
        )

    # ------------------------------------------------------------ properties
    @property
    def baseline(self) -> float:
        """Distance between the two optical centres (m)."""
        return float(np.linalg.norm(self.T))

    @property
    def centres(self) -> FloatArray:
        """(2, 3) [m] both optical centres in the left camera's frame (``p_right = R p_left + T`` is 0 there)."""
        return np.stack([np.zeros(3), -self.R.T @ np.ravel(self.T)])

    @property
    def P1(self) -> np.ndarray:
        """(3, 4) projection of left-frame points to undistorted left pixels."""
        return self._cache.P1

    @property
    def P2(self) -> np.ndarray:
        """(3, 4) projection of left-frame points to undistorted right pixels."""
        return self._cache.P2

    @property
    def E(self) -> np.ndarray:
        """(3, 3) essential matrix, ``x_r^T E x_l = 0`` on normalised coordinates."""
        return self._cache.E

    @property
    def F(self) -> np.ndarray:
        """(3, 3) fundamental matrix (unit Frobenius norm), ``u_r^T F u_l = 0`` on undistorted pixels."""
        return self._cache.F

    # ------------------------------------------------------------ files
    @classmethod
    def load(cls, path: PathLike) -> StereoRig:
        """Read a rig from OpenCV FileStorage YAML; :class:`CalibrationError` if malformed."""
        with YamlReader(Path(path), "stereo rig") as y:
            width = y.integer("image_width", "the image width in pixels, an integer")
            height = y.integer("image_height", "the image height in pixels, an integer")
            K = ((3, 3),)
            D = tuple(s for k in DISTORTION_LENGTHS for s in ((1, k), (k, 1)))
            V3 = ((3, 1), (1, 3))
            nodes = {
                "K1": y.matrix("K1", K, "a 3x3 matrix"),
                "D1": y.matrix("D1", D, "a 1xk matrix, k in 4, 5, 8, 12, 14"),
                "K2": y.matrix("K2", K, "a 3x3 matrix"),
                "D2": y.matrix("D2", D, "a 1xk matrix, k in 4, 5, 8, 12, 14"),
                "R": y.matrix("R", K, "a 3x3 rotation matrix"),
                "T": y.matrix("T", V3, "a 3x1 matrix in metres"),
            }
        try:
            return cls(image_size=(width, height), **nodes)
        except InputError as exc:
            raise CalibrationError(f"{Path(path)}: {exc}") from None

    def save(self, path: PathLike) -> None:
        """Write the rig as OpenCV FileStorage YAML (exact float64 round trip)."""
        write_yaml(
            Path(path),
            {
                "image_width": self.image_size[0],
                "image_height": self.image_size[1],
                "K1": self.K1,
                "D1": self.D1.reshape(1, -1),
                "K2": self.K2,
                "D2": self.D2.reshape(1, -1),
                "R": self.R,
                "T": self.T.reshape(3, 1),
            },
            "stereo rig",
        )

    # ------------------------------------------------------------ images
    def check_image_size(self, image: object, which: str) -> None:
        """Raise :class:`InputError` unless ``image`` (H x W [x C]) matches the rig's size."""
        _check_camera(which)
        shape = getattr(image, "shape", None)
        if shape is None or len(shape) not in (2, 3):
            raise InputError(
                f"{which} image must be an H x W or H x W x C array, got {type(image).__name__}"
                f"{'' if shape is None else f' of shape {shape}'}"
            )
        height, width = shape[:2]
        if (width, height) != self.image_size:
            w, h = self.image_size
            raise InputError(f"{which} image is {width}x{height} but the rig was calibrated at {w}x{h}")

    def scaled(self, image_size: tuple[int, int]) -> StereoRig:
        """This rig for images of ``(width, height)`` of the same aspect ratio: the sensor scaled, not cropped.

        K (focal lengths, principal point, pixel centres at integers as OpenCV's resize has them) scales with the
        image; D, R and T stay. InputError for another aspect ratio (the two scales' widths differ by over 1 px).
        """
        (w0, h0), (w, h) = self.image_size, (int(image_size[0]), int(image_size[1]))
        if w <= 0 or h <= 0 or abs(w0 * h - w * h0) > h0:
            raise InputError(f"a rig calibrated at {w0}x{h0} cannot be scaled to {w}x{h} (another aspect ratio)")
        sx, sy = w / w0, h / h0
        A = np.array([[sx, 0.0, 0.5 * (sx - 1.0)], [0.0, sy, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]])
        return StereoRig((w, h), A @ self.K1, self.D1, A @ self.K2, self.D2, self.R, self.T)

    # ------------------------------------------------------------ geometry
    def project(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Project (N, 3) left-frame points (m) into both images, with distortion: ``(uv_left, uv_right)`` [px].

        Each is (N, 2); a row is NaN where the point is NaN or not in front of that camera.
        """
        points = _points(points, 3, "points")
        return self._project(points, "left"), self._project(points, "right")

    def project_camera(self, points: ArrayLike, camera: str) -> FloatArray:
        """Project (N, 3) left-frame points (m) into one camera ("left" or "right"): (N, 2) px."""
        _check_camera(camera)
        return self._project(_points(points, 3, "points"), camera)

    def depth(self, points: FloatArray, camera: str) -> FloatArray:
        """(N,) [m] the depths of (N, 3) left-frame points along ``camera``'s optical axis ("left" or "right")."""
        return points[:, 2] if camera == "left" else points @ self.R[2] + self.T[2]

    def _project(self, points: FloatArray, camera: str) -> FloatArray:
        """(N, 2) distorted pixels of (N, 3) left-frame points in one camera; NaN where not in front of it."""
        c = self._cache
        depth = self.depth(points, camera)
        ok = depth > 0  # False for NaN rows too
        if ok.all():  # the usual case, without the copies in and out of the rows in front
            uv, _ = cv2.projectPoints(
                points.reshape(-1, 1, 3), c.rvec[camera], c.tvec[camera], c.K[camera], c.D[camera]
            )
            return uv.reshape(-1, 2)  # type: ignore[return-value]  # float64 points in, float64 out
        out = np.full((len(points), 2), np.nan)
        if ok.any():
            uv, _ = cv2.projectPoints(
                points[ok].reshape(-1, 1, 3), c.rvec[camera], c.tvec[camera], c.K[camera], c.D[camera]
            )
            out[ok] = uv.reshape(-1, 2)
        return out

    def undistort(self, uv: ArrayLike, camera: str) -> FloatArray:
        """Observed (N, 2) pixels of one camera -> ideal (distortion-free) pixels, NaN preserved."""
        _check_camera(camera)
        observed = _points(uv, 2, f"uv_{camera}")
        out = np.full_like(observed, np.nan)
        ok = np.isfinite(observed).all(axis=1)
        if ok.any():
            out[ok] = self._undistort(observed[ok], camera)
        return out

    def _undistort(self, uv: FloatArray, camera: str) -> FloatArray:
        """Undistort (N, 2) finite observed pixels of one camera (no checks)."""
        K = self._cache.K[camera]
        ideal = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, self._cache.D[camera], None, None, K, _UNDISTORT_CRITERIA)
        return ideal.reshape(-1, 2)  # type: ignore[return-value]  # float64 points in, float64 out

    def triangulate(self, uv_left: ArrayLike, uv_right: ArrayLike) -> FloatArray:
        """Triangulate matching observed pixels into (N, 3) left-frame points (m).

        ``uv_left`` and ``uv_right`` are (N, 2) observed (distorted) pixels, row i of each the same point; they
        are undistorted, then triangulated linearly (DLT). A row NaN in either camera gives a NaN row. No check
        is made that the pair is consistent: see :meth:`triangulate_checked`.
        """
        uv_l, uv_r, ok = self._pair(uv_left, uv_right)
        out = np.full((len(ok), 3), np.nan)
        if ok.any():
            ideal_l = self._undistort(uv_l[ok], "left")
            ideal_r = self._undistort(uv_r[ok], "right")
            out[ok] = self._dlt(ideal_l, ideal_r)
        return out

    def triangulate_checked(
        self, uv_left: ArrayLike, uv_right: ArrayLike, *, max_reprojection_px: float = 3.0, max_epipolar_px: float = 4.0
    ) -> Triangulation:
        """Triangulate like :meth:`triangulate` and reject inconsistent pairs.

        A point is valid if it is seen in both cameras, lies in front of both,
        its epipolar distance (undistorted pixels) is at most
        ``max_epipolar_px`` and its reprojection error (observed pixels) is at
        most ``max_reprojection_px``. Invalid points are NaN in ``points``; the
        diagnostics are kept for every point seen in both cameras.
        """
        for name, value in (("max_reprojection_px", max_reprojection_px), ("max_epipolar_px", max_epipolar_px)):
            if not value > 0:
                raise InputError(f"{name} must be a positive number of pixels, got {value!r}")
        uv_l, uv_r, ok = self._pair(uv_left, uv_right)
        if ok.all():  # the usual case, without the copies in and out of the seen rows
            xyz, reprojection, epipolar, valid = self._check_pairs(uv_l, uv_r, max_reprojection_px, max_epipolar_px)
            return Triangulation(np.where(valid[:, None], xyz, np.nan), reprojection, epipolar, valid)
        n = len(ok)
        points = np.full((n, 3), np.nan)
        reprojection = np.full(n, np.nan)
        epipolar = np.full(n, np.nan)
        valid = np.zeros(n, dtype=bool)
        if ok.any():
            xyz, reprojection[ok], epipolar[ok], good = self._check_pairs(
                uv_l[ok], uv_r[ok], max_reprojection_px, max_epipolar_px
            )
            valid[ok] = good
            points[np.flatnonzero(ok)[good]] = xyz[good]
        return Triangulation(points, reprojection, epipolar, valid)

    def _check_pairs(
        self, uv_l: FloatArray, uv_r: FloatArray, max_reprojection_px: float, max_epipolar_px: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """(points, reprojection, epipolar, valid) of (N, 2) finite pixel pairs, as :meth:`triangulate_checked`.

        ``points`` are not yet NaN where not valid.
        """
        ideal_l = self._undistort(uv_l, "left")
        ideal_r = self._undistort(uv_r, "right")
        xyz = self._dlt(ideal_l, ideal_r)
        epipolar = self._epipolar_distance(ideal_l, ideal_r)
        reproj_l = np.linalg.norm(self._project(xyz, "left") - uv_l, axis=1)
        reproj_r = np.linalg.norm(self._project(xyz, "right") - uv_r, axis=1)
        in_front = np.isfinite(reproj_l) & np.isfinite(reproj_r)  # _project gives NaN behind a camera
        reprojection = np.where(in_front, np.fmax(reproj_l, reproj_r), np.inf)
        valid = in_front & (reprojection <= max_reprojection_px) & (epipolar <= max_epipolar_px)
        return xyz, reprojection, epipolar, valid

    def _pair(self, uv_left: ArrayLike, uv_right: ArrayLike) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Both cameras' (N, 2) pixels, checked, and the (N,) mask of rows seen in both."""
        uv_l = _points(uv_left, 2, "uv_left")
        uv_r = _points(uv_right, 2, "uv_right")
        if len(uv_l) != len(uv_r):
            raise InputError(f"uv_left and uv_right must have the same number of rows, got {len(uv_l)} and {len(uv_r)}")
        ok = np.isfinite(uv_l).all(axis=1) & np.isfinite(uv_r).all(axis=1)
        return uv_l, uv_r, ok  # type: ignore[return-value]  # (N,) from (N, 2); the stub allows a scalar

    def _dlt(self, ideal_l: FloatArray, ideal_r: FloatArray) -> FloatArray:
        """Linear (DLT) triangulation of undistorted pixel pairs: (N, 3) m, left-camera frame."""
        homogeneous = cv2.triangulatePoints(self.P1, self.P2, ideal_l.T, ideal_r.T)
        return (homogeneous[:3] / homogeneous[3]).T

    def _epipolar_distance(self, ideal_l: FloatArray, ideal_r: FloatArray) -> FloatArray:
        """(N,) the larger of each pair's two point-to-epipolar-line distances (undistorted px)."""
        hl, hr = np.ones((len(ideal_l), 3)), np.ones((len(ideal_r), 3))  # homogeneous
        hl[:, :2], hr[:, :2] = ideal_l, ideal_r
        lines_r = hl @ self.F.T  # epipolar lines in the right image, one per row
        lines_l = hr @ self.F  # and in the left image
        algebraic = np.abs(np.sum(hr * lines_r, axis=1))
        d_r = algebraic / np.hypot(lines_r[:, 0], lines_r[:, 1])
        d_l = algebraic / np.hypot(lines_l[:, 0], lines_l[:, 1])
        return np.fmax(d_l, d_r)


# ---------------------------------------------------------------- validation
def _set(obj: object, name: str, value: object) -> None:
    """Set a field of a frozen dataclass while it is built."""
    object.__setattr__(obj, name, value)


def _frozen(array: ArrayLike) -> FloatArray:
    """A read-only float64 copy."""
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


def _points(points: ArrayLike, dim: int, name: str) -> FloatArray:
    """``points`` as an (N, dim) float64 array, or :class:`InputError`."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != dim:
        unit = "pixels" if dim == 2 else "metres"
        raise InputError(f"{name} must be (N, {dim}) {unit}, got {_shape(array)}")
    return array


def _shape(array: np.ndarray) -> str:
    """The shape as Python prints it: ``(3,)``, ``(3, 3)``."""
    return "(" + ", ".join(str(s) for s in array.shape) + (",)" if array.ndim == 1 else ")")


def _intrinsics(K: ArrayLike, name: str) -> FloatArray:
    """A checked, frozen 3x3 intrinsic matrix."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InputError(f"{name} must be a finite 3x3 intrinsic matrix, got shape {_shape(K)}")
    if not (K[0, 0] > 0 and K[1, 1] > 0) or np.any(K[2] != (0.0, 0.0, 1.0)) or K[1, 0] != 0:
        raise InputError(f"{name} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}")
    return _frozen(K)


def _distortion(D: ArrayLike, name: str) -> FloatArray:
    """Checked, frozen distortion coefficients as a (k,) vector."""
    D = np.asarray(D, dtype=np.float64)
    if D.ndim == 2 and 1 in D.shape:
        D = D.ravel()
    if D.ndim != 1 or len(D) not in DISTORTION_LENGTHS or not np.all(np.isfinite(D)):
        raise InputError(
            f"{name} must be k finite distortion coefficients, k in "
            f"{', '.join(map(str, DISTORTION_LENGTHS))}, got shape {_shape(D)}"
        )
    return _frozen(D)


def _rotation(R: ArrayLike) -> FloatArray:
    """A checked, frozen 3x3 rotation matrix."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"R must be a finite 3x3 rotation matrix, got shape {_shape(R)}")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise InputError("R must be a rotation matrix (orthonormal, det +1)")
    return _frozen(R)


def _vector3(v: ArrayLike, name: str) -> FloatArray:
    """A checked, frozen non-zero (3,) translation."""
    v = np.asarray(v, dtype=np.float64)
    if v.size != 3 or (v.ndim == 2 and 1 not in v.shape) or v.ndim > 2 or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be 3 finite numbers (m), got shape {_shape(v)}")
    v = v.ravel()
    if not np.linalg.norm(v) > 0:
        raise InputError(f"{name} must be a non-zero translation (m): the cameras cannot share a centre")
    return _frozen(v)


def _check_camera(camera: str) -> None:
    """InputError unless ``camera`` is "left" or "right"."""
    if camera not in CAMERAS:
        raise InputError(f"camera must be 'left' or 'right', got {camera!r}")
