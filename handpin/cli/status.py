"""The tracker's status line: fps, capture-to-output latency, per-stage milliseconds, markers seen, residual.

On a terminal the line is redrawn in place a few times a second, within the
terminal's width (``shutil.get_terminal_size``); every figure has a fixed width
so the fields stay put from frame to frame. Into a file or pipe one plain line
is written per second instead, so logs stay readable.

``3-D markers 4/6`` counts markers triangulated from both images; what is missing
is counted in camera views, one per marker and camera (``missing: thumb L,
index L+R``, shortened to ``missing 3 views (L 2, R 1)``). Until the hand is
registered it also says why a neutral pose was not accepted; to make room it
gives up detail (the stage times, the progress bar).
"""

from __future__ import annotations

import shutil
import sys
import time
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, TextIO

import numpy as np

from handpin.registration.neutral_check import REFUSED

if TYPE_CHECKING:
    from handpin.io.frame import FrameRecord

SHOWN_STAGES = ("detect", "triangulate", "ik", "total")
WIDTH = 132  # [characters] the longest line into a file or pipe (on a terminal: its width)
MIN_WIDTH = 40  # [characters] the narrowest line made, however narrow the terminal
TTY_INTERVAL = 0.25  # [s] between redraws on a terminal
STICKY_SECONDS = 2.0  # [s] detail given up stays away this long, so a flickering marker does not reflow the line
LOG_INTERVAL = 1.0  # [s] between lines into a file or pipe
PROBLEM_ROOM = 48  # [characters] a registration problem is cut to this before the missing names are counted
CAMERAS = ("L", "R")  # how the tracker names the cameras in its missing list ("thumb L")


class StatusLine:
    """Accumulates per-frame figures and prints them now and then.

    Args:
        total_frames: frames the run will track (a progress bar: the source's length or
            ``--max-frames``, the smaller), or None for live input without an end.
        stream: where to write (default stderr).
        interval: seconds between updates (default :data:`TTY_INTERVAL` on a terminal,
            :data:`LOG_INTERVAL` otherwise).
        width: the longest line (default: the terminal's width less one on a terminal,
            else :data:`WIDTH`; at least :data:`MIN_WIDTH`).
    """

    def __init__(
        self,
        total_frames: int | None = None,
        stream: TextIO | None = None,
        interval: float | None = None,
        width: int | None = None,
    ) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if interval is not None else (TTY_INTERVAL if self.tty else LOG_INTERVAL)
        if width is None:
            width = shutil.get_terminal_size((WIDTH + 1, 24)).columns - 1 if self.tty else WIDTH
        self.width = max(width, MIN_WIDTH)
        self.total = total_frames
        self.frames = 0
        self._times: deque[float] = deque(maxlen=120)
        self._ms: deque[dict[str, float]] = deque(maxlen=120)
        self._seen: deque[int] = deque(maxlen=120)
        self._residual: deque[float] = deque(maxlen=120)
        self._last_print = 0.0
        self._dirty = False
        self._registered = True
        self._missing: tuple[str, ...] = ()
        self._drifted: tuple[str, ...] = ()
        self._problem: str | None = None
        self._delay_ms: float | None = None
        self._step = 0  # how much detail the line gave up (an index of line()'s steps) ...
        self._step_since = -float("inf")  # ... and when (perf_counter of the update) it last needed that much

    def update(
        self, record: FrameRecord, missing: Sequence[str] = (), problem: str | None = None, drifted: Sequence[str] = ()
    ) -> None:
        """Add one :class:`~handpin.io.frame.FrameRecord`; print if it is time.

        Args:
            record: the frame's record.
            missing: what the tracker did not find in this frame, ``"<marker> <camera>"``
                with camera ``L`` or ``R`` (``Tracker.missing()``).
            problem: why the last neutral pose was not accepted
                (``Tracker.registration_problem``); shown while not registered.
            drifted: markers whose colour left its region, as ``missing``
                (``Tracker.color_drift()``): ``colour off: index L``.
        """
        now = time.perf_counter()
        self._registered = record.registered
        self._missing = tuple(missing)
        self._drifted = tuple(drifted)
        self._problem = problem or None
        self.frames += 1
        self._times.append(now)
        self._ms.append(record.ms)
        self._delay_ms = record.skew_ms
        seen = record.seen if record.seen is not None else np.isfinite(record.markers).all(axis=1)
        self._seen.append(int(np.count_nonzero(seen)))
        err = record.marker_error[np.isfinite(record.marker_error)]
        if err.size:
            self._residual.append(float(np.mean(err)) * 1e3)
        if now - self._last_print >= self.interval:
            self._last_print = now
            self.print(self.line())

    @property
    def fps(self) -> float:
        """Frames per second over the last 120 frames (0 before the second frame)."""
        if len(self._times) < 2:
            return 0.0
        return (len(self._times) - 1) / max(self._times[-1] - self._times[0], 1e-9)

    def line(self) -> str:
        """The current status as one line of text, at most :attr:`width` characters.

        Detail goes, step by step, until the line fits: the stage times but the
        total, the total, the progress bar, the end of the problem's text (cut to
        :data:`PROBLEM_ROOM`), the full marker names (three letters each), the
        names (a count of views instead), the latency and delay with the problem
        cut to what room is left, and last the line's end. Detail given up stays
        away for :data:`STICKY_SECONDS`, so the layout does not jump back and
        forth while a marker flickers. The markers whose colour drifted are shortened as
        the missing ones.
        """
        problem = None if self._registered or self._problem is None else short_problem(self._problem)
        steps: tuple[tuple[bool, tuple[str, ...], int, int | None], ...] = (
            (True, SHOWN_STAGES, 0, None),
            (True, ("total",), 0, None),
            (True, (), 0, None),
            (False, (), 0, None),
            (False, (), 0, PROBLEM_ROOM),
            (False, (), 1, PROBLEM_ROOM),
            (False, (), 2, PROBLEM_ROOM),
        )
        now = self._times[-1] if self._times else 0.0
        first = self._step if now - self._step_since < STICKY_SECONDS else 0
        for step, (bar, stages, level, room) in enumerate(steps[first:], first):
            shown = problem if problem is None or room is None else _clip(problem, room)
            text = self._join(bar, stages, format_missing(self._missing, level), shown, level)
            if len(text) <= self.width:
                if step > 0:
                    self._step, self._step_since = step, now
                return text
        self._step, self._step_since = len(steps) - 1, now
        missing = format_missing(self._missing, 2)
        if problem is not None:
            rest = self.width - len(self._join(False, (), missing, "", 2, timing=False))
            problem = _clip(problem, rest, least=8)
        text = self._join(False, (), missing, problem, 2, timing=False)
        return text if len(text) <= self.width else text[: self.width - 3] + "..."

    def _join(
        self,
        bar: bool,
        stages: Sequence[str],
        missing: str | None,
        problem: str | None,
        level: int = 0,
        timing: bool = True,
    ) -> str:
        """The line from its parts: progress (with the bar?), fps, latency and delay (``timing``), stages, markers ...

        Every figure has a fixed width, so a field keeps its place from frame to frame.
        ``level``: how short the drifted markers are named (as :func:`format_missing`'s).
        """
        parts = []
        if self.total:
            done = min(self.frames / self.total, 1.0)
            bars = "#" * int(done * 20)
            count = f"{self.frames:>{len(str(self.total))}}/{self.total}"
            parts.append(f"[{bars:<20}] {count}" if bar else count)
        else:
            parts.append(f"frame {self.frames:>6}")
        parts.append(f"{self.fps:6.1f} fps")
        latency = [m["latency"] for m in self._ms if "latency" in m]
        if latency and timing:
            parts.append(f"lat {np.median(latency):4.1f} ms")
        if self._delay_ms is not None and timing:
            parts.append(f"delay {self._delay_ms:4.1f} ms")
        if self._ms and stages:
            shown = [f"{s} {np.median([m.get(s, np.nan) for m in self._ms]):4.2f}" for s in stages if s in self._ms[-1]]
            if shown:
                parts.append("ms " + " ".join(shown))
        if self._seen:
            parts.append(f"3-D markers {self._seen[-1]}/6")
        if missing:
            parts.append(missing)
        drifted = format_missing(self._drifted, level, "colour off")
        if drifted:
            parts.append(drifted)
        if problem is not None:
            parts.append(f"waiting: {problem}")
        elif not self._registered:
            parts.append("registering")
        else:
            parts.append(f"residual {np.median(self._residual):3.1f} mm" if self._residual else "residual   - mm")
        return " | ".join(parts)

    def print(self, text: str) -> None:
        """Show ``text`` as the status: redrawn in place on a terminal, a new line otherwise."""
        if self.tty:
            self.stream.write("\r\x1b[2K" + text)
            self._dirty = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """An event line (registration ...) that stays on screen above the status."""
        if self._dirty:
            self.stream.write("\n")
            self._dirty = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Print the final figures and end the line."""
        if self.frames:
            self.print(self.line())
        if self._dirty:
            self.stream.write("\n")
            self._dirty = False
        self.stream.flush()


def format_missing(missing: Sequence[str], level: int = 0, label: str = "missing") -> str | None:
    """``missing: thumb L, index L+R`` from ``["thumb L", "index L", "index R"]``; None if nothing is missing.

    ``label`` starts the text (``colour off: ...`` for the markers whose colour drifted).

    A marker missing in both cameras is named once (``L+R``). ``level`` 1
    shortens the names to three letters (``thu L, ind L+R``), 2 only counts the
    camera views (``missing 3 views (L 2, R 1)``; a camera with none is left out). An entry that
    is not ``"<name> L"`` or ``"<name> R"`` is shown as given.
    """
    if not missing:
        return None
    cameras: dict[str, list[str]] = {}
    for entry in missing:
        name, _, camera = entry.strip().rpartition(" ")
        if not name or camera not in CAMERAS:
            name, camera = entry.strip(), ""
        seen = cameras.setdefault(name, [])
        if camera and camera not in seen:
            seen.append(camera)
    if level >= 2:
        counts = {c: sum(c in cams for cams in cameras.values()) for c in CAMERAS}
        counts["other"] = sum(not cams for cams in cameras.values())
        total = sum(len(cams) or 1 for cams in cameras.values())
        return (
            f"{label} {total} view{'s' if total != 1 else ''} ("
            + ", ".join(f"{c} {n}" for c, n in counts.items() if n)
            + ")"
        )
    names = []
    for name, cams in cameras.items():
        shown = name[:3] if level == 1 and " " not in name else name
        names.append(f"{shown} {'+'.join(c for c in CAMERAS if c in cams)}" if cams else shown)
    return f"{label}: " + ", ".join(names)


def short_problem(message: str) -> str:
    """What a user should know of a registration problem, for the status line.

    A refusal of :func:`handpin.registration.neutral_check.check_neutral_fit` reads
    ``neutral pose not accepted (...); <what is wrong>: <the fix>``; the part
    after the last ``"; "`` is kept, without a leading ``"the "``. Other text is
    kept whole, but for a leading ``"neutral pose not accepted: "``.
    """
    text = " ".join(message.split())
    if "; " in text:
        text = text.rsplit("; ", 1)[1]
    text = text.removeprefix(f"{REFUSED}: ")
    return text[4:] if text.startswith("the ") else text


def _clip(text: str, room: int, least: int = 24) -> str:
    """``text`` cut to at most ``room`` characters (at least ``least``) at a word, marked with ``...``."""
    room = max(room, least)
    if len(text) <= room:
        return text
    cut = text[: room - 3]
    if " " in cut:
        cut = cut[: cut.rindex(" ")]
    return cut.rstrip(" ,;:") + "..."
