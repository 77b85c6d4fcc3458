"""Whether a neutral-pose fit may be used: :func:`check_neutral_fit`.

It refuses a large residual (naming the marker that is off) and a mirrored hand
(the markers of a left hand against a right-hand model, or the reverse); it may
do without one marker that is off or unseen while the other five fit. See
``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.registration.neutral_fit import RegistrationFit, estimate_registration, neutral_markers
from handpin.registration.similarity import umeyama

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.types import ArrayLike, FloatArray, IntArray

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


def check_neutral_fit(
    hand: HandModel,
    samples_cam: ArrayLike,
    *,
    with_scale: bool = True,
    max_rms_mm: float = MAX_NEUTRAL_RMS_MM,
    camera_centers: ArrayLike | None = None,
    leave_out_one: bool = False,
) -> NeutralCheck:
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
    centers = _checked_arguments(max_rms_mm, camera_centers)
    measured = neutral_markers(samples_cam, len(hand.marker_names))
    seen = np.all(np.isfinite(measured), axis=1)
    check, kind = _judge(hand, measured, measured, with_scale, max_rms_mm, centers)
    unseen = np.flatnonzero(~seen)
    if not leave_out_one or kind == _MIRRORED:
        return check
    if len(unseen) > 1:
        return _too_few_seen(hand, check, unseen, len(seen))
    if len(unseen) == 1:
        return replace(check, left_out=int(unseen[0])) if check.ok else check
    if kind != _RESIDUAL:
        return check
    return _without_the_odd_one(hand, measured, check, with_scale, max_rms_mm, centers)


def _too_few_seen(hand: HandModel, check: NeutralCheck, unseen: IntArray, n: int) -> NeutralCheck:
    """``check`` refused: the markers ``unseen`` (more than one of the ``n``) leave too few to do without one."""
    names = " and ".join(hand.marker_names[k] for k in unseen)
    return replace(
        check,
        ok=False,
        message=(
            f"{REFUSED} (the {names} markers not seen: at least {n - 1} of the {n} are needed); "
            "keep all the markers in view of both cameras"
        ),
    )


def _checked_arguments(max_rms_mm: float, camera_centers: ArrayLike | None) -> FloatArray | None:
    """``max_rms_mm`` checked, and ``camera_centers`` as a (2, 3) array (None if not given)."""
    if not (isinstance(max_rms_mm, (int, float)) and math.isfinite(max_rms_mm) and max_rms_mm > 0):
        raise InputError(f"max_rms_mm must be a positive number of millimetres, got {max_rms_mm!r}")
    if camera_centers is None:
        return None
    centers = np.asarray(camera_centers, dtype=np.float64)
    if centers.shape != (2, 3) or not np.all(np.isfinite(centers)):
        raise InputError(
            f"camera_centers must be (2, 3) finite metres (left, right camera centre), got shape {centers.shape}"
        )
    return centers


def _without_the_odd_one(
    hand: HandModel,
    measured: FloatArray,
    check: NeutralCheck,
    with_scale: bool,
    max_rms_mm: float,
    centers: FloatArray | None,
) -> NeutralCheck:
    """All markers seen, ``check`` refused for its residual alone: the fit of the others, if they pass.

    Else ``check`` stands, or the others' refusal if it names a mirrored hand or
    inverted geometry (see :func:`check_neutral_fit`).
    """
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
    return replace(
        check5,
        per_marker_mm=per_marker,
        left_out=k,
        left_out_mm=off_mm,
        message=(
            f"neutral pose accepted without the {hand.marker_names[k]} marker ({off_mm:.0f} mm off): residual "
            f"{fit5.rms_mm:.1f} mm RMS of the other {len(measured) - 1} (limit {max_rms_mm:.1f} mm), largest "
            f"{hand.marker_names[worst]} {fit5.marker_residual_mm[worst]:.1f} mm"
        ),
    )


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


def _judge(
    hand: HandModel,
    measured: FloatArray,
    other_measured: FloatArray,
    with_scale: bool,
    max_rms_mm: float,
    centers: FloatArray | None,
) -> tuple[NeutralCheck, str]:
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
        return result(
            _MIRRORED,
            f"{refused} (residual {rms:.1f} mm RMS as a {hand.side} hand, "
            f"{other_rms:.1f} mm as a {other.side} hand); {fix_side}",
        )
    if facing is False and other_facing is True:
        return result(
            _MIRRORED,
            f"{refused} (as a {hand.side} hand its back, where the markers sit, "
            f"would face away from the cameras); {fix_side}",
        )
    if rms > max_rms_mm:
        return result(*_residual_refusal(hand, measured, with_scale, max_rms_mm, rms))
    if facing is False:
        return result(
            _INVERTED,
            f"{refused} (the fitted hand's back, where the markers sit, faces away from "
            "both cameras); the geometry is inverted: check --calib, and that --cams names "
            "the left camera first",
        )
    worst = int(np.nanargmax(fit.marker_residual_mm))
    return result(
        _OK,
        f"neutral pose accepted: residual {rms:.1f} mm RMS (limit {max_rms_mm:.1f} mm), "
        f"largest {hand.marker_names[worst]} {fit.marker_residual_mm[worst]:.1f} mm",
    )


def _residual_refusal(
    hand: HandModel, measured: FloatArray, with_scale: bool, max_rms_mm: float, rms: float
) -> tuple[str, str]:
    """What decided and the message of :func:`_judge`'s refusal of an RMS residual ``rms`` above ``max_rms_mm``.

    A rigid fit's (``with_scale`` False) may be the hand's size (it names the
    length that fits), else it names the marker that is furthest off.
    """
    residual = f"{REFUSED} (residual {rms:.1f} mm RMS, limit {max_rms_mm:.1f} mm)"
    if not with_scale:  # a rigid fit: the hand may just be another size than the model
        scaled = estimate_registration(hand, measured, with_scale=True)
        if scaled.rms_mm <= max_rms_mm and scaled.rms_mm < _MIRROR_RATIO * rms:
            length = hand.hand_length / scaled.registration.scale
            return (
                _LENGTH,
                f"{residual}; the hand looks {length:.3f} m long, the model is "
                f"{hand.hand_length:.3f} m: use --hand-length {length:.3f}",
            )
    name, off_mm = _worst_marker(hand, measured, with_scale)
    return (
        _RESIDUAL,
        f"{residual}; the {name} marker is {off_mm:.0f} mm off: hold the hand flat "
        "with the fingers straight, and check where that marker sits",
    )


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
        bones = {
            "wrist": (np.zeros(3), keypoints["wrist"]),
            "thumb": (keypoints["thumb_ip"], keypoints["thumb_tip"]),
            **{f: (keypoints[f"{f}_dip"], keypoints[f"{f}_tip"]) for f in hand.marker_names[2:]},
        }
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


def _faces_cameras(
    hand: HandModel, registration: Registration, measured: FloatArray, centers: FloatArray | None
) -> bool | None:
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
            rms = float(np.sqrt(np.mean(others**2)))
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
