"""Palm steps: the arm joints of the paper's steps 1-2, each turned with the digits following.

Six markers leave the palm's orientation to the priors: a wrist pitch moves the
five tips much as a common finger flexion does, and a digit can follow any
small turn of the palm so that its marker stays where it is. A plain arm step
ignores that: it chases the tips, the digits then absorb what is left, and
the split between palm and digits drifts toward the prior optimum by a
fraction per sweep (the priors are 2-3 orders of magnitude weaker than the
markers inside a 1-D step).

Here the arm joints (elbow, then wrist, child first as in the paper) are turned
on the objective in which every digit whose marker they move follows
optimally, to first order. For a digit with joint coordinates x (Jacobian J
at its marker, 3 x n; prior (x - b)^T L (x - b), L diagonal, b the prior
centre minus q), marker residual r and weight w, turns t of the arm joints
(columns C = [a_j x (e - p_j)] at the marker) leave the digit the problem

    min_x  w |r + C t + J x|^2 + |x - b|^2_L,

whose value, with s0 = r + J b and S = I / w + J L^-1 J^T (3 x 3), is the
quadratic (s0 + C t)^T S^-1 (s0 + C t) in t (Woodbury), minimised by
x = b - L^-1 J^T S^-1 (s0 + C t). Summed over the digits, plus the arm's own
prior and the targets no digit moves (the wrist marker, linearised as
Gauss-Newton terms), it is one small quadratic in the arm turns: the
objective reduced to the arm (a Schur complement). Its minimiser is found by
cyclic coordinate descent -- one closed-form turn per arm joint, capped and
clamped into its limits, in the paper's order, repeated ``passes`` times
(projected Gauss-Seidel). Then every digit moves to its x (``blocks``: the
digit as one small joint block in closed form; else only its first-order
following -L^-1 J^T S^-1 C t), clamped into the limits. The caller checks the
stage by Pinocchio FK and undoes it if the true objective went up (the
paper's step 4); the digits' exact 1-D steps then remove what the
linearisation left.

With the DIP-PIP coupling hard, a finger has three coordinates (MP yaw, MP
pitch and the coupled PIP + ratio DIP flexion) for its three-dimensional
marker: exactly determined, so S is well conditioned and the digit stage
that follows converges in a few steps.
"""

from __future__ import annotations

from handpin.ik._plan import COUPLED


def _digit_groups(plan):
    """Per digit: (its single target row, ((kind, qi, partner), ...)); None if a digit drives
    several targets (e.g. all keypoints as frames: the palm steps then do not apply).
    """
    groups = {}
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


class Palm:
    """The palm stage of one solve: the arm joints (paper order), the digits that follow them.

    ``blocks``: after the arm, move each digit to the minimiser of its own linearised problem
    (its small joint block in closed form) instead of its first-order following only.
    ``passes``: Gauss-Seidel passes over the arm joints on the reduced model.
    """

    def __init__(self, plan, weights, blocks=True, passes=16):
        self.blocks, self.passes = blocks, passes
        groups = _digit_groups(plan)
        self.ok = groups is not None
        if not self.ok:
            return
        self.digits = [g for g in groups.values() if weights[g[0]] > 0]
        followers = {t for t, _ in self.digits}
        arm = plan.stages[0] + plan.stages[1]
        self.arm = tuple(step.qi for step in arm)
        # per digit and per free target (moved by the arm alone): the positions in self.arm moving it
        self.digit_arm = tuple(tuple(a for a, step in enumerate(arm) if t in step.targets) for t, _ in self.digits)
        free = sorted({t for step in arm for t in step.targets if t not in followers})
        self.free = tuple((t, tuple(a for a, step in enumerate(arm) if t in step.targets)) for t in free)

    def run(self, rows, E, G, W, q, lam, center, lower, upper, k, cap):
        """Turn the arm joints and move the digits along; changes q only. Returns, with ``blocks``,
        target row -> where the linearised model puts that digit's marker (else empty).

        rows: per joint (v, a) of the world Jacobian at q; E, G, W: effector, goal [m] and weight per
        target; lam, center: the per-joint prior; k: the DIP / PIP ratio of the coupled steps; cap:
        the largest turn of one joint [rad].
        """
        arm = self.arm
        n = len(arm)
        geo = [rows[j] for j in arm]  # (v, a): a turn d moves a point x by d (v + a x x)
        M = [[0.0] * n for _ in range(n)]
        beta = [0.0] * n
        dig = []
        for (t, coords), moved in zip(self.digits, self.digit_arm):
            ex, ey, ez = E[t]
            gx, gy, gz = G[t]
            iw = 1.0 / W[t]
            s0x, s0y, s0z = ex - gx, ey - gy, ez - gz
            Sxx = Syy = Szz = iw
            Sxy = Sxz = Syz = 0.0
            cols = []
            for kind, i, d in coords:
                vx, vy, vz, ax, ay, az = rows[i]
                cx, cy, cz = vx + ay * ez - az * ey, vy + az * ex - ax * ez, vz + ax * ey - ay * ex
                if kind == COUPLED:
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
            dig.append(((i00, i01, i02, i11, i12, i22), [s0x, s0y, s0z], cols, moved, C, t, iw))
        for t, moved in self.free:  # targets no digit moves (the wrist marker): Gauss-Newton terms
            ex, ey, ez = E[t]
            gx, gy, gz = G[t]
            w = W[t]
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
        lo, hi = [], []
        for a, j in enumerate(arm):  # the arm's own prior; limits and cap of each turn
            M[a][a] += lam[j]
            beta[a] -= lam[j] * (center[j] - q[j])
            lo.append(max(lower[j] - q[j], -cap))
            hi.append(min(upper[j] - q[j], cap))
        for a in range(n):
            for b in range(a):
                M[a][b] = M[b][a]
        # projected Gauss-Seidel: one closed-form turn per arm joint, child first, repeated
        th = [0.0] * n
        for _ in range(self.passes):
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
        for a, j in enumerate(arm):
            q[j] += th[a]
        block = self.blocks
        predicted = {}
        for (i00, i01, i02, i11, i12, i22), s0, cols, moved, C, t, iw in dig:
            dsx = dsy = dsz = 0.0
            for u, a in enumerate(moved):
                cx, cy, cz = C[u]
                t_ = th[a]
                dsx += cx * t_
                dsy += cy * t_
                dsz += cz * t_
            if block:  # the digit's best x = b - L^-1 J^T S^-1 (s0 + C th)
                dsx += s0[0]
                dsy += s0[1]
                dsz += s0[2]
            elif dsx == 0.0 and dsy == 0.0 and dsz == 0.0:
                continue
            tx = i00 * dsx + i01 * dsy + i02 * dsz
            ty = i01 * dsx + i11 * dsy + i12 * dsz
            tz = i02 * dsx + i12 * dsy + i22 * dsz
            if block:  # the model's marker residual at x: S^-1 (s0 + C th) / w
                g = G[t]
                predicted[t] = (g[0] + iw * tx, g[1] + iw * ty, g[2] + iw * tz)
            for kind, i, d, ux, uy, uz, b in cols:  # following only: x = -L^-1 J^T S^-1 C th
                dx = -(ux * tx + uy * ty + uz * tz)
                if block:
                    dx += b
                q[i] = min(max(q[i] + dx, lower[i]), upper[i])
                if kind == COUPLED:
                    q[d] = min(max(q[d] + k * dx, lower[d]), upper[d])
        return predicted


_CACHE: dict = {}


def palm_for(plan, weights, blocks, passes):
    """The :class:`Palm` of a plan (cached: plans are cached per hand and target set)."""
    key = (id(plan), tuple(weights), blocks, passes)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not plan:
        hit = _CACHE[key] = (plan, Palm(plan, weights, blocks, passes))
    return hit[1]
