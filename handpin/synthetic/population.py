"""Hands of other proportions, and the range of motion of the subject calibration protocol.

The synthetic world's default hand has the published proportions; real hands differ
by 10-30 % per segment. :func:`random_shape` draws a hand whose segments and MP / CM
positions lie up to ``spread`` (default 15 %) off the defaults, independently per digit,
and whose fingers have their own DIP/PIP ratio; :func:`population` draws several,
seeded. :func:`range_of_motion` is a person following
:data:`handpin.calibration.protocol.PROTOCOL` (held joints kept within a few degrees), as
joint trajectories; :func:`natural_motion` the natural motions of
:mod:`handpin.synthetic.motions` with the hand's own DIP/PIP ratios.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from handpin.calibration.protocol import FPS, PROTOCOL
from handpin.exceptions import InputError
from handpin.model import DIGIT_JOINTS, ELBOW_JOINTS, FINGERS, WRIST_JOINTS
from handpin.shape.hand import DIGITS, HandShape
from handpin.synthetic.motions import RngLike, as_rng, natural_sequence, opposition_pose, ramp

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import FloatArray

_D = math.pi / 180.0
MOTION_RATIO = 2.0 / 3.0  # the DIP/PIP ratio handpin.synthetic.motions builds its motions with
RATIO_RANGE = (0.55, 0.80)  # the fingers' DIP/PIP ratios drawn (people: roughly 0.5-0.8)


def random_shape(
    rng: RngLike = None, hand_length: float = 0.20, side: str = "right", spread: float = 0.15
) -> HandShape:
    """A hand up to ``spread`` off the default proportions of ``hand_length``, per digit independently.

    Every segment is its default times a factor uniform in [1 - spread, 1 + spread]; each
    base's x likewise, its y (not the middle finger's, which defines the palm's x axis)
    shifted by up to ``spread`` x 0.1 hand lengths; the thumb's CM also in z by up to
    ``spread`` x 0.05 hand lengths. Each finger's DIP/PIP ratio is uniform in
    :data:`RATIO_RANGE`.
    """
    if not isinstance(spread, (int, float)) or not 0 <= spread <= 0.3:
        raise InputError(f"spread must be a fraction in [0, 0.3], got {spread!r}")
    rng = as_rng(rng)
    default = HandShape.default(hand_length, side)
    L = default.hand_length
    digits = {}
    for d in DIGITS:
        old = default.digits[d]
        lengths = tuple(v * rng.uniform(1 - spread, 1 + spread) for v in old.lengths)
        x, y, z = old.base
        x *= rng.uniform(1 - spread, 1 + spread)
        if d != "middle":
            y += rng.uniform(-1, 1) * spread * 0.1 * L
        if d == "thumb":
            z += rng.uniform(-1, 1) * spread * 0.05 * L
        ratio = rng.uniform(*RATIO_RANGE) if d in FINGERS else old.dip_pip_ratio
        digits[d] = type(old)((x, y, z), lengths, ratio)  # type: ignore[arg-type]  # three lengths
    return default.replace(digits=digits)


def joint_shape(rng: RngLike = None, hand_length: float = 0.20, side: str = "right", spread: float = 0.20) -> HandShape:
    """A hand whose joint placements and segment lengths are each perturbed on their own, and whose size varies.

    Unlike :func:`random_shape` (one draw per base coordinate, scaled from the default):
    the hand's size is uniform in ``hand_length`` x [0.85, 1.15]; every segment
    length its default times a factor uniform in [1 - spread, 1 + spread]; every
    MP / CM joint moved by up to ``spread`` x 0.1 hand lengths along x, ``spread`` x 0.1
    along y (the middle finger's too) and ``spread`` x 0.05 along z; the forearm
    within +-10 %; the DIP/PIP ratios in :data:`RATIO_RANGE`. The second population
    the registration's thresholds are shown on (they are chosen on :func:`random_shape`).
    """
    if not isinstance(spread, (int, float)) or not 0 <= spread <= 0.3:
        raise InputError(f"spread must be a fraction in [0, 0.3], got {spread!r}")
    rng = as_rng(rng)
    length = hand_length * rng.uniform(0.85, 1.15)
    default = HandShape.default(length, side)
    digits = {}
    for d in DIGITS:
        old = default.digits[d]
        lengths = tuple(v * rng.uniform(1 - spread, 1 + spread) for v in old.lengths)
        shift = rng.uniform(-1, 1, 3) * spread * length * np.array([0.1, 0.1, 0.05])
        base = tuple(float(v) for v in np.asarray(old.base) + shift)
        ratio = rng.uniform(*RATIO_RANGE) if d in FINGERS else old.dip_pip_ratio
        digits[d] = type(old)(base, lengths, ratio)  # type: ignore[arg-type]  # three values each
    return default.replace(digits=digits, forearm_length=default.forearm_length * rng.uniform(0.9, 1.1))


def population(
    n: int = 5, seed: int = 0, hand_length: float = 0.20, side: str = "right", spread: float = 0.15
) -> list[HandShape]:
    """``n`` seeded hands of :func:`random_shape`."""
    if not isinstance(n, int) or n < 1:
        raise InputError(f"n must be a number of hands >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    return [random_shape(rng, hand_length, side, spread) for _ in range(n)]


def with_ratios(hand: HandModel, q: FloatArray, base_ratio: float = MOTION_RATIO) -> FloatArray:
    """Q (F, 27) with each finger's DIP moved from ``base_ratio`` x PIP to the hand's own ratio x PIP."""
    q = np.array(q, dtype=float)
    for f in FINGERS:
        pip, dip = hand.q_index[f"{f}_pip"], hand.q_index[f"{f}_dip"]
        q[:, dip] += (hand.shape.digits[f].dip_pip_ratio - base_ratio) * q[:, pip]
    return hand.clip(q)


def natural_motion(
    hand: HandModel,
    seconds: float = 20.0,
    fps: float = 30.0,
    rng: RngLike = None,
    neutral_hold: float = 1.0,
    names: Sequence[str] | None = None,
) -> FloatArray:
    """:func:`~handpin.synthetic.motions.natural_sequence` with the hand's own DIP/PIP ratios."""
    return with_ratios(hand, natural_sequence(hand, seconds, fps, rng, neutral_hold, names))


def _wobble(t: FloatArray, rng: np.random.Generator, amplitude: float) -> FloatArray:
    """A smooth seeded signal within +-amplitude: two slow sinusoids (0.2-0.7 Hz)."""
    f = rng.uniform(0.2, 0.7, 2)
    phase = rng.uniform(0, 2 * np.pi, 2)
    return amplitude * np.sin(2 * np.pi * f[:, None] * t[None] + phase[:, None]).sum(0) / 2


def _twice(u: FloatArray) -> FloatArray:
    """0 -> 1 -> 0 twice over u in [0, 1], C1."""
    return 0.5 - 0.5 * np.cos(4 * np.pi * np.clip(u, 0.0, 1.0))


def range_of_motion(
    hand: HandModel,
    fps: float = FPS,
    rng: RngLike = None,
    speed: float = 1.0,
    *,
    wander: float = 2.0,
    late: Sequence[float] | None = None,
) -> tuple[FloatArray, list[tuple[str, int, int]]]:
    """A person following the calibration protocol with this hand: (q (F, 27) [rad], phases).

    Phases take the protocol's default seconds divided by ``speed``; ``phases`` is the
    [(name, first frame, end frame), ...] of :func:`handpin.calibrate_shape`, the protocol's
    schedule (what the guide asks for). Held joints wander within about ``wander`` degrees,
    the forearm and wrist within twice that (less in the neutral phase), the DIP follows the
    hand's own ratio of the PIP. ``late``: per phase after the first, how many seconds late
    (negative: early) the person moves on to it -- a protocol done loosely; the schedule
    returned stays the asked-for one.
    """
    if not isinstance(fps, (int, float)) or not 1 <= fps <= 1000:
        raise InputError(f"fps must be a frame rate in [1, 1000], got {fps!r}")
    if not isinstance(speed, (int, float)) or not 0.25 <= speed <= 4:
        raise InputError(f"speed must be in [0.25, 4], got {speed!r}")
    if not isinstance(wander, (int, float)) or not 0 <= wander <= 10:
        raise InputError(f"wander must be in [0, 10] degrees, got {wander!r}")
    rng = as_rng(rng)
    qi = hand.q_index
    phases, start = [], 0
    for name, seconds, _ in PROTOCOL:
        n = max(int(round(seconds / speed * fps)), 2)
        phases.append((name, start, start + n))
        start += n
    F = start
    t = np.arange(F) / float(fps)
    q = np.zeros((F, hand.nq))
    for joints in DIGIT_JOINTS.values():  # held joints: within a few degrees
        for j in joints:
            q[:, qi[j]] = _wobble(t, rng, wander * _D)
    calm = np.ones(F)
    a, b = phases[0][1], phases[0][2]
    calm[a:b] = 0.2
    for j in ELBOW_JOINTS + WRIST_JOINTS:
        q[:, qi[j]] = calm * _wobble(t, rng, 2.0 * wander * _D)
    for name, a, b in _done(phases, late, fps, F):
        _add_phase(hand, q, t, name, a, b, rng)
    for f in FINGERS:  # the DIP follows the hand's ratio of the PIP, plus its own small wander
        q[:, qi[f"{f}_dip"]] += hand.shape.digits[f].dip_pip_ratio * q[:, qi[f"{f}_pip"]]
    return hand.clip(q), phases


def _done(
    phases: list[tuple[str, int, int]], late: Sequence[float] | None, fps: float, n_frames: int
) -> list[tuple[str, int, int]]:
    """The phases as the person does them: each boundary after the first phase moved by ``late`` [s]."""
    if late is None:
        return phases
    if len(late) != len(phases) - 1 or not all(isinstance(v, (int, float)) and abs(v) <= 1.0 for v in late):
        raise InputError(f"late must give {len(phases) - 1} shifts within +-1 s, got {late!r}")
    starts = [0] + [
        int(np.clip(a + round(s * fps), 1, n_frames - 1)) for (_, a, _), s in zip(phases[1:], late, strict=True)
    ]
    ends = starts[1:] + [n_frames]
    return [(name, a, max(b, a + 2)) for (name, _, _), a, b in zip(phases, starts, ends, strict=True)]


def _add_phase(
    hand: HandModel, q: FloatArray, t: FloatArray, name: str, a: int, b: int, rng: np.random.Generator
) -> None:
    """One protocol phase's movement, added to q[a:b] in place (the thumb phase draws from ``rng``)."""
    qi = hand.q_index
    u = (t[a:b] - t[a]) / max(t[b - 1] - t[a], 1e-9)
    s = _twice(u)
    if name == "spread":
        for f, deg in zip(FINGERS, (18.0, 3.0, -10.0, -20.0), strict=True):
            q[a:b, qi[f"{f}_mp_yaw"]] += deg * _D * s
        q[a:b, qi["thumb_cm_yaw"]] += -25.0 * _D * s
    elif name == "knuckles":
        for k, f in enumerate(FINGERS):
            q[a:b, qi[f"{f}_mp_pitch"]] += (-70.0 - 4.0 * k) * _D * s
        q[a:b, qi["thumb_cm_pitch"]] += 35.0 * _D * s
    elif name == "hook":
        for k, f in enumerate(FINGERS):
            q[a:b, qi[f"{f}_pip"]] += (-85.0 - 3.0 * k) * _D * s
        q[a:b, qi["thumb_mp_pitch"]] += -40.0 * _D * s
        q[a:b, qi["thumb_ip"]] += -50.0 * _D * s
    elif name == "fist":
        for k, f in enumerate(FINGERS):
            q[a:b, qi[f"{f}_mp_pitch"]] += (-75.0 - 3.0 * k) * _D * s
            q[a:b, qi[f"{f}_pip"]] += (-90.0 - 2.0 * k) * _D * s
        for j, deg in (("thumb_cm_pitch", 35.0), ("thumb_mp_pitch", -40.0), ("thumb_ip", -45.0)):
            q[a:b, qi[j]] += deg * _D * s
    elif name == "thumb":
        _touches(hand, q, t, a, b, rng)
    elif name == "wrist":
        envelope = np.sin(np.pi * u) ** 2
        q[a:b, qi["wrist_pitch"]] += 35.0 * _D * envelope * np.sin(4 * np.pi * u)
        q[a:b, qi["wrist_yaw"]] += 18.0 * _D * envelope * np.cos(4 * np.pi * u)


def _touches(hand: HandModel, q: FloatArray, t: FloatArray, a: int, b: int, rng: np.random.Generator) -> None:
    """The thumb phase: the thumb tip to each fingertip in turn, added to q[a:b] in place."""
    qi = hand.q_index
    n = b - a
    for k, finger in enumerate(FINGERS):
        lo, hi = a + k * n // len(FINGERS), a + (k + 1) * n // len(FINGERS)
        if hi - lo < 2:
            continue
        pose = opposition_pose(hand, finger, rng=rng)
        pip, dip = qi[f"{finger}_pip"], qi[f"{finger}_dip"]
        pose[dip] = 0.0  # the ratio is applied to the whole sequence afterwards
        u = (t[lo:hi] - t[lo]) / max(t[hi - 1] - t[lo], 1e-9)
        w = ramp(u / 0.4) * ramp((1.0 - u) / 0.4)
        joints = [qi[j] for j in DIGIT_JOINTS["thumb"]] + [qi[f"{finger}_mp_yaw"], qi[f"{finger}_mp_pitch"], pip]
        q[lo:hi, joints] += w[:, None] * pose[joints][None]
