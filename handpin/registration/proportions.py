"""The hand's coarse proportions, fitted with the camera -> model similarity to a neutral-pose hold.

Six markers at q = 0 see each digit's reach (how far its tip lies from where the
digit starts) and the fingertips' spacing across the palm; :func:`fit_proportions`
fits those six factors and the similarity together, a small regularised least
squares (priors from the anthropometric spread), and :func:`proportioned` applies
them to a shape. The derivation: ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.registration.neutral_fit import RegistrationFit
from handpin.registration.similarity import Registration, umeyama
from handpin.shape.hand import DIGITS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.shape.hand import HandShape
    from handpin.types import FloatArray

PROPORTION_NAMES = (*DIGITS, "spacing")  # per-digit reach (segment lengths x factor), then base y x factor
# Each reach factor within 1 +- REACH_RANGE: a digit's segments +-20 % (adult hands against the default) and
# its MP / CM joint up to 20 % further out or in (index: 0.45 hand lengths, 18 % of its reach) add up to ~38 %.
REACH_RANGE = 0.40
SPACING_RANGE = 0.20  # the spacing factor within 1 +- this (the bases' y: +-20 %)
PROPORTION_RANGE = (REACH_RANGE,) * 5 + (SPACING_RANGE,)  # per factor of PROPORTION_NAMES
PROPORTION_SIGMA = 0.08  # [1] prior spread of each factor (per-segment anthropometric spread, a few per cent)
SIZE_SIGMA = 0.10  # [1] prior spread of the hand's size with no length given (adult hand lengths)
GIVEN_SIZE_SIGMA = 0.03  # [1] prior spread of a measured --hand-length (a ruler's +-5 mm on 0.2 m)
MARKER_SIGMA_MM = 2.0  # [mm] one hold marker's error: triangulation, and the hand not exactly at q = 0
_ITERATIONS = 60
_TOLERANCE = 1e-7


@dataclass(frozen=True, eq=False)
class ProportionFit:
    """The similarity and the coarse proportions of one neutral-pose hold against one model.

    Attributes:
        scale, rotation, translation: ``p_model = scale * rotation @ p_cam + translation``
            (the model being ``hand`` with ``factors`` applied).
        factors: (6,) :data:`PROPORTION_NAMES` factors (1 = the model's own).
        residual_mm: (6,) each marker's distance from its model place [mm]; NaN if unseen.
        rms_mm: RMS of the finite residuals [mm].
        cost: the least squares' cost: residuals over :data:`MARKER_SIGMA_MM` squared, plus the priors'.
    """

    scale: float
    rotation: FloatArray
    translation: FloatArray
    factors: FloatArray
    residual_mm: FloatArray
    rms_mm: float
    cost: float


def proportioned(shape: HandShape, factors: FloatArray | tuple[float, ...] | None) -> HandShape:
    """``shape`` with each digit's segment lengths times its reach factor and every base's y times the spacing."""
    if factors is None:
        return shape
    f = np.asarray(factors, dtype=np.float64)
    if f.shape != (len(PROPORTION_NAMES),) or not np.all(np.isfinite(f)) or not np.all(f > 0):
        raise InputError(f"proportions must be {len(PROPORTION_NAMES)} positive factors, got {factors!r}")
    if np.allclose(f, 1.0, rtol=0, atol=1e-12):
        return shape
    digits = {}
    for d, factor in zip(DIGITS, f[:5], strict=True):
        old = shape.digits[d]
        x, y, z = old.base
        digits[d] = type(old)((x, y * f[5], z), tuple(v * factor for v in old.lengths), old.dip_pip_ratio)
    return shape.replace(digits=digits)


def scaled(shape: HandShape, k: float) -> HandShape:
    """``shape`` made ``k`` times as large (every base, length, the forearm and the hand length)."""
    digits = {
        d: type(s)(tuple(k * v for v in s.base), tuple(k * v for v in s.lengths), s.dip_pip_ratio)  # type: ignore[arg-type]
        for d, s in shape.digits.items()
    }
    return shape.replace(digits=digits, hand_length=k * shape.hand_length, forearm_length=k * shape.forearm_length)


def neutral_design(hand: HandModel) -> tuple[FloatArray, FloatArray]:
    """(6, 3) markers at q = 0 and (6, 3, 6) their derivative by the proportion factors [m] (kept with the hand).

    At q = 0 each marker is an affine function of its digit's segment lengths and base,
    so the derivative is exact: a reach factor moves the marker along its digit by the
    part of its distance from the digit's base joint that the segments make, the spacing
    moves it along the palm's y by its base's y.
    """

    def build() -> tuple[FloatArray, FloatArray]:
        q0 = np.zeros(hand.nq)
        markers = hand.marker_positions(q0)
        keypoints = hand.keypoints(q0)
        J = np.zeros((len(markers), 3, len(PROPORTION_NAMES)))
        for k, name in enumerate(hand.marker_names):
            if name not in DIGITS:
                continue
            start = keypoints["thumb_cm" if name == "thumb" else f"{name}_mp"]
            axis = keypoints[f"{name}_tip"] - start
            axis /= np.linalg.norm(axis)
            J[k, :, DIGITS.index(name)] = ((markers[k] - start) @ axis) * axis
            J[k, 1, 5] = hand.shape.digits[name].base[1]  # the palm frame is the model's at q = 0
        for array in (markers, J):
            array.setflags(write=False)
        return markers, J

    return hand.memo(("registration.neutral_design",), build)


def fit_proportions(
    hand: HandModel,
    measured: FloatArray,
    *,
    free: bool = True,
    size_sigma: float | None = SIZE_SIGMA,
) -> ProportionFit:
    """Fit the similarity and (if ``free``) the proportions of ``hand`` to neutral markers.

    Alternates the closed-form similarity (Umeyama, its scale pulled toward 1 by the
    size prior) and the linear least squares of the factors (pulled toward 1 by
    :data:`PROPORTION_SIGMA`, kept within :data:`PROPORTION_RANGE`).

    Args:
        hand: the model (its own proportions are the prior's centre).
        measured: (6, 3) neutral-pose markers [m, camera frame], NaN = unseen (at least 3 seen).
        free: fit the proportions; False keeps the model's (a ``--shape``: only checked).
        size_sigma: the prior spread of the scale (relative); None = free scale, 0 = rigid.

    Raises:
        InputError: fewer than 3 markers seen, or collinear markers.
    """
    m0, J = neutral_design(hand)
    seen = np.all(np.isfinite(measured), axis=1)
    p = np.zeros(len(PROPORTION_NAMES))
    s, R, t = 1.0, np.eye(3), np.zeros(3)
    for _ in range(_ITERATIONS):
        targets = m0 + J @ p
        s, R, t = _similarity(measured, targets, size_sigma)
        if not free:
            break
        placed = s * measured @ R.T + t
        A = J[seen].reshape(-1, len(p))
        b = (placed - m0)[seen].reshape(-1)
        weight = (1.0 / (MARKER_SIGMA_MM * 1e-3)) ** 2
        normal = weight * A.T @ A + np.eye(len(p)) / PROPORTION_SIGMA**2
        new = np.clip(np.linalg.solve(normal, weight * A.T @ b), -np.asarray(PROPORTION_RANGE), PROPORTION_RANGE)
        done = np.abs(new - p).max() < _TOLERANCE
        p = new
        if done:
            break
    targets = m0 + J @ p
    residual_mm = np.linalg.norm(s * measured @ R.T + t - targets, axis=1) * 1e3
    rms_mm = float(np.sqrt(np.nanmean(residual_mm**2)))
    cost = float(np.nansum((residual_mm / MARKER_SIGMA_MM) ** 2) + np.sum((p / PROPORTION_SIGMA) ** 2))
    if size_sigma:
        cost += math.log(s) ** 2 / size_sigma**2
    return ProportionFit(s, R, t, 1.0 + p, residual_mm, rms_mm, cost)


def _similarity(
    measured: FloatArray, targets: FloatArray, size_sigma: float | None
) -> tuple[float, FloatArray, FloatArray]:
    """Umeyama's similarity, its scale pulled toward 1 by a prior of relative spread ``size_sigma``."""
    _, R, _ = umeyama(measured, targets, with_scale=False)
    seen = np.all(np.isfinite(measured), axis=1)
    a = measured[seen] - measured[seen].mean(axis=0)
    b = targets[seen] - targets[seen].mean(axis=0)
    if size_sigma is None or size_sigma > 0:
        prior = 0.0 if size_sigma is None else (MARKER_SIGMA_MM * 1e-3 / size_sigma) ** 2
        s = float((np.sum(b * (a @ R.T)) + prior) / (np.sum(a * a) + prior))
    else:
        s = 1.0
    t = targets[seen].mean(axis=0) - s * R @ measured[seen].mean(axis=0)
    return s, R, t


def size_prior(with_scale: bool, free: bool) -> float:
    """The scale's prior spread of a neutral fit (``fit_proportions``'s ``size_sigma``).

    :data:`SIZE_SIGMA` when the registration keeps the scale; else :data:`GIVEN_SIZE_SIGMA` about
    the model's length, or 0 (rigid) for a person's own shape (not ``free``).
    """
    return SIZE_SIGMA if with_scale else (GIVEN_SIZE_SIGMA if free else 0.0)


def coarse_registration(
    hand: HandModel, measured: FloatArray, *, with_scale: bool = True, free: bool = True
) -> RegistrationFit:
    """The neutral fit of ``hand`` with the coarse proportions (``free``), as a registration to track with.

    ``with_scale``: the registration keeps the fitted scale (the model's size stays, the
    paper's way); else the size is a prior (:data:`GIVEN_SIZE_SIGMA` about the model's
    hand length), and the registration is rigid with the model made the fitted size
    (its ``hand_length``). Not ``free`` (a person's own shape): rigid, the shape only checked.
    """
    fit = fit_proportions(hand, measured, free=free, size_sigma=size_prior(with_scale, free))
    factors = tuple(float(f) for f in fit.factors) if free else None
    if with_scale or not free:
        registration = Registration(fit.scale, fit.rotation, fit.translation, hand.hand_length, hand.side, factors)
        residual = fit.residual_mm
    else:
        length = hand.hand_length / fit.scale
        registration = Registration(1.0, fit.rotation, fit.translation / fit.scale, length, hand.side, factors)
        residual = fit.residual_mm / fit.scale
    rms = float(np.sqrt(np.nanmean(residual**2)))
    return RegistrationFit(registration, residual, rms, registration.hand_length or hand.hand_length, fit.cost)


def registration_shape(registration: Registration, base: HandShape | None = None) -> HandShape | None:
    """The shape a registration with proportions was fitted for (None without them).

    ``base``: the shape whose proportions were fitted (default: the default shape of
    the registration's side), made the registration's hand length.
    """
    if registration.proportions is None:
        return None
    from handpin.shape.hand import HandShape

    if base is None:
        base = HandShape.default(registration.hand_length or 0.20, registration.side or "right")
    elif registration.hand_length is not None and abs(base.hand_length - registration.hand_length) > 1e-9:
        base = scaled(base, registration.hand_length / base.hand_length)
    return proportioned(base, registration.proportions)
