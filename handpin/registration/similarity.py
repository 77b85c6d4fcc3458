"""Camera frame -> model frame: the similarity ``mMc`` of the paper's section 3.3, and its file.

``p_model = s * R @ p_cam + t``, fitted once (:func:`umeyama`, Umeyama's closed
form) to the six markers of a neutral-pose hold against the model's markers at
q = 0 (:mod:`~handpin.registration.neutral_fit`). See ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import CalibrationError, InputError
from handpin.opencv_yaml import YamlReader, write_yaml

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, PathLike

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
        proportions: the coarse proportions the neutral fit found (six factors of
            :data:`~handpin.registration.proportions.PROPORTION_NAMES` applied to the default
            shape of ``hand_length`` and ``side``: the model to track with), or None.
    """

    scale: float
    rotation: FloatArray
    translation: FloatArray
    hand_length: float | None = None
    side: str | None = None
    proportions: tuple[float, ...] | None = None
    _sR: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            scale = float(self.scale)
        except (TypeError, ValueError):
            scale = math.nan
        if not (math.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive number, got {self.scale!r}")
        R = np.array(self.rotation, dtype=np.float64)
        if (
            R.shape != (3, 3)
            or not np.all(np.isfinite(R))
            or np.abs(R @ R.T - np.eye(3)).max() > 1e-6
            or np.linalg.det(R) < 0
        ):
            raise InputError("rotation must be a 3x3 rotation matrix (orthonormal, det +1)")
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InputError(f"translation must be 3 finite numbers (m), got shape {np.shape(self.translation)}")
        if self.hand_length is not None and not (math.isfinite(self.hand_length) and self.hand_length > 0):
            raise InputError(f"hand_length must be None or a positive length in metres, got {self.hand_length!r}")
        if self.side not in (None, "right", "left"):
            raise InputError(f"side must be None, 'right' or 'left', got {self.side!r}")
        if self.proportions is not None:
            factors = tuple(float(f) for f in np.asarray(self.proportions, dtype=np.float64).reshape(-1))
            if len(factors) != 6 or not all(math.isfinite(f) and 0.5 < f < 2.0 for f in factors):
                raise InputError(f"proportions must be 6 factors between 0.5 and 2, got {self.proportions!r}")
            object.__setattr__(self, "proportions", factors)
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
        """Write as OpenCV FileStorage YAML: ``scale``, ``R``, ``t`` (3x1, m), the optional fields if set."""
        nodes: dict[str, object] = {"scale": self.scale, "R": self.rotation, "t": self.translation.reshape(3, 1)}
        if self.hand_length is not None:
            nodes["hand_length"] = self.hand_length
        if self.side is not None:
            nodes["side"] = self.side
        if self.proportions is not None:
            nodes["proportions"] = np.array(self.proportions)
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
            proportions = (
                tuple(y.matrix("proportions", ((6, 1), (1, 6)), "6 factors").reshape(-1))
                if y.has("proportions")
                else None
            )
        try:
            return cls(scale, R, t, hand_length, side, proportions)
        except InputError as exc:
            raise CalibrationError(f"{Path(path)}: {exc}") from None


def _points3(points: ArrayLike, name: str) -> FloatArray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name} must be (N, 3) metres, got {tuple(array.shape)}")
    return array
