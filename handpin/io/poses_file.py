"""Reading a poses file back: its header, its registrations and its frames, from JSONL or CSV.

:func:`read_poses` returns a :class:`Poses`; frames are the Poses JSONL objects (a CSV row is
turned back into one, see :func:`read_csv`). Files written before headers existed read too:
their ``header`` is None and they have no registrations.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handpin.exceptions import InputError
from handpin.io.frame import FrameRecord
from handpin.io.metadata import HEADER, REGISTRATION
from handpin.io.sinks import read_jsonl
from handpin.model import KEYPOINT_NAMES, MARKER_NAMES
from handpin.types import FloatArray, PathLike

_FIXED = {"frame", "t", "registered", "t_left", "t_right", "skew_ms"}


@dataclass
class Poses:
    """A poses file: ``header`` (None in older files), ``registrations`` and ``frames`` in file order.

    ``events`` is every record in file order (header, registrations and frames), for readers that
    need to know which registration came before which frame.
    """

    header: dict[str, Any] | None
    registrations: list[dict[str, Any]] = field(default_factory=list)
    frames: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def fps(self) -> float | None:
        """The source's nominal rate from the header, else from the frames' median time step [Hz]; None if unknown."""
        if self.header is not None and self.header.get("fps"):
            return float(self.header["fps"])
        times = [f["t"] for f in self.frames if f.get("t") is not None]
        steps = sorted(b - a for a, b in zip(times, times[1:], strict=False) if b > a)
        return round(1.0 / steps[len(steps) // 2], 2) if steps else None  # times are kept to 1 us


def read_poses(path: PathLike) -> Poses:
    """A JSONL or CSV poses file (by extension; anything else is read as JSONL)."""
    records = read_csv(path) if Path(path).suffix.lower() == ".csv" else read_jsonl(path)
    header = None
    poses = Poses(None, events=records)
    for number, record in enumerate(records):
        kind = record.get("type")
        if kind == HEADER:
            if number != 0:
                raise InputError(f"{path}: a header record that is not the first record (record {number + 1})")
            header = record
        elif kind == REGISTRATION:
            poses.registrations.append(record)
        elif kind is None:
            poses.frames.append(record)
    poses.header = header
    return poses


def read_csv(path: PathLike) -> list[dict[str, Any]]:
    """The records of a CSV poses file in file order: ``#`` JSON comment lines, and each row as its JSON object.

    A row becomes the Poses JSONL object: ``q`` (null while not registered), ``markers``,
    ``marker_error_mm``, ``ms``, ``t_cams``, ``skew_ms``, ``keypoints`` (null when every cell is
    empty) and ``marker_state``. Comment lines that are not JSON objects are skipped.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    records: list[dict[str, Any]] = []
    columns: list[str] | None = None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        if line.startswith("#"):
            try:
                obj = json.loads(line[1:])
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                records.append(obj)
            continue
        row = next(csv.reader([line]))
        if columns is None:
            columns = row
            continue
        if len(row) != len(columns):
            raise InputError(f"{path}:{number}: {len(row)} cells, the header has {len(columns)}")
        records.append(_row_object(dict(zip(columns, row, strict=True))))
    return records


def _num(text: str) -> float | None:
    return None if text == "" else float(text)


def _row_object(cells: dict[str, str]) -> dict[str, Any]:
    """One CSV row (column -> cell) as the Poses JSONL object."""
    markers = [m for m in MARKER_NAMES if f"{m}_x" in cells]
    stages = [c[:-3] for c in cells if c.endswith("_ms") and c != "skew_ms" and not c.endswith("_error_mm")]
    used = _FIXED | {f"{m}_{a}" for m in markers for a in "xyz"} | {f"{m}_error_mm" for m in markers}
    used |= {f"{s}_ms" for s in stages} | {f"state_{m}" for m in markers}
    used |= {f"kp_{k}_{a}" for k in KEYPOINT_NAMES for a in "xyz"}
    joints = [c for c in cells if c not in used]
    registered = cells["registered"] == "true"
    keypoints = [_xyz(cells, f"kp_{k}") for k in KEYPOINT_NAMES] if f"kp_{KEYPOINT_NAMES[0]}_x" in cells else None
    if keypoints is not None and all(p is None for p in keypoints):
        keypoints = None
    states = {m: cells.get(f"state_{m}") or None for m in markers} if f"state_{markers[0]}" in cells else None
    t = float(cells["t"])
    return {
        "frame": int(cells["frame"]),
        "t": t,
        "registered": registered,
        "q": {j: _num(cells[j]) for j in joints} if registered else None,
        "markers": {m: _xyz(cells, m) for m in markers},
        "marker_error_mm": {m: _num(cells[f"{m}_error_mm"]) for m in markers},
        "ms": {s: float(cells[f"{s}_ms"]) for s in stages if cells[f"{s}_ms"] != ""},
        "t_cams": [float(cells.get("t_left") or t), float(cells.get("t_right") or t)],
        "skew_ms": _num(cells.get("skew_ms", "")),
        "keypoints": keypoints,
        "marker_state": states,
    }


def _xyz(cells: dict[str, str], prefix: str) -> list[float] | None:
    values = [cells[f"{prefix}_{a}"] for a in "xyz"]
    return None if "" in values else [float(v) for v in values]


def q_array(obj: dict[str, Any], joint_names: tuple[str, ...], where: str) -> FloatArray | None:
    """A frame object's ``q`` as (nq,) radians in ``joint_names`` order (a null angle NaN); None if ``q`` is null.

    A joint missing from ``q`` is an InputError naming it, after ``where`` (the file and frame).
    """
    q_obj = obj.get("q")
    if q_obj is None:
        return None
    missing = [n for n in joint_names if n not in q_obj]
    if missing:
        raise InputError(f"{where}: no angle of joint {missing[0]} in q (a file of another hand model?)")
    return np.array([np.nan if q_obj[n] is None else q_obj[n] for n in joint_names], dtype=float)


def frame_record(obj: dict[str, Any], joint_names: tuple[str, ...]) -> FrameRecord:
    """A Poses JSONL frame object as a :class:`FrameRecord` (for writing it to another format).

    ``q`` null (not registered) becomes zeros with ``registered`` False; a joint missing from
    ``q`` is an InputError naming it.
    """
    angles = q_array(obj, joint_names, f"frame {obj.get('frame')}")
    q = np.zeros(len(joint_names)) if angles is None else angles
    markers_obj = obj.get("markers") or {}
    names = tuple(markers_obj) or MARKER_NAMES
    markers = np.array([markers_obj.get(m) or (np.nan,) * 3 for m in names], dtype=float)
    errors_obj = obj.get("marker_error_mm") or {}
    errors = np.array([np.nan if errors_obj.get(m) is None else errors_obj[m] / 1000.0 for m in names])
    keypoints = obj.get("keypoints")
    kp = None
    if keypoints is not None:
        kp = np.array([(np.nan,) * 3 if p is None else p for p in keypoints], dtype=float)
    states = obj.get("marker_state")
    t_cams = obj.get("t_cams")
    return FrameRecord(
        frame=int(obj["frame"]),
        t=float(obj["t"]),
        q=q,
        joint_names=joint_names,
        markers=markers,
        marker_error=errors,
        ms={k: float(v) for k, v in (obj.get("ms") or {}).items() if v is not None},
        marker_names=names,
        registered=bool(obj.get("registered", angles is not None)) and angles is not None,
        t_cams=None if t_cams is None else (float(t_cams[0]), float(t_cams[1])),
        skew_ms=obj.get("skew_ms"),
        keypoints=kp,
        marker_state=None if states is None else tuple(states.get(m) for m in names),
    )
