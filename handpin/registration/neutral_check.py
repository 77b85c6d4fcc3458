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
from handpin.registration.neutral_fit import RegistrationFit, neutral_markers
from handpin.registration.odd_marker import OddMarker, odd_marker
from handpin.registration.proportions import MARKER_SIGMA_MM, coarse_registration, size_prior

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.types import ArrayLike, FloatArray

# [mm] default limit of check_neutral_fit's RMS residual after the coarse fit: a population statistic, what
# hands within +-20 % per segment leave with a hold near q = 0 and marker noise (chosen on random_shape hands,
# with the reach of REACH_RANGE; the figures are in docs/tracking.md, "Registration accepts real hands")
MAX_NEUTRAL_RMS_MM = 4.0
REFUSED = "neutral pose not accepted"  # how every refusal of check_neutral_fit begins
# Another hypothesis (the other side, the cameras swapped) "fits much better" when its cost
# (residuals over the marker noise squared, plus the priors) is lower by this much: the
# log-likelihood ratio of about 3 sigma, so marker noise never decides.
COST_MARGIN = 9.0
# Leaving one marker out "fits much better" (a second marker off) when the RMS falls below this
# fraction of the five's and by at least _ODD_MARGIN_MM.
_ODD_RATIO = 0.5
_ODD_MARGIN_MM = 1.0
# [mm] six markers that pass hold one that is off when the other five fit at noise level (NOISE_MM) and it
# lies this far from where they place them across its digit (what its reach cannot take up): twice the RMS limit
OFF_MM = 2.0 * MAX_NEUTRAL_RMS_MM
# [mm] five markers fit "at noise level" within this RMS: what the hold's median markers leave on a hand of
# the model's own proportions; few hands within +-20 % per segment come as close (docs/tracking.md has the
# populations' figures), so the rule rests mostly on the sixth marker's distance across its digit (OFF_MM)
NOISE_MM = 0.5
CALIBRATE_HINT = "for an unusual hand, calibrate its shape (calibrate.py hand) and give --shape"
SWAPPED_HINT = "the cameras look swapped: give them in the other order, e.g. --cams RIGHT LEFT"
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
        mirror_cost: the cost of that fit (see ``fit.cost``).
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
    mirror_cost: float = math.nan
    faces_cameras: bool | None = None
    left_out: int | None = None
    left_out_mm: float = math.nan


@dataclass(frozen=True)
class _Options:
    """How :func:`check_neutral_fit` fits: the scale, the proportions, the limit, the cameras."""

    with_scale: bool
    free: bool
    max_rms_mm: float
    centers: FloatArray | None


def check_neutral_fit(
    hand: HandModel,
    samples_cam: ArrayLike,
    *,
    with_scale: bool = True,
    max_rms_mm: float = MAX_NEUTRAL_RMS_MM,
    camera_centers: ArrayLike | None = None,
    leave_out_one: bool = False,
    proportions: bool | None = None,
    swapped_cam: ArrayLike | None = None,
) -> NeutralCheck:
    """Fit the neutral pose with the hand's coarse proportions, and say whether to accept it.

    Each hypothesis -- the requested side or its mirror image, the cameras as given
    or swapped -- gets its own fit (similarity and proportions,
    :func:`~handpin.registration.proportions.coarse_registration`); a fit whose back,
    where the markers sit, faces away from both cameras is no hand. Refused, in this
    order: the cameras swapped or the other side fit much better (by
    :data:`COST_MARGIN`: a left hand, say, names ``--side left``); an RMS residual
    above ``max_rms_mm`` (no hand within +-20 % of the model's proportions leaves
    that), naming the marker off its place when the others fit, else the calibration;
    a back that faces away for either side (calibration or camera order).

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
        with_scale: keep the fitted scale; else the size is a prior and the fit's
            registration is rigid, with the model's hand length fitted (see
            :func:`~handpin.registration.proportions.coarse_registration`).
        max_rms_mm: the largest RMS residual accepted (mm).
        camera_centers: (2, 3) the two camera centres in the left-camera frame
            (m): ``(0, 0, 0)`` and ``-R.T @ T`` of the rig; None skips the facing test.
        leave_out_one: accept a fit of all markers but one (see above); the
            result's ``left_out`` names it.
        proportions: fit the coarse proportions (None: when the model has the
            default shape; a person's own shape is only checked).
        swapped_cam: (F, 6, 3) the same markers triangulated with the images swapped
            (the camera-order hypothesis); None skips it.

    Raises:
        InputError: fewer than 3 markers seen, collinear markers, or bad arguments.
    """
    centers = _checked_arguments(max_rms_mm, camera_centers)
    free = hand.shape.is_default() if proportions is None else bool(proportions)
    opt = _Options(with_scale, free, float(max_rms_mm), centers)
    measured = neutral_markers(samples_cam, len(hand.marker_names))
    swapped = None if swapped_cam is None else neutral_markers(swapped_cam, len(hand.marker_names))
    check, kind = _judge(hand, measured, measured, opt, swapped)
    if not leave_out_one or kind in (_MIRRORED, _SWAPPED):
        return check
    return _leave_out_one(hand, measured, check, kind, opt)


def _leave_out_one(
    hand: HandModel, measured: FloatArray, check: NeutralCheck, kind: str, opt: _Options
) -> NeutralCheck:
    """``leave_out_one`` of :func:`check_neutral_fit`: the check of six, or of five without one marker."""
    seen = np.all(np.isfinite(measured), axis=1)
    unseen = np.flatnonzero(~seen)
    if len(unseen) > 1:
        names = " and ".join(hand.marker_names[k] for k in unseen)
        return replace(
            check,
            ok=False,
            message=(
                f"{REFUSED} (the {names} markers not seen: at least {len(seen) - 1} of the {len(seen)} are needed); "
                "keep all the markers in view of both cameras"
            ),
        )
    if len(unseen) == 1:
        return replace(check, left_out=int(unseen[0])) if check.ok else check
    if kind == _OK:  # six that pass may still hold one marker off that the proportions partly absorbed
        odd = _odd_one(hand, measured, opt)
        if odd is None or not _off_while_six_pass(hand, odd, check.fit.rms_mm):
            return check
        five = _without_the_odd_one(hand, measured, replace(check, ok=False), opt)
        return five if five.ok else check
    if kind != _RESIDUAL:
        return check
    return _without_the_odd_one(hand, measured, check, opt)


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


def _without_the_odd_one(hand: HandModel, measured: FloatArray, check: NeutralCheck, opt: _Options) -> NeutralCheck:
    """All markers seen, ``check`` refused for its residual alone: the fit of the others, if they pass.

    Else ``check`` stands, or the others' refusal if it names a mirrored hand or
    inverted geometry (see :func:`check_neutral_fit`).
    """
    odd, other_odd = _odd_one(hand, measured, opt), _odd_one(_other_side(hand), measured, opt)
    if odd is None or other_odd is None:
        return check
    k, off_mm = odd.index, odd.distance_mm
    five, other_five = measured.copy(), measured.copy()
    five[k], other_five[other_odd.index] = np.nan, np.nan
    try:
        check5, kind5 = _judge(hand, five, other_five, opt, None)
    except InputError:  # the five are collinear: no better than the six
        return check
    if kind5 in (_MIRRORED, _INVERTED):
        return check5
    if not check5.ok or not _side_decided(check5) or check5.fit.rms_mm > MARKER_SIGMA_MM:
        return check  # five that fit no better than a real hand's six are no evidence of a marker off
    second = _odd_one(hand, five, opt)  # the five must not hold a second marker that is off
    if second is not None and _much_better(second.rms_mm, check5.fit.rms_mm):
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
            f"{fit5.rms_mm:.1f} mm RMS of the other {len(measured) - 1} (limit {opt.max_rms_mm:.1f} mm), largest "
            f"{hand.marker_names[worst]} {fit5.marker_residual_mm[worst]:.1f} mm"
        ),
    )


# what decided a check (_judge): accepted, a mirrored hand, the cameras swapped, a geometry facing away, the residual
_OK, _MIRRORED, _SWAPPED, _INVERTED, _RESIDUAL = "ok", "mirrored", "swapped", "inverted", "residual"


def _off_while_six_pass(hand: HandModel, odd: OddMarker, six_rms_mm: float) -> bool:
    """Six markers that pass hold ``odd``, off the hand: evidence no real hand gives.

    The five fit much better without it and at the markers' noise (:data:`NOISE_MM`),
    and it lies further than :data:`OFF_MM` from
    where they place it in a direction its own digit's reach cannot take up. Never the
    wrist: five fingertips do not place it (a real hand's lies up to 30 mm from there).
    """
    if hand.marker_names[odd.index] == "wrist":
        return False
    at_noise = odd.rms_mm <= NOISE_MM
    return at_noise and _much_better(odd.rms_mm, six_rms_mm) and odd.unexplained_mm > OFF_MM


def _much_better(rms_mm: float, than_mm: float) -> bool:
    """Leaving a marker out, an RMS of ``rms_mm`` is much better than ``than_mm`` (a second marker off)."""
    return rms_mm < _ODD_RATIO * than_mm and than_mm - rms_mm > _ODD_MARGIN_MM


def _side_decided(check: NeutralCheck) -> bool:
    """The markers tell the requested side from its mirror image: by the cost, or by where the back faces.

    Five markers without the wrist are nearly symmetric under the mirror: both
    sides' models may then fit them alike, and only the facing test can tell.
    """
    return check.fit.cost + COST_MARGIN < check.mirror_cost or check.faces_cameras is True


def _fit(hand: HandModel, measured: FloatArray, opt: _Options) -> RegistrationFit:
    """One hypothesis's coarse fit."""
    try:
        return coarse_registration(hand, measured, with_scale=opt.with_scale, free=opt.free)
    except InputError as exc:
        raise InputError(f"cannot register the neutral pose: {exc}") from None


def _best_swapped(hand: HandModel, swapped: FloatArray, opt: _Options) -> float:
    """The lower cost of either side's fit to the markers triangulated with the cameras swapped (inf: none)."""
    if np.count_nonzero(np.all(np.isfinite(swapped), axis=1)) < 3:
        return math.inf
    best = math.inf
    for model in (hand, _other_side(hand)):
        try:
            fit = _fit(model, swapped, opt)
        except InputError:
            continue
        if fit.rms_mm <= opt.max_rms_mm and _faces_cameras(model, fit.registration, swapped, opt.centers) is not False:
            best = min(best, fit.cost)
    return best


def _judge(
    hand: HandModel,
    measured: FloatArray,
    other_measured: FloatArray,
    opt: _Options,
    swapped: FloatArray | None,
) -> tuple[NeutralCheck, str]:
    """The tests of :func:`check_neutral_fit` on one set of markers, and which one decided.

    ``measured`` is fitted to ``hand``, ``other_measured`` (the same markers,
    or the other side's best subset of them) to the mirror-image model,
    ``swapped`` (the markers with the cameras swapped, or None) to both.
    """
    fit = _fit(hand, measured, opt)
    other = _other_side(hand)
    other_fit = _fit(other, other_measured, opt)
    facing = _faces_cameras(hand, fit.registration, measured, opt.centers)
    other_facing = _faces_cameras(other, other_fit.registration, other_measured, opt.centers)
    rms, other_rms = fit.rms_mm, other_fit.rms_mm
    cost = math.inf if facing is False else fit.cost

    def result(kind: str, message: str) -> tuple[NeutralCheck, str]:
        check = NeutralCheck(fit, kind == _OK, message, fit.marker_residual_mm, other_rms, other_fit.cost, facing)
        return check, kind

    refused = REFUSED
    fix_side = f"the markers look like a {other.side} hand: use --side {other.side}"
    other_fits = other_facing is not False and other_rms <= opt.max_rms_mm
    if swapped is not None and _best_swapped(hand, swapped, opt) + COST_MARGIN < min(
        cost, other_fit.cost if other_fits else math.inf
    ):
        return result(_SWAPPED, f"{refused} (the markers fit a hand only with the images swapped); {SWAPPED_HINT}")
    if other_fits and facing is not False and other_fit.cost + COST_MARGIN < fit.cost:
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
    if rms > opt.max_rms_mm:
        return result(_RESIDUAL, _residual_message(hand, measured, opt, rms))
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
        f"neutral pose accepted: residual {rms:.1f} mm RMS (limit {opt.max_rms_mm:.1f} mm), "
        f"largest {hand.marker_names[worst]} {fit.marker_residual_mm[worst]:.1f} mm",
    )


def _residual_message(hand: HandModel, measured: FloatArray, opt: _Options, rms: float) -> str:
    """Why no fit is accepted: the marker off its place when the others fit a hand, else the shape."""
    residual = f"{REFUSED} (residual {rms:.1f} mm RMS, limit {opt.max_rms_mm:.1f} mm)"
    odd = _odd_one(hand, measured, opt)
    if odd is not None and odd.rms_mm <= opt.max_rms_mm and _much_better(odd.rms_mm, rms):
        name = hand.marker_names[odd.index]
        return (
            f"{residual}; the {name} marker is {odd.distance_mm:.0f} mm off its place while the others fit "
            f"a hand: check where that marker sits (hand flat, fingers straight)"
        )
    shape = "hand of your shape" if not opt.free else "hand within +-20 % of the model's proportions"
    return (
        f"{residual}; the markers fit no {shape}: hold the hand flat with the fingers straight and "
        f"together; {CALIBRATE_HINT}"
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


def _odd_one(hand: HandModel, measured: FloatArray, opt: _Options) -> OddMarker | None:
    """:func:`~handpin.registration.odd_marker.odd_marker` with the fit's size prior."""
    return odd_marker(hand, measured, free=opt.free, size_sigma=size_prior(opt.with_scale, opt.free))
