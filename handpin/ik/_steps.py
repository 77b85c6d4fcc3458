"""The 1-D CCD steps: one joint, or a PIP turning its DIP along, by the exact minimiser.

Each step turns its joint(s) by the minimiser of the weighted squared target error
plus the quadratic priors along that coordinate (closed form, then a few Newton
steps), capped (damping), clamped into the joint limits and dropped if the
objective did not go down (the paper's steps 1-4). Plain Python floats: numpy is
slow on 3-vectors. The closed forms: ``docs/ik.md``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from math import atan2, cos, sin

from handpin.ik._plan import Step

NEWTON_STEPS = 3

Points = list[list[float]]
"""Per target an ``[x, y, z]`` position [m], model frame."""
Rows = list[list[float]]
"""Per joint ``[vx, vy, vz, ax, ay, az]``: the world Jacobian's column (a point p on the axis is a x v)."""


@dataclass(slots=True)
class Solve:
    """The constants of one solve that every step reads (not changed once built).

    Attributes:
        G: per target the goal ``[x, y, z]`` [m].
        W: per target its weight >= 0.
        lam, center: per joint the prior ``lam (q - center)^2`` [m^2/rad^2, rad].
        lower, upper: per joint the limits [rad].
        k: per joint the DIP / PIP ratio of its finger (at its PIP and DIP index; 0 elsewhere).
        lam_c: [m^2/rad^2] the soft coupling prior ``lam_c (dip - k pip)^2``.
        cap: [rad] the largest turn of one joint in one step.
    """

    G: Points
    W: list[float]
    lam: list[float]
    center: list[float]
    lower: list[float]
    upper: list[float]
    k: tuple[float, ...]
    lam_c: float
    cap: float

    def weighted(self, W: list[float]) -> Solve:
        """The same constants with other target weights (the arm stages of the plain arm steps)."""
        return Solve(self.G, W, self.lam, self.center, self.lower, self.upper, self.k, self.lam_c, self.cap)


def _rotate(
    E: Points, idx: Iterable[int], axis: tuple[float, float, float], p: tuple[float, float, float], c: float, s: float
) -> None:
    """Turn the points E[i], i in idx, about the axis through p by the angle with cos c, sin s (Rodrigues)."""
    ax, ay, az = axis
    px, py, pz = p
    t = 1.0 - c
    for i in idx:
        e = E[i]
        rx, ry, rz = e[0] - px, e[1] - py, e[2] - pz
        ar = (ax * rx + ay * ry + az * rz) * t
        e[0] = px + rx * c + (ay * rz - az * ry) * s + ax * ar
        e[1] = py + ry * c + (az * rx - ax * rz) * s + ay * ar
        e[2] = pz + rz * c + (ax * ry - ay * rx) * s + az * ar


def single_step(ctx: Solve, step: Step, rows: Rows, E: Points, q: list[float]) -> tuple[float, float]:
    """Turn the joint of ``step`` by its best angle theta for the step's targets; moves E and q.

    The prior is the joint's own, plus the coupling prior for the DIP of a softly coupled
    finger (``step.partner`` >= 0); theta is capped by ``ctx.cap`` and kept within the limits.
    Returns (theta [rad], change): the objective change (half the change of E [m^2]),
    both 0 if the step was rejected.
    """
    G, W, idx = ctx.G, ctx.W, step.targets
    j = step.qi
    vx, vy, vz, ax, ay, az = rows[j]
    px, py, pz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx  # p = a x v: on the axis
    qj = q[j]
    lam, b = ctx.lam[j], ctx.center[j] - qj
    if step.partner >= 0:  # DIP of a coupled finger: add the coupling prior
        lam_c = ctx.lam_c
        lt_c = lam + lam_c
        b = (lam * b + lam_c * (ctx.k[j] * q[step.partner] - qj)) / lt_c if lt_c > 0 else 0.0
        lam = lt_c
    A = B = 0.0
    for i in idx:
        e, g, w = E[i], G[i], W[i]
        rx, ry, rz = e[0] - px, e[1] - py, e[2] - pz
        sx, sy, sz = g[0] - px, g[1] - py, g[2] - pz
        A += w * (rx * sx + ry * sy + rz * sz - (ax * rx + ay * ry + az * rz) * (ax * sx + ay * sy + az * sz))
        B += w * (ax * (ry * sz - rz * sy) + ay * (rz * sx - rx * sz) + az * (rx * sy - ry * sx))
    th = atan2(B, A)
    if lam > 0.0:
        # Minimise -(A cos + B sin) + lam/2 (th - b)^2: start from the minimum of its
        # quadratic model about the closed form, then Newton.
        R = (A * A + B * B) ** 0.5
        th = (R * th + lam * b) / (R + lam)
        for _ in range(NEWTON_STEPS):
            c, s = cos(th), sin(th)
            h = A * c + B * s + lam
            if h <= 0.0:
                break
            step_ = (A * s - B * c + lam * (th - b)) / h
            th -= step_
            if -1e-9 < step_ < 1e-9:
                break
    cap = ctx.cap
    if th > cap:
        th = cap
    elif th < -cap:
        th = -cap
    hi, lo = ctx.upper[j] - qj, ctx.lower[j] - qj
    if th > hi:
        th = hi
    elif th < lo:
        th = lo
    if th == 0.0:
        return 0.0, 0.0
    c, s = cos(th), sin(th)
    change = -(A * (c - 1.0) + B * s) + 0.5 * lam * (th * th - 2.0 * th * b)
    if change >= 0.0:
        return 0.0, 0.0
    _rotate(E, idx, (ax, ay, az), (px, py, pz), c, s)
    q[j] = qj + th
    return th, change


def _cs(
    ax: float, ay: float, az: float, x: tuple[float, float, float], y: tuple[float, float, float]
) -> tuple[float, float]:
    """C(x, y) = x.y - (a.x)(a.y) and S(x, y) = a.(y x x) for 3-tuples x, y."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    C = x0 * y0 + x1 * y1 + x2 * y2 - (ax * x0 + ay * x1 + az * x2) * (ax * y0 + ay * y1 + az * y2)
    S = ax * (y1 * x2 - y2 * x1) + ay * (y2 * x0 - y0 * x2) + az * (y0 * x1 - y1 * x0)
    return C, S


def coupled_step(ctx: Solve, step: Step, rows: Rows, E: Points, q: list[float]) -> tuple[float, float]:
    """Turn the PIP of ``step`` by d and its DIP (``step.partner``) by k d, d the best for its targets.

    The axes are parallel (the PIP's, through each joint's origin); ``step.targets`` are all
    targets beyond the PIP, ``step.distal`` those beyond the DIP. The prior is both joints',
    d is capped and kept within both joints' limits. Moves E and q; returns (d [rad], change),
    both 0 if the step was rejected.
    """
    G, W, idx, distal = ctx.G, ctx.W, step.targets, step.distal
    j, dj = step.qi, step.partner
    k = ctx.k[j]
    vx, vy, vz, ax, ay, az = rows[j]
    p1x, p1y, p1z = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx  # on the PIP axis
    wx, wy, wz = rows[dj][:3]
    p2 = (ay * wz - az * wy, az * wx - ax * wz, ax * wy - ay * wx)  # on the DIP axis
    qj, qd = q[j], q[dj]
    lam, center, lower, upper = ctx.lam, ctx.center, ctx.lower, ctx.upper
    lj, ld = lam[j], lam[dj]
    lt = lj + k * k * ld
    b = (lj * (center[j] - qj) + k * ld * (center[dj] - qd)) / lt if lt > 0 else 0.0
    lo, hi = lower[j] - qj, upper[j] - qj
    if k > 0:
        lo = max(lo, (lower[dj] - qd) / k)
        hi = min(hi, (upper[dj] - qd) / k)
    cap = ctx.cap
    ak, bk, a1, b1, a2, b2 = _coupled_harmonics(E, G, W, idx, distal, (ax, ay, az), (p1x, p1y, p1z), p2)
    k1 = 1.0 + k
    kk, k1k1 = k * k, k1 * k1
    d = 0.0
    ck = c1 = c2 = 1.0
    sk = s1 = s2 = 0.0
    for _ in range(NEWTON_STEPS):
        g1 = k * (bk * ck - ak * sk) + (b1 * c1 - a1 * s1) + k1 * (b2 * c2 - a2 * s2) + lt * (d - b)
        h = -(kk * (ak * ck + bk * sk) + (a1 * c1 + b1 * s1) + k1k1 * (a2 * c2 + b2 * s2)) + lt
        step_ = -g1 / h if h > 0.0 else (-cap if g1 > 0.0 else cap)
        d_new = min(max(d + step_, -cap, lo), cap, hi)
        if abs(d_new - d) < 1e-9:
            break
        d = d_new
        ck, sk, c1, s1 = cos(k * d), sin(k * d), cos(d), sin(d)
        c2, s2 = c1 * ck - s1 * sk, s1 * ck + c1 * sk  # (1 + k) d by the addition formulas
    if d == 0.0:
        return 0.0, 0.0
    # f(d) - f(0), f(d) = sum of the three harmonics + lt / 2 (d - b)^2; the trig is at the last d
    harmonics = ak * (ck - 1.0) + bk * sk + a1 * (c1 - 1.0) + b1 * s1 + a2 * (c2 - 1.0) + b2 * s2
    change = harmonics + 0.5 * lt * (d * d - 2.0 * d * b)
    if change >= 0.0:
        return 0.0, 0.0
    # move: beyond the DIP by k d about p2 first, then everything by d about p1
    axis = (ax, ay, az)
    _rotate(E, distal, axis, p2, ck, sk)
    _rotate(E, idx, axis, (p1x, p1y, p1z), c1, s1)
    q[dj] += k * d
    q[j] = qj + d
    return d, change


def _coupled_harmonics(
    E: Points,
    G: Points,
    W: list[float],
    idx: tuple[int, ...],
    distal: tuple[int, ...],
    axis: tuple[float, float, float],
    p1: tuple[float, float, float],
    p2: tuple[float, float, float],
) -> tuple[float, float, float, float, float, float]:
    """The coupled step's cost as harmonics of d: the coefficients of cos(w d), sin(w d) for w = k, 1, 1 + k.

    ``p1``, ``p2``: points on the PIP's and the DIP's axis (both along ``axis``); targets in ``distal``
    turn about both, the others about the PIP only.
    """
    ax, ay, az = axis
    p1x, p1y, p1z = p1
    u = (p2[0] - p1x, p2[1] - p1y, p2[2] - p1z)
    ak = bk = a1 = b1 = a2 = b2 = 0.0
    for i in idx:
        e, g, w = E[i], G[i], W[i]
        s_ = (g[0] - p1x, g[1] - p1y, g[2] - p1z)
        if i in distal:
            v = (e[0] - p2[0], e[1] - p2[1], e[2] - p2[2])
            C, S = _cs(ax, ay, az, u, v)
            ak += w * C
            bk += w * S
            C, S = _cs(ax, ay, az, s_, u)
            a1 -= w * C
            b1 -= w * S
            C, S = _cs(ax, ay, az, s_, v)
            a2 -= w * C
            b2 -= w * S
        else:
            C, S = _cs(ax, ay, az, s_, (e[0] - p1x, e[1] - p1y, e[2] - p1z))
            a1 -= w * C
            b1 -= w * S
    return ak, bk, a1, b1, a2, b2
