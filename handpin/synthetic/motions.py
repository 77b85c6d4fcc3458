"""Natural hand motions with ground truth: joint-angle sequences within the limits.

Every motion is a seeded, smooth (C1) sequence ``(F, 27)`` of joint angles
[rad] in ``hand.joint_names`` order that starts and ends at rest in a relaxed
base posture, so motions concatenate smoothly (:func:`natural_sequence`). The
anatomy that shapes them (DIP/PIP coupling, converging fingers, enslaved
neighbours, thumb opposition) and its sources are in ``docs/synthetic.md``.
Used by the IK benchmark, the demo and the synthetic stereo scene.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Sequence, Union

import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError
from handpin.model import DIGIT_JOINTS, FINGERS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import FloatArray

RngLike = Union[np.random.Generator, int, None]
"""A numpy Generator, an int seed, or None (seed 0)."""

MOTIONS = ("grasp", "tapping", "opposition", "wrist", "forearm")

MIN_SECONDS = 1.0  # [s] shortest motion that fits a full profile
TRANSITION = 0.8  # [s] neutral hold (q = 0) -> base posture in natural_sequence
PAD_GAP = 0.017  # [m] tip frame to tip frame at a pad-to-pad pinch (two pad radii)

_D = np.pi / 180.0

# Relaxed base posture [deg], before seeded offsets: a light flexion cascade from
# index to little, fingers slightly spread, thumb resting beside the index.
_BASE_DEG = {
    **{f"{f}_mp_pitch": v for f, v in zip(FINGERS, (-12.0, -16.0, -20.0, -24.0), strict=True)},
    **{f"{f}_pip": v for f, v in zip(FINGERS, (-18.0, -22.0, -26.0, -30.0), strict=True)},
    **{f"{f}_mp_yaw": v for f, v in zip(FINGERS, (6.0, 1.0, -4.0, -9.0), strict=True)},
    "thumb_cm_yaw": -5.0,
    "thumb_cm_pitch": 12.0,
    "thumb_mp_pitch": -8.0,
    "thumb_ip": -10.0,
    "wrist_pitch": 8.0,
    "elbow_roll": -10.0,
}


def ramp(u: FloatArray) -> FloatArray:
    """C1 raised-cosine step: 0 for u <= 0, 1 for u >= 1."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def pulse(t: FloatArray, start: float, rise: float, hold: float, fall: float) -> FloatArray:
    """C1 pulse [0, 1]: rises over ``rise`` s from ``start``, holds, falls over ``fall`` s."""
    return ramp((t - start) / rise) - ramp((t - start - rise - hold) / fall)


def _wobble(t: FloatArray, rng: np.random.Generator, n: int = 2) -> FloatArray:
    """A smooth seeded signal in [-1, 1]: a sum of slow sinusoids (0.15-0.6 Hz)."""
    f = rng.uniform(0.15, 0.6, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    return np.sin(2 * np.pi * f[:, None] * t[None] + phase[:, None]).sum(0) / n


def as_rng(rng: RngLike) -> np.random.Generator:
    """A numpy Generator from a Generator, an int seed or None (seed 0)."""
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(0 if rng is None else int(rng))
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy Generator, an int seed or None, got {type(rng).__name__}")
    return rng


def _frames(seconds: float, fps: float) -> FloatArray:
    if not isinstance(fps, (int, float)) or not 0 < fps < 10_000:
        raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
    if not isinstance(seconds, (int, float)) or not MIN_SECONDS <= seconds < 1e5:
        raise InputError(f"seconds must be a duration >= {MIN_SECONDS} s, got {seconds!r}")
    return np.arange(int(round(seconds * fps))) / float(fps)


class _Track:
    """Joint-angle columns being written by name: base + deltas [rad]."""

    def __init__(self, hand: HandModel, t: FloatArray, base: FloatArray) -> None:
        self.hand, self.t = hand, t
        self.q = np.tile(base, (len(t), 1))

    def add(self, joint: str, values_rad: FloatArray) -> None:
        """Add ``values_rad`` (one per frame) to a joint's column."""
        self.q[:, self.hand.q_index[joint]] += values_rad

    def col(self, joint: str) -> FloatArray:
        """A joint's column, a view."""
        return self.q[:, self.hand.q_index[joint]]


def base_pose(hand: HandModel, rng: RngLike = None) -> FloatArray:
    """A relaxed posture (27,) [rad]: the nominal one with seeded offsets of a few degrees."""
    rng = as_rng(rng)
    q = np.zeros(hand.nq)
    for joint, deg in _BASE_DEG.items():
        q[hand.q_index[joint]] = (deg + rng.uniform(-4.0, 4.0)) * _D
    return hand.clip(q)


# -- the motions (deltas from the base; each returns to zero at both ends) ------


def _grasp(track: _Track, rng: np.random.Generator, seconds: float) -> None:
    t = track.t
    n = max(1, int(round(seconds / rng.uniform(1.6, 2.4))))
    period = seconds / n
    for k in range(n):
        start = k * period + 0.08 * period
        size = rng.uniform(0.65, 1.0)  # object size: how far the hand closes
        for i, f in enumerate(FINGERS):
            lag = rng.uniform(0.0, 0.06) * period + 0.02 * i * period  # ulnar fingers a bit later
            g = pulse(t, start + lag, 0.3 * period, 0.1 * period, 0.3 * period)
            lead = rng.uniform(-0.05, 0.05) * period  # MP leads or lags PIP
            g_mp = pulse(t, start + lag + lead, 0.3 * period, 0.1 * period, 0.3 * period)
            pip0, mp0 = track.col(f"{f}_pip")[0], track.col(f"{f}_mp_pitch")[0]
            track.add(f"{f}_pip", g * (-size * rng.uniform(75, 95) * _D - pip0))
            track.add(f"{f}_mp_pitch", g_mp * (-size * rng.uniform(50, 75) * _D - mp0))
        g = pulse(t, start + rng.uniform(0.0, 0.1) * period, 0.3 * period, 0.1 * period, 0.3 * period)
        for joint, deg in (
            ("thumb_cm_pitch", 30),
            ("thumb_cm_yaw", -12),
            ("thumb_cm_roll", 15),
            ("thumb_mp_pitch", -25),
            ("thumb_mp_yaw", -10),
            ("thumb_ip", -35),
        ):
            track.add(joint, g * size * deg * rng.uniform(0.8, 1.2) * _D)


def _tapping(track: _Track, rng: np.random.Generator, seconds: float) -> None:
    t = track.t
    start = 0.15
    order = list(FINGERS) + ["thumb"]
    while True:
        digit = order[rng.integers(len(order))]
        rise, fall = rng.uniform(0.15, 0.22), rng.uniform(0.18, 0.28)
        if start + rise + fall > seconds - 0.15:
            break
        p = pulse(t, start, rise, 0.0, fall)
        if digit == "thumb":
            track.add("thumb_mp_pitch", -p * rng.uniform(15, 25) * _D)
            track.add("thumb_ip", -p * rng.uniform(10, 25) * _D)
        else:
            mp, pip = -rng.uniform(20, 35) * _D, -rng.uniform(5, 15) * _D
            i = FINGERS.index(digit)
            for j, f in enumerate(FINGERS):  # enslaving of the neighbours
                share = 1.0 if j == i else (rng.uniform(0.1, 0.3) if abs(j - i) == 1 else 0.0)
                track.add(f"{f}_mp_pitch", share * p * mp)
                track.add(f"{f}_pip", share * p * pip)
        start += rise + fall + rng.uniform(0.05, 0.25)


def _opposition(track: _Track, rng: np.random.Generator, seconds: float) -> None:
    hand, t = track.hand, track.t
    order = list(FINGERS)
    if rng.random() < 0.5:
        order.reverse()
    slot = seconds / len(order)
    base = track.q[0].copy()
    for k, f in enumerate(order):
        target = opposition_pose(hand, f, base, rng)
        rise = rng.uniform(0.3, 0.4) * slot
        hold = rng.uniform(0.1, 0.2) * slot
        p = pulse(t, k * slot + 0.05 * slot, rise, hold, 0.85 * slot - rise - hold)
        track.q += p[:, None] * (target - base)[None]


def _wrist(track: _Track, rng: np.random.Generator, seconds: float) -> None:
    t = track.t
    w = ramp(t / 0.6) * ramp((seconds - t) / 0.6)
    f = rng.uniform(0.3, 0.5)
    phase = rng.uniform(0, 2 * np.pi)
    pitch = (rng.uniform(-15, -5) + rng.uniform(30, 42) * np.sin(2 * np.pi * f * t + phase)) * _D
    f_yaw = f if rng.random() < 0.5 else rng.uniform(0.2, 0.6)  # circumduction or independent
    yaw = (rng.uniform(-6, 0) + rng.uniform(8, 18) * np.sin(2 * np.pi * f_yaw * t + phase + np.pi / 2)) * _D
    track.add("wrist_pitch", w * pitch)
    track.add("wrist_yaw", w * yaw)
    extension = np.clip(w * pitch, 0.0, None)
    for f_ in FINGERS:  # tenodesis: the fingers flex a little as the wrist extends
        track.add(f"{f_}_pip", -0.25 * extension)


def _forearm(track: _Track, rng: np.random.Generator, seconds: float) -> None:
    t = track.t
    w = ramp(t / 0.6) * ramp((seconds - t) / 0.6)
    f = rng.uniform(0.25, 0.45)
    track.add(
        "elbow_roll",
        w * (rng.uniform(-20, -12) + rng.uniform(20, 30) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))) * _D,
    )
    track.add(
        "elbow_yaw",
        w
        * (
            rng.uniform(-15, 0)
            + rng.uniform(10, 25) * np.sin(2 * np.pi * rng.uniform(0.15, 0.3) * t + rng.uniform(0, 2 * np.pi))
        )
        * _D,
    )
    lift = pulse(t, 0.2 * seconds, 0.3 * seconds, 0.1 * seconds, 0.3 * seconds)
    track.add("elbow_pitch", -lift * rng.uniform(5, 20) * _D)


_MOTION_FNS: dict[str, Callable[[_Track, np.random.Generator, float], None]] = {
    "grasp": _grasp,
    "tapping": _tapping,
    "opposition": _opposition,
    "wrist": _wrist,
    "forearm": _forearm,
}


def _anatomy(hand: HandModel, q: FloatArray, t: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Couplings applied to a whole sequence: DIP from PIP, MP yaw shrinking with MP flexion."""
    for f in FINGERS:
        pip = q[:, hand.q_index[f"{f}_pip"]]
        ratio = 2.0 / 3.0 + 0.12 * _wobble(t, rng)
        extra = 3.0 * _D * _wobble(t, rng) * ramp(-pip / (20 * _D))
        q[:, hand.q_index[f"{f}_dip"]] = ratio * pip + extra
        flex = np.clip(-q[:, hand.q_index[f"{f}_mp_pitch"]] / (60 * _D), 0.0, 1.0)
        q[:, hand.q_index[f"{f}_mp_yaw"]] *= 1.0 - 0.8 * flex
    return hand.clip(q)


def _drift(hand: HandModel, t: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Small slow wandering of the finger and thumb joints [rad], so nothing is ever still."""
    d = np.zeros((len(t), hand.nq))
    for digit in DIGIT_JOINTS:
        for joint in DIGIT_JOINTS[digit]:
            d[:, hand.q_index[joint]] = 2.0 * _D * _wobble(t, rng)
    return d


def _raw_motion(hand: HandModel, name: str, t: FloatArray, base: FloatArray, rng: np.random.Generator) -> FloatArray:
    if name not in _MOTION_FNS:
        raise InputError(f"unknown motion {name!r}; motions are {', '.join(MOTIONS)}")
    track = _Track(hand, t, base)
    seconds = t[-1]  # the last frame is back at the base
    _MOTION_FNS[name](track, rng, seconds)
    w = ramp(t / 0.5) * ramp((seconds - t) / 0.5)  # the drift too returns to the base at the ends
    track.q += w[:, None] * _drift(hand, t, rng)
    return track.q


def motion(hand: HandModel, name: str, seconds: float = 4.0, fps: float = 30.0, rng: RngLike = None) -> FloatArray:
    """One named motion of :data:`MOTIONS`, (F, 27) [rad] within the limits, F = round(seconds * fps).

    Starts and ends at rest in a seeded relaxed posture (:func:`base_pose`).
    ``rng``: a numpy Generator, an int seed, or None (seed 0).
    """
    rng = as_rng(rng)
    t = _frames(seconds, fps)
    q = _raw_motion(hand, name, t, base_pose(hand, rng), rng)
    return _anatomy(hand, q, t, rng)


def natural_sequence(
    hand: HandModel,
    seconds: float = 20.0,
    fps: float = 30.0,
    rng: RngLike = None,
    neutral_hold: float = 1.0,
    names: Sequence[str] | None = None,
) -> FloatArray:
    """Several motions back to back, (F, 27) [rad], F = round(seconds * fps).

    Holds q = 0 (the registration pose) for ``neutral_hold`` s, moves smoothly to
    a relaxed posture over :data:`TRANSITION` s (skipped with no hold), then plays
    ``names`` (default: every motion of :data:`MOTIONS` in a seeded order), each
    for an equal share of the remaining time.
    """
    rng = as_rng(rng)
    t = _frames(seconds, fps)
    order = [str(n) for n in rng.permutation(MOTIONS)] if names is None else list(names)
    if not order or isinstance(names, str):
        raise InputError(f"names must be a non-empty sequence of motions from {MOTIONS}, got {order!r}")
    if not isinstance(neutral_hold, (int, float)) or neutral_hold < 0:
        raise InputError(f"neutral_hold must be a duration >= 0 s, got {neutral_hold!r}")
    lead = neutral_hold + TRANSITION if neutral_hold > 0 else 0.0
    n_lead = int(round(lead * fps))
    share = (len(t) - n_lead) // len(order)
    if share < MIN_SECONDS * fps:
        raise InputError(
            f"seconds={seconds} leaves under {MIN_SECONDS} s per motion for {len(order)} "
            f"motions after the {lead:.1f} s neutral hold; give at least "
            f"{lead + MIN_SECONDS * len(order):.1f} s"
        )
    base = base_pose(hand, rng)
    q = np.tile(base, (len(t), 1))
    if n_lead:
        q[:n_lead] = ramp((t[:n_lead] - neutral_hold) / TRANSITION)[:, None] * base[None]
    for k, name in enumerate(order):
        lo = n_lead + k * share
        hi = len(t) if k == len(order) - 1 else lo + share
        q[lo:hi] = _raw_motion(hand, name, t[lo:hi] - t[lo], base, rng)
    return _anatomy(hand, q, t, rng)


def random_sequence(
    hand: HandModel,
    seconds: float = 20.0,
    fps: float = 30.0,
    rng: RngLike = None,
    neutral_hold: float = 1.0,
    reach: float = 0.6,
    arm_reach: float = 0.25,
    segment: tuple[float, float] = (0.5, 1.3),
) -> FloatArray:
    """Random smooth joint trajectories within the limits, (F, 27) [rad]: motion not made like the others.

    None of the anatomy of :func:`natural_sequence` (no DIP/PIP coupling, no converging
    or enslaved fingers, no opposition): after a neutral hold of ``neutral_hold`` s
    (q = 0), every joint moves on its own from one random key pose to the next with
    C1 raised-cosine steps of seeded length in ``segment`` [s]. Key angles are uniform
    in ``reach`` times each joint's limits (``arm_reach`` for the elbow and wrist, so
    the hand stays in view); q = 0 is inside every joint's limits.
    """
    rng = as_rng(rng)
    t = _frames(seconds, fps)
    if not 0.0 < reach <= 1.0 or not 0.0 <= arm_reach <= 1.0:
        raise InputError(f"reach must be in (0, 1] and arm_reach in [0, 1], got {reach!r}, {arm_reach!r}")
    if not 0.05 <= segment[0] <= segment[1]:
        raise InputError(
            f"segment must be (shortest, longest) seconds with 0.05 <= shortest <= longest, got {segment!r}"
        )
    if not isinstance(neutral_hold, (int, float)) or neutral_hold < 0:
        raise InputError(f"neutral_hold must be a duration >= 0 s, got {neutral_hold!r}")
    arm = np.zeros(hand.nq, bool)
    for joint in ("elbow_yaw", "elbow_pitch", "elbow_roll", "wrist_pitch", "wrist_yaw"):
        arm[hand.q_index[joint]] = True
    scale = np.where(arm, arm_reach, reach)
    lo, hi = scale * hand.lower, scale * hand.upper
    q = np.zeros((len(t), hand.nq))
    for j in range(hand.nq):
        start, previous = float(neutral_hold), 0.0
        while start < t[-1]:
            length = float(rng.uniform(*segment))
            target = float(rng.uniform(lo[j], hi[j]))
            q[:, j] += (target - previous) * ramp((t - start) / length)
            start, previous = start + length, target
    return hand.clip(q)


def opposition_pose(
    hand: HandModel, finger: str, base: FloatArray | None = None, rng: RngLike = None, iterations: int = 60
) -> FloatArray:
    """A pose (27,) [rad] with the thumb pad on the pad of ``finger``'s tip.

    The finger flexes to a seeded template (more for the ulnar fingers); the
    thumb's six joints and the finger's MP pitch and yaw are then solved by
    damped Gauss-Newton on Pinocchio frame Jacobians, regularised toward that
    template, so the thumb tip frame sits :data:`PAD_GAP` m palmar of the
    fingertip frame. Other joints keep ``base`` (default q = 0).
    """
    if finger not in FINGERS:
        raise InputError(f"finger must be one of {FINGERS}, got {finger!r}")
    rng = as_rng(rng)
    model, data, qi = hand.model, hand.data, hand.q_index
    q = np.zeros(hand.nq) if base is None else hand.check_q(base).copy()
    i = FINGERS.index(finger)
    template = {
        f"{finger}_mp_yaw": 3.0 * i,
        f"{finger}_mp_pitch": -30.0 - 7.0 * i,
        f"{finger}_pip": -35.0 - 6.0 * i,
        "thumb_cm_yaw": -20.0,
        "thumb_cm_pitch": 40.0,
        "thumb_cm_roll": 25.0,
        "thumb_mp_yaw": -20.0,
        "thumb_mp_pitch": -20.0,
        "thumb_ip": -20.0,
    }
    for joint, deg in template.items():
        q[qi[joint]] = (deg + rng.uniform(-4.0, 4.0)) * _D
    q[qi[f"{finger}_dip"]] = 2.0 / 3.0 * q[qi[f"{finger}_pip"]]
    q = hand.clip(q)
    free = np.array([qi[j] for j in DIGIT_JOINTS["thumb"]] + [qi[f"{finger}_mp_pitch"], qi[f"{finger}_mp_yaw"]])
    ref = q[free].copy()
    thumb, tip = hand.frame_id("thumb_tip"), hand.frame_id(f"{finger}_tip")
    lam = 2e-5  # [m^2 / rad^2] pull toward the template
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        palmar = -data.oMf[tip].rotation[:, 2]
        err = data.oMf[thumb].translation - data.oMf[tip].translation - PAD_GAP * palmar
        jac = (
            pin.computeFrameJacobian(model, data, q, thumb, pin.LOCAL_WORLD_ALIGNED)[:3]
            - pin.computeFrameJacobian(model, data, q, tip, pin.LOCAL_WORLD_ALIGNED)[:3]
        )[:, free]
        step = np.linalg.solve(jac.T @ jac + lam * np.eye(len(free)), jac.T @ err + lam * (q[free] - ref))
        q[free] -= step
        q = hand.clip(q)
    return q
