"""Outputs of the tracker: a pose stream to JSONL or CSV files and to UDP.

Every sink takes :class:`~handpin.io.frame.FrameRecord` objects through the same
small interface: ``write(record)``, ``flush()``, ``close()``, and ``with``.

- :class:`JsonlSink` writes DESIGN.md's Poses JSONL: one JSON object per line
  per frame (see :mod:`handpin.io.frame` for the object).
- :class:`CsvSink` writes one row per frame: ``frame, t, registered``
  (``true``/``false``), the joint names (rad, empty while not registered),
  ``<marker>_x/_y/_z`` (m, model frame), ``<marker>_error_mm``,
  ``<stage>_ms`` (``latency_ms``: capture to output), ``t_left``, ``t_right``
  (s, each camera's own timestamp), ``skew_ms``, ``kp_<keypoint>_x/_y/_z`` (m,
  left camera frame) and ``state_<marker>``; an empty cell is a missing value.
- :class:`UdpSink` sends the JSONL object of each frame as one UDP datagram.
- BVH: :class:`handpin.io.bvh.BvhSink`; :func:`handpin.io.outputs.open_output` picks any format.

Before the frames, :meth:`Sink.start` gives each sink the run's header record, and
:meth:`Sink.registered` each registration record when it is made (:mod:`handpin.io.metadata`):
JSONL writes them as lines of their own, CSV as ``#`` comment lines.

The file sinks flush to the operating system after every ``flush_every``
frames (default 1: every frame, one ``write`` call) and on close, so a run
that stops abruptly -- Ctrl-C, a lost camera, a crash of the process --
leaves every frame written so far in the file, each line whole.
"""

from __future__ import annotations

import csv
import io
import json
import socket
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal, TypeVar

from handpin.exceptions import InputError
from handpin.io.frame import FrameRecord
from handpin.model import KEYPOINT_NAMES
from handpin.types import PathLike

_S = TypeVar("_S", bound="Sink")

SINK_EXTENSIONS = {".jsonl": "JsonlSink", ".csv": "CsvSink"}
STDOUT = "-"


class Sink:
    """Base of the outputs: ``write`` one record per frame, ``flush``, ``close``.

    ``close`` is idempotent; writing to a closed sink is a programming error
    (ValueError).
    """

    closed = False

    def write(self, record: FrameRecord) -> None:
        """Output one frame."""
        raise NotImplementedError

    def start(self, header: dict[str, Any]) -> None:
        """The run's header record, before any frame (:func:`~handpin.io.metadata.header_record`); no-op here."""

    def registered(self, record: dict[str, Any]) -> None:
        """A registration record, before the first frame it applies to; no-op here."""

    def flush(self) -> None:
        """Push everything written so far out of the process (no-op by default)."""

    def close(self) -> None:
        """Flush and release the output."""
        self.closed = True

    def _check_open(self, record: object) -> None:
        """A ValueError if this sink is closed, a TypeError if ``record`` is not a FrameRecord."""
        if self.closed:
            raise ValueError(f"write to a closed {type(self).__name__}")
        if not isinstance(record, FrameRecord):
            raise TypeError(f"{type(self).__name__}.write expects a FrameRecord, got {type(record).__name__}")

    def __enter__(self: _S) -> _S:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False


class _FileSink(Sink):
    """A text file written line by line, flushed every ``flush_every`` frames and on close."""

    def __init__(self, path: PathLike, flush_every: int = 1):
        if isinstance(flush_every, bool) or not isinstance(flush_every, int) or flush_every < 1:
            raise InputError(f"flush_every must be an int >= 1 (frames), got {flush_every!r}")
        self.path = Path(path)
        self.flush_every = flush_every
        self.frames_written = 0
        self._stdout = str(path) == STDOUT
        if self._stdout:
            self._file = sys.stdout
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # newline="" so the csv module's \r\n and JSONL's \n are written as given.
            self._file = open(self.path, "w", encoding="utf-8", newline="")
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def _write_meta(self, text: str) -> None:
        """Write a header or registration line (not a frame) and flush it."""
        if self.closed:
            raise ValueError(f"write to a closed {type(self).__name__}")
        try:
            self._file.write(text)
            self._file.flush()
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def _write_text(self, text: str) -> None:
        """Write one frame's text; flush every ``flush_every`` frames."""
        try:
            self._file.write(text)
            self.frames_written += 1
            if self.frames_written % self.flush_every == 0:
                self._file.flush()
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def flush(self) -> None:
        if not self.closed:
            try:
                self._file.flush()
            except OSError as exc:
                raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._file.flush() if self._stdout else self._file.close()  # close flushes
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r}, frames_written={self.frames_written})"


class JsonlSink(_FileSink):
    """Poses JSONL: one :meth:`FrameRecord.to_json` object per line.

    Args:
        path: the file to (over)write; missing parent directories are created.
        flush_every: flush to the OS every this many frames (and on close).
    """

    def start(self, header: dict[str, Any]) -> None:
        """The header as the first line."""
        self._write_meta(json.dumps(header) + "\n")

    def registered(self, record: dict[str, Any]) -> None:
        """The registration as a line of its own."""
        self._write_meta(json.dumps(record) + "\n")

    def write(self, record: FrameRecord) -> None:
        """Append the frame as one JSON line."""
        self._check_open(record)
        self._write_text(record.to_json() + "\n")


class CsvSink(_FileSink):
    """One CSV row per frame; the columns are fixed by the first record.

    Columns: ``frame``, ``t`` [s], ``registered`` (``true`` / ``false``), one
    per joint name [rad; empty cells while not registered], ``<marker>_x``,
    ``<marker>_y``, ``<marker>_z`` [m, model frame], ``<marker>_error_mm``
    [mm], ``<stage>_ms`` [ms] for the stages of the first record (with the
    tracker's ``latency``: ``latency_ms``, capture to output), ``t_left``,
    ``t_right`` [s, each camera's own timestamp], ``skew_ms`` [ms, the right
    camera's estimated delay; empty while unknown], ``kp_<keypoint>_x``,
    ``_y``, ``_z`` for the 21 ``KEYPOINT_NAMES`` [m, left camera frame; empty
    while not registered], ``state_<marker>`` (``seen``, ``one``,
    ``predicted``; empty where not measured or not said). A missing
    value (marker not measured, NaN) is an empty cell; a stage absent from a
    later record is an empty cell too. A later record with other joint or
    marker names, or a stage the header lacks, is an InputError (the columns
    cannot change mid-file). The header and registration records (:meth:`start`,
    :meth:`registered`) are ``# `` comment lines of JSON; a run with no frames has no column names.
    """

    def __init__(self, path: PathLike, flush_every: int = 1):
        super().__init__(path, flush_every)
        self._buffer = io.StringIO()
        self._writer = csv.writer(self._buffer, lineterminator="\n")
        # (joint_names, marker_names, stages) of the header, once the first record has fixed them
        self._layout: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]] | None = None

    @staticmethod
    def header(joint_names: Iterable[str], marker_names: Iterable[str], stages: Iterable[str]) -> list[str]:
        """The column names for these joints, markers and stages."""
        return (
            ["frame", "t", "registered", *joint_names]
            + [f"{m}_{axis}" for m in marker_names for axis in "xyz"]
            + [f"{m}_error_mm" for m in marker_names]
            + [f"{s}_ms" for s in stages]
            + ["t_left", "t_right", "skew_ms"]
            + [f"kp_{k}_{axis}" for k in KEYPOINT_NAMES for axis in "xyz"]
            + [f"state_{m}" for m in marker_names]
        )

    def start(self, header: dict[str, Any]) -> None:
        """The header as a ``#`` comment line (JSON) before the column names."""
        self._write_meta("# " + json.dumps(header) + "\n")

    def registered(self, record: dict[str, Any]) -> None:
        """The registration as a ``#`` comment line (JSON) between the rows."""
        self._write_meta("# " + json.dumps(record) + "\n")

    def write(self, record: FrameRecord) -> None:
        """Append the frame as one row (the first record also writes the header)."""
        self._check_open(record)
        if self._layout is None:
            self._layout = (record.joint_names, record.marker_names, tuple(record.ms))
            self._writer.writerow(self.header(*self._layout))
        joints, markers, stages = self._layout
        if record.joint_names != joints or record.marker_names != markers:
            raise InputError(
                f"{self.path}: frame {record.frame} has other joint or marker names than "
                "the CSV header; the columns cannot change mid-file"
            )
        extra = [s for s in record.ms if s not in stages]
        if extra:
            raise InputError(
                f"{self.path}: frame {record.frame} has stage(s) {extra} that the CSV header "
                f"lacks; the header's stages are {list(stages)}"
            )
        d = record.to_dict()
        q = d["q"]
        row = [
            d["frame"],
            d["t"],
            "true" if d["registered"] else "false",
            *(("",) * len(joints) if q is None else (_cell(q[n]) for n in joints)),
        ]
        for m in markers:
            xyz = d["markers"][m]
            row.extend(("", "", "") if xyz is None else xyz)
        row.extend(_cell(d["marker_error_mm"][m]) for m in markers)
        row.extend(_cell(d["ms"].get(s)) for s in stages)
        row.extend((*d["t_cams"], _cell(d["skew_ms"])))
        for xyz in d["keypoints"] or ((None,) * len(KEYPOINT_NAMES)):
            row.extend(("", "", "") if xyz is None else xyz)
        states = d["marker_state"] or {}
        row.extend(_cell(states.get(m)) for m in markers)
        self._writer.writerow(row)
        text = self._buffer.getvalue()
        self._buffer.seek(0)
        self._buffer.truncate()
        self._write_text(text)


def _cell(value: object) -> object:
    """A CSV cell: the value, or empty for None."""
    return "" if value is None else value


def parse_host_port(spec: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``"[IPv6]:PORT"``) -> (host, port), or an InputError."""
    bad = InputError(f"--udp must be HOST:PORT (e.g. 127.0.0.1:9870), got {spec!r}")
    if not isinstance(spec, str) or ":" not in spec:
        raise bad
    host, _, port_text = spec.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise bad
    return host, int(port_text)


class UdpSink(Sink):
    """Sends each frame's JSONL object (UTF-8, no newline) as one UDP datagram.

    The socket is non-blocking and unconnected: ``write`` never waits. A
    datagram the operating system cannot take right now (send buffer full,
    network unreachable) is dropped -- UDP gives no delivery guarantee
    anyway -- and counted in ``dropped``; ``last_error`` keeps the reason.
    Nobody listening is not an error.

    Args:
        spec: ``"HOST:PORT"``; HOST is a name or address (``[::1]`` for IPv6).
    """

    def __init__(self, spec: str):
        host, port = parse_host_port(spec)
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise InputError(f"--udp host {host!r} does not resolve: {exc.strerror}") from None
        family, kind, proto, _, address = infos[0]
        self.spec = spec
        self.address = address
        self.sent = 0
        self.dropped = 0
        self.last_error: str | None = None
        self._socket = socket.socket(family, kind, proto)
        self._socket.setblocking(False)

    def write(self, record: FrameRecord) -> None:
        """Send the frame as one datagram, or count it in ``dropped`` if the OS refuses it now."""
        self._check_open(record)
        payload = record.to_json().encode("utf-8")
        try:
            self._socket.sendto(payload, self.address)
            self.sent += 1
        except OSError as exc:  # BlockingIOError, ENETUNREACH, ... : the datagram is lost
            self.dropped += 1
            self.last_error = f"{type(exc).__name__}: {exc.strerror or exc}"

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if not self.closed:
            self.closed = True
            self._socket.close()

    def __repr__(self) -> str:
        return f"UdpSink({self.spec!r}, sent={self.sent}, dropped={self.dropped})"


class MultiSink(Sink):
    """Several sinks as one: each call goes to all of them, in order.

    ``close`` closes every sink even if one fails, then raises the first error.
    """

    def __init__(self, sinks: Iterable[Sink]):
        self.sinks = list(sinks)
        for s in self.sinks:
            if not isinstance(s, Sink):
                raise TypeError(f"MultiSink takes Sink objects, got {type(s).__name__}")

    def write(self, record: FrameRecord) -> None:
        """Write the frame to every sink, in order."""
        self._check_open(record)
        for s in self.sinks:
            s.write(record)

    def start(self, header: dict[str, Any]) -> None:
        """The header to every sink."""
        for s in self.sinks:
            s.start(header)

    def registered(self, record: dict[str, Any]) -> None:
        """The registration record to every sink."""
        for s in self.sinks:
            s.registered(record)

    def flush(self) -> None:
        """Flush every sink."""
        for s in self.sinks:
            s.flush()

    def close(self) -> None:
        """Close every sink, even if one fails; then raise the first error (idempotent)."""
        if self.closed:
            return
        self.closed = True
        first_error: Exception | None = None
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:  # noqa: BLE001 - closed the rest, re-raised below
                first_error = first_error or exc
        if first_error is not None:
            raise first_error

    def __repr__(self) -> str:
        return f"MultiSink({self.sinks!r})"


def sink_for_path(path: PathLike, flush_every: int = 1) -> Sink:
    """A file sink chosen by the extension of ``path``: ``.jsonl`` or ``.csv``.

    ``-`` (standard output) and a non-regular file without either extension (``/dev/null``, a
    FIFO) are JSONL. Every format, BVH included: :func:`handpin.io.outputs.open_output`.
    """
    from handpin.io.output_paths import is_regular_target

    suffix = Path(str(path)).suffix.lower()
    if suffix == ".csv":
        return CsvSink(path, flush_every)
    if suffix == ".jsonl" or not is_regular_target(path):
        return JsonlSink(path, flush_every)
    valid = ", ".join(SINK_EXTENSIONS)
    raise InputError(f"output file {path} has extension {suffix or '(none)'!r}; valid extensions are {valid}")


def read_jsonl(path: PathLike) -> list[dict[str, Any]]:
    """The objects of a JSONL file, one per non-empty line (for tests and tools).

    Files written before records carried ``registered`` read as if they did:
    the key is added after ``t``, true where ``q`` is not null. Files written
    before the cameras had their own timestamps get ``t_cams`` = ``[t, t]`` and
    ``skew_ms`` = null (at the end, as new records have them); their ``ms``
    has no ``latency``. Files written before ``keypoints`` and ``marker_state``
    get both as null (unknown: a reader falls back to ``q`` and ``markers``).
    Lines with a ``type`` (header, registration) are returned as they are.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    records = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}:{number}: not valid JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise InputError(f"{path}:{number}: expected a JSON object, got {type(obj).__name__}")
        if "registered" not in obj and "q" in obj:
            obj = _with_registered(obj)
        if "t" in obj and "type" not in obj:  # a frame line (header and registration lines have a type)
            obj.setdefault("t_cams", [obj["t"], obj["t"]])
            obj.setdefault("skew_ms", None)
            obj.setdefault("keypoints", None)
            obj.setdefault("marker_state", None)
        records.append(obj)
    return records


def _with_registered(obj: dict[str, Any]) -> dict[str, Any]:
    """An older Poses object with ``registered`` added after ``t`` (true where ``q`` is not null)."""
    out: dict[str, Any] = {}
    for key, value in obj.items():
        out[key] = value
        if key == "t":
            out["registered"] = obj["q"] is not None
    out.setdefault("registered", obj["q"] is not None)
    return out
