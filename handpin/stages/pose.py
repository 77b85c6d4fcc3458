"""The hand's joint angles: CCD IK warm-started from the last solution, and the output filter."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from handpin.filters import OneEuroFilter
from handpin.ik.ccd import solve_ccd
from handpin.ik.config import CCDConfig
from handpin.stages.one_image import nearest_on_rays

if TYPE_CHECKING:
    from handpin.ik.problem import IKResult
    from handpin.model import HandModel
    from handpin.stages.config import SmoothingConfig
    from handpin.types import BoolArray, FloatArray

# A filled-in marker (a guess from its last sightings) the model cannot meet within this [m] together with the
# others is a wrong guess: twice the 4 mm RMS that a real hand's coarse fit may leave at its markers (the same
# bound as the registration's for a marker off its place, ``registration.neutral_check.OFF_MM``).
GUESS_OFF_M = 0.008


class PoseSolver:
    """Owns the warm start (the last solution) and the One Euro filter of the output.

    Args:
        hand: the model to fit.
        ik: the CCD configuration (None = handpin's default, with priors).
        smoothing: the output filter's parameters, or None for none.
    """

    def __init__(self, hand: HandModel, ik: CCDConfig | None, smoothing: SmoothingConfig | None) -> None:
        self.hand = hand
        self._config = ik or CCDConfig()
        self._filter = (
            None if smoothing is None else OneEuroFilter(smoothing.min_cutoff, smoothing.beta, smoothing.d_cutoff)
        )
        self.q: FloatArray = hand.neutral()  # the last solution, the next frame's warm start

    def restart(self) -> None:
        """Start again from the neutral pose (the filter keeps its state)."""
        self.q = self.hand.neutral()

    def reset(self) -> None:
        """Forget the last solution and the filter's state."""
        if self._filter is not None:
            self._filter.reset()
        self.restart()

    def solve(
        self,
        targets: FloatArray,
        rays: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        guessed: BoolArray | None = None,
    ) -> IKResult:
        """Fit the model's markers to ``targets`` (6, 3) [m, model frame], from the last solution.

        ``rays``: (origins, unit directions) (6, 3) each, and spans (6, 2) [model frame], of markers seen
        in one image only (NaN rows for the others; their ``targets`` rows are ignored; a span is the
        stretch of its ray the marker's blob size allows, NaN = unbounded). The model is fitted
        without them first; each one then aims at its ray (its point nearest the model's marker,
        re-chosen as the fit goes: :func:`~handpin.ik.ccd.solve_ccd`'s ``rays``). ``targets`` gets
        those rows, the rays' points nearest the final model's markers (in place).

        ``guessed``: (6,) the targets filled in rather than measured, or found again outside their
        gate. One the fit leaves further than :data:`GUESS_OFF_M` from its marker is dropped (its
        ``targets`` row becomes NaN) and the frame is fitted again without it: an extrapolation that
        ran away from a fast finger would otherwise drag the measured markers' fit along.
        """
        start = self.q
        result = self._solve(targets, rays)
        if guessed is not None and (off := guessed & (result.marker_error > GUESS_OFF_M)).any():
            targets[off] = np.nan
            self.q = start
            result = self._solve(targets, rays)
        return result

    def _solve(self, targets: FloatArray, rays: tuple[FloatArray, FloatArray, FloatArray] | None) -> IKResult:
        """One fit of ``targets`` (and ``rays``) from the last solution, as :meth:`solve` describes."""
        if rays is None or not (one := np.isfinite(rays[0]).all(axis=1)).any():
            result = solve_ccd(self.hand, targets, q0=self.q, config=self._config)
            self.q = result.q
            return result
        targets[one] = np.nan
        first = solve_ccd(self.hand, targets, q0=self.q, config=self._config)
        origins, directions, span = rays
        marker = self.hand.marker_positions(first.q)[one]
        targets[one] = nearest_on_rays(marker, origins[one], directions[one], span[one])
        result = solve_ccd(
            self.hand, targets, q0=first.q, config=self._config, rays=(origins, directions), ray_span=span
        )
        assert result.targets is not None  # solve_ccd's results carry them
        targets[one] = result.targets[one]  # the rays' points it ended at
        self.q = result.q
        return result

    def output(self, t: float) -> FloatArray:
        """The joint angles to report at time ``t`` [s]: the last solution, filtered."""
        return self.q if self._filter is None else self._filter(self.q, t)
