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

What the tracker's detector sees in one image, with a table (``--colors``,
default: the default marker colours)::

    calibrate.py colors --check left.png --calib rig.yaml [--colors lut.npz] [--out-image seen.png]

prints every blob of each marker colour -- position, area, fill, elongation,
colour distance, accepted or why not -- and draws them into
``left_candidates.png`` next to the image (or ``--out-image``). Whether a blob
is marker-sized depends on the camera's focal length: ``--calib`` gives it
(``--camera right`` for the rig's right camera), else a stated assumption is used.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Sequence, TypedDict

import cv2
import numpy as np

from handpin.cli import EXIT_OK, positive_float
from handpin.exceptions import InputError
from handpin.io.output_paths import check_output_file
from handpin.vision.blobs import find_markers
from handpin.vision.lut import BACKGROUND, DEFAULT_THRESHOLD, MARKER_NAMES, ColorLUT
from handpin.vision.marker_gate import WORKING_RANGE, MarkerGate
from handpin.vision.stereo import CAMERAS

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.candidate import Candidate

SAMPLE_NAMES = MARKER_NAMES + (BACKGROUND,)
ASSUMED_FOV_DEG = 60.0  # [deg] horizontal field of view assumed without --calib (a common webcam's)


class _Group(TypedDict):
    """One ``--image`` and the ``--points`` / ``--mask`` options that follow it."""

    image: str
    points: list[str]
    masks: list[str]


class _NewImage(argparse.Action):
    """``--image PATH``: start a group that the following --points/--mask belong to."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        value: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        groups: list[_Group] = getattr(namespace, "groups", None) or []
        groups.append({"image": str(value), "points": [], "masks": []})
        namespace.groups = groups


class _ToLastImage(argparse.Action):
    """``--points`` / ``--mask``: add to the most recent ``--image``."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        value: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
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
    parser.add_argument(
        "--image", action=_NewImage, dest="groups", metavar="PATH", help="an image of the markers (repeatable)"
    )
    parser.add_argument(
        "--points",
        action=_ToLastImage,
        dest="points",
        metavar="NAME=X,Y;...",
        help="sample points in the last --image, e.g. 'wrist=320,240;thumb=300,200'",
    )
    parser.add_argument(
        "--mask",
        action=_ToLastImage,
        dest="masks",
        metavar="NAME=PATH",
        help="a mask of the last --image whose non-zero pixels are NAME's samples",
    )
    parser.add_argument(
        "--radius",
        type=positive_float,
        default=4.0,
        help="radius of the sampled disc around each point [px] (default 4)",
    )
    parser.add_argument(
        "--threshold",
        type=positive_float,
        default=DEFAULT_THRESHOLD,
        help=f"size of each colour region [standard deviations] (default {DEFAULT_THRESHOLD:g})",
    )
    parser.add_argument("--out", type=Path, metavar="LUT.npz", help="the colour table to write")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    _add_check_arguments(parser)


def _add_check_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--check`` group: what the tracker's detector sees in one image, with a table."""
    check = parser.add_argument_group("checking a table on one image (--check)")
    check.add_argument(
        "--check",
        metavar="IMAGE",
        help="print and draw the marker candidates the tracker's detector finds in IMAGE, instead of building a table",
    )
    check.add_argument(
        "--colors", metavar="LUT.npz", help="the colour table to check (default: the default marker colours)"
    )
    check.add_argument(
        "--calib",
        metavar="RIG.yaml",
        help="the stereo calibration: its focal length says how "
        f"large a marker looks (default: a {ASSUMED_FOV_DEG:g} degree horizontal field of view)",
    )
    check.add_argument(
        "--camera", choices=CAMERAS, default="left", help="which camera of --calib took IMAGE (default left)"
    )
    check.add_argument(
        "--working-range",
        type=positive_float,
        nargs=2,
        metavar=("NEAR", "FAR"),
        default=WORKING_RANGE,
        help="nearest and farthest marker distance from the camera [m] "
        f"(default {WORKING_RANGE[0]:g} {WORKING_RANGE[1]:g})",
    )
    check.add_argument(
        "--out-image",
        type=Path,
        metavar="PNG",
        help="the annotated image to write (default: IMAGE_candidates.png next to IMAGE)",
    )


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
                    raise InputError(f"--points: {name}={x:g},{y:g} is outside image {path} ({width} x {height} px)")
                samples.setdefault(name, []).append(_disc(image, x, y, radius))
        for spec in group["masks"]:
            name, _, mask_path = spec.partition("=")
            if not mask_path:
                raise InputError(f"--mask: expected NAME=PATH, got {spec!r}")
            name = _name(name.strip(), "--mask")
            mask = _read_image(mask_path, cv2.IMREAD_GRAYSCALE, "mask")
            if mask.shape != (height, width):
                raise InputError(
                    f"mask {mask_path} is {mask.shape[1]} x {mask.shape[0]} px, "
                    f"expected the size of image {path} ({width} x {height} px)"
                )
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
            where = (
                f"{det.areas[k]:7d} at ({det.centroids[k, 0]:.1f}, {det.centroids[k, 1]:.1f})"
                if det.seen[k]
                else "      - not found"
            )
            print(f"  {name:8s} {counts[k + 1]:8d}  {where}")


def run(args: argparse.Namespace) -> int:
    """Build the table from the samples, report how it labels them, and write it (or ``--check`` an image)."""
    building = [option for option, given in (("--image", args.groups), ("--out", args.out)) if given]
    checking = [
        option
        for option, given in (("--colors", args.colors), ("--calib", args.calib), ("--out-image", args.out_image))
        if given
    ]
    if args.check is not None:
        if building:
            raise InputError(
                f"--check looks at one image with an existing table (--colors); {building[0]} is "
                "for building a new table: give one or the other"
            )
        return check_image(args)
    if checking:
        raise InputError(f"{checking[0]} is for --check IMAGE")
    if not args.groups:
        raise InputError(
            "give --image PATH with --points/--mask samples and --out LUT.npz to build a table, "
            "or --check IMAGE to see what a table finds"
        )
    if args.out is None:
        raise InputError("--out LUT.npz is needed: the colour table to write")
    if args.out.suffix != ".npz":
        raise InputError(f"--out {args.out}: a colour table is written as .npz")
    check_output_file(args.out, "--out", args.force)
    samples, loaded = collect_samples(args.groups, args.radius)
    lut = ColorLUT.from_samples(samples, threshold=args.threshold)
    lut.meta["images"] = [path for path, _ in loaded]
    _report(lut, samples, loaded)
    path = lut.save(args.out)
    print(f"\nwrote {path}")
    return EXIT_OK


# ---------------------------------------------------------------- --check IMAGE
def _assumed_focal(width: int) -> float:
    """Focal length [px] of a camera of :data:`ASSUMED_FOV_DEG` horizontal field of view, ``width`` px wide."""
    return 0.5 * width / math.tan(math.radians(ASSUMED_FOV_DEG) / 2)


def _gate(args: argparse.Namespace, image: Image, diameter: float) -> tuple[MarkerGate, str]:
    """The size gate for ``--check`` and a line saying where its focal length comes from."""
    from handpin.vision.stereo import StereoRig

    height, width = image.shape[:2]
    working_range = (float(args.working_range[0]), float(args.working_range[1]))
    if args.calib is None:
        focal = _assumed_focal(width)
        return MarkerGate(diameter, focal, working_range), (
            f"no --calib: assuming a focal length of {focal:.0f} px (a {ASSUMED_FOV_DEG:g} degree horizontal field "
            f"of view at {width} px wide); give --calib RIG.yaml for your camera's own"
        )
    rig = StereoRig.load(args.calib)
    if tuple(rig.image_size) != (width, height):
        raise InputError(
            f"image {args.check} is {width}x{height} px but {args.calib} was calibrated at "
            f"{rig.image_size[0]}x{rig.image_size[1]}"
        )
    gate = MarkerGate.for_camera(rig, args.camera, diameter, working_range)
    return gate, f"focal length {gate.focal_px:.0f} px: the {args.camera} camera of {args.calib}"


def _measure(value: float, spec: str) -> str:
    return "-" if not math.isfinite(value) else format(value, spec)


def _candidate_line(candidate: Candidate, verdict: str) -> str:
    """One row of the --check table."""
    x, y = candidate.uv
    return (
        f"  {x:7.1f} {y:7.1f} {candidate.area:7d} {_measure(candidate.fill, '5.2f'):>5s} "
        f"{_measure(candidate.elongation, '6.2f'):>6s} {_measure(candidate.color_distance, '7.1f'):>7s}  {verdict}"
    )


def check_image(args: argparse.Namespace) -> int:
    """``--check IMAGE``: print every candidate per colour and write the annotated image."""
    from handpin.model import load_hand
    from handpin.vision.candidates import CandidateDetector
    from handpin.vision.chroma import ChromaModel
    from handpin.vision.colors import load_colors
    from handpin.vision.debug import draw_candidates

    image = _read_image(args.check, cv2.IMREAD_COLOR, "image")
    out_image: Path = args.out_image or Path(args.check).with_name(f"{Path(args.check).stem}_candidates.png")
    if not out_image.parent.is_dir():
        raise InputError(f"--out-image {out_image}: folder {out_image.parent} does not exist")
    lut = load_colors(args.colors)
    if isinstance(lut, ChromaModel):  # the white's threshold follows the image's brightness, as when tracking
        lut.observe(image)
    diameter = 2.0 * load_hand().marker_offset  # the model's marker, as the tracker gates it
    gate, focal = _gate(args, image, diameter)
    near, far = gate.working_range
    candidates = CandidateDetector(lut, gate, background=False).detect(image)
    height, width = image.shape[:2]
    print(f"{args.check}: {width}x{height} px, colour table {args.colors or 'default (adaptive)'}")
    print(focal)
    print(
        f"a {diameter * 1000:g} mm marker {near:g} to {far:g} m away: blobs of {gate.min_area} to "
        f"{gate.max_area} px may be markers"
    )
    chosen = np.full((len(MARKER_NAMES), 2), np.nan)
    for k, name in enumerate(MARKER_NAMES):
        accepted = candidates.accepted[k]
        rejected = [c for c in candidates.rejected if c.marker == k]
        print(f"\n{name}: {len(accepted)} accepted, {len(rejected)} rejected")
        if not accepted and not rejected:
            continue
        print(f"  {'x [px]':>7s} {'y [px]':>7s} {'area':>7s} {'fill':>5s} {'elong.':>6s} {'colour':>7s}")
        for i, candidate in enumerate(accepted):
            print(_candidate_line(candidate, "accepted" + (" (the largest: drawn as chosen)" if i == 0 else "")))
        for candidate in rejected:
            print(_candidate_line(candidate, f"rejected: {candidate.reason}"))
        if accepted:
            chosen[k] = accepted[0].uv
    found = [name for name, accepted in zip(MARKER_NAMES, candidates.accepted, strict=True) if accepted]
    missing = [name for name in MARKER_NAMES if name not in found]
    print(
        f"\nmarkers with a candidate: {', '.join(found) or 'none'}"
        + (f"; none for: {', '.join(missing)}" if missing else "")
    )
    if not cv2.imwrite(str(out_image), draw_candidates(image, candidates, chosen)):
        raise InputError(f"--out-image {out_image}: cannot write the image (is the extension one OpenCV knows?)")
    print(f"wrote {out_image}")
    return EXIT_OK
