"""scripts/plot.py: a report of a poses file, as one self-contained HTML page or one PNG image.

    python scripts/plot.py poses.jsonl -o report.html    # the figures embedded, opens offline
    python scripts/plot.py poses.csv -o report.png       # every figure in one tall image

The report draws the joint angles over time per digit with the Table 1 limits shaded, the
markers measured per frame (by marker_state: seen in both cameras' images, one, predicted),
each marker's residual, the per-stage times with the total and the latency, and the right
camera's delay (the estimate, skew_ms, and the cameras' timestamps). Frames missing from the
file are gaps in the lines. Needs matplotlib: pip install 'handpin[plot]'. An existing output
file is replaced only with --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from handpin.cli import EXIT_OK, ArgumentParser, doc_parser, parse, run
from handpin.exceptions import InputError

FORMATS = (".html", ".htm", ".png")


def build_parser() -> ArgumentParser:
    """The options of ``plot.py``."""
    p = doc_parser("plot.py", __doc__)
    p.add_argument("input", metavar="POSES.jsonl|.csv", help="the poses file to read (track.py --out)")
    p.add_argument("-o", "--output", required=True, metavar="REPORT.html|.png", help="the report to write")
    p.add_argument("--title", default=None, help="the report's heading (default: the poses file's name)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    return p


def plot(args: argparse.Namespace) -> int:
    """Read the poses file, draw its figures, write the page or the image."""
    from handpin.io.output_paths import check_output_file
    from handpin.io.poses_file import read_poses
    from handpin.report.figures import report_png, require_matplotlib, section_pngs
    from handpin.report.page import report_html
    from handpin.report.series import report_series

    suffix = Path(args.output).suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"-o {args.output}: expected a report file name ending in .html or .png")
    if not Path(args.input).is_file():
        raise InputError(f"{args.input}: no such file (expected a poses file from track.py --out, .jsonl or .csv)")
    check_output_file(args.output, "-o", args.force)
    require_matplotlib()
    poses = read_poses(args.input)
    try:
        series = report_series(poses.frames, poses.header, poses.registrations)
    except InputError as exc:
        raise InputError(f"{args.input}: {exc}") from None
    title = args.title or f"handpin report: {Path(args.input).name}"
    if suffix == ".png":
        data = report_png(series, title)
    else:
        figures = [(section.name, section.title(series), png) for section, png in section_pngs(series)]
        data = report_html(title, series.summary(), figures).encode("utf-8")
    try:
        Path(args.output).write_bytes(data)
    except OSError as exc:
        raise InputError(f"cannot write -o {args.output}: {exc.strerror or exc}") from None
    print(
        f"plot.py: wrote {args.output} from {series.records} frames of {args.input} "
        f"({series.missing_frames} frame numbers missing)",
        file=sys.stderr,
    )
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``plot.py POSES -o REPORT``; returns the exit code (0 written, 2 user mistake)."""
    args = parse(build_parser(), argv)
    return run("plot.py", lambda: plot(args))
