"""Filling in markers a camera did not see (paper 3.2): the last sighting, a short prediction, or nothing.

One :class:`OcclusionFilter` per camera (or per 3-D point set); it works on any ``(N, D)`` array of points
with a NaN row for a missing one, e.g. ``(6, 2)`` centroids [px]. Why the default predicts rather than
holds, as the paper does, is in ``docs/vision.md``.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from handpin.exceptions import InputError
from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray

__all__ = ["OcclusionPolicy", "OcclusionFilter"]


class OcclusionPolicy(str, Enum):
    """What :class:`OcclusionFilter` reports for a point that was not seen."""

    PREDICT = "predict"  # constant-velocity extrapolation of the last two sightings, <= max_gap frames
    PREVIOUS = "previous"  # the last sighting (the paper), <= max_gap frames or forever if max_gap is None
    NONE = "none"  # NaN: report only what was seen


class OcclusionFilter:
    """Stateful per-camera fill-in of missing points; feed it every frame in order.

    policy: an :class:`OcclusionPolicy` or its name. max_gap: the most
    consecutive frames [frames] a point is filled in for; ``None`` (only with
    ``previous``) = for ever, as in the paper. For ``predict`` the last two
    sightings must also be at most ``max_gap`` frames apart.
    After :meth:`update`, ``predicted`` is the (N,) bool mask of filled-in rows.

    :meth:`update` takes an optional time stamp ``t`` [s] per frame: given in
    every frame, ``predict`` extrapolates with the real time steps (a dropped
    frame or a camera's irregular rate moves the prediction accordingly);
    without it each frame is one time unit. ``max_gap`` counts frames either way.
    """

    # per point: the last two sightings and their frame numbers (-1 = none), allocated on the first frame
    _last: FloatArray
    _prev: FloatArray
    _last_frame: IntArray
    _prev_frame: IntArray
    _last_t: FloatArray  # the sightings' times [s], or frame numbers without time stamps
    _prev_t: FloatArray

    def __init__(self, policy: OcclusionPolicy | str = OcclusionPolicy.PREDICT, max_gap: int | None = 3):
        try:
            self.policy = OcclusionPolicy(policy)
        except ValueError:
            raise InputError(
                f"occlusion policy must be one of {', '.join(p.value for p in OcclusionPolicy)}, got {policy!r}"
            ) from None
        if max_gap is None:
            if self.policy is OcclusionPolicy.PREDICT:
                raise InputError(
                    "max_gap must be a number of frames for policy 'predict' (an unbounded extrapolation runs away)"
                )
        elif isinstance(max_gap, bool) or not isinstance(max_gap, (int, np.integer)) or max_gap < 1:
            raise InputError(f"max_gap must be an integer number of frames >= 1 or None, got {max_gap!r}")
        self.max_gap = None if max_gap is None else int(max_gap)
        self.reset()

    def reset(self) -> None:
        """Forget all sightings."""
        self._frame = -1
        self._shape: tuple[int, ...] | None = None  # of the points, set by the first frame
        self.predicted: BoolArray = np.zeros(0, bool)

    def update(self, points: ArrayLike, t: float | None = None) -> FloatArray:
        """(N, D) float64: this frame's points with missing (NaN) rows filled in per the policy.

        ``t``: the frame's time [s]; give it in every frame or in none (see the class).
        """
        points = self._check(points)
        self._frame += 1
        frame = self._frame
        now = float(frame) if t is None else float(t)
        if not np.isfinite(now):
            raise InputError(f"t must be a finite time in seconds or None, got {t!r}")
        seen = np.isfinite(points).all(axis=1)
        out = points.copy()
        out[~seen] = np.nan
        missing = ~seen & (self._last_frame >= 0)
        gap = frame - self._last_frame
        max_gap = self.max_gap
        if max_gap is not None:
            missing &= gap <= max_gap
        if self.policy is OcclusionPolicy.PREVIOUS:
            out[missing] = self._last[missing]
        elif self.policy is OcclusionPolicy.PREDICT:
            assert max_gap is not None  # __init__ requires it for this policy
            span = self._last_frame - self._prev_frame
            missing &= (self._prev_frame >= 0) & (span <= max_gap)
            dt = self._last_t - self._prev_t
            missing &= dt > 0  # a repeated time stamp gives no velocity
            rows = np.flatnonzero(missing)
            velocity = (self._last[rows] - self._prev[rows]) / dt[rows, None]
            out[rows] = self._last[rows] + velocity * (now - self._last_t[rows])[:, None]
        else:
            missing[:] = False
        self.predicted = missing
        self._prev[seen], self._prev_frame[seen] = self._last[seen], self._last_frame[seen]
        self._prev_t[seen] = self._last_t[seen]
        self._last[seen], self._last_frame[seen] = points[seen], frame
        self._last_t[seen] = now
        return out

    def _check(self, points: ArrayLike) -> FloatArray:
        """``points`` as (N, D) float64; the first frame fixes N and D (and allocates the history)."""
        array = np.asarray(points, dtype=np.float64)
        if array.ndim != 2 or array.shape[0] < 1:
            raise InputError(
                f"points must be an (N, D) array with a NaN row for a missing point, got shape {array.shape}"
            )
        if self._shape is None:
            n, d = self._shape = array.shape
            self._last, self._prev = np.full((n, d), np.nan), np.full((n, d), np.nan)
            self._last_frame, self._prev_frame = np.full(n, -1, np.intp), np.full(n, -1, np.intp)
            self._last_t, self._prev_t = np.full(n, np.nan), np.full(n, np.nan)
        elif array.shape != self._shape:
            raise InputError(f"points must keep the shape {self._shape} of the first frame, got {array.shape}")
        return array
