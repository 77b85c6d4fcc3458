"""``calibrate.py hand``: your own hand's shape, from a guided range of motion or from 3-D keypoints.

With the tracker's cameras (live, two video files, or a recording folder)::

    scripts/calibrate.py hand --cams 0 1 --calib rig.yaml --out my_hand.yaml
    scripts/calibrate.py hand --cams left.avi right.avi --calib rig.yaml --out my_hand.yaml
    scripts/calibrate.py hand --cams rec --out my_hand.yaml       # a folder made with track.py --record

it guides you through the subject calibration protocol (``handpin.calibration.protocol``):
one line per phase says what to do, a bar shows how long the phase still lasts.
Live, the protocol starts once all six markers are in view (hold the neutral pose);
in video files the phases run by the frames' time from ``--start``. Then the
shape, the registration and every frame's pose are fitted together
(``handpin.calibrate_shape``) and the fitted segment lengths are printed next to
the default proportions, with the MP / CM joints, each finger's DIP/PIP ratio,
the residual and what the motion could not determine.

From keypoints of the 21 ``KEYPOINT_NAMES`` (motion capture, a markerless
tracker; an ``(F, 21, 3)`` ``.npy`` file in metres, any frame, NaN = not seen)::

    scripts/calibrate.py hand --from-keypoints keypoints.npy --out my_hand.yaml

Use the file with ``track.py --shape my_hand.yaml`` and ``export_urdf.py --shape my_hand.yaml``.
The reasoning: ``docs/shape.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from handpin.calibration.protocol import PROTOCOL, PROTOCOL_SECONDS, protocol_schedule
from handpin.calibration.session import Guide, collect, usable_problem
from handpin.cli import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, ArgumentParser, parse, positive_float
from handpin.cli import run as run_cli
from handpin.cli.camera_options import add_camera_options, camera_controls, fit_rig
from handpin.cli.hand_report import append_uncertainty, shape_report
from handpin.exceptions import InputError
from handpin.io.output_paths import check_output_file
from handpin.model import KEYPOINT_NAMES

if TYPE_CHECKING:
    from handpin.calibration.protocol import TimedPhase
    from handpin.calibration.session import Collected
    from handpin.io.camera_source import StereoSource
    from handpin.types import FloatArray

PROG = "calibrate.py hand"
DEFAULT_CALIB = "rig.yaml"  # as track.py: what the README tells calibrate.py stereo to write
DEFAULT_HAND_LENGTH = 0.20  # [m] the tracker's model while it finds the markers
MAX_METRES = 5.0  # a keypoint coordinate beyond this is not metres


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``calibrate.py hand``."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "\n\n".join((__doc__ or "").split("\n\n")[1:])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--cams",
        nargs="+",
        metavar="SOURCE",
        help="two camera device indices (0 1), two video files (left.avi right.avi), or one "
        "recording folder (track.py --record DIR; its rig.yaml is used unless --calib is given)",
    )
    source.add_argument(
        "--from-keypoints",
        metavar="KEYPOINTS.npy",
        help="fit from 3-D keypoints instead: an (F, 21, 3) .npy array in metres, KEYPOINT_NAMES "
        "order, any frame, NaN = not seen (no cameras)",
    )
    parser.add_argument("--out", required=True, metavar="HAND.yaml", help="the hand shape file to write")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    parser.add_argument("--side", choices=("right", "left"), default="right", help="the hand (default right)")
    _add_camera_group(parser)
    add_camera_options(parser)


def _add_camera_group(parser: argparse.ArgumentParser) -> None:
    """The options that apply with ``--cams``."""
    cams = parser.add_argument_group("with --cams")
    cams.add_argument(
        "--calib",
        metavar="RIG.yaml",
        help=f"stereo calibration (calibrate.py stereo); default: the recording's rig.yaml, else ./{DEFAULT_CALIB}",
    )
    cams.add_argument(
        "--colors",
        metavar="LUT.npz",
        help="marker colour table (calibrate.py colors); default: the default marker colours",
    )
    cams.add_argument(
        "--hand-length",
        type=positive_float,
        default=None,
        metavar="M",
        help="your wrist-crease-to-middle-fingertip length [m]: the size the fit starts from and "
        f"its prior (default: what the neutral pose shows; the tracker finds the markers with a "
        f"{DEFAULT_HAND_LENGTH:g} m hand)",
    )
    cams.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        metavar="S",
        help=f"length of the whole protocol [s] (default {PROTOCOL_SECONDS:g}: "
        f"{', '.join(f'{name} {s:g}' for name, s, _ in PROTOCOL)}); every phase is scaled alike",
    )
    cams.add_argument(
        "--start",
        type=float,
        default=None,
        metavar="S",
        help="video files: the time in the videos where the protocol starts [s] (default 0)",
    )
    cams.add_argument(
        "--record",
        metavar="DIR",
        help="keep the frames in this folder (a recording, as track.py --record makes), to rerun the fit "
        "with --cams DIR; live, without it they go to a folder next to --out",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point, same as ``calibrate.py hand ...``."""
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parse(parser, argv)
    return run_cli(PROG, lambda: run(args))


def run(args: argparse.Namespace) -> int:
    """Measure the hand the options say, write the shape, print the report; the caller maps handpin errors."""
    out = _check_out(args.out)
    check_output_file(out, "--out", args.force)
    if args.from_keypoints is not None:
        given = [
            name
            for name, value in (
                ("--calib", args.calib),
                ("--colors", args.colors),
                ("--hand-length", args.hand_length),
                ("--seconds", args.seconds),
                ("--start", args.start),
                ("--record", args.record),
                ("--capture-size", args.capture_size),
                ("--capture-fps", args.capture_fps),
                ("--exposure", args.exposure),
                ("--white-balance", args.white_balance),
                ("--auto-exposure", args.auto_exposure),
            )
            if value is not None
        ]
        if given:
            raise InputError(
                f"{', '.join(given)} {'is' if len(given) == 1 else 'are'} for --cams; --from-keypoints needs no cameras"
            )
        return _from_keypoints(Path(args.from_keypoints), args.side, out)
    return _from_cameras(args, out)


# -- the options ---------------------------------------------------------------------


def _check_out(given: str) -> Path:
    """``--out`` as a path whose folder exists and is writable (checked before any run)."""
    out = Path(given)
    if out.is_dir():
        raise InputError(f"--out {given} is a folder; give the shape file to write, e.g. {out / 'my_hand.yaml'}")
    folder = out.resolve().parent
    if not folder.is_dir():
        raise InputError(f"cannot write --out {given}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise InputError(f"cannot write --out {given}: {out if out.exists() else folder} is not writable")
    return out


def _cameras(args: argparse.Namespace) -> tuple[list[str], str]:
    """(the two sources, the rig file) from ``--cams`` and ``--calib``; ``--start`` checked against them."""
    from handpin.io.recording import find_recording

    cams, calib = list(args.cams), args.calib
    if len(cams) == 1:
        (source,) = cams
        if source.strip().isdigit():
            raise InputError(
                f"--cams {source}: give two camera indices (--cams 0 1), two video files, or one recording folder"
            )
        recording = find_recording(source)
        cams = [str(recording.left), str(recording.right)]
        if calib is None:
            if recording.rig is None:
                raise InputError(
                    f"the recording {recording.directory} has no rig.yaml; give the stereo calibration "
                    "it was recorded with: --calib RIG.yaml"
                )
            calib = str(recording.rig)
            print(f"using the recording's stereo calibration {calib}", file=sys.stderr)
    elif len(cams) != 2:
        raise InputError(
            f"--cams takes two cameras (0 1), two video files or one recording folder, got {len(cams)} sources"
        )
    if calib is None:
        if not Path(DEFAULT_CALIB).is_file():
            raise InputError(
                f"--cams needs a stereo calibration: no --calib given and no ./{DEFAULT_CALIB} "
                f"(make one with calibrate.py stereo --out {DEFAULT_CALIB})"
            )
        calib = DEFAULT_CALIB
        print(f"using the stereo calibration ./{DEFAULT_CALIB}", file=sys.stderr)
    videos = not all(c.strip().isdigit() for c in cams)
    if args.start is not None and (not videos or not math.isfinite(args.start) or args.start < 0):
        raise InputError(
            "--start is a time in video files, >= 0 seconds"
            if videos
            else "--start is for video files; live, the protocol starts once all six markers are in view"
        )
    return cams, calib


# -- from keypoints ------------------------------------------------------------------


def load_keypoints(path: Path) -> FloatArray:
    """The ``--from-keypoints`` file as an (F, 21, 3) float array, or a one-line InputError naming it."""
    what = f"--from-keypoints {path}"
    expected = f"an (F, {len(KEYPOINT_NAMES)}, 3) array of keypoints in metres saved with numpy.save"
    if not path.exists():
        raise InputError(f"{what}: no such file")
    if not path.is_file():
        raise InputError(f"{what}: not a file; expected {expected}")
    if path.suffix.lower() != ".npy":
        raise InputError(f"{what}: not a .npy file; expected {expected}")
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{what}: not a readable .npy file ({reason}); expected {expected}") from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise InputError(f"{what}: holds {getattr(arr, 'dtype', type(arr).__name__)}, not numbers; expected {expected}")
    if arr.ndim != 3 or arr.shape[1:] != (len(KEYPOINT_NAMES), 3) or len(arr) == 0:
        raise InputError(
            f"{what}: shape {arr.shape}; expected (F, {len(KEYPOINT_NAMES)}, 3): frames, the keypoints "
            "in KEYPOINT_NAMES order, x y z"
        )
    values = np.asarray(arr, dtype=float)
    finite = np.abs(values[np.isfinite(values)])
    if finite.size == 0:
        raise InputError(f"{what}: no finite value (all NaN)")
    if finite.max() > MAX_METRES:
        raise InputError(f"{what}: coordinates up to {finite.max():.4g}, expected metres (millimetres? divide by 1000)")
    return values


def _from_keypoints(path: Path, side: str, out: Path) -> int:
    """``--from-keypoints``: fit_shape, write, report."""
    from handpin.calibration.keypoint_fit import fit_shape

    keypoints = load_keypoints(path)
    try:
        shape = fit_shape(keypoints, side)
    except InputError as exc:
        raise InputError(f"--from-keypoints {path}: {exc}") from None
    shape.save(out)
    print(f"{PROG}: the shape of a {side} hand from {len(keypoints)} frames of keypoints ({path})")
    print(shape_report(shape))
    _closing(out)
    return EXIT_OK


# -- from the cameras ----------------------------------------------------------------


def _from_cameras(args: argparse.Namespace, out: Path) -> int:
    """``--cams``: guide the protocol (keeping the frames where asked), check it, fit, write, report."""
    from handpin.calibration.session import Collected

    cams, calib = _cameras(args)
    schedule = protocol_schedule(args.seconds)
    guide = Guide(schedule)
    got = Collected()
    record: list[Path] = []
    try:
        _run_protocol(args, cams, calib, schedule, guide, got, record)
    except KeyboardInterrupt:
        guide.close()
        kept = f"; the frames are kept in {record[0]}: {_rerun(args, record[0], got, out)}" if record else ""
        print(
            f"{PROG}: interrupted {got.times[-1] if got.times else 0.0:.1f} s into the protocol{kept}", file=sys.stderr
        )
        return EXIT_INTERRUPTED
    if got.note is not None:
        print(f"{PROG}: {got.note}", file=sys.stderr)
    markers = got.marker_array()
    phases = got.phases(schedule)
    problem = got.failure or usable_problem(markers, phases)
    if problem is not None:
        kept = f" (the frames are in {record[0]})" if record else ""
        print(f"{PROG}: error: {problem}{kept}", file=sys.stderr)
        return EXIT_ERROR
    return _fit_and_report(args, cams, markers, phases, out, record)


def _run_protocol(
    args: argparse.Namespace,
    cams: list[str],
    calib: str,
    schedule: Sequence[TimedPhase],
    guide: Guide,
    got: Collected,
    record: list[Path],
) -> None:
    """Open the cameras (and the recorder), and collect the protocol's frames into ``got``."""
    import contextlib

    from handpin.io.camera_source import VideoStereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.model import load_hand
    from handpin.tracker import SWAPPED_MESSAGE, Tracker, TrackerConfig
    from handpin.vision.colors import load_colors
    from handpin.vision.stereo import StereoRig

    controls = camera_controls(args, cams)
    rig = StereoRig.load(calib)
    lut = load_colors(args.colors)
    hand = load_hand(args.hand_length or DEFAULT_HAND_LENGTH, args.side)

    def log(message: str) -> None:  # the registration's own prompts would contradict the protocol's
        if message == SWAPPED_MESSAGE:
            guide.say(f"{PROG}: warning: {message}")

    with contextlib.ExitStack() as stack:
        source = stack.enter_context(VideoStereoSource(cams[0], cams[1], controls=controls, log=_say))
        rig = fit_rig(rig, source.image_size, calib, PROG, source.live)
        _check_start(source, args.start)
        recorder = None
        folder = Path(args.record) if args.record else (_frames_folder(Path(args.out)) if source.live else None)
        if folder is not None:
            size = source.image_size
            recorder = stack.enter_context(
                StereoRecorder(folder, source.fps or 30.0, size, rig=rig, overwrite=not args.record)
            )
            record.append(folder)
            if not args.record:
                guide.say(f"{PROG}: the frames are kept in {folder} (--record DIR to choose)")
        tracker = Tracker(hand, rig, lut, None, TrackerConfig(), log=log)
        _announce(guide, source, schedule, args.start)
        collect(source, tracker, schedule, guide, args.start, recorder, got)


def _frames_folder(out: Path) -> Path:
    """Where a live session keeps its frames without --record: next to the shape file."""
    return out.with_name(out.stem + "_frames")


def _rerun(args: argparse.Namespace, folder: Path, got: Collected, out: Path) -> str:
    """The command that fits the kept frames again."""
    start = f" --start {got.start:.2f}" if got.start else ""
    seconds = f" --seconds {args.seconds:g}" if args.seconds else ""
    side = f" --side {args.side}" if args.side != "right" else ""
    return f"calibrate.py hand --cams {folder}{start}{seconds}{side} --out {out}"


def _fit_and_report(
    args: argparse.Namespace,
    cams: list[str],
    markers: FloatArray,
    phases: list[tuple[str, int, int]],
    out: Path,
    record: list[Path],
) -> int:
    """Fit the shape to the protocol's frames, check each phase showed its motion, write and report."""
    from handpin.calibration.phase_check import protocol_problem
    from handpin.calibration.session import FitProgress
    from handpin.calibration.shape_fit import calibrate_shape

    print(f"{PROG}: fitting the shape to {len(markers)} frames ...", file=sys.stderr, flush=True)
    started = time.perf_counter()
    bar = FitProgress("fit")
    fit = calibrate_shape(markers, args.side, phases, hand_length=args.hand_length, progress=bar)
    bar.close()
    problem = protocol_problem(fit.q, phases, args.side, markers, fit.shape)
    if problem is not None:
        kept = f" (the frames are in {record[0]})" if record else ""
        print(f"{PROG}: error: {problem}{kept}", file=sys.stderr)
        return EXIT_ERROR
    fit.shape.save(out)
    append_uncertainty(out, fit)
    print(
        f"{PROG}: the shape of a {args.side} hand from {len(markers)} frames of {', '.join(cams)} "
        f"(fitted in {time.perf_counter() - started:.1f} s)"
    )
    print(shape_report(fit.shape, fit))
    _closing(out)
    return EXIT_OK


def _check_start(source: StereoSource, start: float | None) -> None:
    """Raise :class:`InputError` if ``--start`` is past the end of the videos."""
    if not source.live and start and source.frame_count and source.fps and start >= source.frame_count / source.fps:
        raise InputError(f"--start {start:g} is past the end of the videos ({source.frame_count / source.fps:.2f} s)")


def _announce(guide: Guide, source: StereoSource, schedule: Sequence[TimedPhase], start: float | None) -> None:
    """Say how the protocol runs: live, once the markers are seen; in videos, by their time from ``start``."""
    total = schedule[-1][2]
    if source.live:
        guide.say(
            f"{PROG}: {len(schedule)} phases, {total:g} s. Put the hand in view of both cameras in the "
            "neutral pose, all six markers showing; the protocol starts when they are seen."
        )
    else:
        guide.say(
            f"{PROG}: the protocol's {len(schedule)} phases ({total:g} s) by the videos' time from {start or 0.0:g} s"
        )


def _say(line: str) -> None:
    """A camera's warning or report, on stderr."""
    print(f"{PROG}: {line}", file=sys.stderr)


def _closing(out: Path) -> None:
    """Where the shape went and how to use it."""
    print(f"\nwrote {out}")
    print(
        f"use it:  python scripts/track.py --cams 0 1 --shape {out}\n"
        f"         python scripts/export_urdf.py --shape {out} -o {out.with_suffix('.urdf').name}"
    )
