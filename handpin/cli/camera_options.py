"""The live cameras' settings on the command line, and a rig fitted to the images they give.

``track.py``, ``calibrate.py stereo`` and ``calibrate.py hand`` share them:
``--capture-size WxH``, ``--capture-fps N`` (and for tracking, exposure and white
balance), checked against the sources; a rig calibrated at another image size of
the same aspect ratio is scaled to the images with a note, any other is refused.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Sequence

from handpin.cli import positive_float
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.io.camera_source import CameraControls
    from handpin.vision.stereo import StereoRig


def size_spec(text: str) -> tuple[int, int]:
    """Argparse type: ``WIDTHxHEIGHT`` in pixels, e.g. ``1280x720``."""
    width, sep, height = text.lower().partition("x")
    if not (sep and width.strip().isdigit() and height.strip().isdigit() and int(width) > 0 and int(height) > 0):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 1280x720, got {text!r}")
    return int(width), int(height)


def add_camera_options(parser: argparse.ArgumentParser, exposure: bool = True) -> None:
    """The camera settings group: capture size and rate, and with ``exposure`` exposure and white balance."""
    cams = parser.add_argument_group(
        "camera settings (--cams with device indices; set when the cameras open"
        + (", lock exposure and white balance so the marker colours stay put)" if exposure else ")")
    )
    cams.add_argument(
        "--capture-size",
        type=size_spec,
        default=None,
        metavar="WxH",
        help="the capture size, e.g. 1280x720 (the camera takes its nearest mode; what it gives is printed)",
    )
    cams.add_argument(
        "--capture-fps",
        type=positive_float,
        default=None,
        metavar="FPS",
        help="the capture rate [frames/s], e.g. 60 (likewise)",
    )
    if not exposure:
        return
    cams.add_argument(
        "--exposure",
        type=float,
        default=None,
        metavar="E",
        help="a fixed exposure in the camera driver's units (Linux V4L2: steps of 100 us, e.g. 100; "
        "Windows: log2 seconds, e.g. -6); turns auto exposure off",
    )
    cams.add_argument(
        "--white-balance",
        type=positive_float,
        default=None,
        metavar="K",
        help="a fixed white balance [K], e.g. 4500; turns auto white balance off",
    )
    cams.add_argument(
        "--auto-exposure",
        choices=("on", "off"),
        default=None,
        help="the camera's auto exposure on or off (off: the driver's manual exposure; --exposure chooses it)",
    )


def camera_controls(args: argparse.Namespace, cams: Sequence[str] | None, demo: bool = False) -> CameraControls | None:
    """The settings of :func:`add_camera_options` for two cameras ``cams``; an InputError for any other source."""
    options = (
        ("--capture-size", "capture_size"),
        ("--capture-fps", "capture_fps"),
        ("--exposure", "exposure"),
        ("--white-balance", "white_balance"),
        ("--auto-exposure", "auto_exposure"),
    )
    given = [option for option, name in options if getattr(args, name, None) is not None]
    if not given:
        return None
    if not cams or not all(str(c).strip().isdigit() for c in cams):
        source = "--demo" if demo else "video files"
        capture = [g.startswith("--capture") for g in given]
        what = (
            "capture size and rate"
            if all(capture)
            else "exposure or white balance"
            if not any(capture)
            else "capture size, rate, exposure or white balance"
        )
        raise InputError(
            f"{', '.join(given)} set{'s' if len(given) == 1 else ''} live cameras (--cams 0 1); "
            f"{source} cannot change {'their' if not demo else 'its'} {what}"
        )
    from handpin.io.camera_source import CameraControls

    auto = getattr(args, "auto_exposure", None)
    return CameraControls(
        auto_exposure=None if auto is None else auto == "on",
        exposure=getattr(args, "exposure", None),
        white_balance=getattr(args, "white_balance", None),
        size=args.capture_size,
        fps=args.capture_fps,
    )


def fit_rig(rig: StereoRig, image_size: tuple[int, int], calib: str, prog: str, live: bool) -> StereoRig:
    """``rig`` for the sources' images: itself, scaled to another size of its aspect ratio (a note), else refused.

    The refusal is one line naming both sizes and the fixes; ``live``: the cameras can be asked for the rig's size.
    """
    (w, h), (rw, rh) = image_size, rig.image_size
    if (w, h) == (rw, rh):
        return rig
    what = "the cameras give" if live else "the videos are"
    try:
        scaled = rig.scaled((w, h))
    except InputError:
        fix = f"--capture-size {rw}x{rh}, or " if live else ""
        raise InputError(
            f"{what} {w}x{h} images but {calib} was calibrated at {rw}x{rh}, another aspect ratio: "
            f"{fix}calibrate at {w}x{h} (calibrate.py stereo{f' --capture-size {w}x{h}' if live else ''})"
        ) from None
    print(
        f"{prog}: note: {calib} was calibrated at {rw}x{rh}; {what} {w}x{h} images, the same aspect ratio, "
        "so its focal lengths and principal points are scaled to them",
        file=sys.stderr,
    )
    return scaled
