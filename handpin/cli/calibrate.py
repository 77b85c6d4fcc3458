"""``scripts/calibrate.py``: stereo rig, marker colour and hand shape calibration."""

from __future__ import annotations

from typing import Sequence

from handpin.cli import dispatch

SUBCOMMANDS = {
    "stereo": ("handpin.cli.calibrate_stereo", "chessboard stereo calibration -> rig.yaml"),
    "colors": (
        "handpin.cli.calibrate_colors",
        "marker colour look-up table from sample pixels -> lut.npz; "
        "--check IMAGE: the marker candidates a table finds in one image",
    ),
    "hand": (
        "handpin.cli.calibrate_hand",
        "your own hand's shape from a guided range of motion (or --from-keypoints FILE.npy) -> my_hand.yaml",
    ),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run one calibration subcommand (stereo, colors, hand); returns the exit code."""
    return dispatch("calibrate.py", __doc__, SUBCOMMANDS, argv)
