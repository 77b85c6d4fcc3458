"""``benchmark.py vision``: marker detection per stereo pair, the paper's way vs ours.

A seeded 2-D stereo scene (:mod:`handpin.synthetic.images`): a skin-coloured hand
with the six markers moves over clutter in near-marker colours, with sensor noise,
markers now and then hidden or half covered. Per pair it times the paper's method
(the full 256^3 table per pixel in numpy, ``ColorLUT.label_reference`` +
``find_markers``), ``ColorLUT.detect`` (the same labels by ``calcBackProject``)
and ``MarkerDetector`` (windows around the last blobs, whole-frame search only when
needed), and compares their centroids with the paper's method and the drawn centres.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np

from handpin.cli import int_at_least, positive_float, seed_int
from handpin.synthetic import images
from handpin.vision.blobs import find_markers
from handpin.vision.lut import ColorLUT
from handpin.vision.markers import REFRESH_EVERY, MarkerDetector

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image, IntArray
    from handpin.vision.blobs import Detection

    Detect = Callable[[Image], Detection]

SIZE = (640, 480)  # (width, height) px
# Hand-local marker positions [px at scale 1]: wrist at the origin, fingers toward -y.
_TIPS = np.array([(-78.0, -85.0), (-38.0, -170.0), (0.0, -182.0), (34.0, -168.0), (64.0, -135.0)])
_RADII = np.array([9.0, 7.0, 7.0, 7.0, 7.0, 6.5])  # marker radius [px at scale 1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py vision``."""
    parser.add_argument(
        "--frames",
        type=int_at_least(2, "whole number of frames"),
        default=300,
        help="stereo pairs to time (default 300)",
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="scene seed (default 0)")
    parser.add_argument("--noise", type=positive_float, default=2.5, help="sensor noise sigma [levels] (default 2.5)")
    parser.add_argument(
        "--occlusion",
        type=positive_float,
        default=0.02,
        help="per frame, camera and marker: chance that an occlusion of 1-8 frames starts (default 0.02)",
    )


class _Occluder:
    """Per camera and marker: now and then hidden or half covered for 1..8 frames."""

    def __init__(self, rng: np.random.Generator, rate: float = 0.02) -> None:
        self.rng, self.rate = rng, rate
        self.left = np.zeros(6, int)  # frames the current occlusion lasts
        self.kind = np.zeros(6, int)  # 1 hidden, 2 half covered

    def step(self) -> IntArray:
        """(6,) this frame's state of each marker: 0 in view, 1 hidden, 2 half covered."""
        start = (self.left == 0) & (self.rng.random(6) < self.rate)
        self.left[start] = self.rng.integers(1, 9, int(start.sum()))
        self.kind[start] = self.rng.integers(1, 3, int(start.sum()))
        state = np.where(self.left > 0, self.kind, 0)
        self.left = np.maximum(self.left - 1, 0)
        return state


def _hand_pose(t: int, camera: int) -> tuple[FloatArray, float]:
    """(6, 2) marker centres [px] and scale of the hand at frame ``t`` in one camera."""
    scale = 1.0 + 0.12 * np.sin(0.031 * t)
    center = np.array([320 + 70 * np.sin(0.023 * t) - 30 * camera * scale, 330 + 30 * np.sin(0.037 * t + 1)])
    angle = 0.35 * np.sin(0.019 * t + 0.5) + 0.05 * camera
    flex = 0.65 + 0.35 * np.abs(np.sin(0.09 * t + np.arange(5)))  # 1 = straight finger
    tips = _TIPS * flex[:, None] * scale
    c, s = np.cos(angle), np.sin(angle)
    tips = tips @ np.array([[c, s], [-s, c]])
    return np.vstack([center, center + tips]), scale


def scene(
    n_frames: int, seed: int, noise: float, occlusion: float = 0.02
) -> Iterator[tuple[Image, Image, FloatArray, IntArray]]:
    """Yield ``(left, right, centres (2, 6, 2) [px], state (2, 6))`` for ``n_frames`` stereo pairs.

    state: 0 = marker in full view, 1 = hidden, 2 = half covered by skin.
    """
    rng = np.random.default_rng(seed)
    backgrounds = [images.cluttered_background(rng, SIZE) for _ in range(2)]
    occluders = [_Occluder(rng, occlusion), _Occluder(rng, occlusion)]
    for t in range(n_frames):
        views: list[Image] = []
        truth: list[FloatArray] = []
        states: list[IntArray] = []
        for cam in range(2):
            centers, scale = _hand_pose(t, cam)
            image = backgrounds[cam].copy()
            images.draw_hand(image, centers[0], centers[1:], finger_radius_px=8 * scale)
            state = occluders[cam].step()
            for k in np.flatnonzero(state != 1):
                radius = _RADII[k] * scale
                images.draw_sphere(image, centers[k], radius, images.MARKER_BGR[k])
                if state[k] == 2:
                    images.draw_sphere(image, centers[k] + (0.0, 0.6 * radius), 0.8 * radius, images.SKIN_BGR)
            views.append(images.add_sensor_noise(image, rng, noise))
            truth.append(centers)
            states.append(state)
        yield views[0], views[1], np.array(truth), np.array(states)


PAPER = "full table, numpy lookup (paper)"


def _methods(lut: ColorLUT) -> dict[str, tuple[Detect, Detect]]:
    """Name -> (left detector, right detector), each image -> Detection."""

    def paper(image: Image) -> Detection:
        return find_markers(lut.label_reference(image))

    return {
        PAPER: (paper, paper),
        "ColorLUT.detect (calcBackProject 64^3)": (lut.detect_full, lut.detect_full),
        "MarkerDetector (windows + search)": (
            MarkerDetector(lut).detect_full,
            MarkerDetector(lut, refresh_offset=REFRESH_EVERY // 2).detect_full,
        ),
    }


def _row(
    name: str,
    times: FloatArray,
    centroids: FloatArray,
    reference: FloatArray,
    truth: FloatArray,
    states: IntArray,
    base_ms: float,
) -> str:
    """One table row; arrays are (frames, 2 cameras, 6 markers, ...)."""
    seen, ref_seen = np.isfinite(centroids[..., 0]), np.isfinite(reference[..., 0])
    both = seen & ref_seen
    gap = np.abs(centroids - reference).max(axis=-1)
    agree = np.where(both, gap < 1e-6, seen == ref_seen)
    max_gap = float(gap[both].max()) if both.any() else float("nan")
    err = np.linalg.norm(centroids - truth, axis=-1)[seen & (states == 0)]
    median = float(np.median(times))
    return (
        f"{name:40s} {median:9.2f} {np.percentile(times, 95):7.2f} {base_ms / median:7.1f}x "
        f"{100 * agree.mean():5.1f}% {max_gap:10.1e} {100 * seen[states != 1].mean():7.1f}% "
        f"{int((seen & (states == 1)).sum()):5d} {np.median(err):6.3f}"
    )


def run(args: argparse.Namespace) -> int:
    """Time every detection method on the same stereo pairs; print the table."""
    methods = _methods(ColorLUT.default())
    ms: dict[str, list[float]] = {name: [] for name in methods}
    found: dict[str, list[FloatArray]] = {name: [] for name in methods}
    truth_rows: list[FloatArray] = []
    state_rows: list[IntArray] = []
    for left, right, centers, state in scene(args.frames, args.seed, args.noise, args.occlusion):
        truth_rows.append(centers)
        state_rows.append(state)
        for name, (detect_left, detect_right) in methods.items():
            start = time.perf_counter()
            pair = detect_left(left), detect_right(right)
            ms[name].append(1e3 * (time.perf_counter() - start))
            found[name].append(np.stack([d.centroids for d in pair]))
    truth, states = np.array(truth_rows), np.array(state_rows)  # (frames, 2, 6, 2), (frames, 2, 6)
    reference = np.array(found[PAPER])
    print(
        f"vision: {args.frames} stereo pairs of {SIZE[0]}x{SIZE[1]} (seed {args.seed}, noise sigma {args.noise:g}),"
        f" six markers each; marker views hidden {100 * (states == 1).mean():.1f} %, "
        f"half covered {100 * (states == 2).mean():.1f} %"
    )
    print(
        f"{'method':40s} {'median ms':>9s} {'p95 ms':>7s} {'speed-up':>8s} {'agree':>6s} {'max |d| px':>10s} "
        f"{'detected':>8s} {'false':>5s} {'err px':>6s}"
    )
    base_ms = float(np.median(ms[PAPER]))
    for name in methods:
        print(_row(name, np.array(ms[name]), np.array(found[name]), reference, truth, states, base_ms))
    print(
        "ms: wall time per stereo pair (both images). agree: marker views where the result is the paper "
        "method's (same centroid to 1e-6 px, or both not seen). max |d|: largest centroid difference to it "
        "where both see the marker. detected: share of the marker views in sight (half-covered ones "
        "included). false: found while hidden. err: median distance to the drawn centre, markers in full view."
    )
    return 0
