"""Where in each image a marker its window missed can still be assigned: its gate's and its reach's spheres.

With a prediction, the stereo assignment takes a marker's pair only within its gate of the prediction or
within its finger's reach (:func:`~handpin.vision.assignment.assign`); a blob anywhere else in the frame
cannot become that marker. :class:`SearchBounds` gives each camera's candidate detector the rectangle those
spheres project to (widened by ``MARGIN_M``), so a lost marker is searched for there, not in the whole frame.
Computed once per frame, on first use. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.stages.prediction import Prediction
    from handpin.types import FloatArray
    from handpin.vision.background import Region
    from handpin.vision.stereo import StereoRig

__all__ = ["MARGIN_M", "SearchBounds"]

# [m] beyond the gate and the reach: the later camera's image shows a moving marker where it was a delay later
# (the assignment compares the candidates brought to the earlier instant), at 1 m/s and a frame at 30 fps
MARGIN_M = 0.035
# the 8 corners of the cube around a unit sphere: its projection holds the sphere's
_CORNERS = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])


class SearchBounds:
    """Per camera and marker, the rectangle [px] its pairs may lie in this frame; None = anywhere.

    Args:
        rig: the calibrated pair.
        prediction: this frame's prediction; without points (no prediction) every marker may be anywhere.
    """

    def __init__(self, rig: StereoRig, prediction: Prediction) -> None:
        self.rig, self.prediction = rig, prediction
        self._rects: list[list[Region | None]] | None = None

    def region(self, camera: int, k: int) -> Region | None:
        """(x0, y0, x1, y1) [px, camera 0 = left, 1 = right] where marker k's pair may be; None = anywhere."""
        if self._rects is None:
            self._rects = self._project()
        return self._rects[camera][k]

    def for_camera(self, camera: int) -> _CameraBounds:
        """The callable one camera's detector asks (marker index -> rectangle or None)."""
        return _CameraBounds(self, camera)

    def _project(self) -> list[list[Region | None]]:
        p = self.prediction
        n = len(p.gate_m)
        if p.points is None:
            return [[None] * n, [None] * n]
        spheres: list[tuple[int, FloatArray, float]] = []
        for k in range(n):  # a marker without a prediction is a free one: its pair may be anywhere
            spheres.append((k, p.points[k], float(p.gate_m[k])))
            if p.reach is not None and np.isfinite(p.points[k]).all():
                spheres.append((k, p.reach[0][k], float(p.reach[1][k])))
        usable = [(k, c, r) for k, c, r in spheres if np.isfinite(c).all() and np.isfinite(r)]
        if not usable:
            return [[None] * n, [None] * n]
        corners = np.concatenate([c + (r + MARGIN_M) * _CORNERS for _, c, r in usable])
        out: list[list[Region | None]] = []
        for uv in self.rig.project(corners):
            rects: list[Region | None] = [None] * n
            bad = [False] * n
            boxes = uv.reshape(len(usable), len(_CORNERS), 2)
            lo, hi = np.min(boxes, axis=1).tolist(), np.max(boxes, axis=1).tolist()
            for (k, _, _), (u0, v0), (u1, v1) in zip(usable, lo, hi, strict=True):
                if bad[k] or not all(np.isfinite((u0, v0, u1, v1))):  # a corner behind the camera: anywhere
                    rects[k], bad[k] = None, True
                    continue
                box = (int(np.floor(u0)), int(np.floor(v0)), int(np.ceil(u1)) + 1, int(np.ceil(v1)) + 1)
                old = rects[k]
                rects[k] = box if old is None else _union(old, box)
            out.append(rects)  # a marker with a corner behind the camera stays None: anywhere
        return out


class _CameraBounds:
    """One camera's view of :class:`SearchBounds`: ``bounds(k)`` -> marker k's rectangle [px] or None."""

    def __init__(self, bounds: SearchBounds, camera: int) -> None:
        self._bounds, self._camera = bounds, camera

    def __call__(self, k: int) -> Region | None:
        return self._bounds.region(self._camera, k)


def _union(a: Region, b: Region) -> Region:
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
