"""``scripts/view_model.py``: show the hand model in the browser (meshcat), optionally moving.

    python scripts/view_model.py                          # q = 0 until Ctrl-C; prints the URL
    python scripts/view_model.py --animate --seconds 20   # natural motions with simulated markers
    python scripts/view_model.py --shape my_hand.yaml     # a person's own hand (calibrate.py hand)
    python scripts/view_model.py --screenshot docs/hand_viewer.png    # the README picture
    python scripts/view_model.py --demo --after-frames 330 --screenshot docs/demo_midrun.png
    python scripts/view_model.py --capture http://127.0.0.1:7000/static/ --screenshot shot.png
    python scripts/view_model.py --benchmark 10 --with-browser        # tracker fps with/without viewer

The meshcat server it starts is stopped on exit, Ctrl-C (exit 130) and SIGTERM
(exit 143); ``--viz-url`` draws into a running server instead and leaves it
running. ``--screenshot`` and ``--with-browser`` need Chromium.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from handpin.cli import (
    EXIT_ERROR,
    EXIT_OK,
    ArgumentParser,
    add_hand_size_options,
    parse,
    positive_float,
    positive_int,
    run,
)
from handpin.exceptions import InputError, ViewerError

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import FloatArray
    from handpin.viz.viewer import HandViewer

PROG = "view_model.py"
SUBMIT_HZ = 60.0  # [Hz] how often --animate hands a pose to the viewer (a tracker's rate)
MARKER_NOISE = 0.004  # [m] std of the simulated measurement noise on the markers (shows the residuals)
SCREENSHOT_SEED = 3


def image_size(text: str) -> tuple[int, int]:
    """Argparse type: ``WIDTHxHEIGHT`` in pixels."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels like 1200x800, got {text!r}") from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise argparse.ArgumentTypeError(f"width and height must be 16..8192 pixels, got {text!r}")
    return width, height


def _add_model_options(p: ArgumentParser) -> None:
    """``--shape``, ``--hand-length``, ``--side``: the model to show."""
    p.add_argument(
        "--shape", type=Path, metavar="YAML", help="show this person's hand shape (calibrate.py hand, HandShape.save)"
    )
    add_hand_size_options(p)


def build_parser() -> ArgumentParser:
    """The options of ``view_model.py``."""
    p = ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    _add_model_options(p)
    p.add_argument(
        "--viz-url",
        metavar="URL",
        help="draw into the meshcat server at this ZMQ URL (e.g. tcp://127.0.0.1:6000) instead of starting one",
    )
    p.add_argument("--rate", type=positive_float, default=30.0, help="viewer draws per second (default 30)")
    p.add_argument("--animate", action="store_true", help="play natural hand motions with simulated measured markers")
    p.add_argument("--seconds", type=positive_float, help="stop after this long (default: until Ctrl-C)")
    p.add_argument(
        "--screenshot", metavar="PNG", type=Path, help="write a screenshot of the viewer to this file and exit"
    )
    p.add_argument("--size", type=image_size, default=(1200, 800), help="screenshot size (default 1200x800)")
    p.add_argument(
        "--capture",
        metavar="WEB_URL",
        help="with --screenshot: capture this already running viewer page (e.g. the demo's) instead",
    )
    p.add_argument(
        "--demo", action="store_true", help="with --screenshot: run `track.py --demo` and capture its viewer mid-run"
    )
    p.add_argument(
        "--after-frames",
        type=positive_int,
        default=1,
        metavar="N",
        help="with --capture or --demo: wait until the viewer has shown N poses (default 1)",
    )
    p.add_argument(
        "--benchmark",
        metavar="SECONDS",
        type=positive_float,
        help="measure a stand-in tracking loop's fps with and without the viewer, then exit",
    )
    p.add_argument(
        "--rounds",
        type=positive_int,
        default=10,
        metavar="N",
        help="with --benchmark: alternating (without, with) rounds to take the median over (default 10)",
    )
    p.add_argument(
        "--with-browser",
        action="store_true",
        help="with --benchmark: keep a headless Chromium on the viewer page while measuring",
    )
    return p


def _check(args: argparse.Namespace) -> None:
    if (args.capture or args.demo) and not args.screenshot:
        raise InputError("--capture and --demo need --screenshot PNG (where to write the picture)")
    if args.capture and args.demo:
        raise InputError("give --capture WEB_URL or --demo, not both")
    if args.capture and args.viz_url:
        raise InputError("--capture takes the page's web URL; --viz-url is not used with it")
    if args.with_browser and args.benchmark is None:
        raise InputError("--with-browser only applies to --benchmark SECONDS")
    if args.screenshot is not None and args.benchmark is not None:
        raise InputError("give --screenshot or --benchmark, not both")
    if args.screenshot is not None and args.screenshot.suffix.lower() != ".png":
        raise InputError(f"--screenshot writes PNG; give a .png path, got {str(args.screenshot)!r}")


def simulated_markers(hand: HandModel, q: FloatArray, rng: np.random.Generator) -> FloatArray:
    """(6, 3) stand-in measurements [m, model frame]: the model's markers plus Gaussian noise."""
    return hand.marker_positions(q) + rng.normal(0.0, MARKER_NOISE, (len(hand.marker_names), 3))


def screenshot_pose(hand: HandModel) -> tuple[FloatArray, FloatArray]:
    """The README picture's pose: a relaxed hand (seeded), markers with simulated noise."""
    from handpin.synthetic.motions import base_pose

    q = base_pose(hand, SCREENSHOT_SEED)
    return q, simulated_markers(hand, q, np.random.default_rng(SCREENSHOT_SEED))


def _capture_page(url: str, path: Path, size: tuple[int, int], ready: str) -> int:
    from handpin.viz.browser import save_png, screenshot
    from handpin.viz.drawing import HIDE_PANEL_JS

    image = screenshot(url, size, ready_js=ready, prepare_js=HIDE_PANEL_JS, timeout=60.0)
    print(f"wrote {save_png(path, image)} ({image.shape[1]}x{image.shape[0]})")
    return EXIT_OK


def _capture_demo(path: Path, size: tuple[int, int], frames: int) -> int:
    """Run ``scripts/track.py --demo`` and capture its viewer once it has shown ``frames`` poses."""
    import re
    import signal
    import subprocess
    import threading

    from handpin.viz.drawing import ready_js

    script = Path(__file__).resolve().parents[2] / "scripts" / "track.py"
    demo = subprocess.Popen(
        [sys.executable, str(script), "--demo", "--seconds", f"{frames / 30 + 30:.0f}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert demo.stderr is not None  # stderr=PIPE
    stderr = demo.stderr
    lines: list[str] = []
    try:
        for line in stderr:
            lines.append(line.rstrip())
            found = re.search(r"viewer: (http://\S+)", line)
            if found:
                break
        else:
            raise InputError(
                f"{script.name} --demo exited with code {demo.wait()} before printing its viewer URL: "
                f"{' | '.join(lines[-3:]) or 'no output'}"
            )
        # Keep reading its status lines, or a full pipe would stall the demo.
        threading.Thread(target=lambda: [None for _ in stderr], daemon=True).start()
        return _capture_page(found.group(1), path, size, ready_js(frames))
    finally:
        if demo.poll() is None:
            demo.send_signal(signal.SIGTERM)  # the demo stops its viewer and server on SIGTERM
            try:
                demo.wait(20)
            except subprocess.TimeoutExpired:
                demo.kill()
                demo.wait()


def _web_url(viewer: HandViewer) -> str:
    """The page of a started viewer."""
    if viewer.url is None:
        raise ViewerError("the viewer has no page URL: it was not started")
    return viewer.url


def _animate(viewer: HandViewer, hand: HandModel, seconds: float | None) -> None:
    """Submit natural motions at SUBMIT_HZ, looping, until ``seconds`` have passed (None: forever)."""
    from handpin.synthetic.motions import natural_sequence

    rng = np.random.default_rng(0)
    sequence = natural_sequence(hand, seconds=20.0, fps=SUBMIT_HZ, rng=0, neutral_hold=0.0)
    started = time.monotonic()
    frame = 0
    while seconds is None or time.monotonic() - started < seconds:
        q = sequence[frame % len(sequence)]
        viewer.submit(q, simulated_markers(hand, q, rng))
        frame += 1
        time.sleep(max(0.0, started + frame / SUBMIT_HZ - time.monotonic()))


def _benchmark(viewer: HandViewer, hand: HandModel, seconds: float, rounds: int, with_browser: bool) -> None:
    from handpin.viz.bench import measure_viewer_overhead, representative_step
    from handpin.viz.drawing import ready_js

    step = representative_step(hand)
    page = None
    if with_browser:
        from handpin.viz.browser import Page

        page = Page(_web_url(viewer), (1024, 768))
    try:
        if page is not None:
            page.wait_for(ready_js(viewer.show(*step(0))), timeout=60.0)
        t0 = time.perf_counter()
        for i in range(50):
            step(i)
        step_ms = 1e3 * (time.perf_counter() - t0) / 50
        load = os.getloadavg()[0]
        # A software-rendered browser works through its backlog for a while after the draws stop.
        result = measure_viewer_overhead(
            step, viewer.submit, seconds=seconds, rounds=rounds, settle=1.5 if with_browser else 0.5
        )
    finally:
        if page is not None:
            page.close()
    stats = viewer.stats()
    print(
        f"stand-in frame: 3 marker FK calls + numpy, {step_ms:.2f} ms; load average before: {load:.2f} "
        f"on {os.cpu_count()} CPUs; browser attached: {'yes (headless Chromium)' if with_browser else 'no'}"
    )
    print(result)
    print(
        f"viewer: {stats.drawn} of {stats.submitted} poses drawn at <= {viewer.rate_hz:g} Hz, "
        f"{stats.mean_draw_ms:.1f} ms per draw"
    )


def model_for(args: argparse.Namespace) -> HandModel:
    """The model to show: ``--shape``'s, else the default proportions of ``--hand-length`` and ``--side``."""
    from handpin.model import load_hand

    if args.shape is not None and not args.shape.is_file():
        raise InputError(f"--shape {args.shape}: no such file (expected a hand shape YAML from calibrate.py hand)")
    return load_hand(hand_length=args.hand_length, side=args.side, shape=args.shape)


def _run(args: argparse.Namespace) -> int:
    _check(args)
    if args.demo:
        return _capture_demo(args.screenshot, args.size, args.after_frames)
    if args.capture:
        from handpin.viz.drawing import ready_js

        return _capture_page(args.capture, args.screenshot, args.size, ready_js(args.after_frames))

    from handpin.viz.camera import ViewCamera
    from handpin.viz.drawing import ready_js
    from handpin.viz.viewer import HandViewer

    hand = model_for(args)
    pose = screenshot_pose(hand) if args.screenshot is not None else None
    camera = ViewCamera.for_hand(hand, q=None if pose is None else pose[0])
    with HandViewer(hand, url=args.viz_url, rate_hz=args.rate, camera=camera) as viewer:
        print(f"viewer: {viewer.url}", flush=True)
        if pose is not None:
            return _capture_page(_web_url(viewer), args.screenshot, args.size, ready_js(viewer.show(*pose)))
        if args.benchmark is not None:
            _benchmark(viewer, hand, args.benchmark, args.rounds, args.with_browser)
            return EXIT_OK
        if args.animate:
            _animate(viewer, hand, args.seconds)
        else:
            viewer.show(hand.neutral())
            if args.seconds is None:
                while True:
                    time.sleep(3600)
            time.sleep(args.seconds)
        if viewer.error:
            print(f"{PROG}: the viewer stopped: {viewer.error}", file=sys.stderr)
            return EXIT_ERROR
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``view_model.py [options]``; returns the exit code."""
    args = parse(build_parser(), argv)
    return run(PROG, lambda: _run(args))
