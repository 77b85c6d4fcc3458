"""The marker without which the other neutral-pose markers fit best: :func:`odd_marker`.

:func:`~handpin.registration.neutral_check.check_neutral_fit` uses it to name a
marker that is off its place, and to decide whether the fit may do without it.
A fingertip marker's distance from where the others place it has a part its own
digit's reach explains (a longer finger) and a part no proportion explains
(:attr:`OddMarker.unexplained_mm`): only the second is evidence of a marker off
the hand. See ``docs/tracking.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.registration.proportions import fit_proportions, neutral_design
from handpin.shape.hand import DIGITS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import FloatArray


@dataclass(frozen=True)
class OddMarker:
    """The marker without which the others fit best.

    Attributes:
        rms_mm: RMS residual of the others' fit [mm].
        index: the marker's index.
        distance_mm: its distance from where the others' fit places it [mm].
        unexplained_mm: that distance less its component along its own digit, which the
            digit's reach would absorb [mm]; the whole distance for the wrist marker.
    """

    rms_mm: float
    index: int
    distance_mm: float
    unexplained_mm: float


def odd_marker(hand: HandModel, measured: FloatArray, *, free: bool, size_sigma: float | None) -> OddMarker | None:
    """Each seen marker left out in turn: the one without which the others fit best, or None.

    Its distance is from where the fit of the others places it (a least-squares
    fit of all six spreads one bad marker's error over the others). None with too
    few markers to leave one out.

    Args:
        hand: the model (its own proportions are the prior's centre).
        measured: (6, 3) neutral-pose markers [m, camera frame], NaN = unseen.
        free: fit the proportions (as :func:`~handpin.registration.proportions.fit_proportions`).
        size_sigma: the scale's prior spread (as :func:`~handpin.registration.proportions.fit_proportions`).
    """
    m0, J = neutral_design(hand)
    seen = np.flatnonzero(np.all(np.isfinite(measured), axis=1))
    best: OddMarker | None = None
    if len(seen) <= 3:
        return None
    for k in seen:
        rest = measured.copy()
        rest[k] = np.nan
        try:
            fit = fit_proportions(hand, rest, free=free, size_sigma=size_sigma)
        except InputError:
            continue
        offset = fit.scale * measured @ fit.rotation.T + fit.translation - (m0 + J @ (fit.factors - 1.0))
        distance = np.linalg.norm(offset, axis=1)
        rms = float(np.sqrt(np.mean(distance[seen[seen != k]] ** 2))) * 1e3
        if best is None or rms < best.rms_mm:
            best = OddMarker(rms, int(k), float(distance[k]) * 1e3, _unexplained(hand, J, int(k), offset[k]) * 1e3)
    return best


def _unexplained(hand: HandModel, J: FloatArray, k: int, offset: FloatArray) -> float:
    """[m] the part of marker ``k``'s ``offset`` (3,) that its own digit's reach cannot take up."""
    name = hand.marker_names[k]
    if name not in DIGITS:
        return float(np.linalg.norm(offset))
    axis = J[k, :, DIGITS.index(name)]
    axis = axis / np.linalg.norm(axis)
    return float(np.linalg.norm(offset - (offset @ axis) * axis))
