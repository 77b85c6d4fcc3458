"""Damped least squares (Levenberg-Marquardt) IK on Pinocchio frame Jacobians.

The baseline for :func:`handpin.solve_ccd`, and a solver in its own right: the same
objective (:mod:`handpin.ik.priors`) within the joint limits, minimised by damped
Gauss-Newton steps on the free joints (a projected active set), each kept only if
the objective went down. Levenberg 1944, Marquardt 1963; for IK, Wampler 1986 and
Nakamura & Hanafusa 1986. The normal equations: ``docs/ik.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from handpin.ik.config import SolverConfig, check_positive
from handpin.ik.priors import Priors, PriorTerms, prior_terms
from handpin.ik.problem import IKProblem, IKResult, finish, prepare

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

__all__ = ["DLSConfig", "solve_dls"]

_LWA = pin.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, kw_only=True)
class DLSConfig(SolverConfig):
    """Settings of :func:`solve_dls`.

    Attributes:
        tol: [m] converged when every seen target is within this distance.
        max_iters: cap on the Levenberg-Marquardt iterations (tried steps).
        damping: [m^2/rad^2] initial mu; adapted per iteration.
        max_step: [rad] the largest change of one joint in one iteration.
        stall: stop when an accepted step lowers the objective by less than this
            fraction of the squared target error.
        weights: (K,) per-target weights >= 0 (None: all 1), in target order.
        priors: the same priors as CCD (default on); ``Priors.none()`` for plain DLS.

    Every field is keyword-only.
    """

    stall: float = 0.01  # the base's field, with this solver's default
    max_iters: int = 30
    damping: float = 1e-6

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("damping", self.damping)
        check_positive("max_iters", self.max_iters, integer=True)

    @classmethod
    def plain(cls, **overrides: Any) -> DLSConfig:
        """Levenberg-Marquardt on the target error alone (no priors)."""
        return cls(priors=Priors.none(), **overrides)


class _Objective:
    """E(q) and its Gauss-Newton model for one problem."""

    def __init__(self, hand: HandModel, problem: IKProblem, priors: Priors) -> None:
        self.model, self.data = hand.model, hand.data
        self.ids = [problem.frame_ids[i] for i in np.flatnonzero(problem.seen)]
        seen = problem.seen
        self.goals = problem.targets[seen]
        self.w3 = np.repeat(problem.weights[seen], 3)  # per residual row
        terms = prior_terms(hand, priors, problem.q_prev)
        self.terms: PriorTerms = terms
        self.hess_prior = np.diag(terms.lam)
        for pip, dip in terms.pairs:  # lam_c (dip - k pip)^2
            k, lc = terms.ratio[pip], terms.lam_coupling
            self.hess_prior[dip, dip] += lc
            self.hess_prior[pip, pip] += lc * k * k
            self.hess_prior[dip, pip] -= lc * k
            self.hess_prior[pip, dip] -= lc * k

    def at(self, q: FloatArray) -> tuple[float, FloatArray, float, float]:
        """FK at q: (E [m^2], residuals (3K,) [m], data E part [m^2], worst target error^2 [m^2])."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        oMf = self.data.oMf
        pos = np.array([oMf[i].translation for i in self.ids])
        res = pos - self.goals
        d2 = np.einsum("ij,ij->i", res, res)
        data_e = float(np.dot(self.w3[::3], d2))
        return data_e + self.terms.cost(q), res.ravel(), data_e, float(d2.max())

    def normal_equations(self, q: FloatArray, res: FloatArray) -> tuple[FloatArray, FloatArray]:
        """J^T W J + P and the gradient J^T W r + grad prior at the point of the last ``at``."""
        J = np.vstack([pin.getFrameJacobian(self.model, self.data, i, _LWA)[:3] for i in self.ids])
        WJ = self.w3[:, None] * J
        grad = WJ.T @ res + self.hess_prior @ q - self.terms.lam * self.terms.center
        return J.T @ WJ + self.hess_prior, grad


def solve_dls(
    hand: HandModel,
    targets: ArrayLike,
    q0: ArrayLike | None = None,
    config: DLSConfig | None = None,
    frames: Sequence[str] | None = None,
    q_prev: ArrayLike | None = None,
) -> IKResult:
    """Fit the hand to target points by damped least squares.

    The arguments and the result are those of :func:`handpin.solve_ccd` (``q_prev``
    defaults to ``q0``), with a :class:`DLSConfig`.
    """
    cfg = DLSConfig.resolve(config)
    if q_prev is None:
        q_prev = q0
    problem = prepare(hand, targets, q0, frames, q_prev, cfg.weights)
    lower, upper = hand.lower, hand.upper
    q = problem.q0.copy()
    iters = 0
    if problem.seen.any():
        obj = _Objective(hand, problem, cfg.priors)
        e, res, data_e, worst = obj.at(q)
        mu = cfg.damping
        H, grad = obj.normal_equations(q, res)
        n = hand.nq
        while iters < cfg.max_iters and worst >= cfg.tol**2:
            iters += 1
            # hold joints at a limit whose descent direction points out of the range
            held = ((q <= lower) & (grad > 0)) | ((q >= upper) & (grad < 0))
            free = ~held
            Hf = H[np.ix_(free, free)] + mu * np.eye(int(free.sum()))
            dq = np.zeros(n)
            dq[free] = -np.linalg.solve(Hf, grad[free])
            big = np.abs(dq).max()
            if big > cfg.max_step:
                dq *= cfg.max_step / big
            q_try = np.clip(q + dq, lower, upper)
            e_try, res_try, data_try, worst_try = obj.at(q_try)
            if e_try < e:
                gain = e - e_try
                q, e, res, data_e, worst = q_try, e_try, res_try, data_try, worst_try
                mu = max(mu / 3.0, 1e-12)
                if gain <= cfg.stall * data_e:
                    break
                H, grad = obj.normal_equations(q, res)
            else:
                mu *= 4.0
                if mu > 1e3:
                    break
    return finish(hand, problem, q, iters, cfg.tol)
