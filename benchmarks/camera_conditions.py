"""The runs of ``benchmark.py cameras``: its camera conditions, the motion at each speed, the trackers over the frames.

What the conditions are and what each run measures: :mod:`benchmarks.cameras`, which prints the table and
checks the goals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.io.capture import StereoFrame
    from handpin.model import HandModel
    from handpin.synthetic.evaluation import Accuracy, TrackedFrames
    from handpin.synthetic.scene import SyntheticScene
    from handpin.tracker import TrackerConfig
    from handpin.types import FloatArray

FPS = 30.0
NEUTRAL_HOLD = 1.5  # [s] the demo's neutral hold at the start (registration)
SPEEDS = (1.0, 2.0)  # the demo's speed and twice it
DRIFT_GAIN, DRIFT_BALANCE = 0.25, 0.12  # auto exposure +-25 %, blue / red white balance +-12 %
DELAY_AFTER_S = 2.0  # [s] after the hold: when the delay estimate is checked
MIN_SECONDS = 4.0  # [s] the hold, the time to the delay check, and at least one motion
TIMING_FRAMES = 60  # frames of each sequence kept in memory, detection timed on them in a loop of its own
TIMING_ROUNDS = 3  # rounds over them; the fastest round's median counts
DELAYS = ("off", "estimate")  # TrackerConfig.delay of the two trackers with the default (adaptive) colours
FIXED = "fixed"  # a third tracker: the delay estimated, the fixed default colour table


@dataclass(frozen=True)
class Condition:
    """One camera condition of the table: the right camera's delay and how far exposure and colour drift."""

    name: str
    delay_ms: float
    drift: bool = False
    gain: float = DRIFT_GAIN
    balance: float = DRIFT_BALANCE


SYNCHRONISED = Condition("synchronised", 0.0)
CONDITIONS = (
    SYNCHRONISED,
    Condition("right 8 ms late", 8.0),
    Condition("right 17 ms late", 17.0),
    Condition("right 33 ms late", 33.0),
    Condition("drift", 0.0, drift=True),
    Condition("drift, right 33 ms late", 33.0, drift=True),
    Condition("strong drift (gain +-40 %, balance +-20 %)", 0.0, drift=True, gain=0.4, balance=0.2),
)


def _tracked_frames() -> TrackedFrames:
    from handpin.synthetic.evaluation import TrackedFrames  # lazily: --help need not load the model

    return TrackedFrames()


@dataclass
class Run:
    """What one tracker did over one sequence (filled frame by frame)."""

    delay: str
    frames: int = 0
    tracked: TrackedFrames = field(default_factory=_tracked_frames)  # the registered frames
    hold_markers: list[int] = field(default_factory=list)  # markers triangulated per frame of the neutral hold
    detect_ms: list[float] = field(default_factory=list)
    detect_loop_ms: float = float("nan")  # median detection over TIMING_FRAMES frames alone, fastest round
    delay_at: float | None = None  # the tracker's delay_ms DELAY_AFTER_S after the hold [ms]
    delay_final: float | None = None  # and after the last frame
    message: str = ""
    accuracy: Accuracy | None = None

    @property
    def registered_at(self) -> int | None:
        """Index of the first frame at which the tracker was registered (None: never)."""
        return self.tracked.registered_at


@dataclass
class Row:
    """One condition at one speed: its runs, keyed by ``TrackerConfig.delay``."""

    condition: Condition
    speed: float
    runs: dict[str, Run]


def motion(hand: HandModel, seconds: float, speed: float, seed: int) -> FloatArray:
    """(F, 27) natural motions after the neutral hold, played ``speed`` times as fast; F = seconds * 30.

    The natural sequence is sampled at ``30 / speed`` fps (each row is then shown for one
    30-fps frame) with its neutral hold stretched by ``speed``, so the hold lasts
    :data:`NEUTRAL_HOLD` s of play at every speed. As many of the five motions as fit.
    """
    from handpin.synthetic.motions import MIN_SECONDS as MOTION_SECONDS
    from handpin.synthetic.motions import MOTIONS, TRANSITION, natural_sequence

    fps = FPS / speed
    frames = int(round(seconds * FPS))
    lead = int(round((NEUTRAL_HOLD * speed + TRANSITION) * fps))
    fits = (frames - lead) // math.ceil(MOTION_SECONDS * fps)
    if fits < 1:
        raise InputError(
            f"--seconds {seconds:g} is too short for the neutral hold and one motion at "
            f"{speed:g}x; give at least {MIN_SECONDS:g}"
        )
    names = None if fits >= len(MOTIONS) else MOTIONS[:fits]
    return natural_sequence(
        hand, seconds * speed, fps, np.random.default_rng(seed), neutral_hold=NEUTRAL_HOLD * speed, names=names
    )


def tracker_config(delay: str) -> TrackerConfig:
    """The default tracker configuration with delay compensation ``delay`` ("off" or "estimate")."""
    from handpin.tracker import TrackerConfig

    return TrackerConfig(delay=delay)


def run_condition(hand: HandModel, condition: Condition, q: FloatArray, seed: int, cluttered: bool) -> dict[str, Run]:
    """Render one condition's sequence once; both trackers step on the same frames."""
    from handpin.io.capture import StereoFrame
    from handpin.synthetic.camera_effects import AutoAdjust, CameraEffects
    from handpin.synthetic.scene import SyntheticScene
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    drift = AutoAdjust(gain=condition.gain, balance=condition.balance) if condition.drift else None
    effects = CameraEffects(right_delay_s=condition.delay_ms * 1e-3, drift=drift)
    scene = SyntheticScene(hand, seed=seed, clutter=cluttered, effects=effects)
    names = (*DELAYS, FIXED)
    runs = {name: Run(name) for name in names}
    logs: dict[str, list[str]] = {name: [] for name in names}
    trackers = {
        name: Tracker(
            hand,
            scene.rig,
            load_colors(fixed=name == FIXED),
            None,
            tracker_config("estimate" if name == FIXED else name),
            log=logs[name].append,
        )
        for name in names
    }
    check_at = NEUTRAL_HOLD + DELAY_AFTER_S
    kept: list[StereoFrame] = []  # the frames detection is timed on: the motion's middle
    keep_from = max(int(round(NEUTRAL_HOLD * FPS)), len(q) // 2 - TIMING_FRAMES // 2)
    for index, t, left, right, truth in scene.frames(q, FPS):
        frame = StereoFrame(index, t, left, right)  # index-aligned, as two video files: one time stamp
        if keep_from <= index < keep_from + TIMING_FRAMES:
            kept.append(frame)
        for delay, tracker in trackers.items():
            run = runs[delay]
            record = tracker.step(frame)
            run.frames += 1
            run.detect_ms.append(record.ms["detect"])
            if t < NEUTRAL_HOLD:
                run.hold_markers.append(int(np.count_nonzero(tracker.stats.triangulated)))
            if run.delay_at is None and t >= check_at - 1e-9:
                run.delay_at = tracker.delay_ms
            if tracker.registered:
                run.tracked.add(index, tracker.q, truth.q, truth.keypoints, record.marker_error)
    for name, run in runs.items():
        tracker = trackers[name]
        run.delay_final = tracker.delay_ms
        run.accuracy = run.tracked.accuracy(hand)
        if run.registered_at is None:
            problem = tracker.registration_problem
            lines = [m for m in logs[name] if "regist" in m]
            run.message = problem or (lines[-1] if lines else "; ".join(tracker.missing()))
    _time_detection(hand, scene, kept, runs)
    return runs


def _time_detection(hand: HandModel, scene: SyntheticScene, kept: list[StereoFrame], runs: dict[str, Run]) -> None:
    """Each ``Run.detect_loop_ms`` of the compensated and the fixed-colours trackers, on the ``kept`` frames.

    Detection timed with nothing else between the frames (the scene's registration: every frame runs it all),
    the best of TIMING_ROUNDS rounds: the other processes of a busy machine only ever add time
    (the adaptive colours and the fixed table in turn, so a busy spell hits both).
    """
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    rounds: dict[str, list[float]] = {"estimate": [], FIXED: []}
    for _ in range(TIMING_ROUNDS):
        for name in ("estimate", FIXED):
            timed = Tracker(
                hand, scene.rig, load_colors(fixed=name == FIXED), scene.true_registration(), tracker_config("estimate")
            )
            rounds[name].append(float(np.median([timed.step(frame).ms["detect"] for frame in kept])))
    for name, times in rounds.items():
        runs[name].detect_loop_ms = min(times)
