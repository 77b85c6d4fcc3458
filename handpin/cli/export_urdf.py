"""``scripts/export_urdf.py``: write the hand's URDF for other tools (RViz, MuJoCo, PyBullet ...)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from handpin.cli import EXIT_OK, ArgumentParser, add_hand_size_options, parse, positive_float, run
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.model import HandModel


def build_parser() -> ArgumentParser:
    """The options of ``export_urdf.py``."""
    p = ArgumentParser(prog="export_urdf.py", description=__doc__)
    p.add_argument(
        "--shape",
        default=None,
        metavar="FILE",
        help="the person's hand shape YAML (calibrate.py hand, handpin.HandShape.save); "
        "default: the standard proportions scaled to --hand-length",
    )
    add_hand_size_options(p)
    p.add_argument(
        "--forearm-length",
        type=positive_float,
        default=None,
        help="elbow to wrist centre [m] (default 1.3 x hand length, or the shape's)",
    )
    p.add_argument(
        "--marker-offset",
        type=float,
        default=None,
        help="skin surface to marker centre [m] (default 0.005, or the shape's)",
    )
    p.add_argument("-o", "--output", default="-", help="output file, or - for stdout (default)")
    p.add_argument("--force", action="store_true", help="overwrite an existing -o file")
    p.add_argument("--summary", action="store_true", help="print a summary of the model to stderr")
    return p


def summary(hand: HandModel) -> str:
    """A few lines describing the model: joints, limits, key dimensions."""
    kp = hand.keypoints(hand.neutral())
    lines = [
        f"{hand!r}",
        f"  {hand.nq} joints, {len(hand.frame_names)} frames, {hand.visual_model.ngeoms} skin primitives",
        f"  wrist -> middle tip at q = 0: {np.linalg.norm(kp['middle_tip'] - kp['wrist']) * 1000:.1f} mm",
        f"  mass of the moving links: {sum(i.mass for i in hand.model.inertias):.3f} kg",
        "  shape: " + ("the default proportions" if hand.shape.is_default() else "own") + " (mm: base x y z; "
        "segments palm outward)",
    ]
    for name, digit in hand.shape.digits.items():
        base = " ".join(f"{1000 * v:6.1f}" for v in digit.base)
        lengths = " ".join(f"{1000 * v:5.1f}" for v in digit.lengths)
        lines.append(f"  {name:<8} {base}   {lengths}")
    lines.append("  joint                lower   upper [deg]")
    for name, lo, hi in zip(hand.joint_names, hand.lower, hand.upper, strict=True):
        lines.append(f"  {name:<18} {np.degrees(lo):7.1f} {np.degrees(hi):7.1f}")
    return "\n".join(lines)


def export(args: argparse.Namespace) -> int:
    """Build the model the options describe and write its URDF (and the summary)."""
    from handpin.io.output_paths import check_output_file
    from handpin.model import load_hand

    check_output_file(args.output, "-o", args.force)
    hand = load_hand(
        args.hand_length, args.side, args.shape, forearm_length=args.forearm_length, marker_offset=args.marker_offset
    )
    if args.output == "-":
        sys.stdout.write(hand.urdf_xml)
    else:
        path = Path(args.output)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(hand.urdf_xml)
        except OSError as exc:
            raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
        own = f", shape {args.shape}" if args.shape is not None else ""
        print(f"wrote {path} ({hand.side} hand, hand_length {hand.hand_length} m{own})", file=sys.stderr)
    if args.summary:
        print(summary(hand), file=sys.stderr)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``export_urdf.py [options]``; returns the exit code."""
    args = parse(build_parser(), argv)
    return run("export_urdf.py", lambda: export(args))
