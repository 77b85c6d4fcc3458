"""The neutral-pose fit: the similarity that lands a hold's markers on the model's markers at q = 0.

:func:`estimate_registration` fits the scale too (the paper's section 3.3); with
``with_scale=False`` it is rigid, as :func:`~handpin.registration.hand_length.fit_hand_length`
uses it. Whether a fit may be used: :mod:`~handpin.registration.neutral_check`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.registration.similarity import Registration, umeyama

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray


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
        cost: the coarse fit's cost (residuals and priors,
            :func:`~handpin.registration.proportions.fit_proportions`); NaN for a plain similarity.
    """

    registration: Registration
    marker_residual_mm: FloatArray
    rms_mm: float
    hand_length: float
    cost: float = float("nan")


def neutral_markers(samples_cam: ArrayLike, n_markers: int = 6) -> FloatArray:
    """(F, M, 3) or (M, 3) camera-frame samples (m) -> (M, 3) per-marker median, NaNs ignored.

    A marker never seen gives a NaN row.
    """
    samples = np.asarray(samples_cam, dtype=np.float64)
    if samples.ndim == 2:
        samples = samples[np.newaxis]
    if samples.ndim != 3 or samples.shape[1:] != (n_markers, 3) or len(samples) == 0:
        raise InputError(
            f"samples_cam must be (F, {n_markers}, 3) metres (frames, markers, xyz), got {np.shape(samples_cam)}"
        )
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
            (see :func:`~handpin.registration.hand_length.fit_hand_length`, the
            recommended way).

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
    rms_mm = float(np.sqrt(np.nanmean(residual_mm**2)))
    return RegistrationFit(registration, residual_mm, rms_mm, hand.hand_length)
