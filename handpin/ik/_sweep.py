"""One CCD sweep: the three stages of the schedule over q, geometry from Pinocchio.

Each sweep reads the joint axes (``computeJointJacobians``) and the target frames
(``oMf``) from Pinocchio; within a stage the cached target points move rigidly with
each accepted turn, and the geometry is read again after an arm stage that moved.
The arm stages are either the palm stage of :mod:`handpin.ik._palm` or, without
palm steps, 1-D steps on the tips weighed by what the digits can still do
(``docs/ik.md``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.ik._palm import palm_for
from handpin.ik._plan import SINGLE, Plan, Step
from handpin.ik._steps import Points, Rows, Solve, coupled_step, single_step
from handpin.model import DIGIT_JOINTS

if TYPE_CHECKING:
    from handpin.ik.config import CCDConfig
    from handpin.ik.priors import PriorTerms
    from handpin.ik.problem import IKProblem
    from handpin.model import HandModel
    from handpin.types import FloatArray

    SweepOut = tuple[float, float, float]  # objective decrease / 2, weighted and worst squared error [m^2]
    PalmOut = tuple[float, float, float, bool]  # the same and whether it was the final sweep


def _digit_indices(hand: HandModel) -> list[int]:
    """Q indices of every digit joint."""
    return [hand.q_index[j] for joints in DIGIT_JOINTS.values() for j in joints]


def _tip_weight(cfg: CCDConfig, lam_digit: float, tracking: bool, hand_length: float) -> float:
    """The factor on the tips' weight in the plain arm steps (``CCDConfig.arm_tip_weight``)."""
    if cfg.arm_tip_weight is not None:
        return cfg.arm_tip_weight
    if tracking and lam_digit > 0:  # the digits' last pose is known: their prior stiffness
        return min(1.0, lam_digit / (0.5 * hand_length) ** 2)
    return 1.0  # a cold start: no pose to expect the digits in


class Sweep:
    """The constants of one solve, and one sweep over q (a list, changed in place)."""

    def __init__(
        self,
        hand: HandModel,
        problem: IKProblem,
        plan: Plan,
        terms: PriorTerms,
        cfg: CCDConfig,
        rays: tuple[FloatArray, FloatArray] | None = None,
        span: FloatArray | None = None,
    ) -> None:
        self.model, self.data = hand.model, hand.data
        # targets anywhere on a ray: row -> (origin, unit direction); each sweep ends by moving them onto the
        # ray's point nearest its marker, within the ray's span (distances from the origin; +-inf = unbounded)
        self.rays: dict[int, tuple[list[float], list[float]]] = {}
        self.spans: dict[int, tuple[float, float]] = {}
        if rays is not None:
            for i in np.flatnonzero(np.isfinite(rays[0]).all(axis=1) & problem.seen).tolist():
                self.rays[i] = (rays[0][i].tolist(), rays[1][i].tolist())
                low, high = (math.nan, math.nan) if span is None else span[i].tolist()
                self.spans[i] = (-math.inf if math.isnan(low) else low, math.inf if math.isnan(high) else high)
        self.stages = plan.stages
        self.ids = problem.frame_ids
        self.seen = [i for i, s in enumerate(problem.seen) if s]
        W = problem.weights.tolist()
        self.ctx = ctx = Solve(
            problem.targets.tolist(),
            W,
            terms.lam.tolist(),
            terms.center.tolist(),
            hand.lower.tolist(),
            hand.upper.tolist(),
            terms.ratio,
            terms.lam_coupling,
            cfg.max_step,
        )
        self.pairs = terms.pairs
        self.tol2 = cfg.tol**2
        self._ray_depths: dict[int, float] = {}  # each ray target's depth [m] at the last rays_settled()
        self.settled2 = cfg.settled**2
        self.every_sweep, self.stall = cfg.every_sweep, cfg.stall
        self._geo: tuple[Rows, Points] | None = None
        digits = hand.memo("ik.digit_joints", lambda: _digit_indices(hand))
        lam = ctx.lam
        # palm steps: the arm joints turned with the digits following (needs a prior on every digit joint)
        self.palm = None
        self.virtual = False
        if cfg.palm_steps and min(lam[i] for i in digits) > 0:
            self.palm = palm_for(hand, plan, W, cfg.digit_blocks, cfg.palm_passes)
            if self.palm is not None:
                return
        lam_digit = sum(lam[i] for i in digits) / len(digits)
        w_tip = _tip_weight(cfg, lam_digit, problem.q_prev is not None, hand.hand_length)
        self.virtual = w_tip < 1.0 and lam_digit > 0 and any(plan.deferred)
        wrist = ctx.weighted([w * w_tip if d else w for w, d in zip(W, plan.deferred, strict=True)])
        self.arm_ctx = (wrist if plan.arm_anchor else ctx, wrist)  # no wrist marker: all alike
        if self.virtual:
            self.digits = np.array(digits)
            self.digit_center = terms.center[digits]

    def objective(self, E: Points, q: list[float]) -> float:
        """Half of E(q) [m^2]: weighted squared target error plus the priors, at effectors E."""
        ctx = self.ctx
        G, W = ctx.G, ctx.W
        data = 0.0
        for i in self.seen:
            e, g = E[i], G[i]
            data += W[i] * ((e[0] - g[0]) ** 2 + (e[1] - g[1]) ** 2 + (e[2] - g[2]) ** 2)
        prior = 0.0
        for lj, cj, qj in zip(ctx.lam, ctx.center, q, strict=True):
            prior += lj * (qj - cj) ** 2
        k, lam_c = ctx.k, ctx.lam_c
        for pip, dip in self.pairs:
            prior += lam_c * (q[dip] - k[pip] * q[pip]) ** 2
        return 0.5 * (data + prior)

    def worst(self, E: Points) -> tuple[float, float]:
        """(weighted squared error [m^2], largest squared error [m^2]) of the seen targets at E."""
        G, W = self.ctx.G, self.ctx.W
        err2 = worst = 0.0
        for i in self.seen:
            e, g = E[i], G[i]
            d2 = (e[0] - g[0]) ** 2 + (e[1] - g[1]) ** 2 + (e[2] - g[2]) ** 2
            err2 += W[i] * d2
            if d2 > worst:
                worst = d2
        return err2, worst

    def onto_rays(self, E: Points) -> None:
        """Move each ray's target to the ray's point nearest its marker at E, within its span (targets: all stages')."""
        G, spans = self.ctx.G, self.spans
        for i, ((ox, oy, oz), (dx, dy, dz)) in self.rays.items():
            e = E[i]
            low, high = spans[i]
            depth = min(max((e[0] - ox) * dx + (e[1] - oy) * dy + (e[2] - oz) * dz, low), high)
            G[i] = [ox + depth * dx, oy + depth * dy, oz + depth * dz]

    def rays_settled(self) -> bool:
        """No ray's target moved along its ray by ``tol`` or more since the last call (True without rays).

        A ray leaves its marker's depth to the priors, whose pull along the ray is small beside the
        other targets' errors: the stall test alone stops the solve long before that depth settles.
        """
        settled = True
        G, last = self.ctx.G, self._ray_depths
        for i, ((ox, oy, oz), (dx, dy, dz)) in self.rays.items():
            g = G[i]
            depth = (g[0] - ox) * dx + (g[1] - oy) * dy + (g[2] - oz) * dz
            if (depth - last.get(i, math.inf)) ** 2 >= self.tol2:
                settled = False
            last[i] = depth
        return settled

    def _positions(self) -> Points:
        """The target frames' positions from Pinocchio's last frame placements."""
        oMf = self.data.oMf
        return [oMf[f].translation.tolist() for f in self.ids]

    def _fk(self, q: list[float]) -> tuple[Rows, Points]:
        """Joint Jacobian rows and target positions at q, by Pinocchio."""
        rows = pin.computeJointJacobians(self.model, self.data, np.array(q)).T.tolist()
        pin.updateFramePlacements(self.model, self.data)
        return rows, self._positions()

    def run_palm(self, q: list[float], check_first: bool = False, last: bool = False) -> PalmOut | None:
        """One sweep with palm steps (see :mod:`handpin.ik._palm`).

        Returns (objective decrease / 2 [m^2], weighted squared error, worst squared error, final),
        or None (no step) with ``check_first`` if every target is already within ``tol``. Unless
        ``every_sweep``, the digits' 1-D steps run only in the final sweep: the one that is
        ``last``, or whose palm stage reached ``tol`` or stalled; earlier sweeps leave the digits
        where their blocks put them, and the next sweep reuses this sweep's FK.
        """
        assert self.palm is not None
        geo, self._geo = self._geo, None
        rows, E = geo if geo is not None and not check_first else self._fk(q)
        if check_first and self.worst(E)[1] < self.tol2:
            return None
        gain, rows, E, predicted = self._palm_stage(rows, E, q)
        self.onto_rays(E)
        err2, worst = self.worst(E)
        if not (self.every_sweep or last or worst < self.tol2 or 2.0 * gain <= self.stall * err2):
            self._geo = (rows, E)  # Pinocchio's geometry at q, for the next sweep
            return gain, err2, worst, False
        g, _ = self._stage(self._unsettled(E, predicted), self.ctx, rows, E, q)
        self.onto_rays(E)
        err2, worst = self.worst(E)
        return gain + g, err2, worst, True

    def _palm_stage(self, rows: Rows, E: Points, q: list[float]) -> tuple[float, Rows, Points, dict]:
        """The palm stage, kept only if the objective went down (the paper's step 4).

        Returns (objective decrease / 2, the geometry at the new q, the digits' predicted markers).
        """
        assert self.palm is not None
        before = q[:]
        obj0 = self.objective(E, q)
        predicted = self.palm.run(self.ctx, rows, E, q)
        if q == before:
            return 0.0, rows, E, predicted
        rows_new, E_new = self._fk(q)
        obj1 = self.objective(E_new, q)
        if obj1 < obj0:
            return obj0 - obj1, rows_new, E_new, predicted
        q[:] = before  # undo
        return 0.0, rows, E, {}

    def _unsettled(self, E: Points, predicted: dict) -> tuple[Step, ...] | list[Step]:
        """The digit steps still to run in this sweep.

        A digit whose marker is where its block's linearised model put it (within
        ``settled``) is at the minimum of its own problem and takes no 1-D steps.
        """
        stage = self.stages[2]
        if not (self.settled2 > 0.0 and predicted):
            return stage
        s2, far = self.settled2, set()
        for i in self.seen:
            e, p = E[i], predicted.get(i)
            if p is None or (e[0] - p[0]) ** 2 + (e[1] - p[1]) ** 2 + (e[2] - p[2]) ** 2 >= s2:
                far.add(i)
        return [step for step in stage if not far.isdisjoint(step.targets)]

    def run(self, q: list[float], check_first: bool = False) -> SweepOut | None:
        """One sweep with the plain arm steps.

        Returns (objective decrease / 2 [m^2], weighted squared error, worst squared error), the
        errors at the end; with ``check_first``, None (and no step) if every target is already
        within ``tol`` at the start.
        """
        model, data = self.model, self.data
        qa = np.array(q)
        rows = pin.computeJointJacobians(model, data, qa).T.tolist()
        if check_first or not self.virtual:
            pin.updateFramePlacements(model, data)
            E = self._positions()
            if check_first and self.worst(E)[1] < self.tol2:
                return None
        if self.virtual:  # the tips as the digits at their prior centre would place them
            qa[self.digits] = self.digit_center
            pin.framesForwardKinematics(model, data, qa)
            E = self._positions()
        elbow, wrist, digits = self.stages
        gain, moved = self._stage(elbow, self.arm_ctx[0], rows, E, q)
        if moved:
            rows = pin.computeJointJacobians(model, data, np.array(q)).T.tolist()
        g, moved_w = self._stage(wrist, self.arm_ctx[1], rows, E, q)
        gain += g
        if moved or moved_w or self.virtual:
            rows = pin.computeJointJacobians(model, data, np.array(q)).T.tolist()
            pin.updateFramePlacements(model, data)
            E = self._positions()
        g, _ = self._stage(digits, self.ctx, rows, E, q)
        self.onto_rays(E)
        err2, worst = self.worst(E)
        return gain + g, err2, worst

    @staticmethod
    def _stage(
        stage: tuple[Step, ...] | list[Step], ctx: Solve, rows: Rows, E: Points, q: list[float]
    ) -> tuple[float, bool]:
        """The steps of one stage; returns (objective decrease / 2, whether any joint turned)."""
        gain = 0.0
        moved = False
        for step in stage:
            th, change = (single_step if step.kind == SINGLE else coupled_step)(ctx, step, rows, E, q)
            if th:
                gain -= change
                moved = True
        return gain, moved
