"""One CCD sweep: the three stages of the schedule over q, geometry from Pinocchio.

Each sweep starts from Pinocchio: ``computeJointJacobians`` gives every
joint's world axis a (angular rows) and a point on it p = a x v (linear rows),
and the frame placements ``oMf`` give the target frames. Within a stage the
cached target points move rigidly with each accepted turn; after an arm stage
that moved, the joint geometry (and, before the digits, the target points) is
read again from Pinocchio, so no step ever works on stale axes.

The arm and the digits share the tips. With priors on, the elbow and wrist
steps do not chase the tips as they are, but as the digits would place them at
their prior centre (mostly the previous frame's pose), each tip weighed by the
digits' prior stiffness (``lam_digit / (hand_length / 2)^2``): so a tip that moved because its finger
flexed does not drag the wrist along, and the arm does not hand its own motion
to the fingers one sweep at a time (the leak of plain CCD, which puts the
motion into the distal joints). Without a previous frame (a cold start) and
with ``arm_tip_weight=1`` the arm steps are the paper's.

With palm steps (the default, :meth:`Sweep.run_palm`) the elbow and wrist
stages are instead the palm stage of :mod:`handpin.ik._palm`: one read of
Pinocchio, the arm turned on the objective reduced to it with the digits
following, the digits moved as blocks, one more read to check the stage (undone
if the objective went up) and to give the digits' 1-D steps fresh geometry.
"""

from __future__ import annotations

import weakref

import numpy as np
import pinocchio as pin

from handpin.ik._palm import palm_for
from handpin.ik._plan import SINGLE
from handpin.ik._steps import coupled_step, single_step
from handpin.model import DIGIT_JOINTS

_DIGITS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _digit_indices(hand):
    """Q indices of every digit joint (cached per hand)."""
    if hand not in _DIGITS:
        _DIGITS[hand] = [hand.q_index[j] for joints in DIGIT_JOINTS.values() for j in joints]
    return _DIGITS[hand]


class Sweep:
    """The constants of one solve, and :meth:`run` for one sweep over q (a list, changed in place)."""

    def __init__(self, hand, problem, plan, terms, cfg):
        self.model, self.data = hand.model, hand.data
        self.stages = plan.stages
        self.ids = problem.frame_ids
        self.seen = [i for i, s in enumerate(problem.seen) if s]
        self.G = problem.targets.tolist()
        self.W = W = problem.weights.tolist()
        self.lam, self.center = terms.lam.tolist(), terms.center.tolist()
        self.k, self.lam_c = terms.ratio, terms.lam_coupling
        self.lower, self.upper = hand.lower.tolist(), hand.upper.tolist()
        self.tol2 = cfg.tol ** 2
        self.cap = cfg.max_step
        self.settled2 = cfg.settled ** 2
        self.every_sweep, self.stall, self._geo = cfg.every_sweep, cfg.stall, None
        digits = _digit_indices(hand)
        lam = self.lam
        # palm steps: the arm joints turned with the digits following (needs a prior on every digit joint)
        self.palm = None
        self.pairs = terms.pairs
        if cfg.palm_steps and min(lam[i] for i in digits) > 0:
            palm = palm_for(plan, W, cfg.digit_blocks, cfg.palm_passes)
            if palm.ok:
                self.palm = palm
                self.virtual = False
                return
        lam_digit = sum(lam[i] for i in digits) / len(digits)
        if cfg.arm_tip_weight is not None:
            w_tip = cfg.arm_tip_weight
        elif problem.q_prev is not None and lam_digit > 0:  # tracking: the digits' last pose is known
            w_tip = min(1.0, lam_digit / (0.5 * hand.hand_length) ** 2)
        else:  # a cold start: no pose to expect the digits in
            w_tip = 1.0
        self.virtual = w_tip < 1.0 and lam_digit > 0 and any(plan.deferred)
        W_wrist = [w * w_tip if d else w for w, d in zip(W, plan.deferred)]
        self.W_arm = (W_wrist if plan.arm_anchor else W, W_wrist)  # no wrist marker: all alike
        if self.virtual:
            self.digits = np.array(digits)
            self.digit_centre = terms.center[digits]

    def objective(self, E, q):
        """Half of E(q) [m^2]: weighted squared target error plus the priors, at effectors E."""
        G, W = self.G, self.W
        data = 0.0
        for i in self.seen:
            e, g = E[i], G[i]
            data += W[i] * ((e[0] - g[0]) ** 2 + (e[1] - g[1]) ** 2 + (e[2] - g[2]) ** 2)
        prior = 0.0
        for lj, cj, qj in zip(self.lam, self.center, q):
            prior += lj * (qj - cj) ** 2
        k = self.k
        for pip, dip in self.pairs:
            prior += self.lam_c * (q[dip] - k * q[pip]) ** 2
        return 0.5 * (data + prior)

    def _fk(self, q):
        rows = pin.computeJointJacobians(self.model, self.data, np.array(q)).T.tolist()
        pin.updateFramePlacements(self.model, self.data)
        return rows, self._positions()

    def run_palm(self, q, check_first=False, last=False):
        """One sweep with palm steps (see :mod:`handpin.ik._palm`).

        Returns (objective decrease / 2 [m^2], weighted squared error, worst squared error, final),
        or None (no step) with ``check_first`` if every target is already within ``tol``. Unless
        ``every_sweep``, the digits' 1-D steps run only in the final sweep: the one that is
        ``last``, or whose palm stage reached ``tol`` or stalled; earlier sweeps leave the digits
        where their blocks put them, and the next sweep reuses this sweep's FK.
        """
        geo, self._geo = self._geo, None
        rows, E = geo if geo is not None and not check_first else self._fk(q)
        if check_first and self.worst(E)[1] < self.tol2:
            return None
        gain = 0.0
        before = q[:]
        obj0 = self.objective(E, q)
        predicted = self.palm.run(rows, E, self.G, self.W, q, self.lam, self.center,
                      self.lower, self.upper, self.k, self.cap)
        if q != before:
            rows_new, E_new = self._fk(q)
            obj1 = self.objective(E_new, q)
            if obj1 < obj0:
                rows, E = rows_new, E_new
                gain = obj0 - obj1
            else:  # undo the palm stage (the paper's step 4)
                q[:] = before
                predicted = {}
        err2, worst = self.worst(E)
        if not (self.every_sweep or last or worst < self.tol2 or 2.0 * gain <= self.stall * err2):
            self._geo = (rows, E)  # Pinocchio's geometry at q, for the next sweep
            return gain, err2, worst, False
        stage = self.stages[2]
        if self.settled2 > 0.0 and predicted:
            # a digit whose marker is where its block's linearised model put it (within settled)
            # is at the minimum of its own problem: it takes no 1-D steps this sweep
            s2, far = self.settled2, set()
            for i in self.seen:
                e, p = E[i], predicted.get(i)
                if p is None or (e[0] - p[0]) ** 2 + (e[1] - p[1]) ** 2 + (e[2] - p[2]) ** 2 >= s2:
                    far.add(i)
            stage = [step for step in stage if not far.isdisjoint(step.targets)]
        g, _ = self._stage(stage, rows, E, self.W, q)
        err2, worst = self.worst(E)
        return gain + g, err2, worst, True

    def _positions(self):
        oMf = self.data.oMf
        return [oMf[f].translation.tolist() for f in self.ids]

    def worst(self, E):
        """(weighted squared error [m^2], largest squared error [m^2]) of the seen targets at E."""
        G, W = self.G, self.W
        err2 = worst = 0.0
        for i in self.seen:
            e, g = E[i], G[i]
            d2 = (e[0] - g[0]) ** 2 + (e[1] - g[1]) ** 2 + (e[2] - g[2]) ** 2
            err2 += W[i] * d2
            if d2 > worst:
                worst = d2
        return err2, worst

    def run(self, q, check_first=False):
        """One sweep. Returns (objective decrease / 2 [m^2], weighted squared error, worst squared
        error), the errors at the end; with ``check_first``, None (and no step) if every target
        is already within ``tol`` at the start.
        """
        model, data = self.model, self.data
        qa = np.array(q)
        rows = pin.computeJointJacobians(model, data, qa).T.tolist()
        if check_first or not self.virtual:
            pin.updateFramePlacements(model, data)
            E = self._positions()
            if check_first:
                if self.worst(E)[1] < self.tol2:
                    return None
        if self.virtual:  # the tips as the digits at their prior centre would place them
            qa[self.digits] = self.digit_centre
            pin.framesForwardKinematics(model, data, qa)
            E = self._positions()
        elbow, wrist, digits = self.stages
        gain, moved = self._stage(elbow, rows, E, self.W_arm[0], q)
        if moved:
            rows = pin.computeJointJacobians(model, data, np.array(q)).T.tolist()
        g, moved_w = self._stage(wrist, rows, E, self.W_arm[1], q)
        gain += g
        if moved or moved_w or self.virtual:
            rows = pin.computeJointJacobians(model, data, np.array(q)).T.tolist()
            pin.updateFramePlacements(model, data)
            E = self._positions()
        g, _ = self._stage(digits, rows, E, self.W, q)
        err2, worst = self.worst(E)
        return gain + g, err2, worst

    def _stage(self, stage, rows, E, W, q):
        """The steps of one stage; returns (objective decrease / 2, whether any joint turned)."""
        G, lam, center, lower, upper = self.G, self.lam, self.center, self.lower, self.upper
        k, lam_c, cap = self.k, self.lam_c, self.cap
        gain = 0.0
        moved = False
        for step in stage:
            j = step.qi
            vx, vy, vz, ax, ay, az = rows[j]
            px, py, pz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx  # p = a x v: on the axis
            qj = q[j]
            if step.kind == SINGLE:
                lt, b = lam[j], center[j] - qj
                if step.partner >= 0:  # DIP of a coupled finger: add the coupling prior
                    lt_c = lt + lam_c
                    b = (lt * b + lam_c * (k * q[step.partner] - qj)) / lt_c if lt_c > 0 else 0.0
                    lt = lt_c
                th, change = single_step(E, G, W, step.targets, ax, ay, az, px, py, pz,
                                         lt, b, lower[j] - qj, upper[j] - qj, cap)
            else:  # PIP turning the DIP along: both priors, both joints' limits
                d = step.partner
                wx, wy, wz = rows[d][:3]
                p2 = (ay * wz - az * wy, az * wx - ax * wz, ax * wy - ay * wx)
                lj, ld = lam[j], lam[d]
                lt = lj + k * k * ld
                b = (lj * (center[j] - qj) + k * ld * (center[d] - q[d])) / lt if lt > 0 else 0.0
                lo, hi = lower[j] - qj, upper[j] - qj
                if k > 0:
                    lo = max(lo, (lower[d] - q[d]) / k)
                    hi = min(hi, (upper[d] - q[d]) / k)
                th, change = coupled_step(E, G, W, step.targets, step.distal, k, ax, ay, az,
                                          (px, py, pz), p2, lt, b, lo, hi, cap)
                if th:
                    q[d] += k * th
            if th:
                q[j] = qj + th
                gain -= change
                moved = True
        return gain, moved
