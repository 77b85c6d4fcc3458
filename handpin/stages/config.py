"""How the tracker runs: :class:`TrackerConfig` (the 2004 paper's choices by :meth:`TrackerConfig.paper`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from handpin.exceptions import InputError
from handpin.ik.config import CCDConfig
from handpin.registration.neutral_check import MAX_NEUTRAL_RMS_MM
from handpin.vision.occlusion import OcclusionFilter, OcclusionPolicy

DELAY_MODES = ("estimate", "off")  # TrackerConfig.delay, besides a fixed delay in ms


@dataclass(frozen=True)
class SmoothingConfig:
    """One Euro filter parameters for the output joint angles (Casiez et al. 2012)."""

    min_cutoff: float = 1.0  # [Hz] cutoff at rest
    beta: float = 10.0  # [1/rad] cutoff rise per rad/s of joint speed (10-20 suits joint angles)
    d_cutoff: float = 1.0  # [Hz] smoothing of the speed estimate


@dataclass(frozen=True)
class TrackerConfig:
    """How the tracker runs; :meth:`paper` gives the 2004 paper's choices.

    Attributes:
        fast_detection: candidate blobs of every marker colour per camera, gated by
            the marker's size and the background memory, and a stereo assignment
            of each marker's left/right pair (True); or the largest blob of each
            colour from the full-table lookup of every pixel (False, the paper).
        partial_markers: correct the centre of a partly covered marker from its
            outline, or drop it if too little is in view (see :mod:`handpin.vision.partial`);
            the paper takes every blob's centroid.
        occlusion, max_gap: what a camera reports for a marker it lost (see
            :class:`~handpin.vision.occlusion.OcclusionFilter`); the paper reuses the
            previous centroid indefinitely.
        max_reprojection_px, max_epipolar_px: a stereo pair worse than this is
            rejected (the marker is treated as not seen) rather than fed to the IK.
        hold_frames, hold_spread: the neutral-pose hold that registers the hand.
        registration_scale: estimate the camera -> model scale (the paper) or keep
            it 1 (metric cameras and a model of the user's own hand length).
        max_registration_rms_mm: a neutral-pose registration with a larger RMS
            residual [mm] after the coarse fit of the hand's proportions is refused
            (and the hold starts again).
        working_range: (near, far) distance [m] of the hand from the cameras: it
            sizes the marker gate and bounds the working volume of the assignment.
        background: learn static blobs of the marker colours as background (fast
            detection only).
        ik: the CCD configuration (None = handpin's default, with priors).
        smoothing: One Euro filter on the output q, or None.
        delay: the delay of the right camera's exposure behind the left one's.
            ``"estimate"``: estimated from the marker tracks, and the later
            camera's centroids brought to the earlier one's instant before
            triangulation (:class:`~handpin.vision.delay.DelayEstimator`); a
            number: a known delay [ms] (``--delay-ms``), compensated, not
            estimated; ``"off"``: neither (the paper).
    """

    fast_detection: bool = True
    partial_markers: bool = True
    occlusion: str = OcclusionPolicy.PREDICT.value
    max_gap: int | None = 3
    max_reprojection_px: float = 3.0
    max_epipolar_px: float = 4.0
    hold_frames: int = 20
    hold_spread: float = 0.004
    registration_scale: bool = True
    max_registration_rms_mm: float = MAX_NEUTRAL_RMS_MM
    working_range: tuple[float, float] = (0.25, 1.5)
    background: bool = True
    ik: CCDConfig | None = None
    smoothing: SmoothingConfig | None = None
    delay: str | float = "estimate"

    def __post_init__(self) -> None:
        _check_delay(self.delay)
        if not (self.max_reprojection_px > 0 and self.max_epipolar_px > 0):
            raise InputError(
                "max_reprojection_px and max_epipolar_px must be positive pixels, got "
                f"{self.max_reprojection_px!r} and {self.max_epipolar_px!r}"
            )
        if not self.max_registration_rms_mm > 0:
            raise InputError(
                f"max_registration_rms_mm must be a positive number of millimetres, "
                f"got {self.max_registration_rms_mm!r}"
            )
        try:
            near, far = (float(v) for v in self.working_range)
            ok = 0 < near < far < np.inf
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(
                f"working_range must be (near, far) metres with 0 < near < far, got {self.working_range!r}"
            )
        OcclusionFilter(self.occlusion, self.max_gap)  # validates both

    @classmethod
    def paper(cls, **overrides: Any) -> TrackerConfig:
        """Fujiki et al. 2004: full-table lookup, previous centroid on occlusion, plain CCD."""
        base = cls(
            fast_detection=False,
            partial_markers=False,
            occlusion=OcclusionPolicy.PREVIOUS.value,
            max_gap=None,
            ik=CCDConfig.paper(),
            smoothing=None,
            delay="off",
        )
        return replace(base, **overrides)


def _check_delay(delay: object) -> None:
    """An InputError unless ``delay`` is one of :data:`DELAY_MODES` or a delay in ms within +-1000."""
    if isinstance(delay, str):
        if delay not in DELAY_MODES:
            raise InputError(f'delay must be "estimate", "off" or a delay in milliseconds, got {delay!r}')
    elif (
        isinstance(delay, bool) or not isinstance(delay, (int, float)) or not abs(delay) < 1000.0
    ):  # NaN compares False
        raise InputError(f'delay must be "estimate", "off" or a delay in milliseconds within +-1000, got {delay!r}')
