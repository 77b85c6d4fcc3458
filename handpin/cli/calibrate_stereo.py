r"""``calibrate.py stereo``: chessboard stereo calibration -> rig YAML.

From image files (pairs matched in sorted order)::

    scripts/calibrate.py stereo --left 'l/*.png' --right 'r/*.png' \
        --board 9x6 --square 0.025 --out rig.yaml

or live from two cameras, capturing a pair whenever the board is seen in
both (move the board between captures; Ctrl-C stops early)::

    scripts/calibrate.py stereo --cams 0 1 --pairs 15 --board 9x6 --square 0.025 --out rig.yaml

Besides the reprojection errors it prints each camera's focal length and the
baseline. A square size that looks like millimetres is refused (``--square``
is in metres); a baseline no desk rig has and image sets given the wrong way
round (the ``--right`` camera to the left of the ``--left`` one) are warnings.
"""

from __future__ import annotations

import argparse
import glob
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Iterator, Sequence

import cv2
import numpy as np

from handpin.cli import ArgumentParser, parse, positive_float, positive_int
from handpin.cli import run as run_cli
from handpin.cli.camera_options import add_camera_options, camera_controls
from handpin.exceptions import CalibrationError, CaptureError, InputError
from handpin.io.camera_source import camera_not_open
from handpin.io.output_paths import check_output_file
from handpin.vision.calibration import MIN_PAIRS, Chessboard, calibrate_stereo, find_corners

if TYPE_CHECKING:
    from handpin.io.camera_source import CameraControls
    from handpin.types import Image
    from handpin.vision.stereo import StereoRig

ImagePair = tuple["Image", "Image"]  # (left, right) 8-bit images, grey or BGR
SQUARE_RANGE = (0.003, 0.2)  # [m] plausible sides of a printed chessboard square
BASELINE_RANGE = (0.02, 2.0)  # [m] plausible distances between the two cameras of a desk rig


def board_spec(text: str) -> tuple[int, int]:
    """Argparse type: ``COLSxROWS`` inner corners, e.g. ``9x6``."""
    try:
        board = Chessboard.parse(text, 1.0)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return board.pattern_size


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``calibrate.py stereo``."""
    source = parser.add_argument_group("source (image files, or two live cameras)")
    source.add_argument("--left", nargs="+", metavar="GLOB", help="left images: files or glob patterns, e.g. 'l/*.png'")
    source.add_argument(
        "--right", nargs="+", metavar="GLOB", help="right images, paired with the left ones in sorted order"
    )
    source.add_argument(
        "--cams",
        nargs=2,
        metavar=("LEFT", "RIGHT"),
        help="capture live from these two cameras (device indices or video files)",
    )
    parser.add_argument(
        "--board",
        type=board_spec,
        required=True,
        metavar="COLSxROWS",
        help="inner corners of the chessboard, e.g. 9x6 for a board of 10x7 squares",
    )
    parser.add_argument(
        "--square", type=positive_float, required=True, metavar="M", help="side of one square in metres, e.g. 0.025"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="RIG.yaml", help="rig file to write")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    parser.add_argument(
        "--min-pairs",
        type=positive_int,
        default=MIN_PAIRS,
        metavar="N",
        help=f"fewest usable pairs (default {MIN_PAIRS})",
    )
    live = parser.add_argument_group("live capture (--cams)")
    live.add_argument("--pairs", type=positive_int, default=15, metavar="N", help="pairs to capture (default 15)")
    live.add_argument(
        "--interval",
        type=positive_float,
        default=1.5,
        metavar="S",
        help="least time between two captures in seconds (default 1.5)",
    )
    live.add_argument(
        "--save-dir",
        type=Path,
        metavar="DIR",
        help="also save the captured pairs as DIR/left_NN.png and DIR/right_NN.png",
    )
    add_camera_options(parser, exposure=False)


def run(args: argparse.Namespace) -> int:
    """Calibrate and write the rig; handpin errors are reported by the caller."""
    cols, rows = args.board
    board = Chessboard(cols, rows, square=args.square)
    if not args.out.parent.is_dir():
        raise InputError(f"--out {args.out}: folder {args.out.parent} does not exist")
    check_output_file(args.out, "--out", args.force)
    square = square_problem(args.square)
    if square is not None:  # now, before a capture that may take minutes
        raise InputError(square)
    controls = camera_controls(args, args.cams) if args.cams is not None else None
    if args.cams is None and (args.capture_size is not None or args.capture_fps is not None):
        raise InputError("--capture-size and --capture-fps set live cameras (--cams 0 1), not image files")
    if args.cams is not None:
        if args.left is not None or args.right is not None:
            raise InputError("give either --left/--right image globs or --cams, not both")
        if args.save_dir is not None and not args.save_dir.is_dir():
            raise InputError(f"--save-dir {args.save_dir}: no such folder")
        captured = capture_pairs(args.cams, board, args.pairs, args.interval, args.save_dir, controls)
        labels = [f"capture {i}" for i in range(len(captured))]
        pairs: Iterable[ImagePair] = captured
    else:
        if args.left is None or args.right is None:
            raise InputError("give --left and --right image globs, or --cams LEFT RIGHT")
        left, right = _globbed_pairs(args.left, args.right)
        labels = [f"{lp.name} + {rp.name}" for lp, rp in zip(left, right, strict=True)]
        pairs = _read_pairs(left, right)
    rig, report = calibrate_stereo(pairs, board, labels=labels, min_pairs=args.min_pairs)
    rig.save(args.out)
    print(report.summary())
    print(focal_lengths(rig))
    print(f"wrote {args.out}")
    for warning in rig_warnings(rig, args.square, "the two --cams" if args.cams is not None else "--left and --right"):
        _warn(warning)
    return 0


def _warn(text: str) -> None:
    print(f"calibrate.py stereo: warning: {text}", file=sys.stderr, flush=True)


def focal_lengths(rig: StereoRig) -> str:
    """One line: both cameras' focal lengths (fx, fy) [px]."""
    return "focal length: " + ", ".join(
        f"{name} {K[0, 0]:.1f} x {K[1, 1]:.1f} px" for name, K in (("left", rig.K1), ("right", rig.K2))
    )


def square_problem(square: float) -> str | None:
    """Why a ``--square`` of ``square`` metres cannot be a printed board's square (it is refused), or None."""
    low, high = SQUARE_RANGE
    if low <= square <= high:
        return None
    hint = "measure one square of the printed board"
    for divisor, unit in ((1000, "mm"), (100, "cm")):
        if low <= square / divisor <= high:
            hint = f"for {square:g} {unit} squares give --square {square / divisor:g}"
            break
    return (
        f"--square {square:g} means squares of {square * 1000:g} mm, but --square is in metres "
        f"(a printed board has {low * 1000:g} to {high * 1000:g} mm squares): {hint}"
    )


def rig_warnings(rig: StereoRig, square: float, sets: str) -> list[str]:
    """One line per implausible result: a baseline no desk rig has, the cameras given the wrong way round.

    ``square`` is the ``--square`` given [m] (a baseline far off usually comes from it); ``sets`` names how
    the cameras were given (``--left/--right`` or ``--cams``), for the fix.
    """
    warnings = []
    baseline = rig.baseline
    if not BASELINE_RANGE[0] <= baseline <= BASELINE_RANGE[1]:
        cause = (
            f"--square is in metres (got {square:g})"
            if square_problem(square) is not None
            else "check --square (in metres) and that both cameras saw the same board at the same moment"
        )
        warnings.append(
            f"the baseline is {baseline * 1000:.0f} mm, implausible for a stereo rig (expected "
            f"{BASELINE_RANGE[0] * 1000:.0f} mm to {BASELINE_RANGE[1]:g} m): {cause}"
        )
    right_x = float(rig.centres[1, 0])  # the right camera's centre in the left camera's frame
    if right_x < 0:
        warnings.append(
            f"the right camera sits {-right_x * 1000:.0f} mm to the left of the left camera "
            f"(x = {right_x * 1000:.0f} mm in the left camera's frame): the two cameras look swapped; "
            f"swap {sets} and calibrate again (this rig works only with the cameras in this order)"
        )
    return warnings


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point, same as ``calibrate.py stereo ...``."""
    parser = ArgumentParser(prog="calibrate.py stereo", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parse(parser, argv)
    return run_cli(parser.prog, lambda: run(args))


def _globbed_pairs(left_patterns: Sequence[str], right_patterns: Sequence[str]) -> tuple[list[Path], list[Path]]:
    left = _expand("--left", left_patterns)
    right = _expand("--right", right_patterns)
    if len(left) != len(right):
        raise InputError(
            f"--left matches {len(left)} files but --right matches {len(right)}; "
            "each left image needs its right partner"
        )
    return left, right


def _expand(option: str, patterns: Sequence[str]) -> list[Path]:
    """Files named or matched by ``patterns`` (the shell may have expanded them already), sorted."""
    files: set[Path] = set()
    for pattern in patterns:
        matches = glob.glob(pattern)
        if not matches:
            raise InputError(f"{option} {pattern!r} matches no files")
        files.update(Path(m) for m in matches if Path(m).is_file())
    if not files:
        raise InputError(f"{option} {' '.join(patterns)!r} matches no files, only folders")
    return sorted(files)


def _read_pairs(left: list[Path], right: list[Path]) -> Iterator[ImagePair]:
    """The image pairs, read one at a time as the calibration asks for them."""
    for l_path, r_path in zip(left, right, strict=True):
        yield _read_image(l_path), _read_image(r_path)


def _read_image(path: Path) -> Image:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise CalibrationError(f"{path}: cannot read the image (missing, or not an image file)")
    return np.asarray(image, dtype=np.uint8)  # no copy: IMREAD_GRAYSCALE reads 8 bits


def capture_pairs(
    cams: Sequence[str],
    board: Chessboard,
    count: int,
    interval: float,
    save_dir: Path | None = None,
    controls: CameraControls | None = None,
) -> list[ImagePair]:
    """Grab up to ``count`` image pairs in which the board is seen by both cameras.

    ``cams`` are device indices ("0") or video files. Ctrl-C, or the end of
    a video, stops early with the pairs captured so far. ``controls``: the
    capture size and rate to ask live cameras for (what each gives is printed).
    """
    captures: list[cv2.VideoCapture] = []
    pairs: list[ImagePair] = []
    last = -float("inf")
    try:
        for source in cams:
            captures.append(_open_camera(source, controls))
        print(f"show the {board.cols}x{board.rows} board to both cameras; move it between captures (Ctrl-C stops)")
        while len(pairs) < count:
            frames = [cap.read() for cap in captures]
            if not all(ok for ok, _ in frames):
                print(f"a camera stopped delivering frames after {len(pairs)} pairs")
                break
            left, right = (np.asarray(image, dtype=np.uint8) for _, image in frames)  # no copy: 8-bit frames
            if time.monotonic() - last < interval:
                continue
            if find_corners(left, board) is None or find_corners(right, board) is None:
                continue
            last = time.monotonic()
            if save_dir is not None:
                for side, image in (("left", left), ("right", right)):
                    cv2.imwrite(str(save_dir / f"{side}_{len(pairs):02d}.png"), image)
            pairs.append((left, right))
            print(f"captured pair {len(pairs)}/{count}")
    except KeyboardInterrupt:
        print(f"stopped after {len(pairs)} pairs")
    finally:
        for cap in captures:
            cap.release()
    return pairs


def _open_camera(source: str, controls: CameraControls | None = None) -> cv2.VideoCapture:
    """The opened camera or video file; with ``controls``, its capture size and rate set and reported."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # our message replaces its warnings
    try:
        cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if not cap.isOpened():
        cap.release()
        if source.isdigit():
            raise InputError(camera_not_open(source))
        raise InputError(f"cannot open video file {source} (missing, not a video, or a codec this OpenCV build lacks)")
    if controls is not None:
        for prop, value in controls.mode_settings():
            cap.set(prop, value)
        ok, image = cap.read()  # the size a camera gives shows in its images
        if not ok or image is None:
            cap.release()
            raise CaptureError(f"camera {source} opened but delivered no frame")
        rate = cap.get(cv2.CAP_PROP_FPS)
        fps = float(rate) if np.isfinite(rate) and rate > 0 else None
        line = controls.mode_report(f"camera {source}", (image.shape[1], image.shape[0]), fps)
        if line.startswith("warning: "):
            _warn(line.removeprefix("warning: "))
        else:
            print(line)
    return cap
