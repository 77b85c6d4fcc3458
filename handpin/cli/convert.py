"""scripts/convert.py: a recorded poses file in another format, chosen by the output's extension.

    python scripts/convert.py poses.jsonl poses.bvh      # the hand's skeleton and its motion
    python scripts/convert.py poses.jsonl poses.mcap     # ROS 2 joint states, /tf and the URDF
    python scripts/convert.py poses.jsonl poses.csv
    python scripts/convert.py poses.csv poses.jsonl

The input is a JSONL or CSV poses file (track.py --out); its header and registration records
give the model (the person's shape, or the registration's coarse proportions) and the nominal
frame rate; a file written before them is read with the default model and the rate of its
timestamps. An existing output file is replaced only with --force.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from handpin.cli import (
    EXIT_INTERRUPTED,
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
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.io.poses_file import Poses
    from handpin.io.sinks import Sink


def build_parser() -> ArgumentParser:
    """The options of ``convert.py``."""
    p = doc_parser("convert.py", __doc__)
    p.add_argument("input", metavar="POSES.jsonl|.csv", help="the poses file to read")
    p.add_argument("output", metavar="OUT.bvh|.mcap|.jsonl|.csv", help="the file to write (- : standard output)")
    p.add_argument("--fps", type=positive_float, default=None, help="the frame rate (default: the file's)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    return p


def _open_sink(output: str, poses: Poses, fps: float | None) -> Sink:
    from handpin.io.outputs import open_output

    return open_output(output, fps=fps or poses.fps)


def _joint_names(poses: Poses) -> tuple[str, ...]:
    """The header's joint names, else the first frame's ``q`` keys, else the model's."""
    from handpin.report.series import names_in_records

    names = names_in_records(poses.header, "joint_names", poses.frames, ("q",))
    if names:
        return names
    from handpin.model import load_hand

    return load_hand().joint_names


def convert(args: argparse.Namespace) -> int:
    """Read the input, write every record of it to the output's format."""
    from handpin.io.output_paths import check_output_file
    from handpin.io.outputs import output_format
    from handpin.io.poses_file import frame_record, read_poses

    output_format(args.output)
    if args.output != "-" and os.path.abspath(args.output) == os.path.abspath(args.input):
        raise InputError(f"{args.output} is the input file; give the output another name")
    if not Path(args.input).is_file():
        raise InputError(f"{args.input}: no such file")
    check_output_file(args.output, "output", args.force)
    poses = read_poses(args.input)
    names = _joint_names(poses)
    previous = signal.signal(signal.SIGTERM, raise_terminated)
    code, written = EXIT_OK, 0
    try:
        with contextlib.ExitStack() as stack:
            sink = stack.enter_context(_open_sink(args.output, poses, args.fps))
            try:
                for record in poses.events:
                    kind = record.get("type")
                    if kind == "header":
                        sink.start(record)
                    elif kind == "registration":
                        sink.registered(record)
                    elif kind is None:
                        sink.write(frame_record(record, names))
                        written += 1
            except KeyboardInterrupt:
                code = EXIT_INTERRUPTED
            except Terminated:
                code = EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, previous)
    stopped = "" if code == EXIT_OK else " (stopped early)"
    print(f"convert.py: wrote {written} frames of {args.input} to {args.output}{stopped}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """``convert.py IN OUT``; returns the exit code (0 done, 2 user mistake, 130, 143)."""
    args = parse(build_parser(), argv)
    return run("convert.py", lambda: convert(args))
