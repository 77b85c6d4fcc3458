"""Which blobs a frame's markers were measured from, and which of them are not the marker (``benchmark.py clutter``).

A blob counts as *used* for a marker in a camera when that camera's own sighting went into the marker's
measurement: the marker has a 3-D point (``FrameStats.triangulated``) and the camera saw it
(``FrameStats.seen_left`` / ``seen_right``: after the partly-covered correction, which drops a sliver it
cannot centre). A marker triangulated from both images uses both; one placed on its ray from one image
(``marker_state`` ``one``) uses that image only; a camera's fill-in of a short occlusion is no blob. The
used blob is the chosen candidate (``FrameStats.uv_left`` / ``uv_right``, its ``area`` from
``FrameStats.candidates``). It is *wrong* ("not that marker") when

- the marker is truly hidden in that camera (coverage 0: nothing of it is in that image), or
- its centroid lies off the marker's disc: farther than the apparent radius + 1 px from the true
  projection (a blob of the marker's visible pixels, however small a part, has its centroid on the disc), or
- it is larger than the marker's visible part can be, more than ``coverage * pi r^2`` plus a one-pixel
  rim (``2 pi r``) [px], and its centroid is more than ``MERGE_SHIFT_PX`` from the centroid of the marker's
  pixels in sight (``FrameTruth.visible_uv_*``): the marker merged with a blob of its colour, whose centroid is
  pulled off (a rim of colour all round, from MJPG or an antialiased edge, leaves the centroid; the scenes
  here have no motion blur).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from handpin.tracker import FrameStats
    from handpin.types import FloatArray

HIDDEN, OFF, LARGER = "hidden", "off the marker", "merged"  # why a used blob is not the marker (wrong_blobs)
# [px] a blob larger than its marker's visible part is another blob merged with it only when its centroid is pulled
# off the visible part's by more than this: MJPG's half-resolution chroma and the antialiased edge add a rim of
# the marker's colour all round, which moves the centroid by a fraction of a pixel
MERGE_SHIFT_PX = 1.0


class UsedBlobs(NamedTuple):
    """Per camera (left, right) the blobs a frame's markers were measured from.

    Attributes:
        uv: (6, 2) each used blob's centroid as chosen [px] (NaN where that camera's blob was not used).
        area: (6,) its area [px] (NaN where not used, or unknown: the paper's pipeline keeps no candidates).
    """

    uv: tuple[FloatArray, FloatArray]
    area: tuple[FloatArray, FloatArray]


def used_blobs(stats: FrameStats) -> UsedBlobs:
    """The blobs behind a frame's measured markers: a camera's own sighting of a marker with a 3-D point."""
    uv_out, area_out = [], []
    for c, (uv, seen) in enumerate(((stats.uv_left, stats.seen_left), (stats.uv_right, stats.seen_right))):
        used = np.asarray(stats.triangulated, bool) & np.asarray(seen, bool) & np.isfinite(uv).all(axis=1)
        uv_c = np.where(used[:, None], np.asarray(uv, float), np.nan)
        area = np.full(len(uv_c), np.nan)
        if stats.candidates is not None:
            found = stats.candidates[c]
            for k in np.flatnonzero(used):
                blobs = [*found.accepted[k], *(b for b in found.rejected if b.marker == k)]
                near = [b for b in blobs if abs(b.uv[0] - uv_c[k, 0]) + abs(b.uv[1] - uv_c[k, 1]) < 1e-6]
                area[k] = near[0].area if near else np.nan
        uv_out.append(uv_c)
        area_out.append(area)
    return UsedBlobs((uv_out[0], uv_out[1]), (area_out[0], area_out[1]))


def wrong_blobs(
    uv: FloatArray,
    area: FloatArray,
    true_uv: FloatArray,
    visible_uv: FloatArray,
    coverage: FloatArray,
    radius: FloatArray,
) -> list[str | None]:
    """Per marker why the used blob of one camera is not the marker (``HIDDEN``, ``OFF``, ``LARGER``), else None.

    ``uv`` (6, 2) and ``area`` (6,) of the used blobs (NaN = none used; an unknown area is not checked),
    against the marker's truth in that image: ``true_uv`` (6, 2) and ``visible_uv`` (6, 2, the centroid of
    its pixels in sight) [px], ``coverage`` (6,), ``radius`` (6,) [px].
    """
    out: list[str | None] = []
    for k in range(len(uv)):
        if not np.isfinite(uv[k]).all():
            out.append(None)
        elif coverage[k] <= 0.0:
            out.append(HIDDEN)
        elif not np.linalg.norm(uv[k] - true_uv[k]) <= radius[k] + 1.0:  # NaN truth: off
            out.append(OFF)
        elif (
            area[k] > np.pi * radius[k] * (coverage[k] * radius[k] + 2.0)
            and np.linalg.norm(uv[k] - visible_uv[k]) > MERGE_SHIFT_PX
        ):
            out.append(LARGER)
        else:
            out.append(None)
    return out
