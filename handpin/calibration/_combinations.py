"""Which combinations of the shape parameters a range-of-motion fit determined, and holding the rest at the prior.

The fit's first pass gives the shape's posterior covariance; in units of the prior's
standard deviations its eigenvectors with a small spread are what the motion determined
(a finger's reach: its MP joint's place plus its segments), the others are held exactly
at the prior in the second pass (the split of that reach between them). A parameter the
determined combinations hardly touch (a distal phalanx, a DIP/PIP ratio) is held whole.
The derivation: ``docs/shape.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from handpin.calibration._chain import PARAMETERS
from handpin.calibration._solver import GAUGE, determined_directions

if TYPE_CHECKING:
    from handpin.types import BoolArray, FloatArray

WHOLE = 0.1  # a parameter the determined combinations carry less than this share of (its prior variance) is held whole
LINKED = 0.5  # parameters the held combinations correlate more than this are reported together


def determined_combinations(cov: FloatArray, sigma0: FloatArray) -> tuple[FloatArray, BoolArray]:
    """(K, N_SHAPE) orthonormal rows spanning what the fit determined, and the parameters held whole.

    The determined combinations are :func:`~handpin.calibration._solver.determined_directions`; a
    parameter they carry less than :data:`WHOLE` of (a distal phalanx, a DIP/PIP ratio) is held
    whole: taken out of them, so what they determine is shared among the others. In prior
    standard deviations.
    """
    free = ~np.isin(PARAMETERS, GAUGE)
    determined = determined_directions(cov, sigma0, free)
    whole = free & (np.sum(determined**2, axis=0) < WHOLE)
    determined[:, whole] = 0.0
    if len(determined):
        _, s, vt = np.linalg.svd(determined, full_matrices=False)
        determined = vt[s > 1e-6]
    return determined, whole


def together(held: FloatArray, out: BoolArray, combined: tuple[str, ...]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Each of ``combined`` with the parameters it was determined together with: (name, partners).

    Its partners are those the projector onto the held combinations correlates it with by more
    than :data:`LINKED` (it does not depend on how the rows are chosen), and at least the most
    correlated one; ``out`` (held whole, the gauge) are no one's partners.
    """
    P = held.T @ held
    d = np.sqrt(np.maximum(np.diag(P), 1e-30))
    corr = np.abs(P) / np.outer(d, d)
    corr[:, out] = 0.0
    np.fill_diagonal(corr, 0.0)
    pairs = []
    for name in combined:
        row = corr[PARAMETERS.index(name)]
        linked = (row > LINKED) | (row == row.max())
        pairs.append((name, tuple(PARAMETERS[j] for j in np.flatnonzero(linked & (row > 0)))))
    return tuple(pairs)


def complement(determined: FloatArray) -> FloatArray:
    """Orthonormal rows spanning what ``determined`` does not, the gauge aside: the combinations held."""
    free = ~np.isin(PARAMETERS, GAUGE)
    values, vectors = np.linalg.eigh(np.diag(free.astype(float)) - determined.T @ determined)
    return np.asarray(vectors[:, values > 0.5].T)


def at_prior(theta: FloatArray, theta0: FloatArray, sigma0: FloatArray, determined: FloatArray) -> FloatArray:
    """``theta`` moved from the prior only along the ``determined`` combinations: the rest exactly the prior's."""
    white = determined.T @ (determined @ ((theta - theta0) / sigma0))
    return np.asarray(theta0 + sigma0 * white)
