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
    from handpin.vision.candidates import CameraCandidates, Candidate
    from handpin.vision.stereo import StereoRig

__all__ = ["MAX_AREA_RATIO", "SMEAR_SLACK", "Pairs", "all_pairs"]

# With the marker's diameter given, a blob may be at most this many times the area of the marker's disc at the
# pair's distance, times what a linear motion smear of the blob's elongation adds (docs/tracking.md): larger is a
# marker merged with a blob of its colour behind it, whose centroid is off.
MAX_AREA_RATIO = 1.4
# Both cameras see the same smear: the smear a blob's elongation claims counts only up to the other camera's
# smear plus this many marker diameters (the two views of one motion differ by the angle between the cameras'
# rays, a small fraction of the smear; docs/vision.md). An elongated blob beside a round one is a merged blob.
SMEAR_SLACK = 1.0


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

    @classmethod
    def empty(cls) -> Pairs:
        """No pairs (no marker has a candidate in both cameras)."""
        empty = np.zeros(0, np.intp)
        return cls(
            empty,
            empty,
            empty,
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros((0, 3)),
            np.zeros(0),
            np.zeros(0),
            [],
            [],
            [],
            [],
            [],
            [],
            [],
            [],
        )


def all_pairs(
    rig: StereoRig,
    left: CameraCandidates,
    right: CameraCandidates,
    depth: tuple[float, float],
    max_epipolar_px: float,
    max_reprojection_px: float,
    diameter: float | None,
) -> Pairs:
    """Every marker's left x right pairs, triangulated and checked in one call."""
    marker, il, ir, uv_l, uv_r = [], [], [], [], []
    blobs: list[tuple[Candidate, Candidate]] = []  # the left and the right blob
    for k, (a, b) in enumerate(zip(left.accepted, right.accepted, strict=True)):
        for i, cl in enumerate(a):
            for j, cr in enumerate(b):
                marker.append(k)
                il.append(i)
                ir.append(j)
                uv_l.append(cl.uv)
                uv_r.append(cr.uv)
                blobs.append((cl, cr))
    if not marker:
        return Pairs.empty()
    uvs_l, uvs_r = np.array(uv_l, dtype=np.float64), np.array(uv_r, dtype=np.float64)
    tri = rig.triangulate_checked(
        uvs_l, uvs_r, max_reprojection_px=max_reprojection_px, max_epipolar_px=max_epipolar_px
    )
    # per pair in plain Python: a frame has a few pairs, and numpy's per-call cost would dominate
    near, far = depth
    valid = tri.valid.tolist()
    point_rows = tri.points.tolist()
    inside = [near <= z <= far for _, _, z in point_rows]  # False for NaN (failed) rows
    sized = [True] * len(valid) if diameter is None else _sized(rig, point_rows, valid, blobs, diameter)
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
    )


def _sized(
    rig: StereoRig,
    point_rows: list[list[float]],
    valid: list[bool],
    blobs: list[tuple[Candidate, Candidate]],
    diameter: float,
) -> list[bool]:
    """Per pair: both blobs' areas fit a marker of ``diameter`` [m] at the pair's distance, allowing for the smear.

    A pair that failed the stereo checks (no distance) is True here.
    """
    sized = []
    r0, r1, r2 = rig.R[2].tolist()
    tz = float(rig.T[2])
    f_left, f_right = float(rig.K1[0, 0]), float(rig.K2[0, 0])
    for (x, y, z), ok, (cl, cr) in zip(point_rows, valid, blobs, strict=True):
        if not ok:
            sized.append(True)
            continue
        z_right = r0 * x + r1 * y + r2 * z + tz
        smear_l, smear_r = _smear(cl.elongation), _smear(cr.elongation)
        sized.append(
            cl.area <= _largest_area(f_left * diameter / z, min(smear_l, smear_r + SMEAR_SLACK))
            and cr.area <= _largest_area(f_right * diameter / z_right, min(smear_r, smear_l + SMEAR_SLACK))
        )
    return sized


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
