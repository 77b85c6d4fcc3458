"""A marker's depth from its blob's size: the range one image's blob allows, calibrated on the paired markers.

A ball of diameter D at depth z [m] shows a disc of f * D / z pixels. Two measures of a blob's diameter bound
its depth from opposite sides. The blob's enclosing circle (its area over its fill) keeps the whole diameter while
less than half the ball is covered, and a motion smear only lengthens it: the depth it gives, ``f D / d_circle``,
is rarely farther than the ball. Its minor axis (its area over its elongation, as an ellipse's) keeps the diameter
across a smear, and a cover only shortens it: the depth it gives is rarely nearer. How rarely, and by how much, is
measured in the run itself: the paired markers' triangulated depths against the same two measures of their blobs,
the low and high :data:`QUANTILE` of the ratios over the last :data:`VIEWS_KEPT` views. The range is a bound that
catches the model's gross depth errors for a marker placed from one image (``docs/tracking.md``), not a measurement.

How far the enclosing circle exceeds the ball depends on the blob: a smear, a blur's halo or a ragged outline widens
it past the ball and lowers the blob's fill (its area over the circle's); the sliver of a ball covered more than
half has a circle smaller than the ball. One quantile over every view lets the few slivers and mispaired views of a
run set the near end of every blob, however full, and leaves a smeared blob's own wide circle a bound far too near.
So the near end's ratio is drawn from the views like the blob (:func:`_near_ratio`): of like fill (within
:data:`FILL_BAND`), and of markers that moved no faster than the blob's own may have (``MOTION_FRAMES`` its image
motion per frame plus :data:`SPEED_SLACK`, in diameters; a smear is that motion during the exposure). A cover lowers
the fill too, but keeps the circle and does not move the marker: a still covered blob is not bounded by the circles
of a fast run's smeared blobs of its fill. With fewer than :data:`MIN_VIEWS` such views, every view's quantile.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from handpin.vision.candidate_pairs import MOTION_FRAMES

if TYPE_CHECKING:
    from handpin.types import FloatArray
    from handpin.vision.assignment import Assignment
    from handpin.vision.candidate import CameraCandidates, Candidate
    from handpin.vision.stereo import StereoRig

QUANTILE = 0.01  # the ratios' low (enclosing circle) and high (minor axis) quantile the range is drawn at
VIEWS_KEPT = 600  # paired views the ratios are kept from (about 50 frames of six markers in two images)
MIN_VIEWS = 60  # no range until this many views were measured (about five frames)
# The near end's views are those of like fill: within the fill a half-pixel change of a 20 px enclosing circle's
# diameter makes (1 / 20 of its area, the measure's resolution) ...
FILL_BAND = 0.05
# ... of markers that moved [diameters per frame] at most MOTION_FRAMES x the blob's own motion plus this: the
# frame-to-frame jitter of a still marker's centroid (a pixel or two of a 20 px disc)
SPEED_SLACK = 0.1


def _measures(c: Candidate, size: tuple[int, int]) -> tuple[float, float] | None:
    """(enclosing circle's, minor axis's) diameters [px] of a blob; None where its size says nothing.

    A blob touching the image's border is cut by it; a disc measured inside a merged blob (``core``) is the
    detector's size, not the blob's.
    """
    x, y, w, h = c.box
    if c.core or x <= 0 or y <= 0 or x + w >= size[0] or y + h >= size[1]:
        return None
    if not (c.area > 0 and c.fill > 0 and c.elongation >= 1):  # NaN (not measured) fails too
        return None
    d_area = math.sqrt(4.0 * c.area / math.pi)
    return d_area / math.sqrt(c.fill), d_area / math.sqrt(c.elongation)


class BlobDepth:
    """The depth range [m] a one-image marker's blob allows, from the paired markers' recent views."""

    def __init__(self) -> None:
        self._near: deque[float] = deque(maxlen=VIEWS_KEPT)  # log(z_triangulated / z_circle) per paired view
        self._far: deque[float] = deque(maxlen=VIEWS_KEPT)  # log(z_triangulated / z_minor)
        self._fill: deque[float] = deque(maxlen=VIEWS_KEPT)  # the blob's fill
        self._speed: deque[float] = deque(maxlen=VIEWS_KEPT)  # [diameters per frame] its marker's motion (NaN: unknown)

    def reset(self) -> None:
        """Forget the measured ratios."""
        for kept in (self._near, self._far, self._fill, self._speed):
            kept.clear()

    def learn(
        self,
        z_pairs: tuple[FloatArray, FloatArray],
        blobs: tuple[list[Candidate | None], ...],
        f: tuple[float, float],
        size: tuple[int, int],
        diameter: float,
        motion_px: tuple[FloatArray, FloatArray] | None = None,
    ) -> None:
        """Add the views of the paired markers: per camera (6,) depths [m] (NaN = not paired) and chosen blobs.

        ``motion_px``: per camera (6,) [px] each marker's image motion per frame (NaN = unknown); None = unknown.
        """
        for z, chosen, fc, moved in zip(z_pairs, blobs, f, _moved(motion_px), strict=True):
            for zk, c, mk in zip(z.tolist(), chosen, moved, strict=True):
                m = None if c is None or not zk > 0 else _measures(c, size)
                if c is not None and m is not None:
                    self._near.append(math.log(zk * m[0] / (fc * diameter)))
                    self._far.append(math.log(zk * m[1] / (fc * diameter)))
                    self._fill.append(c.fill)
                    self._speed.append(mk / m[1])

    def ranges(
        self,
        blobs: tuple[list[Candidate | None], ...],
        f: tuple[float, float],
        size: tuple[int, int],
        diameter: float,
        motion_px: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray] | None:
        """Per camera (6, 2) [m] (nearest, farthest) depth in that camera of each chosen blob's marker (NaN = none).

        ``motion_px`` as :meth:`learn` has it. None until :data:`MIN_VIEWS` paired views were measured.
        """
        if len(self._near) < MIN_VIEWS:
            return None
        views = np.array(self._near), np.array(self._fill), np.array(self._speed)
        low_all = _quantile(views[0], QUANTILE)
        high = math.exp(_quantile(np.array(self._far), 1.0 - QUANTILE))
        out = []
        for chosen, fc, moved in zip(blobs, f, _moved(motion_px), strict=True):
            band = np.full((len(chosen), 2), np.nan)
            for k, (c, mk) in enumerate(zip(chosen, moved, strict=True)):
                m = None if c is None else _measures(c, size)
                if c is not None and m is not None:
                    low = math.exp(_near_ratio(views, c.fill, mk / m[1], low_all))
                    band[k] = fc * diameter / m[0] * low, fc * diameter / m[1] * high
            out.append(band)
        return out[0], out[1]


def _moved(motion_px: tuple[FloatArray, FloatArray] | None) -> tuple[list[float], list[float]]:
    """Per camera the six markers' image motions [px per frame] as lists (NaN = unknown)."""
    if motion_px is None:
        return [math.nan] * 6, [math.nan] * 6
    return motion_px[0].tolist(), motion_px[1].tolist()


def _near_ratio(views: tuple[FloatArray, FloatArray, FloatArray], fill: float, speed: float, low_all: float) -> float:
    """The near end's log ratio for a blob of this fill whose marker moved ``speed`` [diameters per frame].

    ``views``: the kept (log ratios, fills, speeds); the :data:`QUANTILE` of the views of like fill whose markers
    moved no faster than this one may have (:data:`FILL_BAND`, :data:`SPEED_SLACK`); ``low_all`` (every view's)
    where fewer than :data:`MIN_VIEWS` are like it or its motion is unknown.
    """
    if not speed >= 0.0:  # NaN: unknown
        return low_all
    near, fills, speeds = views
    like = (np.abs(fills - fill) <= FILL_BAND) & (speeds <= MOTION_FRAMES * speed + SPEED_SLACK)  # NaN: False
    if int(np.count_nonzero(like)) < MIN_VIEWS:
        return low_all
    return _quantile(near[like], QUANTILE)


def _quantile(values: FloatArray, q: float) -> float:
    """The ``q`` quantile of ``values``, interpolated as :func:`numpy.quantile` does (a sort: several times faster)."""
    ordered = np.sort(values)
    at = q * (len(ordered) - 1)
    i = int(at)
    j = min(i + 1, len(ordered) - 1)
    return float(ordered[i] + (ordered[j] - ordered[i]) * (at - i))


def chosen_blobs(
    found: tuple[CameraCandidates, CameraCandidates], result: Assignment
) -> tuple[list[Candidate | None], list[Candidate | None]]:
    """Per camera each marker's chosen blob (None = none chosen)."""
    return tuple(  # type: ignore[return-value]
        [None if i is None else cands.accepted[k][i] for k, i in enumerate(index)]
        for cands, index in zip(found, (result.index_left, result.index_right), strict=True)
    )


def paired_depths(rig: StereoRig, result: Assignment) -> tuple[FloatArray, FloatArray]:
    """Per camera (6,) the depths [m] of the markers paired in both images (NaN = not paired)."""
    paired = np.array(
        [a is not None and b is not None for a, b in zip(result.index_left, result.index_right, strict=True)]
    )
    points = np.where(paired[:, None], result.points, np.nan)
    return rig.depth(points, "left"), rig.depth(points, "right")
