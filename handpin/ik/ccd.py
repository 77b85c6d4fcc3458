"""Cyclic Coordinate Descent inverse kinematics on the Pinocchio hand model.

:func:`solve_ccd` is the method of Fujiki et al. 2004, section 3.4: the
elbow, then the wrist, then each digit from its last joint back to its MP
(thumb: CM) joint, each joint turned by the exact minimiser of the weighted
squared target error about its axis, capped (damping), clamped into its limits
and undone if it made things worse; repeated until every target is within
``tol`` or the sweep cap. Geometry comes from Pinocchio: every sweep starts
from ``computeJointJacobians`` (each joint's world axis and a point on it) and
the frame placements ``oMf`` of the targets; within a sweep the cached target
points are moved rigidly with each accepted turn, and the joint geometry is
re-read after a stage that moved. The returned errors are Pinocchio FK at the
returned q.

The priors of :mod:`handpin.ik.priors` (DIP-PIP coupling, rest pull, temporal
smoothness) enter every 1-D step as quadratic terms. Six markers leave a null
space that only the priors decide, and inside one 1-D step the priors are
orders of magnitude weaker than the markers, so plain CCD with priors reaches
the markers long before the priors' optimum. By default (``CCDConfig()``) the
null space is taken out of the 1-D steps instead:

* the DIP-PIP coupling is hard (``hard_coupling``): a finger's PIP step turns
  the DIP along (:mod:`handpin.ik._steps`) and there is no DIP step, so each
  finger has three coordinates for its three-dimensional marker;
* the arm steps (the paper's stages 1-2) are palm steps (:mod:`handpin.ik._palm`):
  each arm joint turns by the minimiser of the objective in which the digits
  follow it, so the palm takes the orientation that leaves the digits closest
  to their priors; each digit then moves to the minimiser of its own
  linearised problem (``digit_blocks``), the stage is checked by Pinocchio FK
  and undone if the objective went up;
* the digits' exact 1-D steps run in the final sweep (``every_sweep``), for
  every digit whose block did not land where its linearised model said
  (``settled``): they remove what the linearisation left.

On the IK benchmark (``scripts/benchmark.py ik``) that reaches the accuracy of
damped least squares on the same objective in one or two sweeps.
``CCDConfig.paper()`` switches all of that off: plain CCD as in the paper; and
``CCDConfig(palm_steps=False, hard_coupling=False)`` is the earlier variant
whose arm steps weigh the tips by what the digits can still do
(:mod:`handpin.ik._sweep`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from handpin.checks import is_nonnegative, is_positive
from handpin.exceptions import InputError
from handpin.ik._plan import COUPLED, build_plan
from handpin.ik._sweep import Sweep
from handpin.ik.priors import Priors, prior_terms
from handpin.ik.problem import IKResult, finish, prepare

__all__ = ["CCDConfig", "IKResult", "solve_ccd"]


def _check_common(cfg):
    """Validate (and normalise) the ``weights`` and ``priors`` fields shared with DLSConfig."""
    if cfg.weights is not None:
        try:
            weights = tuple(float(w) for w in cfg.weights)
        except (TypeError, ValueError):
            raise InputError(f"weights must be None or a sequence of numbers >= 0, got {cfg.weights!r}") from None
        if not all(0 <= w < math.inf for w in weights):
            raise InputError(f"weights must be finite and >= 0, got {weights}")
        object.__setattr__(cfg, "weights", weights)
    if not isinstance(cfg.priors, Priors):
        raise InputError(f"priors must be a handpin.ik.priors.Priors, got {type(cfg.priors).__name__}")


def _positive(name, value, integer=False):
    if not is_positive(value) or (integer and not isinstance(value, int)):
        raise InputError(f"{name} must be a positive {'integer' if integer else 'number'}, got {value!r}")


@dataclass(frozen=True)
class CCDConfig:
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
            would place them (see :mod:`handpin.ik._sweep`); 1: the paper's arm
            steps, every target alike.
        priors: the priors (default on); ``Priors.none()`` for the paper's plain CCD.
        hard_coupling: with the priors' DIP-PIP coupling on, hold DIP = ratio x PIP exactly
            (each seen finger's DIP is set so at the start): the coupled PIP + DIP step is the
            finger's one flexion coordinate, so a finger has three for its 3-D marker and the
            finger's own null space (MP vs PIP vs DIP) is gone.
        palm_steps: turn each arm joint with the digits following, at the minimiser of the
            objective reduced to the arm (:mod:`handpin.ik._palm`), which is what resolves the
            palm-orientation null space (wrist pitch / yaw, elbow roll vs the digits). Needs a
            prior on every digit joint and one target per digit (e.g. the six markers); else
            the arm steps of ``arm_tip_weight``.
        digit_blocks: after the palm steps, move each digit to the minimiser of its own
            linearised problem (a closed-form block update of its 3-6 joints); False: the
            digits only follow the arm to first order.
        palm_passes: cyclic passes over the arm joints within one palm stage.
        settled: [m] convergence test of a digit block: a digit whose marker is within this
            of where its block's linearised model put it is at the minimum of its own problem
            and takes no 1-D steps in that sweep (0: every digit steps; then CCD is about 25 %
            slower at the same accuracy on the IK benchmark).
        every_sweep: run the digits' exact 1-D steps in every sweep; False (faster): only in
            the final sweep (the last, or the one whose palm stage reached ``tol`` or stalled),
            earlier sweeps update the digits as blocks.
    """

    tol: float = 0.5e-3
    max_sweeps: int = 30
    max_step: float = 0.35
    stall: float = 0.2
    weights: tuple[float, ...] | None = None
    arm_tip_weight: float | None = None
    priors: Priors = field(default_factory=Priors)
    hard_coupling: bool = True
    palm_steps: bool = True
    digit_blocks: bool = True
    palm_passes: int = 16
    settled: float = 0.1e-3
    every_sweep: bool = False

    def __post_init__(self):
        _positive("tol", self.tol)
        _positive("palm_passes", self.palm_passes, integer=True)
        if not is_nonnegative(self.settled):
            raise InputError(f"settled must be a distance >= 0 in metres, got {self.settled!r}")
        for name in ("hard_coupling", "palm_steps", "digit_blocks", "every_sweep"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.arm_tip_weight is not None and (
                not isinstance(self.arm_tip_weight, (int, float)) or not 0 < self.arm_tip_weight <= 1):
            raise InputError(f"arm_tip_weight must be None or in (0, 1], got {self.arm_tip_weight!r}")
        _positive("max_sweeps", self.max_sweeps, integer=True)
        _positive("max_step", self.max_step)
        if not isinstance(self.stall, (int, float)) or not 0 <= self.stall < 1:
            raise InputError(f"stall must be a fraction in [0, 1), got {self.stall!r}")
        _check_common(self)

    @classmethod
    def paper(cls, **overrides) -> "CCDConfig":
        """Plain CCD as in Fujiki et al. 2004: limits, damping and the warm start, no priors."""
        return cls(priors=Priors.none(), arm_tip_weight=1.0, hard_coupling=False, palm_steps=False,
                   digit_blocks=False, settled=0.0, **overrides)


def solve_ccd(hand, targets, q0=None, config: CCDConfig | None = None, frames=None, q_prev=None) -> IKResult:
    """Fit the hand to target points by CCD.

    Args:
        hand: a :class:`handpin.model.HandModel`.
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
    cfg = CCDConfig() if config is None else config
    if not isinstance(cfg, CCDConfig):
        raise InputError(f"config must be a CCDConfig, got {type(cfg).__name__}")
    if q_prev is None:
        q_prev = q0
    problem = prepare(hand, targets, q0, frames, q_prev, cfg.weights)
    hard = cfg.hard_coupling and cfg.priors.coupled
    plan = build_plan(hand, problem.frame_ids, tuple(problem.seen.tolist()), cfg.priors.coupled, hard)
    terms = prior_terms(hand, cfg.priors, problem.q_prev)
    sweep = Sweep(hand, problem, plan, terms, cfg)
    q = problem.q0.tolist()
    if hard:  # start on the constraint: DIP = ratio x PIP for every finger the plan drives
        lower, upper = hand.lower, hand.upper
        for step in plan.stages[2]:
            if step.kind == COUPLED:
                d = step.partner
                q[d] = min(max(terms.ratio * q[step.qi], lower[d]), upper[d])
    sweeps = 0
    while sweep.palm is not None and sweeps < cfg.max_sweeps and sweep.seen:
        out = sweep.run_palm(q, check_first=sweeps == 0, last=sweeps + 1 == cfg.max_sweeps)
        if out is None:
            break
        sweeps += 1
        gain, err2, worst, final = out
        if final and (worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2 or not cfg.every_sweep):
            break
    while sweep.palm is None and sweeps < cfg.max_sweeps and sweep.seen:
        out = sweep.run(q, check_first=sweeps == 0)
        if out is None:  # the start is already within tol
            break
        sweeps += 1
        gain, err2, worst = out
        if worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2:
            break
    return finish(hand, problem, np.array(q), sweeps, cfg.tol)
