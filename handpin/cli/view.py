"""``scripts/view.py``: replay a poses file in the browser (meshcat), with play, pause, speed and a time slider.

    python scripts/view.py poses.jsonl                      # prints the URL; Ctrl-C closes it
    python scripts/view.py poses.jsonl --shape my_hand.yaml # the person's own hand
    python scripts/view.py poses.jsonl --frames 100:400 --speed 0.5 --loop
    python scripts/view.py poses.jsonl --frames 200: --screenshot replay.png

The page shows the hand, the measured markers and their residual lines as the live view did
(track.py), one recorded frame at a time at the file's rate; meshcat's controls panel
(Open Controls > Animations > default) has play, pause, reset, the time slider [s] and the
speed (timeScale). A frame without joint angles keeps the last pose (q = 0 before the
first registration). The model is --shape's, else the one the file was tracked with (its
header's shape and its last registration's coarse proportions). --frames A:B keeps the frames
numbered A to B-1 (either may be left out); --screenshot writes the first of them as a PNG
(needs Chromium) and exits.
"""

from __future__ import annotations

import argparse
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from handpin.cli import (
    EXIT_OK,
    EXIT_TERMINATED,
    ArgumentParser,
    Terminated,
    doc_parser,
    parse,
    positive_float,
    raise_terminated,
    run,
)
from handpin.cli.view_model import image_size
from handpin.exceptions import InputError, ViewerError
from handpin.model import MARKER_NAMES

if TYPE_CHECKING:
    from handpin.io.poses_file import Poses
    from handpin.model import HandModel
    from handpin.types import FloatArray
    from handpin.viz.replay import ReplayView

PROG = "view.py"
DEFAULT_FPS = 30.0  # [Hz] for a file that says nothing of its rate (one frame, no header)
POLL_S = 0.5  # [s] between checks that the server is still running


def frame_range(text: str) -> tuple[int | None, int | None]:
    """Argparse type: ``A:B`` frame numbers, A included, B not; either may be left out (``100:``, ``:50``)."""
    first, sep, end = text.partition(":")
    try:
        bounds = tuple(None if v.strip() == "" else int(v) for v in (first, end))
    except ValueError:
        bounds = ()
    if not sep or len(bounds) != 2 or any(b is not None and b < 0 for b in bounds):
        raise argparse.ArgumentTypeError(f"expected frame numbers A:B (like 100:400, 100: or :400), got {text!r}")
    a, b = bounds
    if a is not None and b is not None and b <= a:
        raise argparse.ArgumentTypeError(f"the end of A:B must come after its start, got {text!r}")
    return a, b


def build_parser() -> ArgumentParser:
    """The options of ``view.py``."""
    p = doc_parser(PROG, __doc__)
    p.add_argument("poses", metavar="POSES.jsonl|.csv", type=Path, help="a poses file (track.py --out)")
    p.add_argument("--shape", type=Path, metavar="YAML", help="show this hand shape (calibrate.py hand)")
    p.add_argument("--frames", type=frame_range, default=(None, None), metavar="A:B", help="replay frames A..B-1")
    p.add_argument("--speed", type=positive_float, default=1.0, help="replay speed (default 1: the recording's)")
    p.add_argument("--loop", action="store_true", help="play again from the start at the end, until closed")
    p.add_argument("--paused", action="store_true", help="wait at the first frame until play is pressed")
    p.add_argument("--screenshot", metavar="PNG", type=Path, help="write the first frame's view to this file and exit")
    p.add_argument("--size", type=image_size, default=(1200, 800), help="screenshot size (default 1200x800)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --screenshot file")
    return p


@dataclass(frozen=True)
class Recording:
    """A poses file as arrays: the model, and per frame its number, pose and measured markers."""

    hand: HandModel
    numbers: np.ndarray  # (F,) int: each frame's ``frame`` field
    q: FloatArray  # (F, nq) [rad], NaN rows: no angles (not registered)
    markers: FloatArray  # (F, 6, 3) [m, model frame], NaN rows: not measured
    fps: float  # [Hz] the file's nominal rate


def _hand(poses: Poses, shape: Path | None) -> HandModel:
    from handpin.io.metadata import hand_from_metadata
    from handpin.model import load_hand

    if shape is None:
        return hand_from_metadata(poses.header, poses.registrations[-1] if poses.registrations else None)
    if not shape.is_file():
        raise InputError(f"--shape {shape}: no such file (expected a hand shape YAML from calibrate.py hand)")
    return load_hand(shape=shape)


def _frame_arrays(path: Path, number: int, record: dict[str, Any], joints: tuple[str, ...]) -> tuple[Any, Any]:
    """One frame record's (nq,) pose (NaN: no angles) and (6, 3) markers (NaN rows: not measured)."""
    from handpin.io.poses_file import q_array

    where = f"{path}: frame {record.get('frame', f'record {number}')}"
    angles = q_array(record, joints, where)
    q = np.full(len(joints), np.nan) if angles is None else angles
    markers = np.full((len(MARKER_NAMES), 3), np.nan)
    for i, name in enumerate(MARKER_NAMES):
        value = (record.get("markers") or {}).get(name)
        if value is not None:
            if not (isinstance(value, list) and len(value) == 3):
                raise InputError(f"{where}: marker {name} must be [x, y, z] metres or null, got {value!r}")
            markers[i] = value
    return q, markers


def read_recording(path: Path, shape: Path | None = None) -> Recording:
    """The poses file at ``path`` as arrays; InputError (naming the file) if it is not a poses file."""
    from handpin.io.poses_file import read_poses

    if not path.is_file():
        raise InputError(f"{path}: no such file (expected a poses file: track.py --out poses.jsonl)")
    poses = read_poses(path)
    if not poses.events:
        raise InputError(f"{path} is empty (expected a poses file: track.py --out poses.jsonl)")
    if not poses.frames:
        raise InputError(f"{path} has no frames (only its header and registration lines)")
    for number, record in enumerate(poses.frames, start=1):
        if not isinstance(record.get("frame"), int) or "q" not in record:
            raise InputError(
                f"{path}: record {number} is not a poses frame (it has no 'frame' number and 'q'); "
                "expected a file written by track.py --out"
            )
    hand = _hand(poses, shape)
    rows = [_frame_arrays(path, n, r, hand.joint_names) for n, r in enumerate(poses.frames, start=1)]
    numbers = np.array([r["frame"] for r in poses.frames])
    return Recording(
        hand, numbers, np.array([q for q, _ in rows]), np.array([m for _, m in rows]), poses.fps or DEFAULT_FPS
    )


def select_frames(recording: Recording, bounds: tuple[int | None, int | None]) -> tuple[FloatArray, FloatArray]:
    """The poses to show (filled over the whole file first, so a pose carries into the range) and markers of A..B-1."""
    from handpin.viz.replay import filled_poses

    first, end = bounds
    keep = np.ones(len(recording.numbers), bool)
    if first is not None:
        keep &= recording.numbers >= first
    if end is not None:
        keep &= recording.numbers < end
    if not keep.any():
        raise InputError(
            f"--frames {'' if first is None else first}:{'' if end is None else end} selects no frame; "
            f"the file has frames {recording.numbers.min()}..{recording.numbers.max()}"
        )
    return filled_poses(recording.hand, recording.q)[keep], recording.markers[keep]


def _check(args: argparse.Namespace) -> None:
    from handpin.io.output_paths import check_output_file

    if args.screenshot is not None:
        if args.screenshot.suffix.lower() != ".png":
            raise InputError(f"--screenshot writes PNG; give a .png path, got {str(args.screenshot)!r}")
        check_output_file(args.screenshot, "--screenshot", args.force)


def _screenshot(view: ReplayView, path: Path, size: tuple[int, int]) -> int:
    from handpin.viz.browser import Page, save_png
    from handpin.viz.drawing import HIDE_PANEL_JS

    with Page(view.url, size, timeout=60.0) as page:
        (image,) = view.pictures(page, [0], HIDE_PANEL_JS)
    print(f"wrote {save_png(path, image)} ({image.shape[1]}x{image.shape[0]})")
    return EXIT_OK


def _serve(view: ReplayView, shown: int, recording: Recording, args: argparse.Namespace) -> int:
    """Keep the server running until Ctrl-C (exit 0) or SIGTERM (143)."""
    speed = "" if args.speed == 1.0 else f" x{args.speed:g}"
    print(
        f"{PROG}: replaying {shown} frames of {args.poses} at {recording.fps:g} fps{speed}: on the page, "
        "Open Controls > Animations > default: play, pause, time (slider, s), timeScale (speed); Ctrl-C closes it",
        flush=True,
    )
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, raise_terminated) if main_thread else None
    try:
        while view.running:
            time.sleep(POLL_S)
        raise ViewerError("the meshcat server of the replay stopped")
    except KeyboardInterrupt:
        print(f"{PROG}: closed")
        return EXIT_OK
    except Terminated:
        print(f"{PROG}: closed (SIGTERM)")
        return EXIT_TERMINATED
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def _run(args: argparse.Namespace) -> int:
    from handpin.viz.replay import ReplayView, build_clip

    _check(args)
    recording = read_recording(args.poses, args.shape)
    q, markers = select_frames(recording, args.frames)
    clip = build_clip(recording.hand, q, markers, recording.fps * args.speed)
    play = args.screenshot is None and not args.paused
    with ReplayView(recording.hand, clip, play=play, loop=args.loop) as view:
        print(f"viewer: {view.url}", flush=True)
        if args.screenshot is not None:
            return _screenshot(view, args.screenshot, args.size)
        return _serve(view, clip.frames, recording, args)


def main(argv: Sequence[str] | None = None) -> int:
    """``view.py POSES [options]``; returns the exit code (0, 1 viewer failure, 2 user mistake, 143)."""
    args = parse(build_parser(), argv)
    return run(PROG, lambda: _run(args))
