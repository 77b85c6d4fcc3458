"""A predicted marker with no stereo pair: its candidate in one camera, for the one-image ray and the fill-in.

When no pair of a predicted marker fits, one of its two images often still shows it well: the other
camera's view merged it with a blob of its colour behind it (too large, its centroid off), or lost it
and offers only fragments of the background. :func:`one_camera_choices` takes, per such marker, the
candidate nearest its prediction in the one camera that has a near candidate:

- near = within the gate (across the prediction's ray, at its depth), and of the marker's size at that
  depth: a blob too large for it is the marker merged with a blob of its colour, no partner
  (:func:`~handpin.vision.candidate_pairs.fits_marker`);
- if both cameras have a near candidate, the pair failed for a reason a short fill-in would not cure:
  neither is taken.

The reasoning is in ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from handpin.vision.candidate_pairs import fits_marker, motion_smear

if TYPE_CHECKING:
    from handpin.types import FloatArray
    from handpin.vision.candidate import CameraCandidates
    from handpin.vision.stereo import StereoRig

__all__ = ["one_camera_choices"]


def one_camera_choices(
    rig: StereoRig,
    pred: FloatArray,
    gates: FloatArray,
    cameras: tuple[CameraCandidates, CameraCandidates],
    todo: list[int],
    used: set[tuple[float, float]],
    diameter: float | None,
    motion_px: tuple[FloatArray, FloatArray] | None = None,
) -> dict[int, tuple[int, int]]:
    """Marker -> (camera 0 left / 1 right, candidate index) of the markers in ``todo`` taken from one image.

    Args:
        rig: the calibrated pair.
        pred: (6, 3) predictions [m, left-camera frame]; the rows of ``todo`` are finite.
        gates: (6,) gates [m].
        cameras: both cameras' candidates.
        todo: the predicted markers with no pair.
        used: centroids [px] other markers already took.
        diameter: the markers' diameter [m] the size check uses; None = no size check.
        motion_px: per camera (6,) [px] each marker's image motion since the last frame (NaN = unknown): the smear
            its blob may claim (:func:`~handpin.vision.candidate_pairs.motion_smear`); None = unknown.
    """
    if not todo:
        return {}
    near = [_near(rig, pred, gates, cameras[c], todo, used, diameter, c, motion_px) for c in (0, 1)]
    out: dict[int, tuple[int, int]] = {}
    for k, jl, jr in zip(todo, near[0], near[1], strict=True):
        if jl is not None and jr is None:
            out[k] = (0, jl)
        elif jr is not None and jl is None:
            out[k] = (1, jr)
    return out


def _near(
    rig: StereoRig,
    pred: FloatArray,
    gates: FloatArray,
    cands: CameraCandidates,
    todo: list[int],
    used: set[tuple[float, float]],
    diameter: float | None,
    camera: int,
    motion_px: tuple[FloatArray, FloatArray] | None,
) -> list[int | None]:
    """Per marker of ``todo``: one camera's candidate nearest its prediction (within the gate, of the marker's size)."""
    rows = pred[todo]
    name = "left" if camera == 0 else "right"
    proj, depth = rig.project_camera(rows, name), rig.depth(rows, name).tolist()
    focal = float((rig.K1 if camera == 0 else rig.K2)[0, 0])
    ranges = np.linalg.norm(rows - rig.centres[camera], axis=1).tolist()
    moved = None if motion_px is None else motion_px[camera]
    out: list[int | None] = []
    for i, k in enumerate(todo):
        z, best, best_d = depth[i], None, math.inf
        most = math.inf
        if moved is not None and diameter is not None and z > 0:
            most = motion_smear(float(moved[k]), focal * diameter / z, z / ranges[i])
        if z > 0 and np.isfinite(proj[i]).all():
            for j, c in enumerate(cands.accepted[k]):
                d = math.hypot(c.uv[0] - proj[i, 0], c.uv[1] - proj[i, 1]) * z / focal  # [m] across the ray
                if d > gates[k] or d >= best_d or c.uv in used:
                    continue
                if diameter is None or fits_marker(c.area, c.elongation, focal, z, diameter, most):
                    best, best_d = j, d
        out.append(best)
    return out
