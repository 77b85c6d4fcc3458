"""Accuracy of a tracked sequence against ground truth (the paper's Fig. 7 measure, and jitter).

Used by the demo's closing report, the end-to-end test and the benchmarks, so
every figure is computed one way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from handpin.filters import OneEuroFilter
from handpin.model import KEYPOINT_NAMES, TIP_KEYPOINTS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.tracker import SmoothingConfig
    from handpin.types import ArrayLike, BoolArray, FloatArray


@dataclass(frozen=True)
class Accuracy:
    """Errors over the frames that were tracked (registered).

    Attributes:
        frames: frames compared.
        keypoint_mm: mean distance of all 21 keypoints from the truth [mm].
        tip_mm: the same over the five fingertips [mm].
        marker_mm: median marker residual of the IK [mm].
        joint_deg: mean absolute joint-angle error [deg].
    """

    frames: int
    keypoint_mm: float
    tip_mm: float
    marker_mm: float
    joint_deg: float


def keypoint_errors(hand: HandModel, q_estimates: FloatArray, keypoints_true: FloatArray) -> FloatArray:
    """(F, 21) distances [m] between the keypoints of ``hand`` at each estimate and the truth (F, 21, 3)."""
    est = np.stack([hand.keypoint_positions(q) for q in q_estimates])
    return np.linalg.norm(est - keypoints_true, axis=2)


def accuracy(
    hand: HandModel,
    q_est: FloatArray,
    q_true: FloatArray,
    keypoints_true: FloatArray,
    marker_error: FloatArray | None = None,
) -> Accuracy:
    """Compare (F, 27) estimates with (F, 27) true angles and (F, 21, 3) true keypoints [model frame]."""
    if len(q_est) == 0:
        nan = float("nan")
        return Accuracy(0, nan, nan, nan, nan)
    err = keypoint_errors(hand, q_est, keypoints_true)
    tips = [KEYPOINT_NAMES.index(k) for k in TIP_KEYPOINTS]
    marker = (
        np.nan
        if marker_error is None or not np.isfinite(marker_error).any()
        else float(np.nanmedian(marker_error) * 1e3)
    )
    return Accuracy(
        frames=len(q_est),
        keypoint_mm=float(err.mean() * 1e3),
        tip_mm=float(err[:, tips].mean() * 1e3),
        marker_mm=marker,
        joint_deg=float(np.degrees(np.abs(q_est - q_true).mean())),
    )


def frame_jitter_deg(q_series: ArrayLike) -> float:
    """Frame-to-frame jitter [deg RMS] of a (T, J) q series [rad]: RMS(q_t - q_t-1) / sqrt(2).

    For white noise this is its standard deviation; a slow drift (the IK settling
    in directions only its priors decide) barely contributes, unlike the spread
    about the mean (:func:`~handpin.filters.jitter_rms_deg`).
    """
    steps = np.diff(np.asarray(q_series, dtype=float), axis=0)
    return float(np.degrees(np.sqrt(np.nanmean(steps**2) / 2.0)))


def jitter_at_rest(
    q_raw: FloatArray, t: FloatArray, rest: BoolArray, smoothing: SmoothingConfig
) -> tuple[float, float]:
    """Jitter [deg RMS, :func:`frame_jitter_deg`] over the rest frames of a raw q stream, without and with smoothing.

    ``smoothing`` has ``min_cutoff``, ``beta``, ``d_cutoff`` (a
    :class:`~handpin.tracker.SmoothingConfig`). Returns (raw, filtered); NaN if
    fewer than 3 rest frames.
    """
    if np.count_nonzero(rest) < 3:
        return float("nan"), float("nan")
    one_euro = OneEuroFilter(smoothing.min_cutoff, smoothing.beta, smoothing.d_cutoff)
    filtered = np.stack([one_euro(q, ti) for q, ti in zip(q_raw, t, strict=True)])
    return frame_jitter_deg(q_raw[rest]), frame_jitter_deg(filtered[rest])


@dataclass
class TrackedFrames:
    """The frames a tracker had registered, with the truth, collected for :func:`accuracy`."""

    registered_at: int | None = None  # index of the first registered frame
    q_est: list[FloatArray] = field(default_factory=list)
    q_true: list[FloatArray] = field(default_factory=list)
    keypoints: list[FloatArray] = field(default_factory=list)
    marker_error: list[FloatArray] = field(default_factory=list)

    def add(
        self, index: int, q_est: FloatArray, q_true: FloatArray, keypoints_true: FloatArray, marker_error: FloatArray
    ) -> None:
        """One registered frame: the estimate, the truth and the IK's (6,) marker residuals [m]."""
        if self.registered_at is None:
            self.registered_at = index
        self.q_est.append(q_est)
        self.q_true.append(q_true)
        self.keypoints.append(keypoints_true)
        self.marker_error.append(np.asarray(marker_error, float))

    def accuracy(self, hand: HandModel) -> Accuracy | None:
        """The errors over the collected frames (None if none was registered); the frames are then dropped."""
        if not self.q_est:
            return None
        result = accuracy(
            hand, np.stack(self.q_est), np.stack(self.q_true), np.stack(self.keypoints), np.stack(self.marker_error)
        )
        self.q_est, self.q_true, self.keypoints, self.marker_error = [], [], [], []  # free the memory
        return result
