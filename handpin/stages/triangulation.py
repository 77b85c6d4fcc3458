"""This frame's pairs as 3-D points, held to the tracker's stereo thresholds, and why a marker has none."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from handpin.vision import assignment

if TYPE_CHECKING:
    from handpin.stages.stereo_markers import Sighting
    from handpin.types import BoolArray, FloatArray
    from handpin.vision.assignment import Assignment
    from handpin.vision.stereo import StereoRig

TOO_LITTLE = "too little in view"  # a reason: the partly covered marker was dropped (handpin.vision.partial)


def triangulate_pairs(
    rig: StereoRig,
    uv_l: FloatArray,
    uv_r: FloatArray,
    chosen: Assignment | None,
    max_reprojection_px: float,
    max_epipolar_px: float,
) -> tuple[FloatArray, BoolArray]:
    """(6, 3) points [m, left camera] and (6,) valid: the checked triangulation of this frame's pairs.

    A pair the assignment ``chosen`` triangulated unchanged (not corrected, not
    filled in, not moved to the other camera's instant) keeps its point and is
    only held to the thresholds; the others are triangulated here.
    """
    n = len(uv_l)
    # numpy's stubs type .all(axis=...) as "bool or array"
    both: BoolArray = np.isfinite(uv_l).all(axis=1) & np.isfinite(uv_r).all(axis=1)  # type: ignore[assignment]
    points: FloatArray = np.full((n, 3), np.nan)
    valid: BoolArray = np.zeros(n, np.bool_)
    redo = both
    if chosen is not None and chosen.epipolar_px is not None and chosen.reprojection_px is not None:
        same = (
            both
            & np.isfinite(chosen.points[:, 0])
            & (uv_l == chosen.uv_left).all(axis=1)
            & (uv_r == chosen.uv_right).all(axis=1)
        )
        ok = same & (chosen.epipolar_px <= max_epipolar_px) & (chosen.reprojection_px <= max_reprojection_px)
        points[ok], valid[ok] = chosen.points[ok], True
        redo = both & ~same
    if redo.any():
        tri = rig.triangulate_checked(
            uv_l[redo], uv_r[redo], max_reprojection_px=max_reprojection_px, max_epipolar_px=max_epipolar_px
        )
        points[redo], valid[redo] = tri.points, tri.valid
    return points, valid


def rejected_and_reasons(
    sighting: Sighting, seen_left: BoolArray, seen_right: BoolArray, valid: BoolArray
) -> tuple[BoolArray, tuple[str | None, ...]]:
    """The markers seen in both images but not triangulated, and per marker why not (None = triangulated)."""
    if sighting.candidates is None:
        rejected = seen_left & seen_right & ~valid
        reasons = tuple(
            None if v else (assignment.NO_EPIPOLAR if r is None else r)
            for v, r in zip(valid.tolist(), sighting.reasons, strict=True)
        )
        return rejected, reasons
    found = sighting.candidates
    both = np.array([bool(a) and bool(b) for a, b in zip(found[0].accepted, found[1].accepted, strict=True)])
    # assigned, and still not triangulated: too little of it in view, or the corrected pair failed
    partly = (np.isfinite(sighting.chosen_left[:, 0]) & ~seen_left) | (
        np.isfinite(sighting.chosen_right[:, 0]) & ~seen_right
    )
    reasons = tuple(
        None if v else r if r is not None else TOO_LITTLE if p else assignment.NO_EPIPOLAR
        for v, r, p in zip(valid.tolist(), sighting.reasons, partly.tolist(), strict=True)
    )
    return both & ~valid, reasons


def swapped_points(rig: StereoRig, points_cam: FloatArray) -> FloatArray:
    """(..., 3) points [m, left camera] triangulated again with the two images exchanged (NaN: behind a camera).

    The camera-order hypothesis of the registration: the same blobs, had the cameras
    been given the other way round.
    """
    flat = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    uv_l, uv_r = rig.project(flat)
    out = rig.triangulate(uv_r, uv_l)
    in_front = (rig.depth(out, "left") > 0) & (rig.depth(out, "right") > 0)
    out[~in_front] = np.nan
    return out.reshape(np.shape(points_cam))
