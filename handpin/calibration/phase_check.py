"""Whether each phase of a fitted range of motion showed the protocol's motion, and held what it holds.

:func:`phase_report` measures, per phase, on the poses :func:`~handpin.calibration.shape_fit.calibrate_shape`
fitted (its held joints are priors, not constraints: held joints that moved show as moved)
the amplitude of the motion the phase asks for (:data:`MOTION`) and how far the joints it
holds wandered; :func:`protocol_problem` turns the first phase that falls short into one line
naming the phase and the fix; given the fitted shape, it first checks that the neutral phase
passes the tracker's neutral check with it (:func:`neutral_problem`): a shape that does not
would not register from a hold of the same hand. The thresholds: ``docs/shape.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.calibration.protocol import HELD, PROTOCOL, phase_frames
from handpin.model import DIGIT_JOINTS, FINGERS, MARKER_NAMES, load_hand

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.shape.hand import HandShape
    from handpin.types import BoolArray, FloatArray

_D = 180.0 / math.pi
# per phase: (what moves, the protocol's amplitude [deg], the least accepted [deg])
# (the least: about 40 % of the protocol's, below the smallest of loosely done protocols on hands +-20 %
# off the default, and above what free motion shows in the phase's time, docs/shape.md)
MOTION: dict[str, tuple[str, float, float]] = {
    "spread": ("the index and little fingers' spread (MP yaw)", 38.0, 20.0),
    "knuckles": ("the knuckle bend (MP pitch)", 75.0, 30.0),
    "hook": ("the fingers' curl (MP + PIP + DIP)", 150.0, 60.0),
    "fist": ("the fingers' curl (MP + PIP + DIP)", 225.0, 60.0),
    "thumb": ("the thumb's opposition (CM and MP joints)", 40.0, 15.0),
    "wrist": ("the wrist circles (wrist pitch or yaw)", 70.0, 25.0),
}
MIN_SEEN_FRAMES = 5  # a finger's curl is measured over at least this many frames with its marker seen
HELD_LIMIT = 25.0  # [deg] the joints a phase holds: their median range (5th-95th percentile) at most this
HELD_CHECKED = ("spread", "knuckles")  # where the fit tells the held joints from the moving ones apart
_FIX = {
    "spread": "spread the fingers wide and close them, twice, with straight fingers",
    "knuckles": "bend at the knuckles with straight fingers",
    "hook": "curl the fingers with straight knuckles",
    "fist": "make a full fist and open it",
    "thumb": "touch the thumb tip to each fingertip",
    "wrist": "circle the wrist with the hand flat",
}


@dataclass(frozen=True)
class PhaseMeasure:
    """One phase's motion as fitted: its amplitude and how far its held joints wandered [deg]."""

    name: str
    amplitude: float
    held: float  # the held joints' median range; 0 when the phase holds none measured here


def _range(q: FloatArray) -> FloatArray:
    """Per column the 5th-95th percentile range [deg]."""
    return np.asarray((np.percentile(q, 95, axis=0) - np.percentile(q, 5, axis=0)) * _D, dtype=float)


def _amplitude(hand: HandModel, name: str, q: FloatArray, seen: BoolArray) -> float:
    """The amplitude [deg] of the motion phase ``name`` asks for, over its frames' q.

    A finger's curl counts only the frames its marker was seen in (a hidden fingertip's pose
    is the fit's guess); a finger seen in fewer than :data:`MIN_SEEN_FRAMES` is left out.
    """
    qi = hand.q_index
    if name == "spread":
        return float(_range((q[:, qi["index_mp_yaw"]] - q[:, qi["little_mp_yaw"]])[:, None])[0])
    if name in ("knuckles", "hook", "fist"):  # six markers do not split a curl between MP and PIP reliably
        joints = ("mp_pitch",) if name == "knuckles" else ("mp_pitch", "pip", "dip")
        ranges = []
        for f in FINGERS:
            frames = seen[:, MARKER_NAMES.index(f)]
            if frames.sum() >= MIN_SEEN_FRAMES:
                curl = q[frames][:, [qi[f"{f}_{j}"] for j in joints]].sum(axis=1)
                ranges.append(float(_range(curl[:, None])[0]))
        return float(np.mean(ranges)) if ranges else 0.0
    if name == "thumb":
        return float(np.max(_range(q[:, [qi[j] for j in DIGIT_JOINTS["thumb"][:3]]])))
    if name == "wrist":
        return float(np.max(_range(q[:, [qi["wrist_pitch"], qi["wrist_yaw"]]])))
    return 0.0


def _held(hand: HandModel, name: str, q: FloatArray) -> float:
    """The median range [deg] of the finger joints phase ``name`` holds (the DIPs follow the PIPs: left out)."""
    joints = [j for j in HELD[name] if j.split("_", 1)[0] in FINGERS and not j.endswith("_dip")]
    if not joints or name not in HELD_CHECKED:
        return 0.0
    return float(np.median(_range(q[:, [hand.q_index[j] for j in joints]])))


def phase_report(
    q: FloatArray, phases: Sequence[tuple[str, int, int]], side: str = "right", markers: FloatArray | None = None
) -> list[PhaseMeasure]:
    """Each phase's amplitude and held-joint wander, from the fitted poses ``q`` (F, 27).

    ``markers``: (F, 6, 3) as fitted, NaN = not seen (None: every marker seen).
    """
    hand = load_hand(0.20, side)
    shape = (len(q), len(MARKER_NAMES))
    seen = np.ones(shape, bool) if markers is None else np.asarray(np.isfinite(markers).all(axis=2), bool)
    out = []
    for name, a, b in phases:
        if name == "neutral" or b - a < 2:
            continue
        out.append(PhaseMeasure(name, _amplitude(hand, name, q[a:b], seen[a:b]), _held(hand, name, q[a:b])))
    return out


def neutral_problem(shape: HandShape, markers: FloatArray, phases: Sequence[tuple[str, int, int]]) -> str | None:
    """Why the neutral phase's markers (F, 6, 3) would not register with ``shape``, in one line; None if they would.

    The tracker's neutral check: the rigid fit of the model at q = 0 to the phase's per-marker
    median within :data:`~handpin.registration.neutral_check.MAX_NEUTRAL_RMS_MM` RMS.
    """
    from handpin.registration.neutral_check import MAX_NEUTRAL_RMS_MM
    from handpin.registration.neutral_fit import estimate_registration

    rows = phase_frames(np.asarray(markers), phases, "neutral")
    if np.isfinite(rows).all(axis=2).any(axis=0).sum() < 3:
        return None  # too little seen to judge (calibrate_shape refuses a neutral phase showing < 3 markers)
    rms = estimate_registration(load_hand(shape=shape), rows, with_scale=False).rms_mm
    if rms <= MAX_NEUTRAL_RMS_MM:
        return None
    return (
        f"the neutral phase does not fit the calibrated shape at the registration pose (residual {rms:.1f} mm RMS, "
        f"the tracker accepts {MAX_NEUTRAL_RMS_MM:.1f}): the shape would not register from a hold of this hand; "
        "redo the protocol holding the registration pose still through the neutral phase (flat open hand, "
        "fingers straight and together), or its phases do not line up with the videos (--start, --seconds)"
    )


def protocol_problem(
    q: FloatArray,
    phases: Sequence[tuple[str, int, int]],
    side: str = "right",
    markers: FloatArray | None = None,
    shape: HandShape | None = None,
) -> str | None:
    """Why the poses ``q`` (F, 27, as fitted) are not the protocol, in one line naming the phase and the fix.

    None if every phase showed its motion and held what it holds. With the fitted ``shape``
    (and ``markers``), first :func:`neutral_problem`.
    """
    if shape is not None and markers is not None and (problem := neutral_problem(shape, markers, phases)):
        return problem
    names = [name for name, _, _ in phases]
    missing = [name for name, _, _ in PROTOCOL if name not in names]
    if missing:
        return (
            f"the {missing[0]} phase has no frames: the protocol was cut short (give the whole protocol: "
            "longer videos, or --start earlier / --seconds shorter)"
        )
    for m in phase_report(q, phases, side, markers):
        what, expected, least = MOTION[m.name]
        if m.amplitude < least:
            return (
                f"the {m.name} phase did not show its motion: {what} moved {m.amplitude:.0f} deg, the protocol's is "
                f"about {expected:.0f} (at least {least:.0f}): redo the protocol and {_FIX[m.name]}; if the "
                "phases do not line up with the videos, --start (where it begins) or --seconds (its length)"
            )
        if m.held > HELD_LIMIT:
            return (
                f"the {m.name} phase moved what it holds still: the held finger joints ranged {m.held:.0f} deg "
                f"(at most {HELD_LIMIT:.0f}): not the protocol (redo it: {_FIX[m.name]}, nothing else), or its "
                "phases do not line up with the videos (--start, --seconds)"
            )
    return None
