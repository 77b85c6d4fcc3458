"""The guided protocol of ``calibrate.py hand``, run through a stereo source and a tracker.

:func:`collect` steps a :class:`~handpin.tracker.Tracker` over the frames and keeps
each protocol frame's triangulated markers with its phase (:class:`Collected`):
video files by the frames' time from a start, live cameras in real time from
the first frame that shows all six markers. :class:`Guide` prompts each phase
and draws its progress bar; :func:`usable_problem` says whether the frames can
be fitted (:func:`~handpin.calibration.shape_fit.calibrate_shape`). The
reasoning: ``docs/shape.md``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TextIO

import numpy as np

from handpin.exceptions import CaptureError
from handpin.model import MARKER_NAMES

if TYPE_CHECKING:
    from handpin.calibration.protocol import TimedPhase
    from handpin.io.capture import StereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.tracker import Tracker
    from handpin.types import FloatArray

MIN_SEEN = 0.5  # a marker triangulated in fewer than this share of the protocol's frames: too few usable frames
MIN_FRAMES = 30  # frames the protocol must yield at least
MIN_NEUTRAL_MARKERS = 3  # what calibrate_shape needs for the registration
WAIT_SECONDS = 60.0  # live: how long to wait for all six markers before giving up
BAR_WIDTH = 24  # [characters]
REDRAW_SECONDS = 0.1  # the progress bar on a terminal is redrawn at most this often
TIME_EPS = 1e-6  # [s] a frame this close to a phase's end belongs to the next phase (float timestamps)


@dataclass
class Collected:
    """The markers of the protocol's frames, and which phase each belongs to."""

    markers: list[FloatArray] = field(default_factory=list)  # per frame (6, 3) [m, left camera], NaN = missing
    times: list[float] = field(default_factory=list)  # [s] from the protocol's start
    phase: list[int] = field(default_factory=list)  # index into the schedule
    note: str | None = None  # the frames stopped before the protocol's end, or went on after it: said at the end
    failure: str | None = None  # the protocol never started: nothing measured
    start: float | None = None  # [s] the source's time at the protocol's start (None: it did not start)

    def add(self, points: FloatArray, t: float, phase: int) -> None:
        """One protocol frame: its markers (6, 3), its time from the start [s], its phase's index."""
        self.markers.append(points)
        self.times.append(t)
        self.phase.append(phase)

    def marker_array(self) -> FloatArray:
        """(F, 6, 3) the frames' markers [m, left camera], NaN = missing; (0, 6, 3) if none."""
        return np.array(self.markers, dtype=float).reshape(-1, len(MARKER_NAMES), 3)

    def phases(self, schedule: Sequence[TimedPhase]) -> list[tuple[str, int, int]]:
        """[(phase name, first frame, end frame), ...] of the frames collected, as calibrate_shape takes them."""
        out = []
        index = np.asarray(self.phase)
        for k, (name, _, _, _) in enumerate(schedule):
            frames = np.flatnonzero(index == k)
            if len(frames):
                out.append((name, int(frames[0]), int(frames[-1]) + 1))
        return out


class Guide:
    """The prompts and the progress bar on stderr: one line per phase, a bar redrawn in place on a terminal.

    Off a terminal (a file, a pipe) the bar is written once per phase, when it ends.
    """

    def __init__(self, schedule: Sequence[TimedPhase], stream: TextIO | None = None) -> None:
        self.schedule = list(schedule)
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.phase = -1
        self._frames = 0
        self._all_six = 0
        self._t = 0.0
        self._drawn = 0.0
        self._bar_shown = False

    def say(self, text: str) -> None:
        """A line of its own (below the bar, which is redrawn after it)."""
        self._clear()
        print(text, file=self.stream, flush=True)

    def waiting(self, missing: Sequence[str]) -> None:
        """Live, before the start: which markers are still not seen (redrawn on a terminal)."""
        if self.tty and time.perf_counter() - self._drawn >= REDRAW_SECONDS:
            self._drawn = time.perf_counter()
            text = f"  waiting for all six markers: missing {', '.join(missing)}" if missing else "  starting"
            self.stream.write("\r\033[K" + text[:100])
            self.stream.flush()
            self._bar_shown = True

    def frame(self, k: int, t: float, seen: int) -> None:
        """One frame of phase ``k`` at ``t`` [s] from the protocol's start with ``seen`` markers triangulated."""
        while self.phase < k:
            self._finish()
            self.phase += 1
            self._frames = self._all_six = 0
            name, start, end, instruction = self.schedule[self.phase]
            self.say(f"[{self.phase + 1}/{len(self.schedule)}] {name} ({end - start:.1f} s): {instruction}")
        self._frames += 1
        self._all_six += seen == len(MARKER_NAMES)
        self._t = t
        if self.tty and time.perf_counter() - self._drawn >= REDRAW_SECONDS:
            self._drawn = time.perf_counter()
            self._draw(f"markers {seen}/{len(MARKER_NAMES)}")

    def close(self) -> None:
        """End the last phase's bar."""
        self._finish()

    def _bar(self) -> str:
        name, start, end, _ = self.schedule[self.phase]
        u = min(max((self._t - start) / max(end - start, 1e-9), 0.0), 1.0)
        total = self.schedule[-1][2]
        filled = int(round(u * BAR_WIDTH))
        return (
            f"  [{'#' * filled}{'-' * (BAR_WIDTH - filled)}] {name} {max(end - self._t, 0.0):4.1f} s left, "
            f"protocol {100 * min(self._t / total, 1.0):3.0f} %"
        )

    def _draw(self, tail: str) -> None:
        self.stream.write("\r\033[K" + self._bar() + "  " + tail)
        self.stream.flush()
        self._bar_shown = True

    def _clear(self) -> None:
        if self._bar_shown:
            self.stream.write("\r\033[K")
            self._bar_shown = False

    def _finish(self) -> None:
        """The bar of the phase that ends, with what it saw, as a line of its own."""
        if self.phase < 0 or self._frames == 0:
            return
        _, _, end, _ = self.schedule[self.phase]
        self._t = max(self._t, end)
        share = 100.0 * self._all_six / self._frames
        self._clear()
        bar = self._bar().split("]")[0] + "]"
        print(f"{bar} {self._frames} frames, all six markers in {share:.0f} %", file=self.stream, flush=True)
        self._frames = 0


class FitProgress:
    """The fit's progress bar on stderr: redrawn in place on a terminal, a plain line per quarter off one."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._started = time.perf_counter()
        self._drawn = 0.0
        self._quarter = -1

    def __call__(self, done: float) -> None:
        """``done``: the share of the fit done, 0 to 1."""
        done = min(max(float(done), 0.0), 1.0)
        elapsed = time.perf_counter() - self._started
        if self.tty:
            if time.perf_counter() - self._drawn >= REDRAW_SECONDS:
                self._drawn = time.perf_counter()
                filled = int(round(done * BAR_WIDTH))
                bar = f"[{'#' * filled}{'-' * (BAR_WIDTH - filled)}]"
                self.stream.write(f"\r\033[K  {bar} {self.label} {100 * done:3.0f} %, {elapsed:.0f} s")
                self.stream.flush()
        elif int(4 * done) > self._quarter:
            self._quarter = int(4 * done)
            print(f"  {self.label} {25 * self._quarter:3d} %, {elapsed:.0f} s", file=self.stream, flush=True)

    def close(self) -> None:
        """The fit is done: the bar ends at 100 % on a line of its own."""
        self._drawn = 0.0
        if self.tty:
            self(1.0)
            self.stream.write("\n")
            self.stream.flush()
        elif self._quarter < 4:
            self._quarter = 3
            self(1.0)


def collect(
    source: StereoSource,
    tracker: Tracker,
    schedule: Sequence[TimedPhase],
    guide: Guide,
    start: float | None = None,
    recorder: StereoRecorder | None = None,
    got: Collected | None = None,
) -> Collected:
    """Step the tracker over the source and keep each protocol frame's triangulated markers.

    Video files: the protocol starts at ``start`` [s] of the videos (default 0) and the
    phases follow the frames' timestamps. Live cameras: it starts at the first frame with
    all six markers triangulated (given up after :data:`WAIT_SECONDS`), in real time.
    ``recorder``: every frame is written to it first. ``got``: filled in place (what was
    collected stays there when the run is interrupted).
    """
    got = Collected() if got is None else got
    total, ends = schedule[-1][2], [end for _, _, end, _ in schedule]
    t0 = None if source.live else (start or 0.0)
    waited_from, last_t = None, None
    try:
        for frame in source:
            last_t = frame.t
            if recorder is not None:
                recorder.write(frame)
            tracker.step(frame)
            points = _points(tracker)
            seen = int(np.isfinite(points).all(axis=1).sum())
            if t0 is None:  # live, before the start
                waited_from = frame.t if waited_from is None else waited_from
                t0 = _started(frame.t, seen, waited_from, tracker, guide, got)
                if t0 is None:
                    if got.failure is not None:
                        break
                    continue
            got.start = t0
            t = frame.t - t0
            if t < 0:  # a video before --start
                continue
            if t >= total - TIME_EPS:
                if not source.live:
                    got.note = (
                        f"the protocol ends {t0 + total:g} s into the videos; the frames after it are not "
                        "used (--seconds for a longer protocol)"
                    )
                break
            k = next(i for i, end in enumerate(ends) if t < end - TIME_EPS)
            guide.frame(k, t, seen)
            got.add(points, t, k)
        else:
            if not source.live and not got.times:
                got.failure = f"the videos end at {last_t or 0.0:.2f} s, before the protocol's start (--start {t0:g} s)"
            elif not source.live and got.times[-1] < total - 1.5 / (source.fps or 30.0):
                got.note = f"the videos end {got.times[-1]:.1f} s into the protocol's {total:g} s"
    except CaptureError as exc:
        got.note = f"{exc}; the protocol stopped {got.times[-1] if got.times else 0.0:.1f} s in"
    finally:
        guide.close()
    return got


def _started(t: float, seen: int, waited_from: float, tracker: Tracker, guide: Guide, got: Collected) -> float | None:
    """Live, before the start: ``t`` once all six markers are seen; None while waiting (a failure after too long)."""
    if seen == len(MARKER_NAMES):
        return t
    if t - waited_from > WAIT_SECONDS:
        got.failure = (
            f"no frame showed all six markers in {WAIT_SECONDS:g} s, the protocol did not "
            f"start (missing at the end: {', '.join(tracker.missing()) or 'none'}; check the "
            "lighting, --colors and --calib)"
        )
    else:
        guide.waiting(tracker.missing())
    return None


def _points(tracker: Tracker) -> FloatArray:
    """(6, 3) the frame's triangulated markers [m, left camera], NaN where none."""
    points = np.array(tracker.stats.points_cam, dtype=np.float64)
    points[~np.asarray(tracker.stats.triangulated, dtype=bool)] = np.nan
    return points


def usable_problem(markers: FloatArray, phases: Sequence[tuple[str, int, int]]) -> str | None:
    """Why the frames cannot be fitted (too few, markers missing in most of them), in one line; None if they can."""
    n = len(markers)
    if n == 0:
        return "no frame of the protocol was seen"
    seen = np.asarray(np.isfinite(markers).all(axis=2), dtype=bool)  # (F, 6)
    if not seen.any():
        return (
            f"no marker was ever triangulated in both cameras in {n} frames: the calibration likely does not "
            "belong to these cameras/videos (calibrate.py stereo; --cams in the calibration's left, right "
            "order), or the markers' colours are not the table's (calibrate.py colors --check IMAGE)"
        )
    share = seen.mean(axis=0)
    rare = [f"{name} {100 * s:.0f} %" for name, s in zip(MARKER_NAMES, share, strict=True) if s < MIN_SEEN]
    if rare:
        return (
            f"too few usable frames: of {n} frames, markers triangulated in few: {', '.join(rare)} (keep all six "
            "markers in view of both cameras; check the lighting and --colors)"
        )
    if n < MIN_FRAMES:
        return f"too few usable frames: {n}, at least {MIN_FRAMES} needed (a longer --seconds, or longer videos)"
    for name, first, end in phases:
        if name == "neutral":
            shown = np.asarray(seen[first:end].any(axis=0), dtype=bool)
            if shown.sum() < MIN_NEUTRAL_MARKERS:
                missing = [m for m, s in zip(MARKER_NAMES, shown, strict=True) if not s]
                return (
                    f"the neutral phase did not show the markers {', '.join(missing)}: hold the neutral pose "
                    "with all six markers in view at the start"
                )
    return None
