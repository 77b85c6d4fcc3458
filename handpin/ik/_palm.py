"""Palm steps: the arm joints of the paper's steps 1-2, each turned with the digits following.

Six markers leave the palm's orientation to the priors (a wrist pitch moves the tips
much as a common finger flexion does). A palm stage turns the arm joints on the
objective in which every digit follows optimally to first order -- one small
quadratic in the arm turns (a Schur complement), minimised by projected
Gauss-Seidel -- then moves each digit to its own linearised minimiser. The caller
checks the stage by Pinocchio FK and undoes it if the objective went up. The
derivation: ``docs/ik.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from handpin.ik._plan import COUPLED, Plan

if TYPE_CHECKING:
    from handpin.ik._steps import Points, Rows, Solve
    from handpin.model import HandModel

    Coord = tuple[int, int, int]  # (kind, qi, partner) of one digit coordinate
    Digit = tuple[int, tuple[Coord, ...]]  # (its one target row, its coordinates)
    Vec3 = tuple[float, float, float]
    # per digit coordinate: kind, qi, partner, L^-1 J^T column (3), b
    Col = tuple[int, int, int, float, float, float, float]
    # a following digit: S^-1 (6 of the symmetric 3 x 3), s0, coordinates, arm positions moving it,
    # the arm columns at its marker, its target row, 1 / weight
    Follower = tuple[
        tuple[float, float, float, float, float, float], Vec3, list[Col], tuple[int, ...], list[Vec3], int, float
    ]


def _digit_groups(plan: Plan) -> dict[str, Digit] | None:
    """Per digit: (its single target row, ((kind, qi, partner), ...)).

    None if a digit drives several targets (e.g. all keypoints as frames: the palm steps
    then do not apply).
    """
    groups: dict[str, tuple[set[int], list[Coord]]] = {}
    for step in plan.stages[2]:
        digit = step.name.split("_", 1)[0]
        targets, coords = groups.setdefault(digit, (set(), []))
        targets.update(step.targets)
        coords.append((step.kind, step.qi, step.partner))
    out = {}
    for digit, (targets, coords) in groups.items():
        if len(targets) != 1:
            return None
        out[digit] = (next(iter(targets)), tuple(coords))
    return out


class _Reduced:
    """The objective reduced to the arm turns t: ``t^T M t / 2 + beta^T t`` (upper triangle of M)."""

    def __init__(self, geo: list[list[float]], E: Points) -> None:
        n = len(geo)
        self.geo = geo  # per arm joint (v, a): a turn d moves a point x by d (v + a x x)
        self.E = E
        self.M = [[0.0] * n for _ in range(n)]
        self.beta = [0.0] * n

    def add_digit(self, ctx: Solve, rows: Rows, q: list[float], digit: Digit, moved: tuple[int, ...]) -> Follower:
        """Add a digit following the arm optimally (Woodbury); returns what moving it later needs."""
        t, coords = digit
        lam, center, ratio = ctx.lam, ctx.center, ctx.k
        ex, ey, ez = self.E[t]
        gx, gy, gz = ctx.G[t]
        iw = 1.0 / ctx.W[t]
        s0x, s0y, s0z = ex - gx, ey - gy, ez - gz
        Sxx = Syy = Szz = iw
        Sxy = Sxz = Syz = 0.0
        cols = []
        for kind, i, d in coords:
            vx, vy, vz, ax, ay, az = rows[i]
            cx, cy, cz = vx + ay * ez - az * ey, vy + az * ex - ax * ez, vz + ax * ey - ay * ex
            if kind == COUPLED:
                k = ratio[i]
                vx, vy, vz, ax, ay, az = rows[d]
                cx += k * (vx + ay * ez - az * ey)
                cy += k * (vy + az * ex - ax * ez)
                cz += k * (vz + ax * ey - ay * ex)
                li = lam[i] + k * k * lam[d]
                b = (lam[i] * (center[i] - q[i]) + k * lam[d] * (center[d] - q[d])) / li
            else:
                li = lam[i]
                b = center[i] - q[i]
            s0x += cx * b
            s0y += cy * b
            s0z += cz * b
            il = 1.0 / li
            Sxx += cx * cx * il
            Syy += cy * cy * il
            Szz += cz * cz * il
            Sxy += cx * cy * il
            Sxz += cx * cz * il
            Syz += cy * cz * il
            cols.append((kind, i, d, cx * il, cy * il, cz * il, b))
        # S^-1 of the symmetric positive definite S, by cofactors
        m00, m01, m02 = Syy * Szz - Syz * Syz, Sxz * Syz - Sxy * Szz, Sxy * Syz - Sxz * Syy
        f = 1.0 / (Sxx * m00 + Sxy * m01 + Sxz * m02)
        i00, i01, i02 = m00 * f, m01 * f, m02 * f
        i11, i12, i22 = (Sxx * Szz - Sxz * Sxz) * f, (Sxy * Sxz - Sxx * Syz) * f, (Sxx * Syy - Sxy * Sxy) * f
        C, T = [], []
        geo, M, beta = self.geo, self.M, self.beta
        for a in moved:  # arm columns at the marker and S^-1 times them
            vx, vy, vz, ax, ay, az = geo[a]
            cx, cy, cz = vx + ay * ez - az * ey, vy + az * ex - ax * ez, vz + ax * ey - ay * ex
            tx = i00 * cx + i01 * cy + i02 * cz
            ty = i01 * cx + i11 * cy + i12 * cz
            tz = i02 * cx + i12 * cy + i22 * cz
            C.append((cx, cy, cz))
            T.append((tx, ty, tz))
            beta[a] += tx * s0x + ty * s0y + tz * s0z
        for u, a in enumerate(moved):
            tx, ty, tz = T[u]
            row = M[a]
            for v in range(u, len(moved)):
                cx, cy, cz = C[v]
                row[moved[v]] += tx * cx + ty * cy + tz * cz
        return (i00, i01, i02, i11, i12, i22), (s0x, s0y, s0z), cols, moved, C, t, iw

    def add_target(self, e: list[float], g: list[float], w: float, moved: tuple[int, ...]) -> None:
        """Add a target no digit moves (the wrist marker) as a Gauss-Newton term."""
        ex, ey, ez = e
        gx, gy, gz = g
        geo, M, beta = self.geo, self.M, self.beta
        C = []
        for a in moved:
            vx, vy, vz, ax, ay, az = geo[a]
            C.append((vx + ay * ez - az * ey, vy + az * ex - ax * ez, vz + ax * ey - ay * ex))
        for u, a in enumerate(moved):
            cx, cy, cz = C[u]
            beta[a] += w * (cx * (ex - gx) + cy * (ey - gy) + cz * (ez - gz))
            row = M[a]
            for v in range(u, len(moved)):
                dx, dy, dz = C[v]
                row[moved[v]] += w * (cx * dx + cy * dy + cz * dz)

    def solve(self, ctx: Solve, arm: tuple[int, ...], q: list[float], passes: int) -> list[float]:
        """The arm turns [rad] minimising the reduced objective plus the arm's own prior.

        Each turn capped and within its joint's limits: projected Gauss-Seidel, one
        closed-form turn per joint, child first, ``passes`` times.
        """
        M, beta = self.M, self.beta
        lam, center, lower, upper, cap = ctx.lam, ctx.center, ctx.lower, ctx.upper, ctx.cap
        n = len(arm)
        lo, hi = [], []
        for a, j in enumerate(arm):  # the arm's own prior; limits and cap of each turn
            M[a][a] += lam[j]
            beta[a] -= lam[j] * (center[j] - q[j])
            lo.append(max(lower[j] - q[j], -cap))
            hi.append(min(upper[j] - q[j], cap))
        for a in range(n):
            for b in range(a):
                M[a][b] = M[b][a]
        th = [0.0] * n
        for _ in range(passes):
            for a in range(n):
                row = M[a]
                h = row[a]
                if h <= 0.0:
                    continue
                g = beta[a]
                for b in range(n):
                    g += row[b] * th[b]
                x = th[a] - g / h
                th[a] = lo[a] if x < lo[a] else hi[a] if x > hi[a] else x
        return th


def _move_digits(
    ctx: Solve, followers: list[Follower], th: list[float], q: list[float], blocks: bool
) -> dict[int, Vec3]:
    """Move each digit after the arm turns ``th``, clamped into the limits.

    Returns, with ``blocks``, target row -> where the linearised model puts that digit's
    marker (else empty).
    """
    G, lower, upper, ratio = ctx.G, ctx.lower, ctx.upper, ctx.k
    predicted = {}
    for (i00, i01, i02, i11, i12, i22), s0, cols, moved, C, t, iw in followers:
        dsx = dsy = dsz = 0.0
        for u, a in enumerate(moved):
            cx, cy, cz = C[u]
            t_ = th[a]
            dsx += cx * t_
            dsy += cy * t_
            dsz += cz * t_
        if blocks:  # the digit's best x = b - L^-1 J^T S^-1 (s0 + C th)
            dsx += s0[0]
            dsy += s0[1]
            dsz += s0[2]
        elif dsx == 0.0 and dsy == 0.0 and dsz == 0.0:
            continue
        tx = i00 * dsx + i01 * dsy + i02 * dsz
        ty = i01 * dsx + i11 * dsy + i12 * dsz
        tz = i02 * dsx + i12 * dsy + i22 * dsz
        if blocks:  # the model's marker residual at x: S^-1 (s0 + C th) / w
            g = G[t]
            predicted[t] = (g[0] + iw * tx, g[1] + iw * ty, g[2] + iw * tz)
        for kind, i, d, ux, uy, uz, b in cols:  # following only: x = -L^-1 J^T S^-1 C th
            dx = -(ux * tx + uy * ty + uz * tz)
            if blocks:
                dx += b
            q[i] = min(max(q[i] + dx, lower[i]), upper[i])
            if kind == COUPLED:
                q[d] = min(max(q[d] + ratio[i] * dx, lower[d]), upper[d])
    return predicted


class Palm:
    """The palm stage of one plan: the arm joints (paper order) and the digits that follow them.

    ``blocks``: after the arm, move each digit to the minimiser of its own linearised problem
    (its small joint block in closed form) instead of its first-order following only.
    ``passes``: Gauss-Seidel passes over the arm joints on the reduced model.
    """

    def __init__(
        self, plan: Plan, digits: dict[str, Digit], weights: list[float], blocks: bool = True, passes: int = 16
    ) -> None:
        self.blocks, self.passes = blocks, passes
        self.digits = [g for g in digits.values() if weights[g[0]] > 0]
        followers = {t for t, _ in self.digits}
        arm = plan.stages[0] + plan.stages[1]
        self.arm = tuple(step.qi for step in arm)
        # per digit and per free target (moved by the arm alone): the positions in self.arm moving it
        self.digit_arm = tuple(tuple(a for a, step in enumerate(arm) if t in step.targets) for t, _ in self.digits)
        free = sorted({t for step in arm for t in step.targets if t not in followers})
        self.free = tuple((t, tuple(a for a, step in enumerate(arm) if t in step.targets)) for t in free)

    def run(self, ctx: Solve, rows: Rows, E: Points, q: list[float]) -> dict[int, Vec3]:
        """Turn the arm joints and move the digits along; changes q only.

        ``rows``: the world Jacobian at q (per joint (v, a)); ``E``: the targets' frames at q.
        Returns, with ``blocks``, target row -> where the linearised model puts that digit's
        marker (else empty).
        """
        reduced = _Reduced([rows[j] for j in self.arm], E)
        followers = [
            reduced.add_digit(ctx, rows, q, digit, moved)
            for digit, moved in zip(self.digits, self.digit_arm, strict=True)
        ]
        G, W = ctx.G, ctx.W
        for t, moved in self.free:
            reduced.add_target(E[t], G[t], W[t], moved)
        th = reduced.solve(ctx, self.arm, q, self.passes)
        for a, j in enumerate(self.arm):
            q[j] += th[a]
        return _move_digits(ctx, followers, th, q, self.blocks)


def palm_for(hand: HandModel, plan: Plan, weights: list[float], blocks: bool, passes: int) -> Palm | None:
    """The :class:`Palm` of a plan, kept by the hand; None if a digit drives several targets."""

    def build() -> Palm | None:
        digits = _digit_groups(plan)
        return None if digits is None else Palm(plan, digits, weights, blocks, passes)

    return hand.memo(("ik.palm", plan.key, tuple(weights), blocks, passes), build)
