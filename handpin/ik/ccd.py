"""Cyclic Coordinate Descent IK on the Pinocchio hand model (Fujiki et al. 2004, section 3.4).

:func:`solve_ccd` runs the paper's sweeps (elbow, wrist, then each digit from its
last joint back) with exact 1-D steps, capped, clamped into the limits and undone
if they made things worse; by default with the priors of :mod:`handpin.ik.priors`,
the hard DIP-PIP coupling and palm steps that settle the markers' null space.
How and why: ``docs/ik.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin.checks import is_nonnegative
from handpin.exceptions import InputError
from handpin.ik._plan import COUPLED, Plan, build_plan
from handpin.ik._sweep import Sweep
from handpin.ik.config import SolverConfig, check_positive
from handpin.ik.priors import Priors, prior_terms
from handpin.ik.problem import IKResult, finish, prepare

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike

__all__ = ["CCDConfig", "IKResult", "solve_ccd"]


@dataclass(frozen=True, kw_only=True)
class CCDConfig(SolverConfig):
    """Settings of :func:`solve_ccd`.

    Attributes:
        tol: [m] converged when every seen target is within this distance.
        max_sweeps: cap on the sweeps (elbow, wrist, digits) per solve.
        max_step: [rad] damping: the largest turn of one joint in one step.
        stall: stop early when a sweep lowers the objective by less than this
            fraction of the squared target error: noisy targets are never all
            within ``tol``, and a warm-started tracker carries what is left to
            the next frame.
        weights: (K,) per-target weights >= 0 (None: all 1), in target order.
        arm_tip_weight: factor on the weight, in the elbow and wrist steps, of a
            target a digit can still move (a fingertip). None: the digits' prior
            stiffness, with the tips placed as the digits at their prior centre
            would place them; 1: the paper's arm steps, every target alike.
        priors: the priors (default on); ``Priors.none()`` for the paper's plain CCD.
        hard_coupling: with the priors' DIP-PIP coupling on, hold DIP = ratio x PIP exactly
            (each seen finger's DIP is set so at the start): the coupled PIP + DIP step is the
            finger's one flexion coordinate, so a finger has three for its 3-D marker.
        palm_steps: turn each arm joint with the digits following, at the minimiser of the
            objective reduced to the arm, which resolves the palm-orientation null space.
            Needs a prior on every digit joint and one target per digit (e.g. the six
            markers); else the arm steps of ``arm_tip_weight``.
        digit_blocks: after the palm steps, move each digit to the minimiser of its own
            linearised problem (a closed-form block update of its 3-6 joints); False: the
            digits only follow the arm to first order.
        palm_passes: cyclic passes over the arm joints within one palm stage.
        settled: [m] a digit whose marker is within this of where its block's linearised
            model put it takes no 1-D steps in that sweep (0: every digit steps, slower at
            the same accuracy).
        every_sweep: run the digits' exact 1-D steps in every sweep; False (faster): only in
            the final sweep (the last, or the one whose palm stage reached ``tol`` or stalled),
            earlier sweeps update the digits as blocks.

    Every field is keyword-only. ``docs/ik.md`` explains the palm steps, the blocks and
    the arm tip weights.
    """

    max_sweeps: int = 30
    arm_tip_weight: float | None = None
    hard_coupling: bool = True
    palm_steps: bool = True
    digit_blocks: bool = True
    palm_passes: int = 16
    settled: float = 0.1e-3
    every_sweep: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("max_sweeps", self.max_sweeps, integer=True)
        check_positive("palm_passes", self.palm_passes, integer=True)
        if not is_nonnegative(self.settled):
            raise InputError(f"settled must be a distance >= 0 in metres, got {self.settled!r}")
        for name in ("hard_coupling", "palm_steps", "digit_blocks", "every_sweep"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.arm_tip_weight is not None and (
                not isinstance(self.arm_tip_weight, (int, float)) or not 0 < self.arm_tip_weight <= 1):
            raise InputError(f"arm_tip_weight must be None or in (0, 1], got {self.arm_tip_weight!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> CCDConfig:
        """Plain CCD as in Fujiki et al. 2004: limits, damping and the warm start, no priors."""
        return cls(priors=Priors.none(), arm_tip_weight=1.0, hard_coupling=False, palm_steps=False,
                   digit_blocks=False, settled=0.0, **overrides)


def _onto_coupling(q: list[float], plan: Plan, ratio: tuple[float, ...], hand: HandModel) -> None:
    """Set DIP = ratio x PIP (within the DIP's limits; ``ratio`` per joint) for every coupled finger of the plan."""
    lower, upper = hand.lower, hand.upper
    for step in plan.stages[2]:
        if step.kind == COUPLED:
            d = step.partner
            q[d] = min(max(ratio[step.qi] * q[step.qi], lower[d]), upper[d])


def _run(sweep: Sweep, q: list[float], cfg: CCDConfig) -> int:
    """Sweep until every target is within ``tol``, the objective stalls or ``max_sweeps``; the sweeps run."""
    sweeps = 0
    if sweep.palm is not None:
        while sweeps < cfg.max_sweeps and sweep.seen:
            palm_out = sweep.run_palm(q, check_first=sweeps == 0, last=sweeps + 1 == cfg.max_sweeps)
            if palm_out is None:  # the start is already within tol
                break
            sweeps += 1
            gain, err2, worst, final = palm_out
            if final and (worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2 or not cfg.every_sweep):
                break
        return sweeps
    while sweeps < cfg.max_sweeps and sweep.seen:
        out = sweep.run(q, check_first=sweeps == 0)
        if out is None:
            break
        sweeps += 1
        gain, err2, worst = out
        if worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2:
            break
    return sweeps


def solve_ccd(hand: HandModel, targets: ArrayLike, q0: ArrayLike | None = None, config: CCDConfig | None = None,
              frames: Sequence[str] | None = None, q_prev: ArrayLike | None = None) -> IKResult:
    """Fit the hand to target points by CCD.

    Args:
        hand: the hand model.
        targets: (K, 3) [m] in the model frame; a row with NaN is a target not
            seen this frame and is ignored.
        q0: (27,) start [rad], e.g. the previous frame's solution (default q = 0).
        config: :class:`CCDConfig` (default: priors on).
        frames: K keypoint or frame names the rows aim at (default the six
            ``<marker>_marker`` frames in ``MARKER_NAMES`` order).
        q_prev: the previous frame's q for the smoothness prior (default ``q0``;
            no smoothness when both are None).

    Returns:
        :class:`IKResult` with q within the limits and errors by Pinocchio FK.
    """
    cfg = CCDConfig.resolve(config)
    if q_prev is None:
        q_prev = q0
    problem = prepare(hand, targets, q0, frames, q_prev, cfg.weights)
    hard = cfg.hard_coupling and cfg.priors.coupled
    plan = build_plan(hand, problem.frame_ids, tuple(problem.seen.tolist()), cfg.priors.coupled, hard)
    terms = prior_terms(hand, cfg.priors, problem.q_prev)
    sweep = Sweep(hand, problem, plan, terms, cfg)
    q = problem.q0.tolist()
    if hard:  # start on the constraint
        _onto_coupling(q, plan, terms.ratio, hand)
    sweeps = _run(sweep, q, cfg)
    return finish(hand, problem, np.array(q), sweeps, cfg.tol)
