"""The least-squares problem of :func:`handpin.calibrate_shape` and its Levenberg-Marquardt solver.

Per frame the 27 joint angles; shared, the shape parameters, the registration and
the centres of the joints held still. The normal equations have one 27 x 27 block
per frame bordered by the shared parameters (block-arrow), solved by a Schur
complement on the shared block. Residuals, weights and the derivation:
``docs/shape.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.calibration._chain import PARAMETERS
from handpin.model import FINGERS

if TYPE_CHECKING:
    from handpin.calibration._chain import ShapeChain
    from handpin.types import BoolArray, FloatArray, IntArray

    State = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]  # theta, R, t, centres, q

MARKER_SIGMA = 1e-3  # [m] the markers' noise the residuals are scaled by
HOLD_SIGMA = math.radians(4.0)  # how still a held joint is: "within a few degrees"
# the neutral phase's joints: the registration pose, which the tracker's registrar takes for q = 0 exactly;
# held this tightly the shape's q = 0 markers are the hold's, and a hold of the same hand registers
NEUTRAL_SIGMA = math.radians(0.5)
REST_SIGMA = 10.0  # [rad] the weak pull of every joint toward 0, which only breaks ties
COUPLING_SIGMA = math.radians(5.0)  # DIP off ratio x PIP
LIMIT_SIGMA = math.radians(1.0)  # beyond a joint limit
STILL_SIGMA = math.radians(4.0)  # how still a joint held still is, about its phase's centre
GAUGE = ("middle_base_y", "middle_base_z")  # zero by the palm frame's definition: held there
UNDETERMINED = 0.5  # posterior / prior standard deviation above which a parameter is "undetermined"
N_SHAPE = len(PARAMETERS)
_RATIO = {f: PARAMETERS.index(f"{f}_dip_pip_ratio") for f in FINGERS}


class Problem:
    """The least-squares problem over the fitted frames: residuals, Jacobians, normal equations.

    ``q_sigma`` (F, 27) is each joint's prior standard deviation about 0 [rad] (:func:`hold_sigmas`).

    The shared parameters are the shape (``N_SHAPE``), the registration's rotation (3,
    ``R <- exp(omega) R``) and translation (3), and one centre per (phase, joint held still).
    """

    def __init__(
        self,
        chain: ShapeChain,
        markers: FloatArray,
        q_sigma: FloatArray,
        still: IntArray,
        n_centers: int,
        theta0: FloatArray,
        sigma0: FloatArray,
    ) -> None:
        hand = chain.hand
        self.chain = chain
        self.cam = np.nan_to_num(markers)  # (F, 6, 3)
        self.w = np.isfinite(markers).all(axis=2).astype(float) / MARKER_SIGMA  # (F, 6)
        self.prior_w2 = 1.0 / q_sigma**2  # (F, 27), toward 0
        self.still = still  # (F, 27): index of the centre the joint is held still at, or -1
        self.still_w2 = np.where(still >= 0, 1.0 / STILL_SIGMA**2, 0.0)
        self.n_shared = N_SHAPE + 6 + n_centers
        self.theta0, self.sigma0 = theta0, sigma0
        # (N_SHAPE, K) the shape moves only along these columns (None: every parameter on its own)
        self.basis: FloatArray | None = None
        self.lower, self.upper = hand.lower, hand.upper
        self.pairs = [(hand.q_index[f"{f}_pip"], hand.q_index[f"{f}_dip"], _RATIO[f]) for f in FINGERS]

    def _still_offsets(self, q: FloatArray, centers: FloatArray) -> FloatArray:
        """(F, 27) q minus the centre each still joint is held at (0 where none)."""
        return np.where(self.still >= 0, q - np.append(centers, 0.0)[self.still], 0.0)

    def cost(self, theta: FloatArray, R: FloatArray, t: FloatArray, centers: FloatArray, q: FloatArray) -> float:
        """Half the sum of squared scaled residuals."""
        chain = self.chain
        chain.set(theta)
        g = self.cam @ R.T + t
        P = np.array([chain.markers(qf) for qf in q])
        c = float(np.sum(self.w[..., None] ** 2 * (P - g) ** 2))
        c += float(np.sum(self.prior_w2 * q**2))
        c += float(np.sum(self.still_w2 * self._still_offsets(q, centers) ** 2))
        c += float(np.sum((np.maximum(q - self.upper, 0) + np.minimum(q - self.lower, 0)) ** 2)) / LIMIT_SIGMA**2
        for pip, dip, k in self.pairs:
            c += float(np.sum((q[:, dip] - theta[k] * q[:, pip]) ** 2)) / COUPLING_SIGMA**2
        c += float(np.sum(((theta - self.theta0) / self.sigma0) ** 2))
        return 0.5 * c

    def normal(
        self, theta: FloatArray, R: FloatArray, t: FloatArray, centers: FloatArray, q: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Blocks of the Gauss-Newton normal equations: A (F,27,27), B (F,27,S), C (S,S), g_q (F,27), g_s (S,).

        Also the squared marker residuals (F, 6) [m^2].
        """
        n = q.shape[1]
        r, Jq_rows, Jsh_rows, err2 = self._rows(theta, R, t, q)
        JqT = Jq_rows.transpose(0, 2, 1)
        A = JqT @ Jq_rows
        B = JqT @ Jsh_rows
        flat = Jsh_rows.reshape(-1, self.n_shared)
        C = flat.T @ flat
        gq = (JqT @ r[..., None])[..., 0]
        gs = flat.T @ r.reshape(-1)
        # diagonal priors on q: toward 0 (rest, held), back into the limits, toward a still joint's centre
        over = np.maximum(q - self.upper, 0) + np.minimum(q - self.lower, 0)
        out = (over != 0) / LIMIT_SIGMA**2
        offset = self._still_offsets(q, centers)
        w2 = self.still_w2
        gq += self.prior_w2 * q + out * over + w2 * offset
        idx = np.arange(n)
        A[:, idx, idx] += self.prior_w2 + out + w2
        fs, js = np.nonzero(self.still >= 0)
        cs = N_SHAPE + 6 + self.still[fs, js]
        np.add.at(B, (fs, js, cs), -w2[fs, js])
        np.add.at(C, (cs, cs), w2[fs, js])
        np.add.at(gs, cs, -w2[fs, js] * offset[fs, js])
        # the weak shape prior
        inv = 1.0 / self.sigma0**2
        C[np.arange(N_SHAPE), np.arange(N_SHAPE)] += inv
        gs[:N_SHAPE] += inv * (theta - self.theta0)
        return A, B, C, gq, gs, err2

    def _rows(
        self, theta: FloatArray, R: FloatArray, t: FloatArray, q: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Per frame the scaled residual rows, 18 of the markers then the couplings', and their Jacobians.

        Returns r (F, M), d r / d q (F, M, 27), d r / d shared (F, M, S), and the squared marker residuals (F, 6).
        """
        chain = self.chain
        chain.set(theta)
        F, n = q.shape
        S = self.n_shared
        Rc = self.cam @ R.T
        P = np.empty((F, 6, 3))
        Jq = np.empty((F, 6, 3, n))
        Jsh = np.zeros((F, 6, 3, S))
        for f in range(F):
            P[f], Jq[f], Jsh[f, :, :, :N_SHAPE] = chain.marker_jacobians(q[f])
        # d(p - (R c + t)) / d omega = [R c]_x (R <- exp(omega) R), / d t = -I
        x, y, z = Rc[..., 0], Rc[..., 1], Rc[..., 2]
        zero = np.zeros_like(x)
        Jsh[..., N_SHAPE : N_SHAPE + 3] = np.stack(
            [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2
        )
        Jsh[..., N_SHAPE + 3 : N_SHAPE + 6] = -np.eye(3)
        res = P - (Rc + t)
        err2 = np.sum(res**2, axis=2)
        w = self.w[..., None]
        r = (w * res).reshape(F, 18)
        Jq_rows = (w[..., None] * Jq).reshape(F, 18, n)
        Jsh_rows = (w[..., None] * Jsh).reshape(F, 18, S)
        # the coupling rows (dip - k pip) / sigma: 4 per frame
        rc = np.empty((F, len(self.pairs)))
        Jqc = np.zeros((F, len(self.pairs), n))
        Jsc = np.zeros((F, len(self.pairs), S))
        for row, (pip, dip, k) in enumerate(self.pairs):
            rc[:, row] = (q[:, dip] - theta[k] * q[:, pip]) / COUPLING_SIGMA
            Jqc[:, row, dip] = 1.0 / COUPLING_SIGMA
            Jqc[:, row, pip] = -theta[k] / COUPLING_SIGMA
            Jsc[:, row, k] = -q[:, pip] / COUPLING_SIGMA
        r = np.concatenate([r, rc], axis=1)
        Jq_rows = np.concatenate([Jq_rows, Jqc], axis=1)
        Jsh_rows = np.concatenate([Jsh_rows, Jsc], axis=1)
        return r, Jq_rows, Jsh_rows, err2


def hold_sigmas(held: BoolArray, neutral: BoolArray) -> FloatArray:
    """(F, 27) each joint's prior standard deviation about 0: held (F, 27), in the neutral phase (F,), or neither."""
    sigma = np.where(held, HOLD_SIGMA, REST_SIGMA)
    return np.asarray(np.where(held & neutral[:, None], NEUTRAL_SIGMA, sigma))


def reduced(
    basis: FloatArray | None, B: FloatArray, C: FloatArray, gs: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """B, C and g_s in the shared parameters with the shape moving only along ``basis``'s columns.

    The shape's step is ``basis @ dz``: B's shape columns become ``B basis``, C's shape rows and
    columns likewise, g_s's shape part ``basis^T g_s``. ``basis`` None: unchanged.
    """
    if basis is None:
        return B, C, gs
    T = np.zeros((C.shape[0], basis.shape[1] + C.shape[0] - N_SHAPE))
    T[:N_SHAPE, : basis.shape[1]] = basis
    T[N_SHAPE:, basis.shape[1] :] = np.eye(C.shape[0] - N_SHAPE)
    return B @ T, T.T @ C @ T, T.T @ gs


def _expanded(basis: FloatArray | None, ds: FloatArray) -> FloatArray:
    """A step of :func:`reduced`'s parameters as one of all the shared ones."""
    if basis is None:
        return ds
    k = basis.shape[1]
    return np.concatenate([basis @ ds[:k], ds[k:]])


def damped_step(
    A: FloatArray, B: FloatArray, C: FloatArray, gq: FloatArray, gs: FloatArray, mu: float
) -> tuple[FloatArray, FloatArray]:
    """The damped Gauss-Newton step (dq (F, 27), ds (S,)) by the Schur complement on the shared block."""
    n = A.shape[1]
    idx = np.arange(n)
    Ad = A.copy()
    Ad[:, idx, idx] += mu * (A[:, idx, idx] + 1e-9)
    Cd = C + mu * np.diag(np.diag(C) + 1e-9)
    X = np.linalg.solve(Ad, np.concatenate([B, gq[..., None]], axis=2))  # A^-1 [B, g_q]
    XB, Xg = X[..., :-1], X[..., -1]
    Bf = B.reshape(-1, B.shape[2])
    S = Cd - Bf.T @ XB.reshape(Bf.shape)
    rhs = gs - Bf.T @ Xg.reshape(-1)
    ds = -np.linalg.solve(S, rhs)
    dq = -(Xg + XB @ ds)
    return dq, ds


def posterior_cov(
    A: FloatArray, B: FloatArray, C: FloatArray, err2: FloatArray, seen: BoolArray, basis: FloatArray | None = None
) -> FloatArray:
    """(N_SHAPE, N_SHAPE) the shape parameters' covariance from the fit [their units squared].

    The inverse of the normal matrix at the solution, reduced to the shared block (Schur
    complement), scaled by the marker residuals' variance per coordinate over the markers'
    assumed :data:`MARKER_SIGMA`, and never below it (the per-frame poses absorb part of the
    noise, so the residual alone would understate it). Inf where the matrix is singular. With a
    ``basis`` (:func:`reduced`) the shape's covariance is that of its moves along it.
    """
    B, C, _ = reduced(basis, B, C, np.zeros(C.shape[0]))
    X = np.linalg.solve(A, B)
    Bf = B.reshape(-1, B.shape[2])
    S = C - Bf.T @ X.reshape(Bf.shape)
    try:
        cov = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return np.full((N_SHAPE, N_SHAPE), np.inf)
    n_obs = max(3 * int(seen.sum()), 1)
    scale2 = max(float(np.sum(err2[seen])) / MARKER_SIGMA**2 / n_obs, 1.0)
    k = N_SHAPE if basis is None else basis.shape[1]
    cov = cov[:k, :k] * scale2
    if basis is not None:
        cov = basis @ cov @ basis.T
    return np.asarray(0.5 * (cov + cov.T))


def posterior_std(
    A: FloatArray, B: FloatArray, C: FloatArray, err2: FloatArray, seen: BoolArray, basis: FloatArray | None = None
) -> FloatArray:
    """(N_SHAPE,) each shape parameter's standard deviation from the fit (:func:`posterior_cov`) [its units]."""
    return np.sqrt(np.maximum(np.diag(posterior_cov(A, B, C, err2, seen, basis)), 0.0))


def determined_directions(cov: FloatArray, sigma0: FloatArray, free: BoolArray) -> FloatArray:
    """(K, N_SHAPE) the combinations of the ``free`` parameters the fit determined, in prior standard deviations.

    In units of the prior's standard deviations the prior's covariance is the identity; each
    eigenvector of the posterior's whose standard deviation is at most :data:`UNDETERMINED` x
    the prior's is a combination the motion determined: a finger's reach (its MP joint's
    place plus its segments), say, while the segments one against another are left to the
    prior. Rows are orthonormal (zero on the others); ``(row / sigma0) @ (theta - theta0)``
    is the combination. None where the covariance is not finite.
    """
    idx = np.flatnonzero(free)
    sub = cov[np.ix_(idx, idx)]
    if not np.all(np.isfinite(sub)):
        return np.zeros((0, N_SHAPE))
    white = sub / np.outer(sigma0[idx], sigma0[idx])
    values, vectors = np.linalg.eigh(0.5 * (white + white.T))
    rows = np.zeros((int(np.sum(values <= UNDETERMINED**2)), N_SHAPE))
    rows[:, idx] = vectors[:, values <= UNDETERMINED**2].T
    return rows


def undetermined_parameters(std: FloatArray, sigma0: FloatArray) -> tuple[str, ...]:
    """Shape parameters whose posterior standard deviation is above :data:`UNDETERMINED` x the prior's."""
    return tuple(
        name for name, p, s in zip(PARAMETERS, std, sigma0, strict=True) if p > UNDETERMINED * s and name not in GAUGE
    )


def levenberg_marquardt(
    problem: Problem,
    state: State,
    lo: FloatArray,
    hi: FloatArray,
    iterations: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[State, tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:
    """Damped Gauss-Newton steps from ``state`` (theta, R, t, centres, q); each kept only if the cost went down.

    Returns the final state and (A, B, C, squared marker residuals) there. ``progress`` is
    called with the iteration's number after each.
    """
    cost = problem.cost(*state)
    mu = 1e-3
    A, B, C, gq, gs, err2 = problem.normal(*state)
    for k in range(iterations):
        if progress is not None:
            progress(k)
        theta, R, t, centers, q = state
        Br, Cr, gr = reduced(problem.basis, B, C, gs)
        dq, ds = damped_step(A, Br, Cr, gq, gr, mu)
        ds = _expanded(problem.basis, ds)
        trial = (
            np.clip(theta + ds[:N_SHAPE], lo, hi),
            pin.exp3(ds[N_SHAPE : N_SHAPE + 3]) @ R,
            t + ds[N_SHAPE + 3 : N_SHAPE + 6],
            centers + ds[N_SHAPE + 6 :],
            q + dq,
        )
        cost_try = problem.cost(*trial)
        if cost_try < cost:
            gain = cost - cost_try
            state, cost = trial, cost_try
            mu = max(mu / 3.0, 1e-9)
            A, B, C, gq, gs, err2 = problem.normal(*state)
            if gain < 1e-6 * cost:
                break
        else:
            mu *= 4.0
            if mu > 1e6:
                break
    return state, (A, B, C, err2)
