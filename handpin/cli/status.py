"""The tracker's status line: fps, per-stage milliseconds, markers seen, residual, progress.

On a terminal the line is redrawn in place a few times a second; into a file or
pipe a full line is written every few seconds instead, so logs stay readable.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import TYPE_CHECKING, TextIO

import numpy as np

if TYPE_CHECKING:
    from handpin.io.frame import FrameRecord

SHOWN_STAGES = ("detect", "triangulate", "ik", "total")


class StatusLine:
    """Accumulates per-frame figures and prints them now and then.

    Args:
        total_frames: frames in the source (a progress bar), or None for live input.
        stream: where to write (default stderr).
        interval: seconds between updates (default 0.25 on a terminal, 2 otherwise).
    """

    def __init__(self, total_frames: int | None = None, stream: TextIO | None = None,
                 interval: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if interval is not None else (0.25 if self.tty else 2.0)
        self.total = total_frames
        self.frames = 0
        self._times: deque[float] = deque(maxlen=120)
        self._ms: deque[dict[str, float]] = deque(maxlen=120)
        self._seen: deque[int] = deque(maxlen=120)
        self._residual: deque[float] = deque(maxlen=120)
        self._last_print = 0.0
        self._dirty = False

    def update(self, record: FrameRecord) -> None:
        """Add one :class:`~handpin.io.frame.FrameRecord`; print if it is time."""
        now = time.perf_counter()
        self.frames += 1
        self._times.append(now)
        self._ms.append(record.ms)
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
        """The current status as one line of text."""
        parts = []
        if self.total:
            done = min(self.frames / self.total, 1.0)
            bar = "#" * int(done * 20)
            parts.append(f"[{bar:<20}] {self.frames}/{self.total}")
        else:
            parts.append(f"frame {self.frames}")
        parts.append(f"{self.fps:6.1f} fps")
        if self._ms:
            stages = [f"{s} {np.median([m.get(s, np.nan) for m in self._ms]):.2f}" for s in SHOWN_STAGES
                      if s in self._ms[-1]]
            parts.append("ms " + " ".join(stages))
        if self._seen:
            parts.append(f"markers {self._seen[-1]}/6")
        parts.append(f"residual {np.median(self._residual):.1f} mm" if self._residual else "residual -")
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
