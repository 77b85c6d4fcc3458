"""Render the synthetic demo scene and report its cost and what it shows; or write a sample recording.

    python scripts/render_scene.py --seconds 10 --seed 0 [--out DIR]
    python scripts/render_scene.py --sample DIR     # a recording folder to try the commands on

Prints the render time per stereo pair (skin, markers, light and noise; not
the colour table), how often each marker is in sight of each camera, and how
far the default colour table's centroids fall from the true marker centres on
fully visible markers. ``--out DIR`` also records the sequence
(:func:`~handpin.synthetic.write_sequence`).

``--sample DIR`` writes a short recording folder instead (``make sample``): a
hand up to 15 % off the default proportions holding still for 1 s (the
tracker registers) and then going through the calibration protocol at twice
its pace, in Motion JPEG as a webcam delivers it, with the rig, for
``track.py --cams DIR`` and ``calibrate.py hand --cams DIR --start 1 --seconds 10``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from handpin.calibration.protocol import FPS, PROTOCOL_SECONDS
from handpin.cli import EXIT_OK, ArgumentParser, parse, positive_float, run, seed_int
from handpin.exceptions import InputError


def build_parser() -> ArgumentParser:
    """The options of ``render_scene.py``."""
    parser = ArgumentParser(prog="render_scene.py", description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=10.0,
        help="sequence length [s]; at least 6.8 (neutral hold + 5 motions)",
    )
    parser.add_argument("--fps", type=positive_float, default=30.0, help="frame rate [Hz]")
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the motions, background, light and noise")
    parser.add_argument("--out", help="also write left.avi, right.avi, timestamps.csv, truth.npz, rig.yaml here")
    parser.add_argument(
        "--sample",
        metavar="DIR",
        help=f"write a recording folder to try track.py and calibrate.py hand on ({SAMPLE_HOLD + SAMPLE_SECONDS:g} s; "
        "--seed chooses the hand)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``scripts/render_scene.py [options]``; returns the exit code."""
    parser = build_parser()
    args = parse(parser, argv)
    if args.sample is not None:
        return run(parser.prog, lambda: _sample(args.sample, args.seed))
    return run(parser.prog, lambda: _report(args))


SAMPLE_SPEED = 2.0  # the sample runs the calibration protocol at twice its default pace
SAMPLE_SECONDS = PROTOCOL_SECONDS / SAMPLE_SPEED
SAMPLE_HOLD = 1.0  # [s] held still first: the tracker's registration needs 20 steady frames (the protocol's own
# neutral phase lets the forearm wander by millimetres)


def _sample(directory: str, seed: int) -> int:
    """``--sample DIR``: the protocol of another hand, recorded as a folder ``--cams DIR`` replays."""
    from handpin.model import load_hand
    from handpin.synthetic import SyntheticScene, write_sequence
    from handpin.synthetic.population import random_shape, range_of_motion

    folder = Path(directory)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise InputError(f"--sample {directory}: give a new or empty folder (it is not overwritten)")
    hand = load_hand(shape=random_shape(seed))
    q, _ = range_of_motion(hand, fps=FPS, rng=seed, speed=SAMPLE_SPEED)
    q = np.concatenate([np.repeat(q[:1], round(SAMPLE_HOLD * FPS), axis=0), q])
    write_sequence(folder, SyntheticScene(hand, seed=seed), q, fps=FPS, codec="MJPG", overwrite=True)
    print(f"wrote {folder}: {len(q)} frames ({len(q) / FPS:g} s), left.avi, right.avi, timestamps.csv, rig.yaml")
    print(f"try:  python scripts/track.py --cams {folder} --out poses.jsonl")
    print(
        f"      python scripts/calibrate.py hand --cams {folder} --start {SAMPLE_HOLD:g} --seconds {SAMPLE_SECONDS:g} "
        "--out my_hand.yaml"
    )
    return EXIT_OK


def _report(args: argparse.Namespace) -> int:
    from handpin.model import load_hand
    from handpin.synthetic import SyntheticScene, demo_sequence, write_sequence
    from handpin.vision.lut import ColorLUT

    hand = load_hand()
    qs = demo_sequence(hand, args.seconds, args.fps, seed=args.seed)
    scene = SyntheticScene(hand, seed=args.seed)
    lut = ColorLUT.default()
    render_s = 0.0
    visible: list[np.ndarray] = []
    errors: list[float] = []
    frames = scene.frames(qs, args.fps)
    while True:
        start = time.perf_counter()
        item = next(frames, None)
        render_s += time.perf_counter() - start
        if item is None:
            break
        _, _, left, right, truth = item
        for image, uv, cover in (
            (left, truth.uv_left, truth.coverage_left),
            (right, truth.uv_right, truth.coverage_right),
        ):
            visible.append(cover >= 0.5)
            error = np.linalg.norm(lut.detect(image) - uv, axis=1)
            errors.extend(error[(cover > 0.99) & np.isfinite(error)])
    n = len(qs)
    seen = np.mean(visible, axis=0)
    print(f"{n} frames ({args.seconds:g} s at {args.fps:g} Hz), seed {args.seed}")
    print(f"render: {1e3 * render_s / n:.2f} ms per stereo pair (640x480, skin, markers, light, noise)")
    print(
        "in sight of a camera: "
        + ", ".join(f"{m} {100 * s:.0f}%" for m, s in zip(hand.marker_names, seen, strict=True))
    )
    if errors:
        px = np.array(errors)
        print(
            f"default colour table on fully visible markers: median {np.median(px):.3f} px, "
            f"95% {np.percentile(px, 95):.3f} px, max {px.max():.3f} px"
        )
    if args.out:
        path = write_sequence(args.out, scene, qs, args.fps)
        print(f"wrote {path.parent}: left.avi, right.avi, timestamps.csv, {path.name}, rig.yaml")
    return EXIT_OK
