"""What ordinary USB cameras add to the scene: no shared shutter, and their own exposure and colour.

:class:`CameraEffects` is an optional argument of
:class:`~handpin.synthetic.scene.SyntheticScene` (off by default, so the
default scene renders as without it):

- ``right_delay_s``: the right camera exposes this long after the left one
  (free-running cameras; negative = before). The scene renders the right
  image at the joint angles of that instant, interpolated between the
  sequence's frames (:func:`interpolate_q`), with the light of that instant.
- ``drift``: each camera's auto exposure and auto white balance wander
  (:class:`AutoAdjust`): a gain on all three channels and a balance on blue
  and red, each a slow seeded sinusoid whose phase wanders (so it sweeps its
  whole range every cycle, never periodically), applied to the rendered
  (noisy) image as a real camera applies them to its sensor's signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, Image

__all__ = ["AutoAdjust", "CameraDrift", "CameraEffects", "interpolate_q", "jpeg_roundtrip", "vignette"]

_PHASE_WANDER = 1.0  # [rad] amplitude of the phase modulation of each wandering factor


@dataclass(frozen=True)
class AutoAdjust:
    """How far and how fast a camera's auto exposure and white balance wander.

    Attributes:
        gain: the exposure gain stays in ``1 +- gain`` (all channels).
        balance: the blue and the red channel's balance each stay in ``1 +- balance``, independently.
        periods: (shortest, longest) period of the wandering's sinusoids [s].
    """

    gain: float = 0.25
    balance: float = 0.12
    periods: tuple[float, float] = (4.0, 12.0)

    def __post_init__(self) -> None:
        for name in ("gain", "balance"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise InputError(f"AutoAdjust.{name} must be in [0, 1), got {getattr(self, name)!r}")
        lo, hi = self.periods
        if not 0.0 < lo <= hi:
            raise InputError(
                f"AutoAdjust.periods must be (shortest, longest) seconds with 0 < shortest <= longest, "
                f"got {self.periods!r}"
            )


@dataclass(frozen=True)
class CameraEffects:
    """Camera behaviour added to a synthetic scene.

    Attributes:
        right_delay_s: the right camera's exposure comes this long after the left one's [s].
        drift: auto exposure and white balance wandering per camera, or None for steady cameras.
        vignetting: the share of brightness the corners lose (0 = none; cos^4 falloff of a wide lens: ~0.3).
        jpeg_quality: MJPG compression quality 1-100 of each image, or None for none.
    """

    right_delay_s: float = 0.0
    drift: AutoAdjust | None = None
    vignetting: float = 0.0
    jpeg_quality: int | None = None

    def __post_init__(self) -> None:
        if not (
            isinstance(self.right_delay_s, (int, float))
            and math.isfinite(self.right_delay_s)
            and abs(self.right_delay_s) <= 1.0
        ):
            raise InputError(
                f"CameraEffects.right_delay_s must be a delay in seconds within +-1 s, got {self.right_delay_s!r}"
            )
        if self.drift is not None and not isinstance(self.drift, AutoAdjust):
            raise InputError(f"CameraEffects.drift must be an AutoAdjust or None, got {type(self.drift).__name__}")
        if not (isinstance(self.vignetting, (int, float)) and 0.0 <= self.vignetting < 1.0):
            raise InputError(f"CameraEffects.vignetting must be in [0, 1), got {self.vignetting!r}")
        quality = self.jpeg_quality
        if quality is not None and (
            isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100
        ):
            raise InputError(f"CameraEffects.jpeg_quality must be an int in 1..100 or None, got {quality!r}")

    @property
    def active(self) -> bool:
        """Whether these effects change anything."""
        return (
            self.right_delay_s != 0.0
            or self.drift is not None
            or self.vignetting > 0.0
            or self.jpeg_quality is not None
        )

    def deliver(self, image: Image) -> Image:
        """``image`` as the camera delivers it: vignetted, then JPEG-compressed (the drift is applied before)."""
        if self.vignetting > 0.0:
            image = vignette(image, self.vignetting)
        return image if self.jpeg_quality is None else jpeg_roundtrip(image, self.jpeg_quality)


def vignette(image: Image, strength: float) -> Image:
    """``image`` darkened towards its corners: by ``strength`` there, quadratically in the distance from the centre."""
    h, w = image.shape[:2]
    ys, xs = np.ogrid[0:h, 0:w]
    r2 = ((xs - (w - 1) / 2.0) ** 2 + (ys - (h - 1) / 2.0) ** 2) / (((w - 1) / 2.0) ** 2 + ((h - 1) / 2.0) ** 2)
    falloff = (1.0 - strength * r2).astype(np.float32)
    return np.clip(image * falloff[..., None] + 0.5, 0, 255).astype(np.uint8)


def jpeg_roundtrip(image: Image, quality: int) -> Image:
    """``image`` JPEG-encoded at ``quality`` (OpenCV's default 4:2:0 chroma subsampling) and decoded."""
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InputError("JPEG encoding failed")
    return cv2.imdecode(data, cv2.IMREAD_COLOR)  # type: ignore[return-value]  # uint8 BGR


class CameraDrift:
    """One camera's wandering gain and blue/red balance, seeded: ``factors(t)`` and ``apply(image, t)``."""

    def __init__(self, adjust: AutoAdjust, rng: np.random.Generator) -> None:
        self.adjust = adjust
        lo, hi = adjust.periods
        # three factors (gain, blue, red), each sin(2 pi f t + phase + wander(t)): within [-1, 1]
        self._freq = 1.0 / rng.uniform(lo, hi, 3)
        self._phase = rng.uniform(0.0, 2 * math.pi, 3)
        self._wander_freq = self._freq * rng.uniform(0.2, 0.5, 3)
        self._wander_phase = rng.uniform(0.0, 2 * math.pi, 3)

    def wander(self, t: float) -> FloatArray:
        """(3,) the gain, blue and red wandering at ``t`` [s], each in [-1, 1]."""
        wander = _PHASE_WANDER * np.sin(2 * math.pi * self._wander_freq * t + self._wander_phase)
        return np.sin(2 * math.pi * self._freq * t + self._phase + wander)

    def factors(self, t: float) -> FloatArray:
        """(3,) the B, G, R multipliers at ``t`` [s]: gain times (blue balance, 1, red balance)."""
        g, b, r = self.wander(t)
        gain = 1.0 + self.adjust.gain * g
        return gain * np.array([1.0 + self.adjust.balance * b, 1.0, 1.0 + self.adjust.balance * r])

    def apply(self, image: Image, t: float) -> Image:
        """``image`` (H, W, 3) uint8 BGR as the camera delivers it at ``t`` [s] (rounded, saturated)."""
        return cv2.transform(image, np.diag(self.factors(t)))  # type: ignore[return-value]  # uint8 in, uint8 out


def interpolate_q(q_sequence: ArrayLike, fps: float, t: float) -> FloatArray:
    """(27,) joint angles at time ``t`` [s] of a sequence sampled at ``fps`` (row i at ``i / fps``).

    Linear between the neighbouring rows; before the first row or after the last, that row.
    """
    qs = np.asarray(q_sequence, dtype=float)
    position = float(t) * float(fps)
    last = len(qs) - 1
    if position <= 0.0 or last == 0:
        return qs[0].copy()
    if position >= last:
        return qs[last].copy()
    i = int(math.floor(position))
    a = position - i
    return (1.0 - a) * qs[i] + a * qs[i + 1]
