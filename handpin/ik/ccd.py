"""Cyclic Coordinate Descent IK on the Pinocchio hand model (Fujiki et al. 2004, section 3.4).

:func:`solve_ccd` runs the paper's sweeps (elbow, wrist, then each digit from its
last joint back) with exact 1-D steps, capped, clamped into the limits and undone
if they made things worse; by default with the priors of :mod:`handpin.ik.priors`,
the hard DIP-PIP coupling and palm steps that settle the markers' null space.
How and why: ``docs/ik.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.ik._plan import COUPLED, Plan, build_plan
from handpin.ik._sweep import Sweep
from handpin.ik.config import CCDConfig
from handpin.ik.priors import prior_terms
from handpin.ik.problem import IKResult, finish, prepare

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

__all__ = ["IKResult", "solve_ccd"]


def _onto_coupling(q: list[float], plan: Plan, ratio: tuple[float, ...], hand: HandModel) -> None:
    """Set DIP = ratio x PIP (within the DIP's limits; ``ratio`` per joint) for every coupled finger of the plan."""
    lower, upper = hand.lower, hand.upper
    for step in plan.stages[2]:
        if step.kind == COUPLED:
            d = step.partner
            q[d] = min(max(ratio[step.qi] * q[step.qi], lower[d]), upper[d])


def _run(sweep: Sweep, q: list[float], cfg: CCDConfig) -> int:
    """Sweep until every target is within ``tol`` or the objective stalls, and the rays' depths have settled.

    Returns the sweeps run (at most ``max_sweeps``).
    """
    sweeps = 0
    if sweep.palm is not None:
        while sweeps < cfg.max_sweeps and sweep.seen:
            palm_out = sweep.run_palm(q, check_first=sweeps == 0, last=sweeps + 1 == cfg.max_sweeps)
            if palm_out is None:  # the start is already within tol
                break
            sweeps += 1
            gain, err2, worst, final = palm_out
            stop = worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2 or not cfg.every_sweep
            if final and stop and sweep.rays_settled():  # a ray's depth, which only the priors move, has settled
                break
        return sweeps
    while sweeps < cfg.max_sweeps and sweep.seen:
        out = sweep.run(q, check_first=sweeps == 0)
        if out is None:
            break
        sweeps += 1
        gain, err2, worst = out
        if (worst < sweep.tol2 or 2.0 * gain <= cfg.stall * err2) and sweep.rays_settled():
            break
    return sweeps


def _checked_rays(rays: tuple[FloatArray, FloatArray], k: int) -> tuple[FloatArray, FloatArray]:
    """``rays`` as (K, 3) origins and unit directions (NaN rows: no ray), or an InputError saying what is expected."""
    origins, directions = (np.asarray(a, dtype=float) for a in rays)
    if origins.shape != (k, 3) or directions.shape != (k, 3):
        raise InputError(
            f"rays must be (origins, directions) of shape ({k}, 3) each, one row per target, "
            f"got {origins.shape} and {directions.shape}"
        )
    length = np.linalg.norm(directions, axis=1, keepdims=True)
    if np.any(length[np.isfinite(length)] == 0):
        raise InputError("a ray's direction must not be zero")
    return origins, directions / length


def _checked_span(span: ArrayLike, k: int) -> FloatArray:
    """``span`` as (K, 2) float, or an InputError saying what is expected."""
    out = np.asarray(span, dtype=float)
    if out.shape != (k, 2) or np.any(out[:, 0] > out[:, 1]):
        raise InputError(f"ray_span must be ({k}, 2) (nearest, farthest) distances along the rays, got {out.shape}")
    return out


def solve_ccd(
    hand: HandModel,
    targets: ArrayLike,
    q0: ArrayLike | None = None,
    config: CCDConfig | None = None,
    frames: Sequence[str] | None = None,
    q_prev: ArrayLike | None = None,
    rays: tuple[FloatArray, FloatArray] | None = None,
    ray_span: ArrayLike | None = None,
) -> IKResult:
    """Fit the hand to target points by CCD.

    Args:
        hand: the hand model.
        targets: (K, 3) [m] in the model frame; a row with NaN is a target not
            seen this frame and is ignored.
        q0: (27,) start [rad], e.g. the previous frame's solution (default q = 0).
        config: :class:`~handpin.ik.config.CCDConfig` (default: priors on).
        frames: K keypoint or frame names the rows aim at (default the six
            ``<marker>_marker`` frames in ``MARKER_NAMES`` order).
        q_prev: the previous frame's q for the smoothness prior (default ``q0``;
            no smoothness when both are None).
        rays: (origins, unit directions), (K, 3) each [m, model frame], NaN rows for point
            targets: a row with a ray aims anywhere on that ray (a marker seen in one image).
            Its target is moved to the ray's point nearest the marker after every sweep, so
            the fit settles where the model and its priors meet the ray; its ``targets`` row
            is the first guess, and its error is the marker's distance to the ray. The solve
            ends only once the rays' targets have stopped moving along them (by ``tol``).
        ray_span: (K, 2) [m, model frame] with ``rays``: the stretch of each ray, as distances from its
            origin along its direction, its target stays within (NaN = unbounded on that side).

    Returns:
        :class:`IKResult` with q within the limits and errors by Pinocchio FK.
    """
    cfg = CCDConfig.resolve(config)
    if q_prev is None:
        q_prev = q0
    problem = prepare(hand, targets, q0, frames, q_prev, cfg.weights)
    rays = None if rays is None else _checked_rays(rays, len(problem.targets))
    hard = cfg.hard_coupling and cfg.priors.coupled
    plan = build_plan(hand, problem.frame_ids, tuple(problem.seen.tolist()), cfg.priors.coupled, hard)
    terms = prior_terms(hand, cfg.priors, problem.q_prev)
    span = None if rays is None or ray_span is None else _checked_span(ray_span, len(problem.targets))
    sweep = Sweep(hand, problem, plan, terms, cfg, rays, span)
    q = problem.q0.tolist()
    if hard:  # start on the constraint
        _onto_coupling(q, plan, terms.ratio, hand)
    sweeps = _run(sweep, q, cfg)
    for i in sweep.rays:
        problem.targets[i] = sweep.ctx.G[i]
    return finish(hand, problem, np.array(q), sweeps, cfg.tol)
