"""The hand's joint angles: CCD IK warm-started from the last solution, and the output filter."""

from __future__ import annotations

from typing import TYPE_CHECKING

from handpin.filters import OneEuroFilter
from handpin.ik.ccd import solve_ccd
from handpin.ik.config import CCDConfig

if TYPE_CHECKING:
    from handpin.ik.problem import IKResult
    from handpin.model import HandModel
    from handpin.stages.config import SmoothingConfig
    from handpin.types import FloatArray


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

    def solve(self, targets: FloatArray) -> IKResult:
        """Fit the model's markers to ``targets`` (6, 3) [m, model frame], from the last solution."""
        result = solve_ccd(self.hand, targets, q0=self.q, config=self._config)
        self.q = result.q
        return result

    def output(self, t: float) -> FloatArray:
        """The joint angles to report at time ``t`` [s]: the last solution, filtered."""
        return self.q if self._filter is None else self._filter(self.q, t)
