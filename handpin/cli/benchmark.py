"""``scripts/benchmark.py``: measured speed and accuracy, printed as tables.

Every number in the README comes from one of these subcommands.
"""

from __future__ import annotations

from typing import Sequence

from handpin.cli._subcommands import dispatch

SUBCOMMANDS = {
    "ik": ("handpin.bench.ik", "CCD vs damped least squares on seeded natural motions"),
    "vision": ("handpin.bench.vision", "marker detection per stereo pair: full-table lookup vs ours"),
    "e2e": ("handpin.bench.e2e", "whole pipeline fps from two images to joint angles"),
    "clutter": ("handpin.bench.clutter", "registration, accuracy and wrong blobs in a cluttered room"),
    "shape": ("handpin.bench.shape", "calibrate_shape and tracking on a population of hands"),
    "cameras": ("handpin.bench.cameras", "late right camera and drifting exposure / white balance, with and "
                "without delay compensation"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run one benchmark subcommand (ik, vision, e2e, clutter, shape, cameras); returns the exit code."""
    return dispatch("benchmark.py", __doc__, SUBCOMMANDS, argv)
