"""The left x right candidate pairs of every marker, triangulated and checked: what the assignment chooses among.

:func:`all_pairs` triangulates every pair of each marker's candidates in one call and checks each: the
epipolar constraint, the reprojection error, the depth within the working volume and, with the marker's
diameter, the blobs' areas at that depth, allowing for the motion smear both cameras see
(``docs/vision.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.types import FloatArray
    from handpin.vision.candidate import CameraCandidates, Candidate
    from handpin.vision.stereo import StereoRig

__all__ = [
    "DIAMETER_RANGE",
    "MAX_AREA_RATIO",
    "MOTION_FRAMES",
    "SMEAR_SLACK",
    "STILL_SMEAR",
    "Pairs",
    "all_pairs",
    "fits_marker",
    "motion_smear",
    "within_bead_range",
]

# With the marker's diameter given, a blob may be at most this many times the area of the marker's disc at the
# pair's distance, times what a linear motion smear of the blob's elongation adds (docs/tracking.md): larger is a
# marker merged with a blob of its colour behind it, whose centroid is off.
MAX_AREA_RATIO = 1.4
# Both cameras see the same smear: the smear a blob's elongation claims counts only up to the other camera's
# smear plus this many marker diameters where the marker's motion in the two views is unknown (the two views of
# one motion differ by the angle between the cameras' rays, a small fraction of the smear; docs/vision.md). An
# elongated blob beside a round one is a merged blob. Where the motion is known in both views, the two smears
# differ by no more than the two image motions do over the exposure (MOTION_FRAMES times their difference in a
# frame: what the angle between the rays and a motion in depth make of one motion), plus STILL_SMEAR.
SMEAR_SLACK = 1.0
# The markers' real diameter may differ from the nominal one (beads of 10-16 mm for a nominal 10): the size check
# uses the frame's own markers' size, measured on the pairs that fit the stereo geometry (the upper median of
# the markers' best pairs, so one or two merged markers do not move it), within this range of the nominal
# diameter; with fewer than SIZE_MARKERS markers measured, the diameter recent frames showed (the tracker's median
# of them), else the nominal one: a hand half out of the frame keeps its beads' size (docs/tracking.md).
DIAMETER_RANGE = (1.0, 1.6)
SIZE_MARKERS = 3
# A smear is the marker's motion during the exposure, at most a frame: with the marker's image motion since the
# last frame known, a blob may claim no more smear than MOTION_FRAMES times that motion (it may speed up), plus
# the elongation a still ball shows off the optical axis (its outline an ellipse of aspect 1 / cos), plus
# STILL_SMEAR diameters (a rim of colour bleed, a ragged edge); an elongated blob of a still marker is a merged
# one (docs/vision.md).
MOTION_FRAMES = 1.5
STILL_SMEAR = 0.3


@dataclass
class Pairs:
    """Every left x right candidate pair of every marker, flat, with what the checks found."""

    marker: np.ndarray  # (P,) marker index
    il: np.ndarray  # (P,) index into the left candidates of that marker
    ir: np.ndarray  # (P,) into the right ones
    uv_l: FloatArray  # (P, 2) [px]
    uv_r: FloatArray
    points: FloatArray  # (P, 3) [m] left-camera frame (NaN where the pair failed the stereo checks)
    epipolar_px: FloatArray  # (P,) [px] as Triangulation has them
    reprojection_px: FloatArray  # (P,) [px]
    epipolar_ok: list[bool]  # per pair
    stereo_ok: list[bool]  # the stereo checks (epipolar, reprojection, in front)
    inside: list[bool]  # the depth is inside the working volume
    sized: list[bool]  # the blobs' areas fit the marker at that distance (True without a diameter)
    # the same as Python rows, for the per-pair loops (numpy's per-call cost would dominate on a few pairs)
    index_rows: list[tuple[int, int]]  # (il, ir) per pair
    point_rows: list[list[float]]  # points
    epipolar_rows: list[float]
    reprojection_rows: list[float]
    diameter: float | None = None  # [m] the markers' diameter the size check used this frame; None = no check


def all_pairs(
    rig: StereoRig,
    left: CameraCandidates,
    right: CameraCandidates,
    depth: tuple[float, float],
    max_epipolar_px: float,
    max_reprojection_px: float,
    diameter: float | None,
    motion_px: tuple[FloatArray, FloatArray] | None = None,
    views_differ_px: FloatArray | None = None,
    shown_diameter: float | None = None,
) -> Pairs:
    """Every marker's left x right pairs, triangulated and checked in one call.

    ``motion_px``: per camera (6,) [px] each marker's image motion in a frame (NaN / None = unknown), which bounds
    the smear its blobs may claim (``MOTION_FRAMES``); ``views_differ_px``: (6,) [left px] how far the two views'
    motions differ (None = unknown: ``SMEAR_SLACK``), which bounds how much their smears may differ;
    ``shown_diameter``: [m] the beads' size recent frames showed, for a frame of fewer than ``SIZE_MARKERS`` pairs.
    """
    found = [
        (k, i, j, cl, cr)
        for k, (a, b) in enumerate(zip(left.accepted, right.accepted, strict=True))
        for i, cl in enumerate(a)
        for j, cr in enumerate(b)
    ]
    if not found:
        return _no_pairs(None if diameter is None else _fallback(diameter, shown_diameter))
    marker, il, ir = [f[0] for f in found], [f[1] for f in found], [f[2] for f in found]
    uv_l, uv_r = [f[3].uv for f in found], [f[4].uv for f in found]
    uvs_l, uvs_r = np.array(uv_l, dtype=np.float64), np.array(uv_r, dtype=np.float64)
    tri = rig.triangulate_checked(
        uvs_l, uvs_r, max_reprojection_px=max_reprojection_px, max_epipolar_px=max_epipolar_px
    )
    valid, point_rows = tri.valid.tolist(), tri.points.tolist()  # plain Python: numpy's per-call cost dominates
    inside = [depth[0] <= z <= depth[1] for _, _, z in point_rows]  # False for NaN (failed) rows
    sized, frame_diameter = (
        ([True] * len(point_rows), None)
        if diameter is None
        else _sized(rig, valid, point_rows, found, diameter, (motion_px, views_differ_px), shown_diameter)
    )
    epipolar = tri.epipolar_px.tolist()
    return Pairs(
        np.array(marker),
        np.array(il),
        np.array(ir),
        uvs_l,
        uvs_r,
        tri.points,
        tri.epipolar_px,
        tri.reprojection_px,
        [e <= max_epipolar_px for e in epipolar],
        valid,
        inside,
        sized,
        list(zip(il, ir, strict=True)),
        point_rows,
        epipolar,
        tri.reprojection_px.tolist(),
        frame_diameter,
    )


def fits_marker(
    area: float, elongation: float, focal_px: float, z: float, diameter: float, most_smear: float = math.inf
) -> bool:
    """Whether one blob of ``area`` px and ``elongation`` fits a marker of ``diameter`` [m] at depth ``z`` [m].

    The pairs' size check (``MAX_AREA_RATIO``, the blob's own smear up to ``most_smear`` diameters, what its
    motion allows: :func:`motion_smear`) for a blob with no partner: larger is a marker merged with a blob of its
    colour, whose centroid is off.
    """
    return z > 0 and area <= _largest_area(focal_px * diameter / z, min(_smear(elongation), most_smear))


def _fallback(nominal: float, shown: float | None) -> float:
    """[m] the size check's diameter with too few pairs to measure it: the one recent frames showed, else nominal.

    Within ``DIAMETER_RANGE`` x ``nominal``.
    """
    if shown is None or not shown > 0:
        return nominal
    return within_bead_range(shown, nominal)


def within_bead_range(diameter: float, nominal: float) -> float:
    """[m] ``diameter`` clipped into ``DIAMETER_RANGE`` x ``nominal``, the range of real beads."""
    return min(max(diameter, DIAMETER_RANGE[0] * nominal), DIAMETER_RANGE[1] * nominal)


def _no_pairs(diameter: float | None) -> Pairs:
    """No pair at all; the size check's diameter is the fallback one (no pair to estimate it from)."""
    empty = np.zeros(0, np.intp)
    no: list[bool] = []
    return Pairs(
        empty, empty, empty, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
        no, [], [], [], [], [], [], [], diameter,
    )  # fmt: skip


def _smears(elongation_left: float, elongation_right: float, slack: float = SMEAR_SLACK) -> tuple[float, float]:
    """The smears (L / d) the two blobs' size checks allow: each at most the other's plus ``slack`` diameters."""
    smear_l, smear_r = _smear(elongation_left), _smear(elongation_right)
    return min(smear_l, smear_r + slack), min(smear_r, smear_l + slack)


def _slack(differ_px: float, focal_px: float, z: float, diameter: float) -> float:
    """[diameters] how much the two views' smears may differ, for image motions ``differ_px`` apart in a frame.

    ``focal_px`` and ``z`` [m]: the left camera's focal length and the pair's depth; ``diameter`` [m]. Unknown
    (NaN) differences, or depths: ``SMEAR_SLACK``.
    """
    if not (differ_px >= 0.0 and z > 0):
        return SMEAR_SLACK
    return min(SMEAR_SLACK, STILL_SMEAR + MOTION_FRAMES * differ_px * z / (focal_px * diameter))


def _sized(
    rig: StereoRig,
    valid: list[bool],
    points: list[list[float]],
    found: list[tuple[int, int, int, Candidate, Candidate]],
    nominal: float,
    motion: tuple[tuple[FloatArray, FloatArray] | None, FloatArray | None],
    shown: float | None = None,
) -> tuple[list[bool], float]:
    """Per pair: whether both blobs' areas fit the frame's marker diameter at its distance (invalid pairs pass).

    ``found``: per pair (marker, left index, right index, left candidate, right candidate). ``motion``: per camera
    each marker's image motion, and how far the two views' motions differ (``all_pairs``' ``motion_px`` and
    ``views_differ_px``). The smear each blob claims counts only up to what its marker's motion allows
    (:func:`motion_smear`) and up to the other blob's plus what the views' difference allows (:func:`_slack`).
    Also the frame's diameter [m] (:func:`_frame_diameter`).
    """
    motion_px, differ = motion
    marker = [f[0] for f in found]
    area_l, area_r = [float(f[3].area) for f in found], [float(f[4].area) for f in found]  # [px]
    f_left, f_right = float(rig.K1[0, 0]), float(rig.K2[0, 0])
    differs = [math.nan] * len(found) if differ is None else [float(differ[k]) for k in marker]
    smears = [
        _smears(f[3].elongation, f[4].elongation, _slack(differs[p], f_left, points[p][2], nominal))
        for p, f in enumerate(found)
    ]
    r0, r1, r2 = rig.R[2].tolist()
    tz = float(rig.T[2])
    z_right = [r0 * x + r1 * y + r2 * z + tz for x, y, z in points]
    range_right = _right_rows(rig, points)
    unknown = [math.nan] * (max(marker, default=-1) + 1)
    moved = (unknown, unknown) if motion_px is None else (motion_px[0].tolist(), motion_px[1].tolist())
    # per valid pair: the diameter [m] its blobs' areas imply, the larger of the two cameras'
    implied = [
        max(
            _implied_diameter(area_l[p], smears[p][0], f_left, row[2]),
            _implied_diameter(area_r[p], smears[p][1], f_right, z_right[p]),
        )
        if valid[p]
        else math.nan
        for p, row in enumerate(points)
    ]
    d = _frame_diameter(marker, implied, nominal, shown)
    out = []
    for p, row in enumerate(points):
        if not valid[p]:
            out.append(True)
            continue
        k, z_r = marker[p], z_right[p]
        d_l, d_r = f_left * d / row[2], f_right * d / z_r
        smear_l = min(smears[p][0], motion_smear(moved[0][k], d_l, row[2] / math.hypot(*row)))
        smear_r = min(smears[p][1], motion_smear(moved[1][k], d_r, z_r / range_right[p]))
        out.append(area_l[p] <= _largest_area(d_l, smear_l) and area_r[p] <= _largest_area(d_r, smear_r))
    return out, d


def motion_smear(motion_px: float, diameter_px: float, cos_off_axis: float) -> float:
    """The largest smear [diameters] a blob of a marker that moved ``motion_px`` since the last frame may claim.

    ``diameter_px``: its apparent diameter; ``cos_off_axis``: the cosine of the angle between its camera's
    optical axis and the ray to it. Unknown motion (NaN): no bound (inf).
    """
    if not motion_px >= 0.0:
        return math.inf
    still = _smear(1.0 / max(cos_off_axis, 0.1))
    return still + STILL_SMEAR + MOTION_FRAMES * motion_px / diameter_px


def _right_rows(rig: StereoRig, points: list[list[float]]) -> list[float]:
    """[m] each point's distance from the right camera's centre (NaN rows stay NaN)."""
    cx, cy, cz = (float(v) for v in rig.centres[1])
    return [math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) for x, y, z in points]


def _implied_diameter(area: float, smear: float, focal_px: float, z: float) -> float:
    """The diameter [m] of a marker at depth ``z`` whose disc, smeared over ``smear`` diameters, covers ``area`` px."""
    if not z > 0:
        return math.nan
    return math.sqrt(area / ((math.pi / 4.0) * (1.0 + (4.0 / math.pi) * smear))) * z / focal_px


def _frame_diameter(marker: list[int], implied: list[float], nominal: float, shown: float | None = None) -> float:
    """The markers' diameter [m] this frame's pairs imply, within ``DIAMETER_RANGE`` x ``nominal``.

    Per marker the smallest diameter its valid pairs imply (its best pair); of the markers, the upper median.
    With fewer than ``SIZE_MARKERS`` markers measured, the diameter recent frames showed (``shown``), else the
    nominal one (a lone blob tells nothing).
    """
    best: dict[int, float] = {}
    for k, d in zip(marker, implied, strict=True):
        if d == d and d < best.get(k, math.inf):  # d == d: not NaN
            best[k] = d
    if len(best) < SIZE_MARKERS:
        return _fallback(nominal, shown)
    sizes = sorted(best.values())
    return within_bead_range(sizes[len(sizes) // 2], nominal)


def _smear(elongation: float) -> float:
    """The smear length over the diameter, ``L / d``, of a blob of this elongation (0 for NaN or round).

    A disc of diameter d smeared over a length L has second moments that give
    an elongation e with ``L / d = sqrt(3 (e^2 - 1)) / 2``.
    """
    e2 = elongation * elongation if elongation > 1.0 else 1.0  # NaN compares False
    return math.sqrt(3.0 * (e2 - 1.0)) / 2.0


def _largest_area(diameter_px: float, smear: float) -> float:
    """The largest area [px] a marker of this apparent diameter may have, smeared over ``smear`` diameters.

    A disc of diameter d smeared over a length L covers ``pi d^2 / 4 + d L``:
    the smear multiplies the disc's area by ``1 + (4 / pi) L / d``.
    """
    return MAX_AREA_RATIO * (math.pi / 4.0) * diameter_px**2 * (1.0 + (4.0 / math.pi) * smear)
