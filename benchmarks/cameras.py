"""``benchmark.py cameras``: the tracker with cameras that are not synchronised and adjust themselves.

The synthetic scene (natural motions after the demo's neutral hold, from which
the tracker registers itself) is rendered as two index-aligned video files
would deliver it (both images of a pair carry the same time stamp), under
these conditions (:class:`~handpin.synthetic.camera_effects.CameraEffects`): the
right camera exposing 0, 8, 17 and 33 ms after the left one; auto exposure
and white balance wandering in each camera (gain +-25 %, blue and red balance
+-12 %); and both at once. Each condition is played at the demo's speed and
at twice it (the natural motion sampled at twice its rate, the neutral hold
kept as long). Every sequence runs through two trackers on the same frames:
without delay compensation (``delay="off"``) and with the delay estimated from
the marker tracks and compensated (``delay="estimate"``).

Per run: frames until registered (from the first frame, where the hold
starts), mean 3-D markers per frame during the hold, keypoint and tip error
over the registered frames against the truth at the left image's instant,
the estimated delay 2 s after the hold and at the end against the true one,
and the median detection time per stereo pair (``FrameRecord.ms["detect"]``), in the run
(between renders) and in a loop of its own over frames of the motion kept in memory (the
fastest of a few rounds: other processes only add time).
The goals of issue 12 are then checked on the table.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING

import numpy as np

from benchmarks.camera_conditions import (
    CONDITIONS,
    DELAY_AFTER_S,
    DRIFT_BALANCE,
    DRIFT_GAIN,
    FIXED,
    FPS,
    MIN_SECONDS,
    NEUTRAL_HOLD,
    SPEEDS,
    SYNCHRONISED,
    TIMING_FRAMES,
    TIMING_ROUNDS,
    Condition,
    Row,
    motion,
    run_condition,
)
from handpin.cli import positive_float, seed_int
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from benchmarks.camera_conditions import Run
    from handpin.synthetic.evaluation import Accuracy

SPEED_GOAL = 2.0  # the delay goals are at twice the demo's speed
DELAY_GOAL_PCT = 15.0  # delayed: keypoint and tip error within this of the synchronised case [%]
DELAY_GOAL_MS = 3.0  # the estimated delay within this of the truth after DELAY_AFTER_S [ms]
DRIFT_GOAL_PCT = 10.0  # drifting: keypoint error within this of steady light [%]
DETECT_GOAL_MS = 1.5  # detection per stereo pair [ms]
GOAL_DRIFT = tuple(c for c in CONDITIONS if c.drift and c.gain == DRIFT_GAIN and c.balance == DRIFT_BALANCE)
Table = dict[tuple[Condition, float], Row]  # the rows by (condition, speed)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py cameras``."""
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=10.0,
        help=f"length of each sequence [s] at 30 fps, the {NEUTRAL_HOLD:g} s neutral hold included; "
        f"at least {MIN_SECONDS:g} (default 10)",
    )
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the scene, the motions and the drift (default 0)"
    )
    parser.add_argument(
        "--cluttered", action="store_true", help="render over the cluttered background instead of a plain grey room"
    )


def _mm(acc: Accuracy | None, name: str) -> float:
    """A figure [mm] of an accuracy, NaN without one."""
    return float("nan") if acc is None else float(getattr(acc, name))


def _cell(value: float | None, digits: int = 1) -> str:
    return "—" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _registered(run: Run) -> str:
    return "never" if run.registered_at is None else str(run.registered_at + 1)


def format_table(rows: list[Row]) -> str:
    """A Markdown table, one row per condition and speed."""
    lines = [
        "| condition | speed | registered after [frames] | 3-D markers in the hold | keypoint mm, off | "
        "keypoint mm, comp. | tip mm, off | tip mm, comp. | true delay ms | est. delay ms after 2 s | "
        "est. delay ms at end | detect ms | detect ms, loop | fixed colours: registered after | "
        "fixed colours: keypoint mm | fixed colours: detect ms, loop | not registered: why |",
        "|" + "---|" * 17,
    ]
    for row in rows:
        off, est, fixed = row.runs["off"], row.runs["estimate"], row.runs[FIXED]
        registered = (
            _registered(est)
            if _registered(off) == _registered(est)
            else f"{_registered(est)} (off: {_registered(off)})"
        )
        hold = "—" if not est.hold_markers else f"{np.mean(est.hold_markers):.1f} / 6"
        unregistered = [r for r in (off, est, fixed) if r.registered_at is None]
        messages = {r.message for r in unregistered}
        why = (
            next(iter(messages))
            if len(messages) == 1 and len(unregistered) == 3
            else "; ".join(f"{r.delay}: {r.message}" for r in unregistered)
        )
        lines.append(
            f"| {row.condition.name} | {row.speed:g}x | {registered} | {hold} | "
            f"{_cell(_mm(off.accuracy, 'keypoint_mm'))} | {_cell(_mm(est.accuracy, 'keypoint_mm'))} | "
            f"{_cell(_mm(off.accuracy, 'tip_mm'))} | {_cell(_mm(est.accuracy, 'tip_mm'))} | "
            f"{row.condition.delay_ms:g} | {_cell(est.delay_at)} | {_cell(est.delay_final)} | "
            f"{np.median(est.detect_ms):.2f} | {_cell(est.detect_loop_ms, 2)} | {_registered(fixed)} | "
            f"{_cell(_mm(fixed.accuracy, 'keypoint_mm'))} | {_cell(fixed.detect_loop_ms, 2)} | "
            f"{why.replace('|', '/')} |"
        )
    return "\n".join(lines)


def _pct(value: float, reference: float) -> float:
    """How far ``value`` is above ``reference`` [%]; NaN if either is missing."""
    return 100.0 * (value / reference - 1.0) if np.isfinite(value) and np.isfinite(reference) else float("nan")


def _signed(value: float) -> str:
    return "—" if not np.isfinite(value) else f"{value:+.1f} %"


def _verdict(met: bool) -> str:
    return "met" if met else "MISSED"


def goals(rows: list[Row]) -> list[str]:
    """One line per goal of issue 12, met or missed, with its figures (compensated runs unless said)."""
    table = {(r.condition, r.speed): r for r in rows}
    return _delay_goal(table) + _delay_estimate_goal(table) + _drift_goals(table) + _detection_goal(rows)


def _delay_goal(table: Table) -> list[str]:
    """Delay up to one frame, twice the demo's speed: errors within 15 % of the synchronised, uncompensated run."""
    reference = table.get((SYNCHRONISED, SPEED_GOAL))
    if reference is None:
        return []
    ref = reference.runs["off"].accuracy
    parts: list[str] = []
    parts_off: list[str] = []
    ok = True
    for c in (c for c in CONDITIONS if not c.drift):
        row = table.get((c, SPEED_GOAL))
        if row is None:
            continue
        for delay, out in (("estimate", parts), ("off", parts_off)):
            acc = row.runs[delay].accuracy
            dk = _pct(_mm(acc, "keypoint_mm"), _mm(ref, "keypoint_mm"))
            dt = _pct(_mm(acc, "tip_mm"), _mm(ref, "tip_mm"))
            out.append(f"{c.delay_ms:g} ms {_signed(dk)} / {_signed(dt)}")
            if delay == "estimate":
                ok &= bool(np.isfinite(dk) and np.isfinite(dt) and dk <= DELAY_GOAL_PCT and dt <= DELAY_GOAL_PCT)
    return [
        f"- [{_verdict(ok)}] delay up to one frame at {SPEED_GOAL:g}x: keypoint / tip error within "
        f"{DELAY_GOAL_PCT:g} % of the synchronised case "
        f"({_cell(_mm(ref, 'keypoint_mm'))} / {_cell(_mm(ref, 'tip_mm'))} mm, no compensation). "
        f"Compensated: {', '.join(parts)}; without compensation: {', '.join(parts_off)}"
    ]


def _delay_estimate_goal(table: Table) -> list[str]:
    """The estimated delay within 3 ms of the truth, 2 s after the hold."""
    parts, ok = [], True
    for speed in SPEEDS:
        here = []
        for c in (c for c in CONDITIONS if not c.drift):
            row = table.get((c, speed))
            if row is None:
                continue
            value = row.runs["estimate"].delay_at
            good = value is not None and abs(value - c.delay_ms) <= DELAY_GOAL_MS
            ok &= good
            here.append(f"{c.delay_ms:g} -> {_cell(value)}")
        parts.append(f"{speed:g}x: " + ", ".join(here))
    return [
        f"- [{_verdict(ok)}] estimated delay within {DELAY_GOAL_MS:g} ms of the truth {DELAY_AFTER_S:g} s "
        f"after the hold (true -> estimated ms): " + "; ".join(parts)
    ]


def _drift_goals(table: Table) -> list[str]:
    """Drift: registered as fast as in steady light, keypoint error within 10 % (a stronger drift: the same, shown)."""
    lines = []
    for c in (c for c in CONDITIONS if c.drift):
        steady = next(s for s in CONDITIONS if not s.drift and s.delay_ms == c.delay_ms)
        parts, ok = [], True
        for speed in SPEEDS:
            row, base = table.get((c, speed)), table.get((steady, speed))
            if row is None or base is None:
                continue
            run, ref_run = row.runs["estimate"], base.runs["estimate"]
            fast = (
                run.registered_at is not None
                and ref_run.registered_at is not None
                and run.registered_at <= ref_run.registered_at
            )
            dk = _pct(_mm(run.accuracy, "keypoint_mm"), _mm(ref_run.accuracy, "keypoint_mm"))
            ok &= fast and bool(np.isfinite(dk) and dk <= DRIFT_GOAL_PCT)
            parts.append(
                f"{speed:g}x: registered after {_registered(run)} frames (steady {_registered(ref_run)}), "
                f"keypoints {_signed(dk)}"
            )
        extra = (
            f"; the delay {DELAY_AFTER_S:g} s after the hold: {c.delay_ms:g} ms -> "
            + ", ".join(f"{_cell(table[(c, s)].runs['estimate'].delay_at)} ({s:g}x)" for s in SPEEDS if (c, s) in table)
            + " ms"
            if c.delay_ms
            else ""
        )
        verdict = _verdict(ok) if c in GOAL_DRIFT else f"beyond the goal: {'as' if ok else 'NOT as'} for the goal"
        lines.append(
            f"- [{verdict}] {c.name} vs {steady.name}: registered as fast, keypoint error within "
            f"{DRIFT_GOAL_PCT:g} %: " + "; ".join(parts) + extra
        )
    return lines


def _detection_goal(rows: list[Row]) -> list[str]:
    """Detection per stereo pair: in its own loop (the goal), and between renders (as in the run)."""
    estimates = [(r, r.runs["estimate"]) for r in rows]
    if not estimates:
        return []
    loop = max(estimates, key=lambda e: e[1].detect_loop_ms)
    run_worst = max(float(np.median(e[1].detect_ms)) for e in estimates)
    drift = [e[1].detect_loop_ms for e in estimates if e[0].condition.drift]
    worst = loop[1].detect_loop_ms
    ratios = [e[1].detect_loop_ms / e[0].runs[FIXED].detect_loop_ms for e in estimates]
    return [
        f"- [{_verdict(bool(worst <= DETECT_GOAL_MS))}] detection <= {DETECT_GOAL_MS:g} ms per stereo "
        f"pair: median {worst:.2f} ms in its own loop in the slowest row ({loop[0].condition.name}, "
        f"{loop[0].speed:g}x)"
        + (f", {max(drift):.2f} ms with drift" if drift else "")
        + f"; {run_worst:.2f} ms at most between renders; in the same loops the fixed colour table "
        f"takes {np.min([e[0].runs[FIXED].detect_loop_ms for e in estimates]):.2f}-"
        f"{np.max([e[0].runs[FIXED].detect_loop_ms for e in estimates]):.2f} ms, the adaptive colours "
        f"x{np.median(ratios):.2f} of it (median over the rows)"
    ]


def run(args: argparse.Namespace) -> int:
    """Render every condition at both speeds, run both trackers on its frames, print the table and the goals."""
    from handpin.model import load_hand

    if args.seconds < MIN_SECONDS:
        raise InputError(
            f"--seconds must be at least {MIN_SECONDS:g} (the {NEUTRAL_HOLD:g} s hold, "
            f"{DELAY_AFTER_S:g} s to the delay check and a motion), got {args.seconds:g}"
        )
    hand = load_hand()
    start = time.perf_counter()
    motions = {speed: motion(hand, args.seconds, speed, args.seed) for speed in SPEEDS}
    rows: list[Row] = []
    for speed in SPEEDS:
        for condition in CONDITIONS:
            print(f"{condition.name}, {speed:g}x: {len(motions[speed])} frames ...", flush=True)
            rows.append(
                Row(condition, speed, run_condition(hand, condition, motions[speed], args.seed, args.cluttered))
            )
    rows.sort(key=lambda r: (CONDITIONS.index(r.condition), r.speed))
    room = "the cluttered background" if args.cluttered else "a plain grey room"
    print(
        f"cameras: {args.seconds:g} s per sequence at {FPS:g} fps (seed {args.seed}), 640x480 stereo pairs in "
        f"{room}, index-aligned as two video files; natural motions after a {NEUTRAL_HOLD:g} s neutral hold "
        f"(the tracker registers itself); drift: gain +-{100 * DRIFT_GAIN:.0f} %, blue / red balance "
        f"+-{100 * DRIFT_BALANCE:.0f} % per camera; {time.perf_counter() - start:.0f} s in all"
    )
    print(format_table(rows))
    print(
        "speed: the demo's natural motion (1x) or sampled at twice its rate (2x). registered after: frames from "
        "the first (the hold starts there), the compensated tracker's. 3-D markers in the hold: mean markers "
        "triangulated per frame during the hold. keypoint, tip: mean error over the registered frames against "
        'the truth at the left image\'s instant; off = no delay compensation (delay="off"), comp. = delay '
        f'estimated and compensated (delay="estimate"). est. delay: the tracker\'s delay_ms {DELAY_AFTER_S:g} s '
        "after the hold and after the last frame. detect: median ms per stereo pair of the compensated tracker's "
        'detect stage (record.ms["detect"]) in the run, between renders; loop: the same on '
        f"{TIMING_FRAMES} frames of the motion kept in memory, with nothing else in the loop (the scene's "
        f"registration given), the fastest of {TIMING_ROUNDS} rounds. fixed colours: a third tracker with the "
        "delay estimated and the fixed default colour table (--fixed-colors) instead of the adaptive colours."
    )
    print("goals:")
    print("\n".join(goals(rows)))
    return 0
