"""The per-frame result of the tracker, and its JSON form (the Poses JSONL object).

A :class:`FrameRecord` is what every output (files, UDP, viewer) consumes. Its
:meth:`FrameRecord.to_dict` is the object of DESIGN.md's Poses JSONL format::

    {"frame": 12, "t": 0.4, "registered": true,
     "q": {"elbow_roll": -0.01, ...},                 # joint name -> rad, all 27; null while not registered
     "markers": {"wrist": [x, y, z], "thumb": null, ...},   # m, model frame
     "marker_error_mm": {"wrist": 1.2, "thumb": null, ...}, # mm
     "ms": {"detect": 1.3, "ik": 4.1, ..., "latency": 9.8},  # stage -> milliseconds; latency: capture to output
     "t_cams": [0.4, 0.412],                          # s, each camera's own timestamp [left, right]
     "skew_ms": 12.0,                                 # ms, estimated delay of the right camera; null if unknown
     "keypoints": [[x, y, z], ...],                   # m, left camera, KEYPOINT_NAMES order; null unregistered
     "marker_state": {"wrist": "seen", "thumb": null, ...}}  # how each of "markers" was measured

``marker_state`` per marker: ``seen`` (triangulated from both images), ``one``
(from one image, through the model), ``predicted`` (a camera's centroid filled
in while it lost the marker), or null exactly where ``markers`` is null; the
whole field is null when the producer did not say (files written before it).

NaN becomes ``null`` (a marker row with any NaN is ``null`` as a whole), so
the text is always valid JSON. Values are rounded far below what the system
can measure: angles to 1 urad, positions to 1 um, errors to 1 um, times to 1 us.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handpin.exceptions import InputError
from handpin.model import KEYPOINT_NAMES, MARKER_NAMES
from handpin.types import BoolArray, FloatArray

# Decimal places of each kind of value in the JSON form.
Q_DECIMALS = 6  # rad -> 1 urad
POSITION_DECIMALS = 6  # m -> 1 um
ERROR_MM_DECIMALS = 3  # mm -> 1 um
MS_DECIMALS = 3  # ms -> 1 us
T_DECIMALS = 6  # s -> 1 us

JSON_KEYS = (
    "frame",
    "t",
    "registered",
    "q",
    "markers",
    "marker_error_mm",
    "ms",
    "t_cams",
    "skew_ms",
    "keypoints",
    "marker_state",
)
DELAY_DECIMALS = 3  # ms -> 1 us

# How a marker's position was measured (``marker_state``).
SEEN = "seen"  # triangulated from both images
ONE = "one"  # from one image, through the model
PREDICTED = "predicted"  # a camera's centroid filled in while that camera lost the marker
MARKER_STATES = (SEEN, ONE, PREDICTED)


def _number(value: float, decimals: int) -> float | None:
    """A float rounded for output, or None for NaN / inf."""
    value = float(value)
    return round(value, decimals) if math.isfinite(value) else None


@dataclass(eq=False, kw_only=True)
class FrameRecord:
    """What the tracker measured in one stereo frame.

    Attributes:
        frame: index of the stereo frame in its source (0-based).
        t: timestamp of the frame [s] (the source's clock, see capture.py).
        q: (J,) joint angles [rad] in ``joint_names`` order (J = 27 for the hand).
        joint_names: the J joint names, q order (``HandModel.joint_names``).
        markers: (M, 3) measured marker positions [m, model frame]; a NaN row
            is a marker that was not measured in this frame.
        marker_error: (M,) distance from each measured marker to the model's
            marker at ``q`` [m]; NaN where the marker was not measured.
        ms: stage name -> wall time of that stage for this frame [ms].
        marker_names: the M marker names (default ``MARKER_NAMES``).
        seen: optional (M,) bool, the marker was found in both images. For
            in-process consumers (viewer, statistics); not part of the JSON form.
        registered: the camera -> model registration was known, so ``q`` was
            measured; when False the outputs write ``q`` as null (``q`` itself is
            kept, e.g. the neutral pose a viewer shows).
        t_cams: (left, right) each camera's own timestamp of its image [s]
            (``StereoFrame.t_left``, ``t_right``); None = both ``t``.
        skew_ms: the estimated delay of the right camera behind the left [ms],
            or None while there is no estimate.
        keypoints: (21, 3) the model's joint positions at ``q`` in ``KEYPOINT_NAMES``
            order [m, left camera frame], or None (not registered, or not given);
            written as null while not registered.
        marker_state: per marker one of ``MARKER_STATES`` or None, None exactly
            where ``markers`` has a NaN row; or None as a whole = not given.
    """

    frame: int
    t: float
    q: FloatArray
    joint_names: tuple[str, ...]
    markers: FloatArray
    marker_error: FloatArray
    ms: dict[str, float] = field(default_factory=dict)
    marker_names: tuple[str, ...] = MARKER_NAMES
    seen: BoolArray | None = None
    registered: bool = True
    t_cams: tuple[float, float] | None = None
    skew_ms: float | None = None
    keypoints: FloatArray | None = None
    marker_state: tuple[str | None, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.frame, bool) or not isinstance(self.frame, (int, np.integer)) or self.frame < 0:
            raise InputError(f"FrameRecord.frame must be an int >= 0, got {self.frame!r}")
        self.frame = int(self.frame)
        if not isinstance(self.registered, (bool, np.bool_)):
            raise InputError(f"FrameRecord.registered must be True or False, got {self.registered!r}")
        self.registered = bool(self.registered)
        try:
            self.t = float(self.t)
        except (TypeError, ValueError):
            raise InputError(f"FrameRecord.t must be a number of seconds, got {self.t!r}") from None
        if not math.isfinite(self.t):
            raise InputError(f"FrameRecord.t must be finite seconds, got {self.t!r}")
        if self.t_cams is None:
            self.t_cams = (self.t, self.t)
        else:
            try:
                left, right = (float(v) for v in self.t_cams)
            except (TypeError, ValueError):
                raise InputError(f"FrameRecord.t_cams must be (left, right) seconds, got {self.t_cams!r}") from None
            if not (math.isfinite(left) and math.isfinite(right)):
                raise InputError(f"FrameRecord.t_cams must be finite seconds, got {self.t_cams!r}")
            self.t_cams = (left, right)
        if self.skew_ms is not None:
            if isinstance(self.skew_ms, bool) or not isinstance(self.skew_ms, (int, float, np.integer, np.floating)):
                raise InputError(f"FrameRecord.skew_ms must be milliseconds or None, got {self.skew_ms!r}")
            self.skew_ms = float(self.skew_ms)
        self.joint_names = tuple(self.joint_names)
        self.marker_names = tuple(self.marker_names)
        n_joints, n_markers = len(self.joint_names), len(self.marker_names)
        self.q = _array("q", self.q, (n_joints,), "joint angles in rad, one per joint name")
        self.markers = _array("markers", self.markers, (n_markers, 3), "m in the model frame, NaN rows for missing")
        self.marker_error = _array("marker_error", self.marker_error, (n_markers,), "m, NaN for missing")
        if not isinstance(self.ms, dict) or not all(
            isinstance(k, str) and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            for k, v in self.ms.items()
        ):
            raise InputError(f"FrameRecord.ms must be a dict stage name -> milliseconds, got {self.ms!r}")
        if self.seen is not None:
            seen = np.asarray(self.seen)
            if seen.shape != (n_markers,) or seen.dtype != bool:
                raise InputError(f"FrameRecord.seen must be a ({n_markers},) bool array, got {seen.dtype} {seen.shape}")
            self.seen = seen
        if self.keypoints is not None:
            self.keypoints = _array(
                "keypoints",
                self.keypoints,
                (len(KEYPOINT_NAMES), 3),
                "m in the left camera frame, KEYPOINT_NAMES order",
            )
        if self.marker_state is not None:
            self.marker_state = _marker_state(self.marker_state, self.markers)

    def to_dict(self) -> dict[str, Any]:
        """The Poses JSONL object of this frame (plain Python; NaN -> None; ``q`` None while not registered)."""
        markers = dict(zip(self.marker_names, _positions(self.markers), strict=True))
        q = (
            {n: _number(v, Q_DECIMALS) for n, v in zip(self.joint_names, self.q.tolist(), strict=True)}
            if self.registered
            else None
        )
        return {
            "frame": self.frame,
            "t": round(self.t, T_DECIMALS),
            "registered": self.registered,
            "q": q,
            "markers": markers,
            "marker_error_mm": {
                n: _number(1e3 * v, ERROR_MM_DECIMALS)
                for n, v in zip(self.marker_names, self.marker_error.tolist(), strict=True)
            },
            "ms": {k: _number(v, MS_DECIMALS) for k, v in self.ms.items()},
            "t_cams": [round(v, T_DECIMALS) for v in self.t_cams or (self.t, self.t)],
            "skew_ms": None if self.skew_ms is None else _number(self.skew_ms, DELAY_DECIMALS),
            "keypoints": _positions(self.keypoints) if self.registered and self.keypoints is not None else None,
            "marker_state": None
            if self.marker_state is None
            else dict(zip(self.marker_names, self.marker_state, strict=True)),
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as one line of JSON (never the invalid tokens NaN / Infinity)."""
        return json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":"))


def _array(name: str, value: object, shape: tuple[int, ...], expected: str) -> FloatArray:
    """``value`` as a float64 array of ``shape``, or an InputError naming the field."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"FrameRecord.{name} must be numbers ({expected}), got {type(value).__name__}") from None
    if arr.shape != shape:
        raise InputError(f"FrameRecord.{name} must have shape {shape} ({expected}), got {arr.shape}")
    return arr


def _positions(points: FloatArray) -> list[list[float] | None]:
    """(N, 3) positions [m] as rounded [x, y, z] lists; a row with any NaN is None."""
    return [
        [round(v, POSITION_DECIMALS) for v in row] if all(math.isfinite(v) for v in row) else None
        for row in points.tolist()
    ]


def _marker_state(value: Iterable[str | None], markers: FloatArray) -> tuple[str | None, ...]:
    """``value`` as a per-marker state tuple, None exactly where ``markers`` is missing; else an InputError."""
    valid = " / ".join(MARKER_STATES)
    try:
        states = tuple(value)
    except TypeError:
        raise InputError(f"FrameRecord.marker_state must be one state ({valid}) or None per marker") from None
    if len(states) != len(markers) or any(s is not None and s not in MARKER_STATES for s in states):
        raise InputError(
            f"FrameRecord.marker_state must be one of {valid} or None for each of the {len(markers)} markers, "
            f"got {states!r}"
        )
    measured: list[bool] = np.all(np.isfinite(markers), axis=1).tolist()
    if any((s is not None) != m for s, m in zip(states, measured, strict=True)):
        raise InputError(
            f"FrameRecord.marker_state must be None exactly where markers is NaN, got {states!r} for "
            f"measured {measured}"
        )
    return states
