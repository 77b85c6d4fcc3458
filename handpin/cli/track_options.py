"""``track.py``'s options: the source and the cameras, the model, the outputs, the pipeline, the demo.

``handpin.cli.track.build_parser`` puts them, in this order, on the parser it makes; the groups
and their help texts are the ``track.py --help`` output.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from handpin.cli import positive_float, positive_int, seed_int
from handpin.cli.camera_options import add_camera_options
from handpin.cli.track_run import DEBUG_EVERY, DEBUG_FIRST_SECONDS, DEBUG_MAX_IMAGES

if TYPE_CHECKING:
    from handpin.cli import ArgumentParser

DEFAULT_CALIB = "rig.yaml"  # what scripts/calibrate.py stereo is told to write in the README
DEMO_SECONDS = 20.0
WORKING_RANGE = (0.25, 1.5)  # [m] TrackerConfig's default


def add_options(p: ArgumentParser) -> None:
    """All of ``track.py``'s options, in the order ``--help`` lists them."""
    _add_source_options(p)
    _add_model_options(p)
    _add_output_options(p)
    _add_pipeline_options(p)
    _add_demo_options(p)


def _add_source_options(p: ArgumentParser) -> None:
    """``--cams`` or ``--demo``, and the live cameras' settings."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--cams",
        nargs="+",
        metavar="SOURCE",
        help="two camera device indices (0 1), two video files (left.avi right.avi), or one "
        "recording folder (made with --record; its rig and registration are used unless "
        "--calib / --registration are given)",
    )
    src.add_argument("--demo", action="store_true", help="the built-in synthetic stereo scene instead of cameras")
    add_camera_options(p)


def _add_model_options(p: ArgumentParser) -> None:
    """The rig, the colours, the registration and the hand."""
    p.add_argument(
        "--calib",
        metavar="RIG.yaml",
        help=f"stereo calibration (scripts/calibrate.py stereo); default with --cams: ./{DEFAULT_CALIB} if it exists",
    )
    p.add_argument(
        "--colors",
        metavar="LUT.npz",
        help="marker colour table (scripts/calibrate.py colors), used "
        "as it is; default: the default marker colours by chromaticity, the white relative to the scene, "
        "each camera's learnt online from confirmed markers (holds under auto exposure and white balance)",
    )
    p.add_argument(
        "--fixed-colors", action="store_true", help="the default colours as a fixed table (as --paper), not learnt"
    )
    p.add_argument(
        "--registration",
        metavar="REG.yaml",
        help="camera -> model registration; default: hold the neutral pose at the start",
    )
    p.add_argument("--save-registration", metavar="REG.yaml", help="write the registration estimated at the start")
    p.add_argument(
        "--hand-length",
        type=positive_float,
        default=None,
        help="your wrist-crease-to-middle-fingertip length [m] (default 0.20; when given, the prior of the "
        "hand's size: the neutral fit still fits size and proportions, and the registration keeps scale 1)",
    )
    p.add_argument(
        "--side",
        choices=("right", "left"),
        default=None,
        help="the hand you track (default: right, or the side of --shape)",
    )
    p.add_argument(
        "--shape",
        metavar="HAND.yaml",
        help="your own hand's shape (scripts/calibrate.py hand); the registration then keeps scale 1 "
        "and only checks the shape",
    )


def _add_output_options(p: ArgumentParser) -> None:
    """Where the records, the recording, the debug images and the view go; when to stop."""
    p.add_argument(
        "--out",
        action="append",
        metavar="POSES.jsonl|.csv|.bvh|.mcap",
        help="write one record per frame; the extension picks the format (JSONL, CSV, BVH, MCAP: ROS 2 joint "
        "states, /tf and the URDF, extra handpin[ros]); may be given several times; - is JSONL on standard output",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite existing output files (--out, --save-registration) and write into "
        "non-empty --record / --debug-images folders",
    )
    p.add_argument("--udp", metavar="HOST:PORT", help="send one JSON datagram per frame")
    p.add_argument(
        "--lsl",
        metavar="NAME",
        help="a Lab Streaming Layer outlet NAME: joint angles and keypoints per frame (extra handpin[lsl])",
    )
    p.add_argument(
        "--lsl-wait",
        type=positive_float,
        default=None,
        metavar="S",
        help="with --lsl: wait up to S seconds for a consumer (e.g. LabRecorder) before tracking starts",
    )
    p.add_argument(
        "--record",
        metavar="DIR",
        help="record both camera streams, their timestamps, the rig and "
        "(once registered) the registration in DIR; replay with --cams DIR",
    )
    p.add_argument(
        "--debug-images",
        metavar="DIR",
        help="write annotated frames to DIR: every marker-colour "
        "candidate of both cameras, rejected ones with the reason, the pairs chosen",
    )
    p.add_argument(
        "--debug-every",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"with --debug-images: every frame for the first {DEBUG_FIRST_SECONDS:g} s, then one in N "
        f"(default {DEBUG_EVERY}); at most {DEBUG_MAX_IMAGES} images",
    )
    p.add_argument("--no-viz", action="store_true", help="no meshcat viewer")
    p.add_argument(
        "--keep-viewer",
        action="store_true",
        help="keep the viewer open after the run ends, until Ctrl-C (then exit 0: the run was complete)",
    )
    p.add_argument(
        "--viz-url", metavar="URL", help="attach to a running meshcat server (its zmq URL) instead of starting one"
    )
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after N frames")


def _add_pipeline_options(p: ArgumentParser) -> None:
    """The tracker's choices: smoothing, occlusion, working range, the right camera's delay, the paper's pipeline."""
    smooth = p.add_mutually_exclusive_group()
    smooth.add_argument(
        "--smooth",
        dest="smooth",
        action="store_true",
        default=None,
        help="One Euro filter on the joint angles (default for live cameras)",
    )
    smooth.add_argument(
        "--no-smooth",
        dest="smooth",
        action="store_false",
        help="raw joint angles (default for video files and the demo)",
    )
    p.add_argument(
        "--occlusion",
        choices=("predict", "previous", "none"),
        default="predict",
        help="a marker lost by a camera: predicted for a few frames (default), the previous "
        "centroid (the paper), or missing",
    )
    p.add_argument(
        "--working-range",
        type=positive_float,
        nargs=2,
        default=WORKING_RANGE,
        metavar=("NEAR", "FAR"),
        help="nearest and farthest distance of the hand from the cameras [m] (default "
        f"{WORKING_RANGE[0]:g} {WORKING_RANGE[1]:g}): blobs too large or too small for a marker "
        "anywhere in it are not markers",
    )
    p.add_argument(
        "--delay-ms",
        "--skew-ms",
        dest="delay_ms",
        type=_delay_ms,
        default=None,
        metavar="MS",
        help="the right camera's exposure is MS milliseconds after the left one's (negative: before): "
        "compensated, not estimated; 0 for cameras with a shared shutter (default: estimated "
        "from the marker tracks and compensated; the status line and every record show it)",
    )
    p.add_argument(
        "--no-background", action="store_true", help="do not learn static blobs of the marker colours as background"
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the 2004 paper's pipeline: full-table lookup, previous centroid, plain CCD",
    )


def _add_demo_options(p: ArgumentParser) -> None:
    """The demo scene's length, seed and pace."""
    p.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        help=f"length of the demo's sequence [s], its neutral hold included (default {DEMO_SECONDS:g}); "
        "then 2 s at rest",
    )
    p.add_argument("--seed", type=seed_int, default=None, help="random seed of the demo scene (default 0)")
    p.add_argument(
        "--realtime",
        dest="realtime",
        action="store_true",
        default=None,
        help="play the demo at its frame rate (default when the viewer is on)",
    )
    p.add_argument("--fast", dest="realtime", action="store_false", help="run the demo as fast as possible")


def _delay_ms(text: str) -> float:
    """``--delay-ms``: a finite delay within +-1000 ms."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a delay in milliseconds, got {text!r}") from None
    if not abs(value) < 1000.0:  # NaN compares False
        raise argparse.ArgumentTypeError(f"expected a delay in milliseconds within +-1000, got {text!r}")
    return value
