"""``benchmark.py clutter``: the tracker in a room, scored against the ground truth of every blob.

Each scenario is a synthetic sequence that starts with the neutral hold
(registration) and then moves; the tracker registers itself (no true
registration is given). Scenarios: the clean scene; the same frames in a room
(:class:`~handpin.synthetic.room.RoomClutter`: objects in the six marker
colours and darker room versions of them, smaller than, like and larger than
a marker, marker-sized balls near the hand, specks, a ball crossing the view),
also with both cameras' auto exposure and white balance wandering
(:class:`~handpin.synthetic.camera_effects.AutoAdjust`, gain +-25 %, balance +-12 %);
a mirrored hand (a left hand rendered, the right-hand model tracked) and
swapped cameras, which must not register; and data the scene was not tuned on
(another hand length, another seed family, random joint trajectories instead
of natural motions; clean and in a room); and the hand over real photographs (scikit-image's ``PHOTOS``,
through MJPG at quality 85 and a wide lens's vignetting; none without scikit-image). Each runs through handpin's
pipeline (adaptive colours, the default), handpin's with the fixed default
colour table, and the 2004 paper's (``TrackerConfig.paper()``), on the same
frames.

Per run: markers triangulated per frame during the neutral hold; frames until
registered (from the first frame, where the hold starts); keypoint and tip
error over the registered frames; frames in which a wrong blob was used as a
marker; for markers truly hidden in a camera while a marker-sized look-alike
of their colour is in its view, the share of those views reported missing;
detection (with assignment and triangulation) ms per stereo pair; and the
tracker's registration message.

Which blobs count as used and as wrong: :mod:`benchmarks.wrong_blobs`.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from benchmarks.wrong_blobs import UsedBlobs, used_blobs, wrong_blobs
from handpin.cli import positive_float, seed_int

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.synthetic.evaluation import Accuracy, TrackedFrames
    from handpin.synthetic.scenarios import Scenario
    from handpin.synthetic.scene import FrameTruth
    from handpin.tracker import TrackerConfig
    from handpin.types import FloatArray
    from handpin.vision.colors import Colors

FPS = 30.0
DRIFT_SCENARIO = "room, auto exposure + white balance"
NO_OBJECT = "no object"  # a wrong centroid on no room object of the marker's colour
UNSEEN_HAND_LENGTH = 0.17  # [m] a hand the defaults were not chosen on
UNSEEN_SEED_OFFSET = 1000  # the unseen scenario's seeds: another family than the tuning seeds
DETECTION_STAGES = ("detect", "assign", "triangulate")  # summed per frame where the tracker reports them
CAMERAS = ("L", "R")
# scikit-image's photographs behind the hand (the validation's motorcycle stays out): a colourful portrait with red,
# blue and yellow, and a cup on a wooden table (warm, skin-like browns)
PHOTOS = ("astronaut", "coffee")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py clutter``."""
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=12.0,
        help="length of each sequence [s] at 30 fps, neutral hold included; at least 6.8 (default 12)",
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the scenes and motions (default 0)")


def _tracked_frames() -> TrackedFrames:
    from handpin.synthetic.evaluation import TrackedFrames  # lazily: --help need not load the model

    return TrackedFrames()


@dataclass
class Run:
    """What one pipeline did over one scenario (filled frame by frame)."""

    scenario: str
    pipeline: str
    frames: int = 0
    tracked: TrackedFrames = field(default_factory=_tracked_frames)  # the registered frames
    wrong_frames: int = 0
    object_frames: int = 0  # frames in which a wrong blob was a room object (not the marker's own, off-centre)
    wrong_by: dict[str, dict[str, int]] = field(default_factory=dict)  # "thumb L" -> what it was -> frames
    hidden_views: int = 0  # (frame, camera, marker): truly hidden with a marker-sized look-alike in view
    hidden_missing: int = 0  # of those, reported missing
    detect_ms: list[float] = field(default_factory=list)
    hold_markers: list[int] = field(default_factory=list)  # markers triangulated in each frame of the neutral hold
    message: str = ""
    accuracy: Accuracy | None = None

    @property
    def registered_at(self) -> int | None:
        """Index of the first frame at which the tracker was registered (None: never)."""
        return self.tracked.registered_at


def _what_was_used(truth: FrameTruth, marker: int, camera: str, uv: FloatArray) -> str:
    """Which room object of the marker's colour a wrong centroid lies on ("wall large", "near marker", ...)."""
    c = truth.clutter
    if c is None:
        return NO_OBJECT
    centers, radii = (c.uv_left, c.radius_left) if camera == "left" else (c.uv_right, c.radius_right)
    near = np.linalg.norm(np.nan_to_num(centers - uv, nan=1e9), axis=1) <= radii + 2.0
    hits = np.flatnonzero(near & (c.markers == marker))
    if not len(hits):
        return NO_OBJECT
    obj = c.objects[int(hits[np.argmin(radii[hits])])]
    return f"{obj.place} {obj.size} {obj.kind}"


def score_frame(run: Run, truth: FrameTruth, used: UsedBlobs, names: tuple[str, ...]) -> None:
    """Count a frame's wrong blobs (:func:`wrong_blobs`) and hidden-with-look-alike views into ``run``."""
    wrong_here = on_object = False
    per_camera = (
        (truth.uv_left, truth.visible_uv_left, truth.coverage_left, truth.radius_left, "left"),
        (truth.uv_right, truth.visible_uv_right, truth.coverage_right, truth.radius_right, "right"),
    )
    for c, (true_uv, visible_uv, coverage, radius, camera) in enumerate(per_camera):
        uv = used.uv[c]
        r = np.full(len(uv), 5.0) if radius is None else np.asarray(radius, float)
        seen_uv = true_uv if visible_uv is None else visible_uv
        for k, why in enumerate(wrong_blobs(uv, used.area[c], true_uv, seen_uv, coverage, r)):
            if why is None:
                continue
            counts = run.wrong_by.setdefault(f"{names[k]} {CAMERAS[c]}", {})
            what = _what_was_used(truth, k, camera, uv[k])
            counts[f"{what} ({why})"] = counts.get(f"{what} ({why})", 0) + 1
            on_object |= what != NO_OBJECT
            wrong_here = True
        if truth.clutter is not None:
            for hidden in np.flatnonzero(coverage <= 0.0).tolist():
                if len(truth.clutter.lookalikes(hidden, camera)):
                    run.hidden_views += 1
                    run.hidden_missing += int(not np.isfinite(uv[hidden]).all())
    run.wrong_frames += int(wrong_here)
    run.object_frames += int(on_object)


def pipelines() -> dict[str, tuple[TrackerConfig, Callable[[], Colors]]]:
    """The pipelines of the table: name -> (tracker configuration, a fresh colour model)."""
    from handpin.tracker import TrackerConfig
    from handpin.vision.colors import default_colors
    from handpin.vision.lut import ColorLUT

    return {
        "handpin": (TrackerConfig(), default_colors),
        "handpin, fixed colours": (TrackerConfig(), ColorLUT.default),
        "paper": (TrackerConfig.paper(), ColorLUT.default),
    }


def run_scenario(scenario: Scenario, configs: dict[str, tuple[TrackerConfig, Callable[[], Colors]]]) -> list[Run]:
    """Play a scenario once, every pipeline stepping on the same frames; returns one :class:`Run` each."""
    from handpin.io.capture import StereoFrame
    from handpin.tracker import Tracker

    hand = scenario.tracked_hand
    runs, trackers, logs = [], [], []
    for name, (config, colors) in configs.items():
        messages: list[str] = []
        tracker = Tracker(hand, scenario.scene.rig, colors(), None, config, log=messages.append)
        runs.append(Run(scenario.name, name))
        trackers.append(tracker)
        logs.append(messages)
    for index, t, left, right, truth in scenario.frames():
        frame = StereoFrame(index, t, left, right)
        for run, tracker in zip(runs, trackers, strict=True):
            record = tracker.step(frame)
            run.frames += 1
            run.detect_ms.append(sum(record.ms.get(s, 0.0) for s in DETECTION_STAGES))
            score_frame(run, truth, used_blobs(tracker.stats), hand.marker_names)
            if not np.any(truth.q):  # the neutral hold
                run.hold_markers.append(int(np.count_nonzero(tracker.stats.triangulated)))
            if tracker.registered:
                run.tracked.add(index, tracker.q, truth.q, truth.keypoints, record.marker_error)
    truth_hand = scenario.scene.hand
    for run, tracker, messages in zip(runs, trackers, logs, strict=True):
        run.accuracy = run.tracked.accuracy(truth_hand)
        problem = getattr(tracker, "registration_problem", None)
        registration_lines = [m for m in messages if "regist" in m and not m.startswith("registering:")]
        run.message = str(problem) if problem else (registration_lines[-1] if registration_lines else "")
    return runs


def build_scenarios(hand: HandModel, seconds: float, seed: int) -> list[Scenario]:
    """The scenarios of the table, in its order."""
    from handpin.model import load_hand
    from handpin.synthetic import SyntheticScene, demo_sequence
    from handpin.synthetic.camera_effects import AutoAdjust, CameraEffects
    from handpin.synthetic.motions import random_sequence
    from handpin.synthetic.room import RoomClutter
    from handpin.synthetic.scenarios import Scenario, mirrored_hand

    q = demo_sequence(hand, seconds, FPS, seed=seed)  # starts with the neutral hold
    left = mirrored_hand(hand)
    other = load_hand(hand_length=UNSEEN_HAND_LENGTH)
    unseen_seed = seed + UNSEEN_SEED_OFFSET
    q_other = random_sequence(other, seconds, FPS, rng=unseen_seed)
    return [
        Scenario("clean", SyntheticScene(hand, seed=seed), q, fps=FPS),
        Scenario("room", SyntheticScene(hand, seed=seed, room=RoomClutter()), q, fps=FPS),
        Scenario(
            DRIFT_SCENARIO,
            SyntheticScene(hand, seed=seed, room=RoomClutter(), effects=CameraEffects(drift=AutoAdjust())),
            q,
            fps=FPS,
        ),
        Scenario(
            "mirrored hand",
            SyntheticScene(left, seed=seed),
            demo_sequence(left, seconds, FPS, seed=seed),
            hand=hand,
            fps=FPS,
        ),
        Scenario("swapped cameras", SyntheticScene(hand, seed=seed), q, swap=True, fps=FPS),
        Scenario("unseen, clean", SyntheticScene(other, seed=unseen_seed), q_other, hand=hand, fps=FPS),
        Scenario(
            "unseen, room", SyntheticScene(other, seed=unseen_seed, room=RoomClutter()), q_other, hand=hand, fps=FPS
        ),
        *_photo_scenarios(hand, q, seed),
    ]


def _photo_scenarios(hand: HandModel, q: FloatArray, seed: int) -> list[Scenario]:
    """The hand over scikit-image's photographs (``PHOTOS``), sent as MJPG through a wide lens; none without it."""
    from handpin.synthetic import SyntheticScene
    from handpin.synthetic.camera_effects import CameraEffects
    from handpin.synthetic.images import sample_photo
    from handpin.synthetic.scenarios import Scenario

    try:
        photos = [(name, sample_photo(name)) for name in PHOTOS]
    except ImportError:
        return []
    effects = CameraEffects(jpeg_quality=85, vignetting=0.3)
    return [
        Scenario(f"photo: {name}", SyntheticScene(hand, seed=seed, backdrop=photo, effects=effects), q, fps=FPS)
        for name, photo in photos
    ]


def _cell(value: float, digits: int = 1) -> str:
    return "—" if not np.isfinite(value) else f"{value:.{digits}f}"


def format_table(runs: list[Run]) -> str:
    """A Markdown table, one row per scenario and pipeline."""
    lines = [
        "| scene | pipeline | 3-D markers in the hold | registered after | keypoint mm | tip mm | "
        "wrong-blob frames | hidden with look-alike: missing | detect+assign ms | registration |",
        "|" + "---|" * 10,
    ]
    for r in runs:
        registered = (
            "never"
            if r.registered_at is None
            else f"{r.registered_at + 1} frames ({(r.registered_at + 1) / FPS:.2f} s)"
        )
        acc = r.accuracy
        keypoint, tip = (float("nan"), float("nan")) if acc is None else (acc.keypoint_mm, acc.tip_mm)
        hidden = (
            "—" if r.hidden_views == 0 else f"{100.0 * r.hidden_missing / r.hidden_views:.0f} % of {r.hidden_views}"
        )
        message = r.message.replace("|", "/")
        hold = "—" if not r.hold_markers else f"{np.mean(r.hold_markers):.1f} / 6"
        lines.append(
            f"| {r.scenario} | {r.pipeline} | {hold} | {registered} | {_cell(keypoint)} | {_cell(tip)} | "
            f"{r.wrong_frames} / {r.frames} | {hidden} | {np.median(r.detect_ms):.2f} | {message} |"
        )
    return "\n".join(lines)


def _wrong_details(runs: list[Run]) -> list[str]:
    """Per run: frames with a wrong blob per marker and camera, and the room objects those blobs were."""
    lines = []
    for r in runs:
        if r.wrong_by:
            worst = sorted(r.wrong_by.items(), key=lambda kv: -sum(kv[1].values()))
            parts = []
            for key, what in worst:
                objects = ", ".join(f"{name} {n}" for name, n in sorted(what.items(), key=lambda kv: -kv[1]))
                parts.append(f"{key} {sum(what.values())} ({objects})")
            lines.append(f"- {r.scenario} / {r.pipeline}: " + "; ".join(parts))
    return lines


def _goals(runs: list[Run]) -> list[str]:
    """One line per goal of the issue, from the handpin rows."""
    rows = {(r.scenario, r.pipeline): r for r in runs}
    ours = "handpin"
    clean, room = rows.get(("clean", ours)), rows.get(("room", ours))
    lines = []
    if clean is not None and room is not None:
        within = room.registered_at is not None and room.registered_at + 1 <= FPS
        lines.append(f"- room registered within 1 s of the hold's start: {'yes' if within else 'no'}")
        if clean.accuracy is not None and room.accuracy is not None:
            dk = 100.0 * (room.accuracy.keypoint_mm / clean.accuracy.keypoint_mm - 1.0)
            dt = 100.0 * (room.accuracy.tip_mm / clean.accuracy.tip_mm - 1.0)
            lines.append(f"- room vs clean error: keypoints {dk:+.0f} %, tips {dt:+.0f} % (goal: within 10 %)")
        lines.append(
            f"- room, wrong-blob frames: {room.wrong_frames} (goal 0); hidden markers with a look-alike "
            f"in view reported missing: "
            + (
                "no such views"
                if room.hidden_views == 0
                else f"{100.0 * room.hidden_missing / room.hidden_views:.0f} % (goal 100 %)"
            )
        )
        lines.append(
            f"- detection + assignment: {np.median(room.detect_ms):.2f} ms per stereo pair in the room, "
            f"{np.median(clean.detect_ms):.2f} ms clean (goal <= 1.5 ms)"
        )
    drift = rows.get((DRIFT_SCENARIO, ours))
    if drift is not None and room is not None:
        registered = "never" if drift.registered_at is None else str(drift.registered_at + 1)
        steady = "never" if room.registered_at is None else str(room.registered_at + 1)
        line = (
            f"- {DRIFT_SCENARIO} (issue 12): frames with a marker taken from another object "
            f"{drift.object_frames} (steady light {room.object_frames}; goal: none the drift adds), "
            f"wrong-blob frames in all {drift.wrong_frames} (steady {room.wrong_frames}), registered after "
            f"{registered} frames (steady {steady})"
        )
        if drift.accuracy is not None and room.accuracy is not None:
            line += f", keypoints {100.0 * (drift.accuracy.keypoint_mm / room.accuracy.keypoint_mm - 1.0):+.0f} %"
        lines.append(line)
    for name in ("mirrored hand", "swapped cameras"):
        r = rows.get((name, ours))
        if r is not None:
            verdict = "not registered" if r.registered_at is None else "REGISTERED (wrong joint angles written)"
            lines.append(f"- {name}: {verdict}; message: {r.message or '(none)'}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Render every scenario once, run every pipeline on its frames, print the table."""
    from handpin.model import load_hand

    hand = load_hand()
    configs = pipelines()
    start = time.perf_counter()
    scenarios = build_scenarios(hand, args.seconds, args.seed)
    runs: list[Run] = []
    for scenario in scenarios:
        print(f"{scenario.name}: {len(scenario.q)} frames ...", flush=True)
        runs.extend(run_scenario(scenario, configs))
    print(
        f"clutter: {args.seconds:g} s per scenario at {FPS:g} fps (seed {args.seed}), 640x480 stereo pairs; "
        f"the tracker registers itself from the neutral hold at the start; "
        f"{time.perf_counter() - start:.0f} s in all"
    )
    print(
        f"unseen: a {UNSEEN_HAND_LENGTH:.2f} m hand (the tracker has the default {hand.hand_length:.2f} m model), "
        f"seed {args.seed + UNSEEN_SEED_OFFSET}, random joint trajectories (motions.random_sequence) instead "
        f"of the natural motions"
    )
    print(format_table(runs))
    print(
        "3-D markers in the hold: mean markers triangulated per frame while the hand holds the neutral pose. "
        "registered after: frames from the first (the hold starts there). keypoint, tip: mean error over the "
        "registered frames. wrong-blob frames: frames where a blob that is not the marker (ground truth) went "
        "into a triangulated marker. hidden with look-alike: views of a truly hidden marker while a "
        "marker-sized object of its colour is in sight, and the share of them reported missing. "
        "detect+assign: median ms per stereo pair of detection, assignment and triangulation."
    )
    details = _wrong_details(runs)
    if details:
        print("wrong blobs per marker and camera (frames):")
        print("\n".join(details))
    print("goals (handpin):")
    print("\n".join(_goals(runs)))
    return 0
