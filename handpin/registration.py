"""Camera frame -> model frame: the similarity ``mMc`` of the paper's section 3.3.

``p_model = s * R @ p_cam + t``, fitted once (Umeyama's closed form) to the
six markers of a neutral-pose hold against the model's markers at q = 0.
:func:`estimate_registration` fits the scale too (the paper);
:func:`fit_hand_length` keeps ``s = 1`` and fits the model's size instead
(recommended: residuals stay in true millimetres). See ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from handpin.exceptions import CalibrationError, InputError
from handpin.io.opencv_yaml import YamlReader, write_yaml

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray, PathLike

HAND_LENGTH_BOUNDS = (0.14, 0.26)  # [m] search range of fit_hand_length, adult hands with margin
_MIN_SPREAD = 1e-4  # second / first singular value of centred points below this = collinear


# ---------------------------------------------------------------- Umeyama
def umeyama(src: ArrayLike, dst: ArrayLike, with_scale: bool = True) -> tuple[float, FloatArray, FloatArray]:
    """Least-squares similarity with ``dst ≈ s * R @ src + t`` (Umeyama 1991).

    Args:
        src: (N, 3) points (m); a row that is NaN in either array is ignored.
        dst: (N, 3) the corresponding points (m).
        with_scale: estimate ``s``; otherwise ``s = 1`` (a rigid fit).

    Returns:
        ``(s, R, t)``: scale, (3, 3) rotation (det +1, never a reflection),
        (3,) translation (m).

    Raises:
        InputError: fewer than 3 usable rows, or collinear points.
    """
    p_src = _points3(src, "src")
    p_dst = _points3(dst, "dst")
    if len(p_src) != len(p_dst):
        raise InputError(f"src and dst must have the same number of rows, got {len(p_src)} and {len(p_dst)}")
    ok = np.all(np.isfinite(p_src), axis=1) & np.all(np.isfinite(p_dst), axis=1)
    if ok.sum() < 3:
        raise InputError(f"a similarity needs at least 3 points finite in both src and dst, got {int(ok.sum())}")
    p_src, p_dst = p_src[ok], p_dst[ok]
    mean_src, mean_dst = p_src.mean(axis=0), p_dst.mean(axis=0)
    a, b = p_src - mean_src, p_dst - mean_dst
    for name, centered in (("src", a), ("dst", b)):
        spread = np.linalg.svd(centered, compute_uv=False)
        if not spread[1] > _MIN_SPREAD * spread[0]:
            raise InputError(f"the {name} points are collinear (or coincide); a rotation needs 3 non-collinear points")
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    d = 1.0 if np.linalg.det(U) * np.linalg.det(Vt) > 0 else -1.0  # right also when the points are coplanar
    R = U @ np.diag([1.0, 1.0, d]) @ Vt
    s = float((S[0] + S[1] + d * S[2]) / np.mean(np.sum(a * a, axis=1))) if with_scale else 1.0
    t = mean_dst - s * R @ mean_src
    return s, R, t


# ---------------------------------------------------------------- the transform
@dataclass(frozen=True, eq=False)
class Registration:
    """The similarity ``mMc`` from the left-camera frame to the model frame.

    ``p_model = scale * rotation @ p_cam + translation``.

    Attributes:
        scale: s > 0 (1 for a rigid registration).
        rotation: (3, 3) rotation matrix, camera axes in model coordinates.
        translation: (3,) model-frame position of the camera's origin, m.
        hand_length: the model's hand length it was fitted against (m), or None.
        side: the model's side ("right" / "left"), or None.
    """

    scale: float
    rotation: FloatArray
    translation: FloatArray
    hand_length: float | None = None
    side: str | None = None
    _sR: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            scale = float(self.scale)
        except (TypeError, ValueError):
            scale = math.nan
        if not (math.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive number, got {self.scale!r}")
        R = np.array(self.rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) \
                or np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise InputError("rotation must be a 3x3 rotation matrix (orthonormal, det +1)")
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InputError(f"translation must be 3 finite numbers (m), got shape {np.shape(self.translation)}")
        if self.hand_length is not None and not (math.isfinite(self.hand_length) and self.hand_length > 0):
            raise InputError(f"hand_length must be None or a positive length in metres, got {self.hand_length!r}")
        if self.side not in (None, "right", "left"):
            raise InputError(f"side must be None, 'right' or 'left', got {self.side!r}")
        for array in (R, t):
            array.setflags(write=False)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "hand_length", None if self.hand_length is None else float(self.hand_length))
        object.__setattr__(self, "_sR", scale * R)

    @classmethod
    def identity(cls) -> Registration:
        """The model frame is the camera frame."""
        return cls(1.0, np.eye(3), np.zeros(3))

    @property
    def matrix(self) -> FloatArray:
        """(4, 4) homogeneous ``mMc``, the scale in the upper-left block."""
        M = np.eye(4)
        M[:3, :3] = self._sR
        M[:3, 3] = self.translation
        return M

    def apply(self, points_cam: ArrayLike) -> FloatArray:
        """(N, 3) left-camera points (m) -> (N, 3) model-frame points (m); NaN rows stay NaN."""
        return _points3(points_cam, "points_cam") @ self._sR.T + self.translation

    def inverse_apply(self, points_model: ArrayLike) -> FloatArray:
        """(N, 3) model-frame points (m) -> (N, 3) left-camera points (m), i.e. ``cMm``."""
        return (_points3(points_model, "points_model") - self.translation) @ self.rotation / self.scale

    # ------------------------------------------------------------ files
    def save(self, path: PathLike) -> None:
        """Write as OpenCV FileStorage YAML: ``scale``, ``R`` (3x3), ``t`` (3x1, m)[, ``hand_length``, ``side``]."""
        nodes: dict[str, object] = {"scale": self.scale, "R": self.rotation, "t": self.translation.reshape(3, 1)}
        if self.hand_length is not None:
            nodes["hand_length"] = self.hand_length
        if self.side is not None:
            nodes["side"] = self.side
        write_yaml(Path(path), nodes, "registration")

    @classmethod
    def load(cls, path: PathLike) -> Registration:
        """Read a file written by :meth:`save`; :class:`CalibrationError` if malformed."""
        with YamlReader(Path(path), "registration") as y:
            scale = y.real("scale", "a positive number")
            R = y.matrix("R", ((3, 3),), "a 3x3 rotation matrix")
            t = y.matrix("t", ((3, 1), (1, 3)), "a 3x1 matrix in metres")
            hand_length = y.real("hand_length", "a length in metres") if y.has("hand_length") else None
            side = y.string("side", "'right' or 'left'") if y.has("side") else None
        try:
            return cls(scale, R, t, hand_length, side)
        except InputError as exc:
            raise CalibrationError(f"{Path(path)}: {exc}") from None


# ---------------------------------------------------------------- fitting to the hand
@dataclass(frozen=True, eq=False)
class RegistrationFit:
    """A registration and how well the neutral-pose markers fit it.

    Attributes:
        registration: the fitted ``mMc``.
        marker_residual_mm: (6,) distance of each registered marker (median
            over frames) from the model's marker at q = 0 (mm); NaN if that
            marker was never seen.
        rms_mm: RMS of the finite residuals (mm).
        hand_length: the model's hand length (m).
    """

    registration: Registration
    marker_residual_mm: FloatArray
    rms_mm: float
    hand_length: float


def neutral_markers(samples_cam: ArrayLike, n_markers: int = 6) -> FloatArray:
    """(F, M, 3) or (M, 3) camera-frame samples (m) -> (M, 3) per-marker median, NaNs ignored.

    A marker never seen gives a NaN row.
    """
    samples = np.asarray(samples_cam, dtype=np.float64)
    if samples.ndim == 2:
        samples = samples[np.newaxis]
    if samples.ndim != 3 or samples.shape[1:] != (n_markers, 3) or len(samples) == 0:
        raise InputError(f"samples_cam must be (F, {n_markers}, 3) metres (frames, markers, xyz), "
                         f"got {np.shape(samples_cam)}")
    seen = np.all(np.isfinite(samples), axis=2)
    out = np.full((n_markers, 3), np.nan)
    for k in range(n_markers):
        if seen[:, k].any():
            out[k] = np.median(samples[seen[:, k], k], axis=0)
    return out


def estimate_registration(hand: HandModel, samples_cam: ArrayLike, with_scale: bool = True) -> RegistrationFit:
    """Fit ``mMc`` so the neutral-pose samples land on the model's markers at q = 0.

    Args:
        hand: a :class:`~handpin.model.HandModel`.
        samples_cam: (F, 6, 3) marker positions in the left-camera frame (m)
            over F frames of the neutral pose (or one (6, 3) frame); NaN rows
            (unseen markers) are ignored; the per-marker median is fitted.
        with_scale: estimate the scale (paper 3.3); False keeps ``s = 1``
            (see :func:`fit_hand_length`, the recommended way).

    Raises:
        InputError: fewer than 3 markers seen, or collinear markers.
    """
    measured = neutral_markers(samples_cam, len(hand.marker_names))
    targets = hand.marker_positions(np.zeros(hand.model.nq))
    try:
        s, R, t = umeyama(measured, targets, with_scale=with_scale)
    except InputError as exc:
        raise InputError(f"cannot register the neutral pose: {exc}") from None
    registration = Registration(s, R, t, hand.hand_length, hand.side)
    residual_mm = np.linalg.norm(registration.apply(measured) - targets, axis=1) * 1000.0
    rms_mm = float(np.sqrt(np.nanmean(residual_mm ** 2)))
    return RegistrationFit(registration, residual_mm, rms_mm, hand.hand_length)


def fit_hand_length(samples_cam: ArrayLike, side: str = "right", *,
                    bounds: tuple[float, float] = HAND_LENGTH_BOUNDS, tolerance: float = 2.5e-4,
                    load: Callable[..., HandModel] | None = None, **model_options: Any) -> RegistrationFit:
    """The model hand length, and its rigid registration, that best fit the user's markers.

    A golden-section search over ``hand_length`` in ``bounds`` (m) of the
    RMS residual of a rigid (``s = 1``) :func:`estimate_registration`, to
    within ``tolerance`` (m). Each candidate model is built by ``load``
    (default :func:`handpin.load_hand`, which caches) with ``side`` and
    ``model_options`` (e.g. ``forearm_length``, ``marker_offset``); use the
    same options, and the returned ``hand_length``, for tracking.

    Raises:
        CalibrationError: the best fit lies at a bound of the search (the
            markers do not look like a neutral hand of that size range).
    """
    lo, hi = (float(b) for b in bounds)
    if not 0 < lo < hi:
        raise InputError(f"bounds must be (low, high) hand lengths in metres with 0 < low < high, got {bounds!r}")
    if not tolerance > 0:
        raise InputError(f"tolerance must be a positive length in metres, got {tolerance!r}")
    if load is None:
        from handpin.model import load_hand

        load = load_hand
    neutral = neutral_markers(samples_cam)
    fits: dict[float, RegistrationFit] = {}

    def rms(length: float) -> float:
        if length not in fits:
            assert load is not None
            fits[length] = estimate_registration(load(hand_length=length, side=side, **model_options),
                                                 neutral, with_scale=False)
        return fits[length].rms_mm

    best = _golden_section(rms, lo, hi, tolerance)
    if min(best - lo, hi - best) < tolerance:
        raise CalibrationError(
            f"the best-fit hand length {best:.3f} m is at the edge of the search range {lo:g}..{hi:g} m; "
            "check that the hand is in the neutral pose and the markers are on the right fingers")
    return fits[best]


def _golden_section(f: Callable[[float], float], lo: float, hi: float, tolerance: float) -> float:
    """The x in [lo, hi] minimising a unimodal f, to within ``tolerance``."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tolerance:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = f(d)
    return c if fc <= fd else d


def _points3(points: ArrayLike, name: str) -> FloatArray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name} must be (N, 3) metres, got {tuple(array.shape)}")
    return array
