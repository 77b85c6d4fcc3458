"""A poses file's frame records as the report's time series: plain arrays, one row per frame.

:func:`report_series` reads the Poses JSONL frame objects (DESIGN.md "File formats") into a
:class:`ReportSeries`: joint angles in degrees with their Table 1 limits, each marker's
residual, how many markers were measured in which way (``marker_state``), the per-stage times
and latency, and the right camera's delay. A null value is NaN. Where the frame numbers jump
(dropped frames) one row of NaN is put between the two records, so a drawn line breaks there
instead of bridging the gap; ``missing_frames`` counts the frames the file does not have.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from handpin.exceptions import InputError
from handpin.model import DIGIT_JOINTS, ELBOW_JOINTS, JOINT_LIMITS_DEG, MARKER_NAMES, WRIST_JOINTS
from handpin.types import BoolArray, FloatArray

# How a marker was measured, as the report counts it: the record's marker_state values, then
# "unknown" (a marker measured in a record without marker_state) and "none" (not measured).
STATE_COUNTS = ("seen", "one", "predicted", "unknown", "none")
RECORDED_STATES = ("seen", "one", "predicted")
# ``ms`` keys that are not one stage: the sum of the stages, and capture to output.
TOTAL, LATENCY = "total", "latency"
# The joint panels: the arm (elbow and wrist), then each digit from the palm outward.
JOINT_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("elbow and wrist", ELBOW_JOINTS + WRIST_JOINTS),
    *((digit, joints) for digit, joints in DIGIT_JOINTS.items()),
)


@dataclass(frozen=True, eq=False)
class ReportSeries:
    """The report's series; R rows (one per frame record, plus one NaN row at each gap in the frame numbers).

    Attributes:
        t: (R,) the frame's time [s]; a gap row is half way between its neighbours.
        frame: (R,) the frame number, NaN on a gap row.
        registered: (R,) the frame had joint angles (False on gap rows).
        joint_names: the J joints, in the file's ``q`` order.
        q_deg: (R, J) joint angles [deg], NaN where null or not registered.
        lower_deg, upper_deg: (J,) the Table 1 limits [deg] (NaN for a joint the table has not).
        marker_names: the M markers.
        residual_mm: (R, M) each marker's distance to the fitted model's [mm], NaN where null.
        state_counts: state (``STATE_COUNTS``) -> (R,) how many markers were measured that way; NaN on gap rows.
        stage_names: the S stages of ``ms`` (not ``total`` or ``latency``), in the file's order.
        stage_ms: (R, S) each stage's wall time [ms].
        total_ms, latency_ms: (R,) the frame's total stage time and its capture-to-output latency [ms].
        delay_ms: (R,) the tracker's estimate of the right camera's delay (``skew_ms``) [ms].
        stamp_delay_ms: (R,) the right camera's timestamp minus the left's (``t_cams``) [ms].
        registration_t: the time [s] of each registration record that has one.
        records: how many frame records the file has.
        missing_frames: how many frame numbers between the first and last record have no record.
    """

    t: FloatArray
    frame: FloatArray
    registered: BoolArray
    joint_names: tuple[str, ...]
    q_deg: FloatArray
    lower_deg: FloatArray
    upper_deg: FloatArray
    marker_names: tuple[str, ...]
    residual_mm: FloatArray
    state_counts: dict[str, FloatArray]
    stage_names: tuple[str, ...]
    stage_ms: FloatArray
    total_ms: FloatArray
    latency_ms: FloatArray
    delay_ms: FloatArray
    stamp_delay_ms: FloatArray
    registration_t: tuple[float, ...]
    records: int
    missing_frames: int

    @property
    def joint_groups(self) -> list[tuple[str, tuple[str, ...]]]:
        """(panel title, joint names) of the joints in this file: the arm, each digit, then any other."""
        groups = [(title, tuple(j for j in joints if j in self.joint_names)) for title, joints in JOINT_GROUPS]
        grouped = {j for _, joints in groups for j in joints}
        others = tuple(j for j in self.joint_names if j not in grouped)
        return [g for g in groups if g[1]] + ([("other joints", others)] if others else [])

    @property
    def states_missing(self) -> bool:
        """True if some record measured markers without saying how (no ``marker_state``: older files)."""
        return bool(np.nansum(self.state_counts["unknown"]) > 0)

    def summary(self) -> list[tuple[str, str]]:
        """(what, value) lines for the report's head: frames, registration, residual, latency, delay."""
        registered = int(self.registered.sum())
        duration = float(np.nanmax(self.t) - np.nanmin(self.t)) if len(self.t) else 0.0
        return [
            ("frames", f"{self.records} records over {duration:.2f} s, {self.missing_frames} frame numbers missing"),
            ("registered", f"{registered} of {self.records} frames ({len(self.registration_t)} registrations)"),
            ("marker residual", _median_text(self.residual_mm, "mm")),
            ("total stage time", _median_text(self.total_ms, "ms")),
            ("latency", _median_text(self.latency_ms, "ms")),
            ("delay estimate", _median_text(self.delay_ms, "ms")),
        ]


def _median_text(values: FloatArray, unit: str) -> str:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "none in this file"
    return f"median {np.median(finite):.2f} {unit}, 95th percentile {np.percentile(finite, 95):.2f} {unit}"


def report_series(
    frames: Sequence[Mapping[str, Any]],
    header: Mapping[str, Any] | None = None,
    registrations: Iterable[Mapping[str, Any]] = (),
) -> ReportSeries:
    """The series of a poses file's frame records (``Poses.frames``), in file order.

    Args:
        frames: the Poses JSONL frame objects; each needs ``frame`` (a whole number, increasing
            from record to record) and ``t`` [s]; every other field may be null or absent.
        header: the file's header record (its ``joint_names`` and ``marker_names``), or None.
        registrations: the file's registration records (their ``t`` marks the joint panels).

    Raises:
        InputError: no frame records, a frame number that does not increase, or a field that
            is not what the format says (naming the frame and the field).
    """
    if not frames:
        raise InputError("the file has no frame records (only a header or registrations?)")
    joints = names_in_records(header, "joint_names", frames, ("q",)) or tuple(JOINT_LIMITS_DEG)
    markers = names_in_records(header, "marker_names", frames, ("markers", "marker_error_mm")) or MARKER_NAMES
    stage_keys = (k for f in frames if isinstance(f.get("ms"), dict) for k in f["ms"])  # a bad "ms": _row says
    stages = tuple(dict.fromkeys(k for k in stage_keys if k not in (TOTAL, LATENCY)))
    rows: list[dict[str, Any]] = []
    missing, previous = 0, None
    for index, record in enumerate(frames):
        number, t = _frame_and_time(record, index)
        if previous is not None:
            if number <= previous[0]:
                raise InputError(f"frame record {index + 1}: frame {number} does not follow frame {previous[0]}")
            if number > previous[0] + 1:
                missing += number - previous[0] - 1
                rows.append({"t": 0.5 * (previous[1] + t)})
        rows.append(_row(record, number, t, joints, markers, stages))
        previous = (number, t)
    return _series(rows, joints, markers, stages, registrations, len(frames), missing)


def _series(
    rows: list[dict[str, Any]],
    joints: tuple[str, ...],
    markers: tuple[str, ...],
    stages: tuple[str, ...],
    registrations: Iterable[Mapping[str, Any]],
    records: int,
    missing: int,
) -> ReportSeries:
    """The arrays of the rows (a gap row has only ``t``: every other value is NaN)."""

    def column(key: str, width: int | None = None) -> FloatArray:
        empty = np.full(width, np.nan) if width is not None else np.nan
        return np.array([row.get(key, empty) for row in rows], dtype=float)

    limits = np.array([JOINT_LIMITS_DEG.get(j, (math.nan, math.nan)) for j in joints], dtype=float)
    return ReportSeries(
        t=column("t"),
        frame=column("frame"),
        registered=np.array([bool(row.get("registered", False)) for row in rows]),
        joint_names=joints,
        q_deg=np.degrees(column("q", len(joints)).reshape(len(rows), len(joints))),
        lower_deg=limits[:, 0],
        upper_deg=limits[:, 1],
        marker_names=markers,
        residual_mm=column("residual", len(markers)).reshape(len(rows), len(markers)),
        state_counts={s: column(f"state_{s}") for s in STATE_COUNTS},
        stage_names=stages,
        stage_ms=column("stages", len(stages)).reshape(len(rows), len(stages)),
        total_ms=column(TOTAL),
        latency_ms=column(LATENCY),
        delay_ms=column("delay"),
        stamp_delay_ms=column("stamp_delay"),
        registration_t=tuple(
            float(r["t"]) for r in registrations if isinstance(r.get("t"), (int, float)) and math.isfinite(r["t"])
        ),
        records=records,
        missing_frames=missing,
    )


def names_in_records(
    header: Mapping[str, Any] | None, key: str, frames: Sequence[Mapping[str, Any]], fields: tuple[str, ...]
) -> tuple[str, ...]:
    """The header's list of names, else the keys of the first record that has one of ``fields``."""
    if header is not None and isinstance(header.get(key), list) and header[key]:
        return tuple(str(n) for n in header[key])
    for record in frames:
        for name in fields:
            value = record.get(name)
            if isinstance(value, dict) and value:
                return tuple(value)
    return ()


def _frame_and_time(record: Mapping[str, Any], index: int) -> tuple[int, float]:
    number, t = record.get("frame"), record.get("t")
    if isinstance(number, bool) or not isinstance(number, int) or number < 0:
        raise InputError(f"frame record {index + 1}: frame must be a whole number >= 0, got {number!r}")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise InputError(f"frame {number}: t must be a number of seconds, got {t!r}")
    return number, float(t)


def _row(
    record: Mapping[str, Any],
    number: int,
    t: float,
    joints: tuple[str, ...],
    markers: tuple[str, ...],
    stages: tuple[str, ...],
) -> dict[str, Any]:
    """One frame record's values (NaN for null), checked."""
    where = f"frame {number}"
    q = _mapping(record, "q", where)
    ms = _mapping(record, "ms", where) or {}
    errors = _mapping(record, "marker_error_mm", where) or {}
    t_cams = record.get("t_cams")
    stamp_delay = math.nan
    if isinstance(t_cams, list) and len(t_cams) == 2:
        left, right = (_number(v, f"{where}: t_cams") for v in t_cams)
        stamp_delay = 1e3 * (right - left)
    elif t_cams is not None:
        raise InputError(f"{where}: t_cams must be [left, right] seconds, got {t_cams!r}")
    row: dict[str, Any] = {
        "t": t,
        "frame": float(number),
        "registered": q is not None,
        "q": [math.nan if q is None else _number(q.get(j), f"{where}: q.{j}") for j in joints],
        "residual": [_number(errors.get(m), f"{where}: marker_error_mm.{m}") for m in markers],
        "stages": [_number(ms.get(s), f"{where}: ms.{s}") for s in stages],
        TOTAL: _number(ms.get(TOTAL), f"{where}: ms.total"),
        LATENCY: _number(ms.get(LATENCY), f"{where}: ms.latency"),
        "delay": _number(record.get("skew_ms"), f"{where}: skew_ms"),
        "stamp_delay": stamp_delay,
    }
    row.update({f"state_{s}": float(n) for s, n in _state_counts(record, markers, where).items()})
    return row


def _state_counts(record: Mapping[str, Any], markers: tuple[str, ...], where: str) -> dict[str, int]:
    """How many of the markers were measured in each way (``STATE_COUNTS``)."""
    counts = dict.fromkeys(STATE_COUNTS, 0)
    states = _mapping(record, "marker_state", where)
    positions = _mapping(record, "markers", where) or {}
    for name in markers:
        if states is not None:
            state = states.get(name)
            if state is not None and state not in RECORDED_STATES:
                raise InputError(
                    f"{where}: marker_state.{name} must be one of {', '.join(RECORDED_STATES)} or null, got {state!r}"
                )
            counts[state or "none"] += 1
        else:
            counts["unknown" if positions.get(name) is not None else "none"] += 1
    return counts


def _mapping(record: Mapping[str, Any], key: str, where: str = "a frame") -> dict[str, Any] | None:
    """``record[key]`` as an object (name -> value), None where it is null or absent; else an InputError."""
    value = record.get(key)
    if value is None or isinstance(value, dict):
        return value
    raise InputError(f"{where}: {key} must be an object (name -> value) or null, got {type(value).__name__}")


def _number(value: Any, where: str) -> float:
    """A record's number as a float; null is NaN; anything else is an InputError naming it."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where} must be a number or null, got {value!r}")
    return float(value)
