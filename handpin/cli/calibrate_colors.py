r"""``calibrate.py colors``: a marker colour table from sample pixels of your own markers.

Each ``--points`` / ``--mask`` belongs to the ``--image`` before it::

    calibrate.py colors --image left.png --points 'wrist=320,240;thumb=300,200;...' \
                        --image right.png --points 'wrist=...' --mask ring=right_ring.png \
                        --out lut.npz

``--points NAME=X,Y;...`` samples a disc of ``--radius`` px around each point
(x right, y down, pixels); ``--mask NAME=PATH`` samples the non-zero pixels of a
mask image of the same size. NAME is a marker (wrist, thumb, index, middle,
ring, little) or ``background`` (pixels that must stay unlabelled, e.g. skin).
All six markers need samples. The report gives, per marker, the pixels sampled
and the share of them the new table labels as that marker, and per image the
pixels it labels and the largest blob's size and centroid.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Sequence, TypedDict

import cv2
import numpy as np

from handpin.cli import EXIT_OK, positive_float
from handpin.exceptions import InputError
from handpin.vision.blobs import find_markers
from handpin.vision.lut import BACKGROUND, DEFAULT_THRESHOLD, MARKER_NAMES, ColorLUT

if TYPE_CHECKING:
    from handpin.types import Image

SAMPLE_NAMES = MARKER_NAMES + (BACKGROUND,)


class _Group(TypedDict):
    """One ``--image`` and the ``--points`` / ``--mask`` options that follow it."""

    image: str
    points: list[str]
    masks: list[str]


class _NewImage(argparse.Action):
    """``--image PATH``: start a group that the following --points/--mask belong to."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 value: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        groups: list[_Group] = getattr(namespace, "groups", None) or []
        groups.append({"image": str(value), "points": [], "masks": []})
        namespace.groups = groups


class _ToLastImage(argparse.Action):
    """``--points`` / ``--mask``: add to the most recent ``--image``."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 value: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        groups: list[_Group] | None = getattr(namespace, "groups", None)
        if not groups:
            parser.error(f"{option_string} must follow the --image it refers to")
        key: Literal["points", "masks"] = "points" if self.dest == "points" else "masks"
        groups[-1][key].append(str(value))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``calibrate.py colors``."""
    doc = __doc__ or ""
    parser.description = doc.split("\n\n")[0]
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "\n\n".join(doc.split("\n\n")[1:])
    parser.add_argument("--image", action=_NewImage, dest="groups", metavar="PATH", required=True,
                        help="an image of the markers (repeatable)")
    parser.add_argument("--points", action=_ToLastImage, dest="points", metavar="NAME=X,Y;...",
                        help="sample points in the last --image, e.g. 'wrist=320,240;thumb=300,200'")
    parser.add_argument("--mask", action=_ToLastImage, dest="masks", metavar="NAME=PATH",
                        help="a mask of the last --image whose non-zero pixels are NAME's samples")
    parser.add_argument("--radius", type=positive_float, default=4.0,
                        help="radius of the sampled disc around each point [px] (default 4)")
    parser.add_argument("--threshold", type=positive_float, default=DEFAULT_THRESHOLD,
                        help=f"size of each colour region [standard deviations] (default {DEFAULT_THRESHOLD:g})")
    parser.add_argument("--out", type=Path, required=True, metavar="LUT.npz", help="the colour table to write")


def _read_image(path: str, flags: int, what: str) -> Image:
    if not Path(path).is_file():
        raise InputError(f"{what} {path} does not exist")
    image = cv2.imread(path, flags)
    if image is None:
        raise InputError(f"{what} {path} could not be read as an image")
    return np.asarray(image, dtype=np.uint8)  # already 8-bit: these flags read 8 bits per channel


def _name(name: str, where: str) -> str:
    if name not in SAMPLE_NAMES:
        raise InputError(f"{where}: unknown marker name {name!r}; expected one of {', '.join(SAMPLE_NAMES)}")
    return name


def parse_points(spec: str) -> list[tuple[str, float, float]]:
    """``'wrist=320,240;thumb=300.5,200'`` -> [(name, x, y), ...] [px]."""
    points = []
    for item in filter(None, (part.strip() for part in spec.split(";"))):
        name, _, xy = item.partition("=")
        try:
            x, y = (float(v) for v in xy.split(","))
        except ValueError:
            raise InputError(f"--points: expected NAME=X,Y[;NAME=X,Y ...], got {item!r}") from None
        points.append((_name(name.strip(), "--points"), x, y))
    if not points:
        raise InputError(f"--points: expected NAME=X,Y[;NAME=X,Y ...], got {spec!r}")
    return points


def _disc(image: Image, x: float, y: float, radius: float) -> Image:
    """(N, 3) pixels of ``image`` within ``radius`` px of (x, y)."""
    height, width = image.shape[:2]
    x0, x1 = max(int(np.floor(x - radius)), 0), min(int(np.ceil(x + radius)) + 1, width)
    y0, y1 = max(int(np.floor(y - radius)), 0), min(int(np.ceil(y + radius)) + 1, height)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    inside = np.hypot(xs - x, ys - y) <= radius
    return image[y0:y1, x0:x1][inside]


def collect_samples(groups: list[_Group], radius: float) -> tuple[dict[str, Image], list[tuple[str, Image]]]:
    """(name -> (N, 3) uint8 BGR samples, [(image path, image), ...]) from the parsed groups."""
    samples: dict[str, list[Image]] = {}
    loaded: list[tuple[str, Image]] = []
    for group in groups:
        path = group["image"]
        image = _read_image(path, cv2.IMREAD_COLOR, "image")
        height, width = image.shape[:2]
        loaded.append((path, image))
        for spec in group["points"]:
            for name, x, y in parse_points(spec):
                if not (-0.5 <= x < width - 0.5 and -0.5 <= y < height - 0.5):
                    raise InputError(f"--points: {name}={x:g},{y:g} is outside image {path} "
                                     f"({width} x {height} px)")
                samples.setdefault(name, []).append(_disc(image, x, y, radius))
        for spec in group["masks"]:
            name, _, mask_path = spec.partition("=")
            if not mask_path:
                raise InputError(f"--mask: expected NAME=PATH, got {spec!r}")
            name = _name(name.strip(), "--mask")
            mask = _read_image(mask_path, cv2.IMREAD_GRAYSCALE, "mask")
            if mask.shape != (height, width):
                raise InputError(f"mask {mask_path} is {mask.shape[1]} x {mask.shape[0]} px, "
                                 f"expected the size of image {path} ({width} x {height} px)")
            if not mask.any():
                raise InputError(f"mask {mask_path} has no non-zero pixels")
            samples.setdefault(name, []).append(image[mask > 0])
    return {name: np.concatenate(parts) for name, parts in samples.items()}, loaded


def _report(lut: ColorLUT, samples: dict[str, Image], loaded: list[tuple[str, Image]]) -> None:
    print(f"{'marker':10s} {'sampled px':>10s} {'labelled as it':>14s}")
    for k, name in enumerate(SAMPLE_NAMES, start=1):
        if name not in samples:
            continue
        px = samples[name]
        want = 0 if name == BACKGROUND else k
        share = np.mean(lut.table[px[:, 2], px[:, 1], px[:, 0]] == want)
        print(f"{name:10s} {len(px):10d} {100 * share:13.1f}%")
    for path, image in loaded:
        labels = lut.label(image)
        counts = np.bincount(labels.ravel(), minlength=len(MARKER_NAMES) + 1)
        det = find_markers(labels)
        print(f"\n{path}: pixels labelled, largest blob [px] at centroid (x, y) [px]")
        for k, name in enumerate(MARKER_NAMES):
            where = (f"{det.areas[k]:7d} at ({det.centroids[k, 0]:.1f}, {det.centroids[k, 1]:.1f})"
                     if det.seen[k] else "      - not found")
            print(f"  {name:8s} {counts[k + 1]:8d}  {where}")


def run(args: argparse.Namespace) -> int:
    """Build the table from the samples, report how it labels them, and write it."""
    if args.out.suffix != ".npz":
        raise InputError(f"--out {args.out}: a colour table is written as .npz")
    samples, loaded = collect_samples(args.groups, args.radius)
    lut = ColorLUT.from_samples(samples, threshold=args.threshold)
    lut.meta["images"] = [path for path, _ in loaded]
    _report(lut, samples, loaded)
    path = lut.save(args.out)
    print(f"\nwrote {path}")
    return EXIT_OK
