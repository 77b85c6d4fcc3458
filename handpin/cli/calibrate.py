"""``scripts/calibrate.py``: stereo rig and marker colour calibration."""

from __future__ import annotations

from typing import Sequence

from handpin.cli._subcommands import dispatch

SUBCOMMANDS = {
    "stereo": ("handpin.cli.calibrate_stereo", "chessboard stereo calibration -> rig.yaml"),
    "colors": ("handpin.cli.calibrate_colors", "marker colour look-up table from sample pixels -> lut.npz"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run one calibration subcommand (stereo, colors); returns the exit code."""
    return dispatch("calibrate.py", __doc__, SUBCOMMANDS, argv)
