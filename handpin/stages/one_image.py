"""A marker seen in one image only: its point on that camera's ray, at the depth the model gives.

One image fixes a marker's direction from the camera and leaves its depth open. A ray that misses the
marker's prediction by more than its gate is not this marker. The model supplies the depth: the IK is
solved without the marker, and the marker's target is then the point of its ray nearest the model's
marker (:meth:`~handpin.stages.pose.PoseSolver.solve`). That is a measurement across the ray (two of its
three coordinates) and the model's pose along it, the record's ``one`` (``docs/tracking.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from handpin.registration.similarity import Registration
    from handpin.stages.prediction import Prediction
    from handpin.types import BoolArray, FloatArray
    from handpin.vision.stereo import StereoRig


# A ray from one image has no epipolar check to pass: it must pass within this [m] of the marker's prediction, or
# within the marker's own gate if that is tighter (a look-alike on the wall is then left alone, as the clutter
# benchmark's unseen room shows: 17 frames of a wrong index from one image with the 40-60 mm gates, 3 with this).
ONE_IMAGE_GATE_M = 0.02


def camera_rays(rig: StereoRig, uv: FloatArray, camera: str) -> tuple[FloatArray, FloatArray]:
    """(origin (3,), unit directions (N, 3)) [left camera frame] of the rays through (N, 2) observed pixels."""
    ideal = rig.undistort(uv, camera)
    K = rig.K1 if camera == "left" else rig.K2
    x = (ideal[:, 0] - K[0, 2]) / K[0, 0]
    y = (ideal[:, 1] - K[1, 2]) / K[1, 1]
    directions = np.stack([x, y, np.ones_like(x)], axis=1)
    if camera == "right":  # X_right = R X_left + T: the right camera's rays turned by R^T
        directions = directions @ np.asarray(rig.R, np.float64)
    origin = rig.centres[0 if camera == "left" else 1]
    return origin, directions / np.linalg.norm(directions, axis=1, keepdims=True)


def nearest_on_rays(
    points: FloatArray, origins: FloatArray, directions: FloatArray, span: FloatArray | None = None
) -> FloatArray:
    """(N, 3) the points of the rays (origins, unit directions; (N, 3) each) nearest (N, 3) ``points``.

    ``span``: (N, 2) the stretch of each ray, as distances from its origin, the point is kept within (NaN = any).
    """
    depth = np.einsum("ij,ij->i", points - origins, directions)
    if span is not None:
        depth = np.clip(
            depth,
            np.where(np.isnan(span[:, 0]), -np.inf, span[:, 0]),
            np.where(np.isnan(span[:, 1]), np.inf, span[:, 1]),
        )
    return origins + depth[:, None] * directions


class OneImageRays(NamedTuple):
    """The rays of the markers seen in one image only, in the left camera's frame.

    Attributes:
        origins: (6, 3) [m] the camera's centre (NaN rows = no ray).
        directions: (6, 3) unit directions.
        valid: (6,) the marker has a ray that passes within its gate of its prediction.
        near: (6, 3) [m] the ray's point nearest the prediction (NaN where not valid), within ``span``.
        span: (6, 2) [m] the stretch of the ray, from its origin, that the blob's size allows (NaN = any).
    """

    origins: FloatArray
    directions: FloatArray
    valid: BoolArray
    near: FloatArray
    span: FloatArray


def one_image_rays(
    rig: StereoRig,
    uv_left: FloatArray,
    uv_right: FloatArray,
    single: BoolArray,
    predicted: FloatArray,
    gate_m: FloatArray,
    depth_range: tuple[FloatArray, FloatArray] | None = None,
    sized_gate_m: FloatArray | None = None,
) -> OneImageRays:
    """The :class:`OneImageRays` of the markers ``single`` seen in one image only.

    Args:
        rig: the calibrated rig.
        uv_left: (6, 2) observed centroids [px] in the left image (NaN = not seen there).
        uv_right: (6, 2) the same in the right image; a ``single`` marker has them in exactly one.
        single: (6,) the markers to place from one image.
        predicted: (6, 3) [m, left camera] where each marker should be this frame (NaN = no idea).
        gate_m: (6,) how far from its prediction each marker may be [m].
        depth_range: per camera (6, 2) [m] the (nearest, farthest) depth in that camera its blob's size allows
            (NaN rows = unknown), or None.
        sized_gate_m: (6,) the gate [m] of a marker whose ray has a range (default ``gate_m``).

    A marker's ray is valid when it passes within its gate of the prediction, in front of the camera. Where the
    blob's size gives a range, the ray's point is kept within it, and it must also lie within ``sized_gate_m`` of
    the prediction there: the size bounds the depth, along the ray, and says nothing across it, where a look-alike
    of the marker's colour (a bead-sized disc on a far wall) differs.
    """
    n = len(single)
    origins: FloatArray = np.full((n, 3), np.nan)
    directions: FloatArray = np.full((n, 3), np.nan)
    span: FloatArray = np.full((n, 2), np.nan)
    valid: BoolArray = np.zeros(n, np.bool_)
    known = single & np.isfinite(predicted).all(axis=1)
    for c, (camera, uv) in enumerate((("left", uv_left), ("right", uv_right))):
        mine = known & np.isfinite(uv).all(axis=1)
        if mine.any():
            origins[mine], directions[mine] = camera_rays(rig, uv[mine], camera)
            if depth_range is not None:  # a depth in the camera over its ray's z there: the distance along the ray
                z_axis = np.asarray(rig.R, np.float64)[2] if c else np.array([0.0, 0.0, 1.0])
                span[mine] = depth_range[c][mine] / (directions[mine] @ z_axis)[:, None]
    near = np.full((n, 3), np.nan)
    if known.any():
        across = np.linalg.norm(
            nearest_on_rays(predicted[known], origins[known], directions[known]) - predicted[known], axis=1
        )
        near[known] = nearest_on_rays(predicted[known], origins[known], directions[known], span[known])
        ahead = np.einsum("ij,ij->i", near[known] - origins[known], directions[known]) > 0
        gate = gate_m if sized_gate_m is None else np.where(np.isfinite(span).all(axis=1), sized_gate_m, gate_m)
        valid[known] = (
            ahead & (across <= gate_m[known]) & (np.linalg.norm(near[known] - predicted[known], axis=1) <= gate[known])
        )
    origins[~valid], directions[~valid], near[~valid], span[~valid] = np.nan, np.nan, np.nan, np.nan
    return OneImageRays(origins, directions, valid, near, span)


def single_image_rays(
    rig: StereoRig,
    uv_left: FloatArray,
    uv_right: FloatArray,
    seen: tuple[BoolArray, BoolArray],
    measured: BoolArray,
    prediction: Prediction | None,
    depth_range: tuple[FloatArray, FloatArray] | None = None,
) -> OneImageRays | None:
    """The :class:`OneImageRays` of this frame's markers that one image saw and the other did not; None if none.

    Args:
        rig: the calibrated rig.
        uv_left: (6, 2) this frame's centroids [px] in the left image, after the fill-in and the delay.
        uv_right: the same in the right image.
        seen: (left, right) (6,) each image's own sighting of each marker (before any fill-in).
        measured: (6,) the markers already triangulated from both images' own sightings: left alone.
        prediction: this frame's; None or without points (not registered, reacquiring): no rays.
        depth_range: the :class:`~handpin.stages.stereo_markers.Sighting`'s: the depths each blob's size allows.
    """
    seen_left, seen_right = seen
    todo = (seen_left ^ seen_right) & ~measured
    if prediction is None or prediction.points is None or not todo.any():
        return None
    uv_l = np.where(seen_left[:, None], uv_left, np.nan)
    uv_r = np.where(seen_right[:, None], uv_right, np.nan)
    gate = np.minimum(prediction.gate_m, ONE_IMAGE_GATE_M)
    return one_image_rays(rig, uv_l, uv_r, todo, prediction.points, gate, depth_range, prediction.gate_m)


def rays_in_model(registration: Registration, rays: OneImageRays) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(origins, unit directions) (6, 3) each, and spans (6, 2), of ``rays`` in the model's frame (NaN stays)."""
    origins = registration.apply(rays.origins)
    ends = registration.apply(rays.origins + rays.directions)
    return (
        origins,
        (ends - origins) / np.linalg.norm(ends - origins, axis=1, keepdims=True),
        rays.span * registration.scale,
    )
