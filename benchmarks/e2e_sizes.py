"""``benchmark.py e2e --sizes``: the tracker at several camera sizes of one field of view, with the MJPG decode.

The demo scene is rendered at each size through the same virtual rig (``rig_for_hand`` with that
``image_size``: the same field of view, so a marker is proportionally more pixels across). Per size, in
alternating rounds: the registered frames' median per-stage ms (``ms.total``, decoding excluded), the
search frames' (the tracker reset before every frame: no window, the whole image searched), and decoding the
frame's two images as MJPG at quality 85 (``cv2.imencode`` then ``cv2.imdecode``, one thread). The paper's
pipeline runs at 640x480 in the same rounds, for the default pipeline's fps ratio.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.synthetic.scene import SyntheticScene
    from handpin.tracker import TrackerConfig
    from handpin.types import Image

JPEG_QUALITY = 85
CAMERA_FPS = 30.0


def image_sizes(text: str) -> list[tuple[int, int]]:
    """``"640x480,1920x1080"`` -> [(640, 480), (1920, 1080)] (an argparse type: a bad one is a usage error)."""
    sizes = []
    for part in text.split(","):
        w, sep, h = part.strip().lower().partition("x")
        if not (sep and w.isdigit() and h.isdigit() and int(w) >= 64 and int(h) >= 48):
            raise argparse.ArgumentTypeError(f"image sizes are WxH,... with W >= 64, H >= 48, got {part!r}")
        sizes.append((int(w), int(h)))
    return sizes


def _scene(hand: HandModel, size: tuple[int, int], seconds: float, seed: int) -> tuple[Any, list[tuple[Image, Image]]]:
    from handpin.synthetic import SyntheticScene, demo_sequence
    from handpin.synthetic.rig import rig_for_hand

    rig, cMm = rig_for_hand(hand, image_size=size)
    scene = SyntheticScene(hand, rig=rig, cMm=cMm, seed=seed)
    q_true = demo_sequence(hand, seconds, 30.0, seed=seed, neutral_hold=0.0)
    return scene, [(left, right) for _, _, left, right, _ in scene.frames(q_true)]


def _tracker_ms(
    hand: HandModel, scene: SyntheticScene, pairs: list[tuple[Image, Image]], config: TrackerConfig, search: bool
) -> dict[str, float]:
    """Median per-stage ms and the fps of one pass; ``search``: the tracker reset before each frame."""
    from handpin.io.capture import StereoFrame
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    tracker = Tracker(hand, scene.rig, load_colors(fixed=not config.fast_detection), scene.true_registration(), config)
    records = []
    start = time.perf_counter()
    for i, (left, right) in enumerate(pairs):
        if search:
            tracker.reset()
        records.append(tracker.step(StereoFrame(i, i / 30.0, left, right)))
    elapsed = time.perf_counter() - start
    stages = ("detect", "triangulate", "ik", "total")
    out = {s: float(np.median([r.ms[s] for r in records if r.registered])) for s in stages}
    out["fps"] = len(pairs) / elapsed
    return out


def _decode_ms(pairs: list[tuple[Image, Image]]) -> float:
    """Median ms to decode one frame's two images from MJPG at ``JPEG_QUALITY``."""
    coded = [
        [cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1] for image in pair]
        for pair in pairs[:: max(1, len(pairs) // 30)]
    ]
    times = []
    for pair in coded:
        t0 = time.perf_counter()
        for data in pair:
            cv2.imdecode(data, cv2.IMREAD_COLOR)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def _median(values: list[float]) -> float:
    return float(np.median(values))


def run_sizes(args: argparse.Namespace) -> int:
    """Render each size, time the tracker (registered, search), the decode and the paper's pipeline; print."""
    from handpin.model import load_hand
    from handpin.tracker import TrackerConfig

    hand = load_hand()
    sizes = args.sizes
    scenes = {}
    for size in sizes:
        print(f"rendering {args.seconds:g} s at {size[0]}x{size[1]} (seed {args.seed}) ...", flush=True)
        scenes[size] = _scene(hand, size, args.seconds, args.seed)
    vga = (640, 480)
    paper_scene = scenes[vga] if vga in scenes else _scene(hand, vga, args.seconds, args.seed)
    rounds: dict[Any, list[dict[str, float]]] = {key: [] for key in [*sizes, "paper"]}
    for _ in range(args.repeat):  # the sizes take turns, so a busy spell of the machine hits them alike
        for size in sizes:
            scene, pairs = scenes[size]
            row = _tracker_ms(hand, scene, pairs, TrackerConfig(), search=False)
            row["search"] = _tracker_ms(hand, scene, pairs, TrackerConfig(), search=True)["total"]
            row["decode"] = _decode_ms(pairs)
            rounds[size].append(row)
        rounds["paper"].append(_tracker_ms(hand, paper_scene[0], paper_scene[1], TrackerConfig.paper(), False))
    print(format_sizes({key: {k: _median([r[k] for r in rs]) for k in rs[0]} for key, rs in rounds.items()}, sizes))
    return 0


def format_sizes(rows: dict[Any, dict[str, float]], sizes: list[tuple[int, int]]) -> str:
    """The table, one row per size and the paper's, then the ratios and the 30 fps budget of two cameras."""
    base = rows.get(sizes[0], {}).get("total", float("nan"))
    lines = [
        "| pipeline | size | fps | detect ms | triangulate ms | ik ms | ms.total registered | x first size | "
        "ms.total search | MJPG decode ms (2 images) | decode + track ms | spare at 30 fps ms |",
        "|" + "---|" * 12,
    ]
    for size in sizes:
        r = rows[size]
        busy = r["decode"] + r["total"]
        lines.append(
            f"| handpin | {size[0]}x{size[1]} | {r['fps']:.0f} | {r['detect']:.2f} | {r['triangulate']:.2f} | "
            f"{r['ik']:.2f} | {r['total']:.2f} | x{r['total'] / base:.2f} | {r['search']:.2f} | "
            f"{r['decode']:.2f} | {busy:.2f} | {1e3 / CAMERA_FPS - busy:.2f} |"
        )
    p = rows["paper"]
    lines.append(
        f"| paper | 640x480 | {p['fps']:.0f} | {p['detect']:.2f} | {p['triangulate']:.2f} | {p['ik']:.2f} | "
        f"{p['total']:.2f} | | | | | |"
    )
    if (640, 480) in rows:
        lines.append(f"\ndefault pipeline at 640x480: x{rows[(640, 480)]['fps'] / p['fps']:.1f} the paper's fps")
    return "\n".join(lines)
