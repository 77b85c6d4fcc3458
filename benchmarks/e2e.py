"""``benchmark.py e2e``: the whole pipeline, two 640x480 images in memory -> joint angles.

Frames of the synthetic scene are rendered first and kept in memory; then each
pipeline runs over the same frames (nothing but the tracker in the timed loop,
the scene's true registration, so every frame runs the IK), side by side in
alternating rounds: handpin's defaults (as ``track.py``), the 2004 paper's choices
(full-table lookup, previous centroid, plain CCD), and with ``--viewer`` handpin
with the meshcat viewer attached.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from benchmarks.e2e_sizes import image_sizes
from handpin.cli import int_at_least, positive_float, seed_int

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.synthetic.scene import FrameTruth, SyntheticScene
    from handpin.tracker import TrackerConfig
    from handpin.types import Image
    from handpin.viz.viewer import HandViewer

STAGES = ("detect", "triangulate", "ik", "total")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py e2e``."""
    parser.add_argument(
        "--seconds", type=positive_float, default=9.0, help="length of the rendered sequence [s] at 30 fps (default 9)"
    )
    parser.add_argument("--seed", type=seed_int, default=0)
    parser.add_argument(
        "--repeat",
        type=int_at_least(1, "whole number of rounds"),
        default=3,
        help="alternating rounds of every pipeline over the frames (default 3)",
    )
    parser.add_argument(
        "--sizes",
        type=image_sizes,
        metavar="WxH,...",
        help="instead: the tracker at these camera sizes of one field of view, e.g. 640x480,1280x720,1920x1080, "
        "with the MJPG decode and the paper's pipeline at 640x480 (benchmarks/e2e_sizes.py)",
    )
    parser.add_argument(
        "--viewer",
        action="store_true",
        help="also run handpin with the meshcat viewer attached (starts a meshcat server)",
    )


def render_frames(
    hand: HandModel, seconds: float, seed: int
) -> tuple[SyntheticScene, list[tuple[Image, Image]], list[FrameTruth]]:
    """Rendered (left, right) pairs and their ground truth, in memory."""
    from handpin.synthetic import SyntheticScene, demo_sequence

    scene = SyntheticScene(hand, seed=seed)
    q_true = demo_sequence(hand, seconds, 30.0, seed=seed, neutral_hold=0.0)
    pairs: list[tuple[Image, Image]] = []
    truths: list[FrameTruth] = []
    for _, _, left, right, truth in scene.frames(q_true):
        pairs.append((left, right))
        truths.append(truth)
    return scene, pairs, truths


def run_pipeline(
    hand: HandModel,
    scene: SyntheticScene,
    pairs: list[tuple[Image, Image]],
    truths: list[FrameTruth],
    config: TrackerConfig,
    viewer: HandViewer | None = None,
    fixed_colors: bool | None = None,
) -> dict[str, Any]:
    """Time one pass of a pipeline over the frames; returns fps, per-stage medians and accuracy.

    ``fixed_colors``: the fixed default colour table instead of the adaptive colours; None = as
    ``track.py`` runs the pipeline (the table for the paper's, adaptive for handpin's).
    """
    from handpin.io.capture import StereoFrame
    from handpin.synthetic.evaluation import accuracy
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    walls: list[float] = []
    records = []
    q_est = []
    # the colours track.py runs with: adaptive by default, the fixed table for the paper's pipeline
    colors = load_colors(fixed=not config.fast_detection if fixed_colors is None else fixed_colors)
    tracker = Tracker(hand, scene.rig, colors, scene.true_registration(), config)
    frames = [StereoFrame(i, i / 30.0, left, right) for i, (left, right) in enumerate(pairs)]
    start = time.perf_counter()
    for frame in frames:
        t0 = time.perf_counter()
        record = tracker.step(frame)
        if viewer is not None:
            viewer.submit(record.q, record.markers)
        walls.append(time.perf_counter() - t0)
        records.append(record)
        q_est.append(tracker.q)
    elapsed = time.perf_counter() - start
    errors = np.stack([r.marker_error for r in records])
    acc = accuracy(
        hand, np.stack(q_est), np.stack([t.q for t in truths]), np.stack([t.keypoints for t in truths]), errors
    )
    ms = {s: float(np.median([r.ms[s] for r in records])) for s in STAGES}
    walls_ms = np.array(walls) * 1e3
    return {
        "fps": len(pairs) / elapsed,
        "median_ms": float(np.median(walls_ms)),
        "p95_ms": float(np.percentile(walls_ms, 95)),
        "stage_ms": ms,
        "accuracy": acc,
    }


def format_table(rows: dict[str, dict[str, Any]]) -> str:
    """A Markdown table, one row per pipeline."""
    header = (
        "| pipeline | fps | median ms | p95 ms | detect ms | triangulate ms | ik ms | keypoint mm | "
        "tip mm | joint deg |"
    )
    lines = [header, "|" + "---|" * 10]
    for name, r in rows.items():
        s, a = r["stage_ms"], r["accuracy"]
        lines.append(
            f"| {name} | {r['fps']:.0f} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} | {s['detect']:.2f} | "
            f"{s['triangulate']:.2f} | {s['ik']:.2f} | {a.keypoint_mm:.1f} | {a.tip_mm:.1f} | "
            f"{a.joint_deg:.1f} |"
        )
    return "\n".join(lines)


def _median_round(rounds: list[dict[str, Any]]) -> dict[str, Any]:
    """The round with the median fps (its other figures come with it)."""
    return sorted(rounds, key=lambda r: r["fps"])[len(rounds) // 2]


def run(args: argparse.Namespace) -> int:
    """Render the frames, then time every pipeline over them in alternating rounds; print the table."""
    if args.sizes:
        from benchmarks.e2e_sizes import run_sizes

        return run_sizes(args)
    from handpin.model import load_hand
    from handpin.tracker import TrackerConfig

    hand = load_hand()
    print(f"rendering {args.seconds:g} s of the synthetic scene (seed {args.seed}) ...", flush=True)
    scene, pairs, truths = render_frames(hand, args.seconds, args.seed)
    names = {
        "ours": "handpin",
        "fixed": "handpin, fixed colour table (--fixed-colors)",
        "paper": "paper (full table, previous centroid, plain CCD)",
        "viewer": "handpin + meshcat viewer",
    }
    configs = {
        "ours": (TrackerConfig(), None),
        "fixed": (TrackerConfig(), True),
        "paper": (TrackerConfig.paper(), None),
    }
    rounds: dict[str, list[dict[str, Any]]] = {key: [] for key in names}
    viewer = None
    with contextlib.ExitStack() as stack:
        if args.viewer:
            from handpin.viz.viewer import HandViewer

            viewer = stack.enter_context(HandViewer(hand))
            viewer.start()
            viewer.show(hand.neutral())  # the drawing process is up and has drawn once
            time.sleep(1.0)  # and has settled: its start-up is not the tracker's cost
        # the pipelines take turns, round after round, so a busy spell of the machine
        # hits them alike; each figure is the median round's
        for _ in range(args.repeat):
            for key, (config, fixed_table) in configs.items():
                rounds[key].append(run_pipeline(hand, scene, pairs, truths, config, fixed_colors=fixed_table))
            if viewer is not None:
                rounds["viewer"].append(run_pipeline(hand, scene, pairs, truths, configs["ours"][0], viewer=viewer))
    rows = {names[key]: _median_round(r) for key, r in rounds.items() if r}
    print(
        f"{len(pairs)} stereo frames of 640x480, 2 images each, 6 markers; fps = frames / wall time; "
        f"median of {args.repeat} alternating rounds"
    )
    print(format_table(rows))
    ours, paper, fixed = rows[names["ours"]], rows[names["paper"]], rows[names["fixed"]]
    extra_ms = ours["stage_ms"]["detect"] - fixed["stage_ms"]["detect"]
    print(
        f"speed-up over the paper's pipeline: x{ours['fps'] / paper['fps']:.1f} "
        f"(goal: >= 300 fps; the paper reported 14 fps with display on a Pentium 4); the adaptive colours "
        f"cost {extra_ms:+.2f} ms of detection, fps x{ours['fps'] / fixed['fps']:.2f} of the fixed table's"
    )
    if viewer is not None:
        v = rows[names["viewer"]]
        print(f"with the viewer: {v['fps']:.0f} fps, {100 * (1 - v['fps'] / ours['fps']):+.1f} % slower (goal: < 10 %)")
    return 0
