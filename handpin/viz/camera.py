"""The browser's view of the hand: where meshcat's orbit camera looks from, and the pixels it maps points to.

:meth:`ViewCamera.project` is the browser's pinhole, so tests (and overlays)
know where a model point appears in a screenshot (docs/viewer.md, "The scene").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray


@dataclass(frozen=True)
class ViewCamera:
    """Where the browser's camera looks from: an orbit about ``target``.

    Attributes:
        target: point at the centre of the image [m, model frame].
        azimuth: direction of the eye from the target about +z, from +x [rad].
        elevation: angle of the eye above the model's xy plane [rad].
        distance: eye to target [m].
        fov_deg: vertical field of view [deg] (three.js's unit for it).
    """

    target: tuple[float, float, float] = (0.365, 0.005, 0.0)
    azimuth: float = math.radians(-150.0)
    elevation: float = math.radians(50.0)
    distance: float = 0.37
    fov_deg: float = 40.0

    def __post_init__(self) -> None:
        target = np.asarray(self.target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise InputError(f"target must be a finite (3,) point in metres, got {self.target!r}")
        object.__setattr__(self, "target", tuple(float(v) for v in target))
        if not (math.isfinite(self.distance) and self.distance > 0):
            raise InputError(f"distance must be > 0 metres, got {self.distance!r}")
        if not 1.0 <= self.fov_deg <= 170.0:
            raise InputError(f"fov_deg must be in [1, 170] degrees, got {self.fov_deg!r}")
        if not abs(self.elevation) < math.pi / 2:
            raise InputError(
                f"elevation must be in (-pi/2, pi/2) rad (not straight up or down), got {self.elevation!r}"
            )

    @classmethod
    def for_hand(
        cls,
        hand: HandModel,
        q: ArrayLike | None = None,
        elevation: float = math.radians(50.0),
        fov_deg: float = 40.0,
        distance: float | None = None,
    ) -> ViewCamera:
        """The default view of a hand: from above, behind the wrist, slightly from the little-finger side.

        Centred just past the palm of the pose ``q`` (default q = 0, the open
        hand), at ``distance`` [m] (default 1.85 hand lengths: the open hand
        fills a 3:2 view).
        """
        kp = hand.keypoints(hand.neutral() if q is None else q)
        target = 0.47 * kp["wrist"] + 0.53 * kp["middle_tip"] + (kp["thumb_tip"] - kp["wrist"]) * np.array([0, 0.06, 0])
        azimuth = math.radians(-150.0 if hand.side == "right" else 150.0)  # a left hand is the mirror image
        return cls(
            tuple(target), azimuth, elevation, 1.85 * hand.hand_length if distance is None else distance, fov_deg
        )

    def eye_offset(self) -> FloatArray:
        """(3,) eye minus target [m, model frame axes]."""
        ce = math.cos(self.elevation)
        return self.distance * np.array(
            [ce * math.cos(self.azimuth), ce * math.sin(self.azimuth), math.sin(self.elevation)]
        )

    def project(self, points: ArrayLike, size: tuple[int, int]) -> FloatArray:
        """(N, 2) pixel coordinates (x right, y down) of model-frame points in a (width, height) view.

        The same pinhole as three.js's PerspectiveCamera looking at ``target``
        with +z up; points behind the eye come out NaN.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        width, height = size
        eye = self.eye_offset()
        forward = -eye / np.linalg.norm(eye)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = points - np.asarray(self.target) - eye
        depth = rel @ forward
        focal = 0.5 * height / math.tan(math.radians(self.fov_deg) / 2)  # [px]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = 0.5 * width + focal * (rel @ right) / depth
            y = 0.5 * height - focal * (rel @ up) / depth
        uv = np.stack([x, y], axis=1)
        uv[depth <= 0] = np.nan
        return uv
