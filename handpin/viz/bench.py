"""How much the live viewer slows a tracking loop: frames per second with and without it.

:func:`measure_viewer_overhead` runs a per-frame callable in alternating
rounds, without and with a call to ``viewer.submit`` after each frame, and
compares the median rates. Alternating rounds (and swapping their order each
time) cancels slow drifts of the machine. The tracker's benchmark can pass its
real per-frame step; :func:`representative_step` is a stand-in until then.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from handpin.exceptions import InputError
from handpin.types import FloatArray

if TYPE_CHECKING:
    from handpin.model import HandModel

Step = Callable[[int], tuple[FloatArray, FloatArray]]  # frame index -> (q (27,), targets (6, 3))


@dataclass(frozen=True)
class ViewerOverhead:
    """Loop rates [frames/s] without and with the viewer, per round, and their comparison."""

    fps_without: tuple[float, ...]  # one per round
    fps_with: tuple[float, ...]
    seconds_per_round: float
    settle: float

    @property
    def slowdown(self) -> float:
        """1 - median over rounds of (fps with / fps without); 0.05 = the viewer costs 5 % of the frames."""
        return 1.0 - float(np.median(np.divide(self.fps_with, self.fps_without)))

    @property
    def median_fps_without(self) -> float:
        """Median loop rate over the rounds without the viewer [frames/s]."""
        return float(np.median(self.fps_without))

    @property
    def median_fps_with(self) -> float:
        """Median loop rate over the rounds with the viewer [frames/s]."""
        return float(np.median(self.fps_with))

    def __str__(self) -> str:
        return (
            f"{self.median_fps_without:.0f} fps without viewer, {self.median_fps_with:.0f} fps with viewer: "
            f"slowdown {100 * self.slowdown:+.1f} % (median of {len(self.fps_with)} paired rounds "
            f"of {self.seconds_per_round:.2f} s, each after {self.settle:.2f} s to settle)"
        )


def representative_step(hand: HandModel, numpy_ms: float = 1.0, fk_calls: int = 3, seed: int = 0) -> Step:
    """A stand-in for one tracker frame: ``fk_calls`` marker FK calls and ~``numpy_ms`` of numpy work.

    The numpy part thresholds and counts a 640x480 image (as labelling does),
    repeated to take about ``numpy_ms`` [ms] on this machine. The pose follows a
    slow smooth finger motion so consecutive frames differ.
    """
    if not numpy_ms >= 0 or fk_calls < 1:
        raise InputError(f"numpy_ms must be >= 0 and fk_calls >= 1, got {numpy_ms!r}, {fk_calls!r}")
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    timings = []
    for _ in range(5):  # the fastest of 5 batches: the op's cost without interference
        t0 = time.perf_counter()
        for level in range(20):
            np.count_nonzero(image > level)
        timings.append((time.perf_counter() - t0) / 20)
    op_ms = 1e3 * min(timings)
    repeats = max(int(round(numpy_ms / op_ms)), 0)
    amplitude = 0.5 * hand.lower  # half-way into flexion for every joint that flexes
    phases = rng.uniform(0, 2 * np.pi, hand.nq)

    def step(i: int) -> tuple[FloatArray, FloatArray]:
        q = hand.clip(amplitude * (0.5 + 0.5 * np.sin(0.05 * i + phases)))
        for _ in range(fk_calls):
            targets = hand.marker_positions(q)
        for k in range(repeats):
            np.count_nonzero(image > ((i + k) & 0xFF))
        return q, targets

    return step


def measure_viewer_overhead(
    step: Step,
    submit: Callable[[np.ndarray, np.ndarray], object],
    seconds: float = 10.0,
    rounds: int = 10,
    settle: float = 0.5,
    clock: Callable[[], float] = time.perf_counter,
) -> ViewerOverhead:
    """Frames per second of ``step`` alone and followed by ``submit(q, targets)``.

    Args:
        step: frame index -> (q, targets), the tracker's work for one frame.
        submit: e.g. ``viewer.submit`` of a started HandViewer.
        seconds: total measuring time, split evenly between the two conditions.
        rounds: how many (without, with) pairs; the slowdown is the median of the pairs' ratios.
        settle: [s] run in each round's condition before measuring, so the work
            the viewer (and a browser) still has from the previous round is done.
        clock: [s] the time the rounds are measured with (a test passes a clock the work advances).
    """
    if not (seconds > 0 and rounds >= 1 and settle >= 0):
        raise InputError(f"seconds must be > 0, rounds >= 1 and settle >= 0, got {seconds!r}, {rounds!r}, {settle!r}")
    per_round = seconds / (2 * rounds)
    rates: dict[bool, list[float]] = {False: [], True: []}
    frame = 0

    def loop(duration: float, with_viewer: bool) -> float:
        nonlocal frame
        n, started = 0, clock()
        while (elapsed := clock() - started) < duration:
            q, targets = step(frame)
            if with_viewer:
                submit(q, targets)
            n += 1
            frame += 1
        return n / elapsed

    for r in range(rounds):
        for with_viewer in (False, True) if r % 2 == 0 else (True, False):
            loop(settle, with_viewer)
            rates[with_viewer].append(loop(per_round, with_viewer))
    return ViewerOverhead(tuple(rates[False]), tuple(rates[True]), per_round, settle)
