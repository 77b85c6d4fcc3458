"""The model's hand length that best fits a user's neutral-pose markers, with its rigid registration.

Recommended over fitting the scale: the residuals stay in true millimetres.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

from handpin.exceptions import CalibrationError, InputError
from handpin.minimize import golden_section
from handpin.registration.neutral_fit import RegistrationFit, estimate_registration, neutral_markers

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike

HAND_LENGTH_BOUNDS = (0.14, 0.26)  # [m] search range of fit_hand_length, adult hands with margin


def fit_hand_length(
    samples_cam: ArrayLike,
    side: str = "right",
    *,
    bounds: tuple[float, float] = HAND_LENGTH_BOUNDS,
    tolerance: float = 2.5e-4,
    load: Callable[..., HandModel] | None = None,
    **model_options: Any,
) -> RegistrationFit:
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
            fits[length] = estimate_registration(
                load(hand_length=length, side=side, **model_options), neutral, with_scale=False
            )
        return fits[length].rms_mm

    best = golden_section(rms, lo, hi, tolerance)
    if min(best - lo, hi - best) < tolerance:
        raise CalibrationError(
            f"the best-fit hand length {best:.3f} m is at the edge of the search range {lo:g}..{hi:g} m; "
            "check that the hand is in the neutral pose and the markers are on the right fingers"
        )
    return fits[best]
