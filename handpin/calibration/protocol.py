"""The subject calibration protocol: the range of motion :func:`handpin.calibrate_shape` fits.

Six markers cannot tell phalanx lengths apart in arbitrary poses; what makes the
shape observable is what the person holds still in each phase (``docs/shape.md``).
:data:`PROTOCOL` is the table of ``shared/DESIGN.md``: (phase, default seconds,
instruction); :data:`HELD` the joints each phase holds at 0, which the fit uses as
priors; :data:`STILL` those it holds still wherever they are (a per-phase constant the fit
finds). Its timing in frames: :func:`default_phases`; in seconds, as ``calibrate.py hand``
guides it: :func:`protocol_schedule`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from handpin.exceptions import InputError
from handpin.model import DIGIT_JOINTS, ELBOW_JOINTS, FINGERS, JOINT_LIMITS_DEG, WRIST_JOINTS

PROTOCOL: tuple[tuple[str, float, str], ...] = (
    ("neutral", 2.0, "hold the registration pose: forearm and flat open hand along the table, fingers together"),
    ("spread", 3.0, "spread the fingers and close them, twice; fingers straight, wrist still"),
    ("knuckles", 3.0, "bend at the knuckles with straight fingers, and back, twice; wrist still"),
    ("hook", 3.0, "curl the fingers with straight knuckles (a hook fist), and back, twice; wrist still"),
    ("fist", 3.0, "make a full fist and open it, twice; wrist still"),
    ("thumb", 4.0, "touch the thumb tip to each fingertip, index to little; forearm still"),
    ("wrist", 2.0, "wrist circles with the hand flat"),
)
PHASES = tuple(name for name, _, _ in PROTOCOL)
PROTOCOL_SECONDS = sum(seconds for _, seconds, _ in PROTOCOL)  # [s] the whole protocol at the default timing
FPS = 30.0  # the default timing's frame rate

_MP = tuple(f"{f}_mp_{a}" for f in FINGERS for a in ("yaw", "pitch"))
_FLEX = tuple(f"{f}_{j}" for f in FINGERS for j in ("pip", "dip"))
# Joints held (about) at 0 in each phase.
HELD: dict[str, tuple[str, ...]] = {
    "neutral": tuple(JOINT_LIMITS_DEG),
    "spread": tuple(f"{f}_mp_pitch" for f in FINGERS) + _FLEX,
    "knuckles": tuple(f"{f}_mp_yaw" for f in FINGERS) + _FLEX,
    "hook": _MP,
    "fist": (),
    "thumb": (),
    "wrist": tuple(j for joints in DIGIT_JOINTS.values() for j in joints),
}
# Joints held (about) still, wherever they are, in each phase. Without the forearm and the wrist
# still, fingers that move together cannot tell their MP joints from the arm (a palm turned, or a
# forearm rolled, with them): the forearm rests on the table through the finger phases.
ARM_JOINTS = ELBOW_JOINTS + WRIST_JOINTS
STILL: dict[str, tuple[str, ...]] = {
    **{name: () for name in HELD},
    **{name: ARM_JOINTS for name in ("spread", "knuckles", "hook", "fist")},
    "thumb": ELBOW_JOINTS,
}


def default_phases(n_frames: int | None = None, fps: float = FPS) -> list[tuple[str, int, int]]:
    """The protocol's default timing from frame 0: [(phase, first frame, end frame), ...].

    ``n_frames``: phases past the end are cut (and dropped if empty).
    """
    out, start = [], 0
    for name, seconds, _ in PROTOCOL:
        end = start + int(round(seconds * fps))
        if n_frames is not None:
            end = min(end, n_frames)
        if end > start:
            out.append((name, start, end))
        start = end
    return out


def check_phases(phases: Sequence[tuple[str, int, int]], n_frames: int) -> list[tuple[str, int, int]]:
    """``phases`` checked: known names, integer frame ranges within the recording; InputError naming the entry."""
    if isinstance(phases, (str, bytes)) or not isinstance(phases, Sequence):
        raise InputError(f"phases must be a list of (name, first_frame, end_frame), got {type(phases).__name__}")
    out = []
    for k, entry in enumerate(phases):
        if not isinstance(entry, (tuple, list)) or len(entry) != 3:
            raise InputError(f"phases[{k}] must be (name, first_frame, end_frame), got {entry!r}")
        name, first, end = entry
        if name not in HELD:
            raise InputError(f"phases[{k}]: unknown phase {name!r}; phases are {', '.join(PHASES)}")
        if (
            not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (first, end))
            or not 0 <= first < end <= n_frames
        ):
            raise InputError(
                f"phases[{k}] ({name}): frames must be integers with 0 <= first < end <= "
                f"{n_frames}, got {first!r}, {end!r}"
            )
        out.append((str(name), int(first), int(end)))
    return out


class TimedPhase(NamedTuple):
    """A phase of the protocol in time, as :func:`protocol_schedule` gives it."""

    name: str
    start: float  # [s] from the protocol's start
    end: float  # [s] from the protocol's start
    instruction: str


def protocol_schedule(seconds: float | None = None) -> list[TimedPhase]:
    """The protocol's phases as (name, start, end [s from the protocol's start], instruction).

    ``seconds``: the whole protocol's length; every phase scaled alike (None: the default timing).
    """
    scale = 1.0 if seconds is None else seconds / PROTOCOL_SECONDS
    out: list[TimedPhase] = []
    start = 0.0
    for name, length, instruction in PROTOCOL:
        out.append(TimedPhase(name, start, start + length * scale, instruction))
        start += length * scale
    return out


def phase_frames(markers: np.ndarray, phases: Sequence[tuple[str, int, int]], name: str) -> np.ndarray:
    """The frames of ``markers`` (F, ...) in every phase called ``name``, in order (none: zero rows)."""
    spans = [markers[a:b] for phase, a, b in phases if phase == name]
    return np.concatenate(spans) if spans else markers[:0]
