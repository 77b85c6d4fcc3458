"""One CCD step about one axis, in plain Python floats (numpy is slow on 3-vectors).

Single joint. Turning the effectors e_i by theta about the unit axis a through
p, toward goals g_i with weights w_i, with r_i = e_i - p and s_i = g_i - p:

    sum_i w_i |R(theta) r_i - s_i|^2 = const - 2 (A cos(theta) + B sin(theta)),
    A = sum_i w_i (r_i . s_i - (a . r_i)(a . s_i))      (r, s projected normal to a)
    B = sum_i w_i a . (r_i x s_i),

because R r = (a.r) a + cos(theta) r_perp + sin(theta) a x r and
(a x r) . s = a . (r x s). The exact minimiser is theta* = atan2(B, A): the
paper's steps 1-2 (bring the effector toward the goal), for several targets at
once. A quadratic prior (lam / 2)(theta - b)^2 (rest, smoothness, coupling;
all in the same [m^2] units) is added to half that objective; then a Newton
step or two from the closed form finds the minimum. The step is capped
(damping), clamped into the joint limits (step 3) and dropped if the objective
did not decrease (step 4) -- a test that is exact and free here, because the
1-D objective is known in closed form.

Coupled PIP + DIP. Turning the PIP by d and the DIP by k d (parallel axes
through p1 and p2) moves an effector beyond the DIP to
p1 + R(d)(u + R(k d) v), u = p2 - p1, v = e - p2. With s = g - p1 its
squared distance to g is, up to a constant,

    2 [C(u, v) cos(k d) + S(u, v) sin(k d)] - 2 [C(s, u) cos d + S(s, u) sin d]
      - 2 [C(s, v) cos((1 + k) d) + S(s, v) sin((1 + k) d)],

with C(x, y) = x . y - (a . x)(a . y) and S(x, y) = a . (y x x); effectors
between PIP and DIP keep the single-joint form. That sum of three harmonics is
minimised by safeguarded Newton steps from d = 0.

Both return the objective change (half the change of E [m^2]); 0 if rejected.
"""

from __future__ import annotations

from math import atan2, cos, sin

NEWTON_STEPS = 3


def _rotate(E, idx, ax, ay, az, px, py, pz, c, s):
    """Turn the points E[i], i in idx, about the axis (a, p) by the angle with cos c, sin s."""
    t = 1.0 - c
    for i in idx:
        e = E[i]
        rx, ry, rz = e[0] - px, e[1] - py, e[2] - pz
        ar = (ax * rx + ay * ry + az * rz) * t
        e[0] = px + rx * c + (ay * rz - az * ry) * s + ax * ar
        e[1] = py + ry * c + (az * rx - ax * rz) * s + ay * ar
        e[2] = pz + rz * c + (ax * ry - ay * rx) * s + az * ar


def single_step(E, G, W, idx, ax, ay, az, px, py, pz, lam, b, lo, hi, cap):
    """Best turn theta [rad] of one joint (axis a through p) for the targets idx; moves E.

    E, G: lists of [x, y, z] effector / goal positions [m]; W: weights; lam [m^2/rad^2]
    and b [rad]: the prior (lam / 2)(theta - b)^2; lo, hi: allowed theta (limits minus
    the current angle); cap: the largest |theta| (damping). Returns (theta, change).
    """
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
            step = (A * s - B * c + lam * (th - b)) / h
            th -= step
            if -1e-9 < step < 1e-9:
                break
    if th > cap:
        th = cap
    elif th < -cap:
        th = -cap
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
    _rotate(E, idx, ax, ay, az, px, py, pz, c, s)  # turn the effectors: Rodrigues about (a, p)
    return th, change


def _cs(ax, ay, az, x, y):
    """C(x, y) = x.y - (a.x)(a.y) and S(x, y) = a.(y x x) for 3-tuples x, y."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    C = x0 * y0 + x1 * y1 + x2 * y2 - (ax * x0 + ay * x1 + az * x2) * (ax * y0 + ay * y1 + az * y2)
    S = ax * (y1 * x2 - y2 * x1) + ay * (y2 * x0 - y0 * x2) + az * (y0 * x1 - y1 * x0)
    return C, S


def coupled_step(E, G, W, idx, distal, k, ax, ay, az, p1, p2, lam, b, lo, hi, cap):
    """Best d [rad] for turning PIP by d and DIP by k d (parallel axes a through p1, p2); moves E.

    idx: all targets beyond the PIP; distal: those beyond the DIP. lam, b: the prior
    (lam / 2)(d - b)^2; lo, hi: allowed d (both joints' limits). Returns (d, change).
    """
    p1x, p1y, p1z = p1
    u = (p2[0] - p1x, p2[1] - p1y, p2[2] - p1z)
    # coefficients of cos(w d), sin(w d) for w = k, 1, 1 + k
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
    k1 = 1.0 + k
    kk, k1k1 = k * k, k1 * k1
    d = 0.0
    ck = c1 = c2 = 1.0
    sk = s1 = s2 = 0.0
    for _ in range(NEWTON_STEPS):
        g1 = k * (bk * ck - ak * sk) + (b1 * c1 - a1 * s1) + k1 * (b2 * c2 - a2 * s2) + lam * (d - b)
        h = -(kk * (ak * ck + bk * sk) + (a1 * c1 + b1 * s1) + k1k1 * (a2 * c2 + b2 * s2)) + lam
        step = -g1 / h if h > 0.0 else (-cap if g1 > 0.0 else cap)
        d_new = min(max(d + step, -cap, lo), cap, hi)
        if abs(d_new - d) < 1e-9:
            break
        d = d_new
        ck, sk, c1, s1 = cos(k * d), sin(k * d), cos(d), sin(d)
        c2, s2 = c1 * ck - s1 * sk, s1 * ck + c1 * sk  # (1 + k) d by the addition formulas
    if d == 0.0:
        return 0.0, 0.0
    # f(d) - f(0), f(d) = sum of the three harmonics + lam / 2 (d - b)^2; the trig is at the last d
    change = (ak * (ck - 1.0) + bk * sk + a1 * (c1 - 1.0) + b1 * s1 + a2 * (c2 - 1.0) + b2 * s2
              + 0.5 * lam * (d * d - 2.0 * d * b))
    if change >= 0.0:
        return 0.0, 0.0
    # move: beyond the DIP by k d about p2 first, then everything by d about p1
    _rotate(E, distal, ax, ay, az, p2[0], p2[1], p2[2], ck, sk)
    _rotate(E, idx, ax, ay, az, p1x, p1y, p1z, c1, s1)
    return d, change

