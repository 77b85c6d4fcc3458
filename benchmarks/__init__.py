"""``scripts/benchmark.py``: measured speed and accuracy, printed as tables.

Every number in the README comes from one of these subcommands.
"""

from __future__ import annotations

from typing import Sequence

from handpin.cli import dispatch

# Each subcommand is one module here (``add_arguments``, ``run``; ``camera_conditions`` holds the runs of
# ``cameras``); they run from a checkout, not from the installed package, and use handpin's public names only.
SUBCOMMANDS = {
    "ik": ("benchmarks.ik", "CCD vs damped least squares on seeded natural motions"),
    "vision": ("benchmarks.vision", "marker detection per stereo pair: full-table lookup vs ours"),
    "e2e": ("benchmarks.e2e", "whole pipeline fps from two images to joint angles"),
    "clutter": ("benchmarks.clutter", "registration, accuracy and wrong blobs in a cluttered room"),
    "shape": ("benchmarks.shape", "calibrate_shape and tracking on a population of hands"),
    "hands": ("benchmarks.hands", "real-proportioned hands: registered from the neutral hold, calibrated, tracked"),
    "unseen": ("benchmarks.unseen", "the 15 joints six targets leave to the priors, with the person's fitted shape"),
    "cameras": (
        "benchmarks.cameras",
        "late right camera and drifting exposure / white balance, with and without delay compensation",
    ),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run one benchmark subcommand (ik, vision, e2e, clutter, shape, hands, unseen, cameras); returns the exit code."""
    return dispatch("benchmark.py", __doc__, SUBCOMMANDS, argv)
