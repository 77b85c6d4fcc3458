"""Camera frame -> model frame: the similarity ``mMc`` of the paper's section 3.3.

``p_model = s * R @ p_cam + t``, fitted once (Umeyama's closed form) to the
six markers of a neutral-pose hold against the model's markers at q = 0.
:func:`estimate_registration` fits the scale too (the paper);
:func:`fit_hand_length` keeps ``s = 1`` and fits the model's size instead
(recommended: residuals stay in true millimetres). :func:`check_neutral_fit`
decides whether a neutral-pose fit may be used: it refuses a large residual
(naming the marker that is off) and a mirrored hand (the markers of a left
hand against a right-hand model, or the reverse); it may do without one
marker that is off or unseen while the other five fit. See ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from handpin.exceptions import CalibrationError, InputError
from handpin.io.opencv_yaml import YamlReader, write_yaml
from handpin.minimize import golden_section

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray, PathLike

HAND_LENGTH_BOUNDS = (0.14, 0.26)  # [m] search range of fit_hand_length, adult hands with margin
_MIN_SPREAD = 1e-4  # second / first singular value of centred points below this = collinear

MAX_NEUTRAL_RMS_MM = 3.0  # [mm] default limit of check_neutral_fit's RMS residual
REFUSED = "neutral pose not accepted"  # how every refusal of check_neutral_fit begins
# The other side's model "fits much better" when its RMS residual is below this fraction of
# ours and at least _MIRROR_MARGIN_MM smaller (so sub-millimetre noise never decides).
_MIRROR_RATIO = 0.5
_MIRROR_MARGIN_MM = 1.0
# The back of the hand faces the cameras when the cosine between the back's normal and the
# direction to a camera exceeds this for at least one camera, and faces away when it is below
# minus this for both; in between (a hand seen edge-on) the test does not decide.
_FACING_COS = 0.25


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


# ---------------------------------------------------------------- checking a neutral-pose fit
@dataclass(frozen=True, eq=False)
class NeutralCheck:
    """Whether a neutral-pose registration may be used, and why not.

    Attributes:
        fit: the fit against the requested side's model (of five markers when
            one is left out: its residual of that marker is NaN).
        ok: accept this registration.
        message: one line; when not ``ok`` it says what happened and ends with
            the fix (e.g. ``... the markers look like a left hand: use --side left``).
        per_marker_mm: (6,) residual of each marker in ``fit`` (mm; NaN if never
            seen; for a marker left out because it is off, its distance from where
            the fit places it).
        mirror_rms_mm: RMS residual of the same markers against the other side's model (mm).
        faces_cameras: the fitted hand's back faces the cameras (True), away
            from them (False), or undecided / no cameras given (None).
        left_out: index of the one marker an accepted fit does without (never
            seen, or off while the other five fit: see ``leave_out_one`` of
            :func:`check_neutral_fit`), else None.
        left_out_mm: how far that marker is from where the fit places it (mm),
            NaN if it was never seen or none is left out.
    """

    fit: RegistrationFit
    ok: bool
    message: str
    per_marker_mm: FloatArray
    mirror_rms_mm: float = math.nan
    faces_cameras: bool | None = None
    left_out: int | None = None
    left_out_mm: float = math.nan


def check_neutral_fit(hand: HandModel, samples_cam: ArrayLike, *, with_scale: bool = True,
                      max_rms_mm: float = MAX_NEUTRAL_RMS_MM, camera_centers: ArrayLike | None = None,
                      leave_out_one: bool = False) -> NeutralCheck:
    """Fit the neutral pose as :func:`estimate_registration` does, and say whether to accept it.

    Refused, in this order: a mirrored hand -- the other side's model (same
    size) fits much better, or the fitted hand's back, where the markers sit,
    faces away from both cameras while the other side's faces them (a flat
    hand's mirror image is the hand turned over, so its residual alone can be
    small); a back that faces away for either side (the geometry is wrong:
    calibration or camera order); an RMS residual above ``max_rms_mm``, naming
    the marker that is furthest from where the other markers place it.

    With ``leave_out_one`` a fit may do without one marker (a marker in front
    of a blob of its colour has its centroid pulled off, for as long as the
    scene is static): at least ``n - 1`` markers must be seen, and when all
    are and the fit is refused for its residual alone, the odd marker (the one
    without which the others fit best) is left out and the other five are
    checked again, mirror tests included (each side's best five against the
    other's). Their fit is accepted if it passes; else the first refusal stands,
    or the five's if it names a mirrored hand or inverted geometry.

    Args:
        hand: the model to register against (its ``side`` is the one requested).
        samples_cam: (F, 6, 3) neutral-pose markers in the left-camera frame (m), NaN = unseen.
        with_scale: fit the scale too (see :func:`estimate_registration`).
        max_rms_mm: the largest RMS residual accepted (mm).
        camera_centers: (2, 3) the two camera centres in the left-camera frame
            (m): ``(0, 0, 0)`` and ``-R.T @ T`` of the rig; None skips the facing test.
        leave_out_one: accept a fit of all markers but one (see above); the
            result's ``left_out`` names it.

    Raises:
        InputError: fewer than 3 markers seen, collinear markers, or bad arguments.
    """
    if not (isinstance(max_rms_mm, (int, float)) and math.isfinite(max_rms_mm) and max_rms_mm > 0):
        raise InputError(f"max_rms_mm must be a positive number of millimetres, got {max_rms_mm!r}")
    centers = None
    if camera_centers is not None:
        centers = np.asarray(camera_centers, dtype=np.float64)
        if centers.shape != (2, 3) or not np.all(np.isfinite(centers)):
            raise InputError(f"camera_centers must be (2, 3) finite metres (left, right camera centre), "
                             f"got shape {centers.shape}")
    measured = neutral_markers(samples_cam, len(hand.marker_names))
    seen = np.all(np.isfinite(measured), axis=1)
    check, kind = _judge(hand, measured, measured, with_scale, max_rms_mm, centers)
    unseen = np.flatnonzero(~seen)
    if not leave_out_one or kind == _MIRRORED:
        return check
    if len(unseen) > 1:
        names = " and ".join(hand.marker_names[k] for k in unseen)
        return replace(check, ok=False, message=(
            f"{REFUSED} (the {names} markers not seen: at least {len(seen) - 1} of the {len(seen)} are needed); "
            "keep all the markers in view of both cameras"))
    if len(unseen) == 1:
        return replace(check, left_out=int(unseen[0])) if check.ok else check
    if kind != _RESIDUAL:
        return check
    odd, other_odd = _odd_one(hand, measured, with_scale), _odd_one(_other_side(hand), measured, with_scale)
    if odd is None or other_odd is None:
        return check
    k, off_mm = odd[1], 1000.0 * odd[2]
    five, other_five = measured.copy(), measured.copy()
    five[k], other_five[other_odd[1]] = np.nan, np.nan
    try:
        check5, kind5 = _judge(hand, five, other_five, with_scale, max_rms_mm, centers)
    except InputError:  # the five are collinear: no better than the six
        return check
    if kind5 in (_MIRRORED, _INVERTED):
        return check5
    if not check5.ok or not _side_decided(check5):
        return check
    second = _odd_one(hand, five, with_scale)  # the five must not hold a second marker that is off
    if second is not None and _much_better(1000.0 * second[0], check5.fit.rms_mm):
        return check
    per_marker = check5.per_marker_mm.copy()
    per_marker[k] = off_mm
    fit5 = check5.fit
    worst = int(np.nanargmax(fit5.marker_residual_mm))
    return replace(check5, per_marker_mm=per_marker, left_out=k, left_out_mm=off_mm, message=(
        f"neutral pose accepted without the {hand.marker_names[k]} marker ({off_mm:.0f} mm off): residual "
        f"{fit5.rms_mm:.1f} mm RMS of the other {len(seen) - 1} (limit {max_rms_mm:.1f} mm), largest "
        f"{hand.marker_names[worst]} {fit5.marker_residual_mm[worst]:.1f} mm"))


# what decided a check (_judge): accepted, a mirrored hand, a geometry facing away, the residual, the hand size
_OK, _MIRRORED, _INVERTED, _RESIDUAL, _LENGTH = "ok", "mirrored", "inverted", "residual", "hand length"


def _much_better(rms_mm: float, than_mm: float) -> bool:
    """A fit of RMS ``rms_mm`` is much better than one of ``than_mm`` (the mirror test's margins)."""
    return rms_mm < _MIRROR_RATIO * than_mm and than_mm - rms_mm > _MIRROR_MARGIN_MM


def _side_decided(check: NeutralCheck) -> bool:
    """The markers tell the requested side from its mirror image: by the residual, or by where the back faces.

    Five markers without the wrist are nearly symmetric under the mirror: both
    sides' models may then fit them alike, and only the facing test can tell.
    """
    return _much_better(check.fit.rms_mm, check.mirror_rms_mm) or check.faces_cameras is True


def _judge(hand: HandModel, measured: FloatArray, other_measured: FloatArray, with_scale: bool,
           max_rms_mm: float, centers: FloatArray | None) -> tuple[NeutralCheck, str]:
    """The tests of :func:`check_neutral_fit` on one set of markers, and which one decided.

    ``measured`` is fitted to ``hand``, ``other_measured`` (the same markers,
    or the other side's best subset of them) to the mirror-image model.
    """
    fit = estimate_registration(hand, measured, with_scale=with_scale)
    other = _other_side(hand)
    other_fit = estimate_registration(other, other_measured, with_scale=with_scale)
    facing = _faces_cameras(hand, fit.registration, measured, centers)
    other_facing = _faces_cameras(other, other_fit.registration, other_measured, centers)
    rms, other_rms = fit.rms_mm, other_fit.rms_mm

    def result(kind: str, message: str) -> tuple[NeutralCheck, str]:
        return NeutralCheck(fit, kind == _OK, message, fit.marker_residual_mm, other_rms, facing), kind

    refused = REFUSED
    fix_side = f"the markers look like a {other.side} hand: use --side {other.side}"
    if _much_better(other_rms, rms):
        return result(_MIRRORED, f"{refused} (residual {rms:.1f} mm RMS as a {hand.side} hand, "
                                 f"{other_rms:.1f} mm as a {other.side} hand); {fix_side}")
    if facing is False and other_facing is True:
        return result(_MIRRORED, f"{refused} (as a {hand.side} hand its back, where the markers sit, "
                                 f"would face away from the cameras); {fix_side}")
    if rms > max_rms_mm:
        residual = f"{refused} (residual {rms:.1f} mm RMS, limit {max_rms_mm:.1f} mm)"
        if not with_scale:  # a rigid fit: the hand may just be another size than the model
            scaled = estimate_registration(hand, measured, with_scale=True)
            if scaled.rms_mm <= max_rms_mm and scaled.rms_mm < _MIRROR_RATIO * rms:
                length = hand.hand_length / scaled.registration.scale
                return result(_LENGTH, f"{residual}; the hand looks {length:.3f} m long, the model is "
                                        f"{hand.hand_length:.3f} m: use --hand-length {length:.3f}")
        name, off_mm = _worst_marker(hand, measured, with_scale)
        return result(_RESIDUAL, f"{residual}; the {name} marker is {off_mm:.0f} mm off: hold the hand flat "
                                 "with the fingers straight, and check where that marker sits")
    if facing is False:
        return result(_INVERTED, f"{refused} (the fitted hand's back, where the markers sit, faces away from "
                                 "both cameras); the geometry is inverted: check --calib, and that --cams names "
                                 "the left camera first")
    worst = int(np.nanargmax(fit.marker_residual_mm))
    return result(_OK, f"neutral pose accepted: residual {rms:.1f} mm RMS (limit {max_rms_mm:.1f} mm), "
                       f"largest {hand.marker_names[worst]} {fit.marker_residual_mm[worst]:.1f} mm")


def _other_side(hand: HandModel) -> HandModel:
    """The mirror-image model of ``hand``: the other side, same size and options (kept with the hand)."""
    def build() -> HandModel:
        from handpin.model import load_hand

        return load_hand(shape=hand.shape.mirrored())

    return hand.memo(("registration.other_side",), build)


def _dorsal_direction(hand: HandModel) -> FloatArray:
    """(3,) unit normal of the back of the hand at q = 0 (model frame), from where the markers sit.

    Each marker sits above the bone that carries it (the distal phalanx, or the
    forearm for the wrist marker); the mean of the unit offsets perpendicular to
    those bones is the dorsal direction, right for either side without knowing
    how the model mirrors.
    """
    def build() -> FloatArray:
        q0 = np.zeros(hand.model.nq)
        keypoints = hand.keypoints(q0)
        bones = {"wrist": (np.zeros(3), keypoints["wrist"]), "thumb": (keypoints["thumb_ip"], keypoints["thumb_tip"]),
                 **{f: (keypoints[f"{f}_dip"], keypoints[f"{f}_tip"]) for f in hand.marker_names[2:]}}
        total = np.zeros(3)
        for name, marker in zip(hand.marker_names, hand.marker_positions(q0), strict=True):
            start, end = bones[name]
            axis = (end - start) / np.linalg.norm(end - start)
            offset = marker - start
            offset = offset - (offset @ axis) * axis
            total += offset / np.linalg.norm(offset)
        direction = total / np.linalg.norm(total)
        direction.setflags(write=False)
        return direction

    return hand.memo(("registration.dorsal",), build)


def _faces_cameras(hand: HandModel, registration: Registration, measured: FloatArray,
                   centers: FloatArray | None) -> bool | None:
    """Whether the registered hand's back faces the cameras (True), away (False), or None (undecided)."""
    if centers is None:
        return None
    back_cam = registration.rotation.T @ _dorsal_direction(hand)  # a model direction in the camera frame
    seen = np.all(np.isfinite(measured), axis=1)
    to_cameras = centers - measured[seen].mean(axis=0)
    cosines = to_cameras @ back_cam / np.linalg.norm(to_cameras, axis=1)
    if cosines.max() > _FACING_COS:
        return True
    if cosines.max() < -_FACING_COS:
        return False
    return None


def _odd_one(hand: HandModel, measured: FloatArray, with_scale: bool) -> tuple[float, int, float] | None:
    """The marker without which the others fit best: (RMS of the others, its index, its distance [m]).

    Each seen marker is left out in turn, and its distance is from where the
    fit of the others places it (a least-squares fit of all six spreads one bad
    marker's error over the others). None with too few markers to leave one out.
    """
    targets = hand.marker_positions(np.zeros(hand.model.nq))
    seen = np.flatnonzero(np.all(np.isfinite(measured), axis=1))
    best: tuple[float, int, float] | None = None
    if len(seen) > 3:
        for k in seen:
            rest = measured.copy()
            rest[k] = np.nan
            try:
                s, R, t = umeyama(rest, targets, with_scale=with_scale)
            except InputError:
                continue
            placed = s * measured @ R.T + t
            distance = np.linalg.norm(placed - targets, axis=1)
            others = distance[seen[seen != k]]
            rms = float(np.sqrt(np.mean(others ** 2)))
            if best is None or rms < best[0]:
                best = (rms, int(k), float(distance[k]))
    return best


def _worst_marker(hand: HandModel, measured: FloatArray, with_scale: bool) -> tuple[str, float]:
    """The marker furthest from where the others place it: name and distance (mm, model frame)."""
    best = _odd_one(hand, measured, with_scale)
    if best is None:  # too few markers to leave one out: the largest residual of the full fit
        targets = hand.marker_positions(np.zeros(hand.model.nq))
        seen = np.flatnonzero(np.all(np.isfinite(measured), axis=1))
        s, R, t = umeyama(measured, targets, with_scale=with_scale)
        distance = np.linalg.norm(s * measured @ R.T + t - targets, axis=1)
        worst = int(seen[np.argmax(distance[seen])])
        return hand.marker_names[worst], 1000.0 * float(distance[worst])
    return hand.marker_names[best[1]], 1000.0 * best[2]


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

    best = golden_section(rms, lo, hi, tolerance)
    if min(best - lo, hi - best) < tolerance:
        raise CalibrationError(
            f"the best-fit hand length {best:.3f} m is at the edge of the search range {lo:g}..{hi:g} m; "
            "check that the hand is in the neutral pose and the markers are on the right fingers")
    return fits[best]


def _points3(points: ArrayLike, name: str) -> FloatArray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name} must be (N, 3) metres, got {tuple(array.shape)}")
    return array
