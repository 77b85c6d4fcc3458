"""The marker gate: which blobs can be the physical marker at some working distance, and the shape measures it judges.

A :class:`MarkerGate` rejects what cannot be the physical marker at any working distance: too large, too small,
elongated or hollow; partly covered and motion-blurred markers pass. :func:`blob_shape` measures a blob's fill,
elongation, solidity and holes. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.lut import DEFAULT_HSV_RANGES

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.stereo import StereoRig

__all__ = [
    "MIN_SAMPLED_DIAMETER",
    "MIN_SEARCH_DIAMETER",
    "WINDOW_ANGLE",
    "WORKING_RANGE",
    "MarkerGate",
    "blob_shape",
    "muted",
]

WORKING_RANGE = (0.25, 1.5)  # [m] nearest and farthest distance of a marker from a camera
# The gate (docs/vision.md derives each bound):
MIN_VISIBLE = 0.25  # x the far disc's area: a third of it in view, of which the table may label three quarters
BLUR_GROWTH = 4.0  # x the near disc's area: a disc smeared to aspect 3 covers 3.5 times its area
MIN_AREA_FLOOR = 6  # [px] fewer pixels have no measurable shape
MAX_ELONGATION = 4.0  # smeared to aspect 3 a disc has 2.5, a third of a disc 2.4
MIN_FILL = 0.2  # the same two fill 0.39 and 0.36 of their enclosing circle; an ellipse of aspect 5 0.2
MIN_SOLIDITY = 0.5  # area / convex hull area: a disc with a third left behind a finger as wide has 0.56
# A coloured marker's blob, its mean colour with the camera's balance divided out, is at least as saturated as
# the default table lets its pixels be (paint is saturated; pastel, beige, skin and grey are not)
SAT_FLOOR = (0.0, *(DEFAULT_HSV_RANGES[name].sat[0] for name in MARKER_NAMES[1:]))
MAX_HOLES = 0.25  # unlabelled part of the outline's inside: a ring of inner radius R / 2 has 0.25, a disc 0
# Detection may look at every n-th pixel of a row and column as long as the marker at the far end of the working
# range still spans this many of them: there the smallest blob the gate admits (MIN_VISIBLE of the disc) is no
# smaller than MIN_AREA_FLOOR samples, so the sampled gate admits what the full image's would (5.5 samples)
MIN_SAMPLED_DIAMETER = math.sqrt(MIN_AREA_FLOOR / (MIN_VISIBLE * math.pi / 4))
# The whole-frame search (no prediction) may read coarser: the far marker as wide as a 10 mm bead at 1.5 m is to a
# 640x480 camera with a 60 degree field of view (3.7 px), what whole-frame search was chosen on; each blob it finds
# is then looked at in a window at the detection's own step
MIN_SEARCH_DIAMETER = 3.5
# [rad] how far a marker may move off its constant-velocity prediction in one frame, as seen from the camera:
# 20 mm at 0.5 m (the 24 px it was chosen as, to a 640x480 camera of focal length 600 px)
WINDOW_ANGLE = 0.04


@dataclass(frozen=True)
class MarkerGate:
    """Which blobs can be a marker of diameter ``diameter_m`` seen by a camera of focal length ``focal_px``.

    A ball of diameter ``d`` at distance ``Z`` appears ``f d / Z`` pixels
    across. Anywhere in ``working_range`` [m] a marker is neither larger than
    the near disc smeared by motion blur (``BLUR_GROWTH``), nor smaller than a
    third of the far disc (``MIN_VISIBLE``); motion-blurred markers (ellipses
    along the motion, up to about 3 long) and partly covered ones pass the
    shape tests (``MAX_ELONGATION``, ``MIN_FILL``, ``MIN_SOLIDITY``).
    """

    diameter_m: float
    focal_px: float
    working_range: tuple[float, float] = WORKING_RANGE

    def __post_init__(self) -> None:
        for what, value in (("diameter_m", self.diameter_m), ("focal_px", self.focal_px)):
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.floating))
                or not math.isfinite(value)
                or value <= 0
            ):
                raise InputError(f"{what} must be a positive number, got {value!r}")
        try:
            near, far = (float(v) for v in self.working_range)
        except (TypeError, ValueError):
            raise InputError(f"working_range must be (near, far) in metres, got {self.working_range!r}") from None
        if not (0 < near < far and math.isfinite(far)):
            raise InputError(
                f"working_range must be (near, far) metres with 0 < near < far, got {self.working_range!r}"
            )
        object.__setattr__(self, "working_range", (near, far))
        object.__setattr__(self, "diameter_m", float(self.diameter_m))
        object.__setattr__(self, "focal_px", float(self.focal_px))

    @classmethod
    def for_camera(
        cls, rig: StereoRig, camera: str, diameter_m: float, working_range: tuple[float, float] = WORKING_RANGE
    ) -> MarkerGate:
        """The gate of one camera (``"left"`` or ``"right"``) of a rig: its focal length sqrt(fx fy)."""
        if camera not in ("left", "right"):
            raise InputError(f"camera must be 'left' or 'right', got {camera!r}")
        K = rig.K1 if camera == "left" else rig.K2
        return cls(diameter_m, math.sqrt(float(K[0, 0]) * float(K[1, 1])), working_range)

    @functools.cached_property
    def sampling_step(self) -> int:
        """Every how many pixels detection may sample the image: the far marker still ``MIN_SAMPLED_DIAMETER`` wide.

        With a 10 mm bead and a 60 degree field of view: 1 up to 1280x720, 2 at 1920x1080, so the work per
        marker grows far slower than the pixels (``docs/vision.md``).
        """
        return max(1, int(self.diameter_px(self.working_range[1]) // MIN_SAMPLED_DIAMETER))

    @functools.cached_property
    def window_margin(self) -> int:
        """[px] how far a search window reaches beyond the predicted blob: ``WINDOW_ANGLE`` at this focal length."""
        return max(1, math.ceil(WINDOW_ANGLE * self.focal_px))

    def sampled(self, step: int) -> MarkerGate:
        """The gate of the image sampled at every ``step``-th pixel (its focal length ``focal_px / step``)."""
        return self if step == 1 else MarkerGate(self.diameter_m, self.focal_px / step, self.working_range)

    def diameter_px(self, distance_m: float) -> float:
        """Apparent diameter [px] of the marker at ``distance_m``."""
        return self.focal_px * self.diameter_m / distance_m

    @functools.cached_property
    def min_area(self) -> int:
        """Smallest blob [px] that may be a marker."""
        far = math.pi / 4 * self.diameter_px(self.working_range[1]) ** 2
        return max(MIN_AREA_FLOOR, math.ceil(MIN_VISIBLE * far))

    @functools.cached_property
    def max_area(self) -> int:
        """Largest blob [px] that may be a marker."""
        near = math.pi / 4 * self.diameter_px(self.working_range[0]) ** 2
        return max(self.min_area, math.floor(BLUR_GROWTH * near))

    def reason(
        self, area: int, fill: float, elongation: float, solidity: float = 1.0, holes: float = 0.0
    ) -> str | None:
        """None if a blob of these measures may be a marker, else why not (NaN measures pass)."""
        if area < self.min_area:
            return "too small"
        if area > self.max_area:
            return "too large"
        if elongation > MAX_ELONGATION or fill < MIN_FILL:
            return "elongated"
        if holes > MAX_HOLES or solidity < MIN_SOLIDITY:
            return "hollow"
        return None


def muted(marker: int, bgr: Sequence[float], tint: Sequence[float] | None) -> str | None:
    """Reason "muted" if a coloured marker's blob of mean colour ``bgr`` is less saturated than ``SAT_FLOOR``.

    ``tint``: the camera's balance (B/G, R/G; an adaptive model's scene tint), divided out first, so a balance
    that pulls a pastel or beige surface's blue and red apart does not make it a marker's colour; None = neutral.
    The white (marker 0) has its own rule (:mod:`~handpin.vision.white`).
    """
    if marker == 0:
        return None
    tb, tr = (1.0, 1.0) if tint is None else (float(tint[0]), float(tint[1]))
    b, g, r = bgr[0] / tb, bgr[1], bgr[2] / tr
    top = max(b, g, r)
    return "muted" if top <= 0 or (top - min(b, g, r)) / top < SAT_FLOOR[marker] else None


def blob_shape(blob: Image, area: int) -> tuple[float, float, float, float]:
    """(fill, elongation, solidity, holes) of one blob's 0/255 mask (cut to its box).

    Contours run through pixel centres, so the enclosing circle is widened by half
    a pixel, and the areas inside the hull and the outline by half a pixel all
    round, as the pixels themselves are.
    """
    m = cv2.moments(blob, binaryImage=True)
    m00 = m["m00"]
    a, c, b = m["mu20"] / m00 + 1 / 12, m["mu02"] / m00 + 1 / 12, m["mu11"] / m00  # a pixel is a unit square
    half_sum, half_diff = (a + c) / 2, math.hypot((a - c) / 2, b)
    elongation = math.sqrt((half_sum + half_diff) / max(half_sum - half_diff, 1e-12))
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = contours[0] if len(contours) == 1 else max(contours, key=len)  # 8-connected: one outline
    _, radius = cv2.minEnclosingCircle(outline)
    fill = min(1.0, area / (math.pi * (radius + 0.5) ** 2))
    hull = cv2.convexHull(outline)
    solidity = min(1.0, area / (cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + math.pi / 4))
    inside = cv2.contourArea(outline) + 0.5 * cv2.arcLength(outline, True) + math.pi / 4
    holes = max(0.0, 1.0 - area / inside)
    return fill, elongation, solidity, holes
