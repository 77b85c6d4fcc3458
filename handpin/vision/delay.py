"""The delay between two free-running cameras: estimated from the marker tracks, and compensated.

Two unsynchronised cameras expose at different instants; a marker moving
across the image is then triangulated from two different positions. The
delay is the one that makes the tracks agree with the rig's epipolar
geometry: bring the right camera's centroids to the left camera's instants by
linear interpolation between neighbouring right frames, and the mean squared
distance to the epipolar lines of the left centroids is least at the true
delay. :class:`DelayEstimator` keeps a short history of both tracks, fits the
delay every few frames (:func:`~handpin.vision.delay_fit.fit_delay`), smooths
the fits and keeps its estimate while the hand is too still to tell;
:meth:`DelayEstimator.compensate` brings the later camera's centroids to the
earlier camera's instant before triangulation
(:mod:`~handpin.vision.delay_compensation`). :class:`DelayPacing` is how the
tracker uses the estimator. The derivation and its limits are in
``docs/vision.md``.

Times: the left camera's exposure of a frame is at its time stamp
``t_left``; the right one's at ``t_right + offset_s``. The delay of a frame
pair (``delay_s``) is ``t_right - t_left + offset_s``; for two video files
(equal time stamps) it is the offset itself.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.vision.delay_compensation import compensate
from handpin.vision.delay_fit import DelayFit, fit_delay

if TYPE_CHECKING:
    from collections.abc import Sequence

    from handpin.types import ArrayLike, BoolArray, FloatArray
    from handpin.vision.stereo import StereoRig

__all__ = ["DelayEstimator", "DelayPacing"]

_MIN_FIT_FRAMES = 4  # a fit needs the four right frames around a left one (Catmull-Rom)
# one frame of the history: t_left, t_right, the chosen centroids of each camera, and the same undistorted
_Frame = tuple[float, float, "FloatArray", "FloatArray", "FloatArray", "FloatArray"]


class DelayEstimator:
    """The delay of the right camera behind the left, estimated online from the chosen marker tracks.

    Feed it every frame in order with :meth:`update` (the centroids the stereo
    assignment chose, NaN where none, and the frame's two time stamps), then
    call :meth:`compensate` on the centroids to be triangulated.

    Args:
        rig: the calibrated pair (undistortion and the fundamental matrix).
        fixed_s: a known delay of the right camera's exposure behind the left one's [s]; then
            nothing is estimated and every frame pair has this delay (time stamps are not used).
        history_s: the tracks fitted [s].
        min_history_s: the regular fits wait for this much history [s].
        update_every: frames between regular fits.
        first_window_s: until the first good fit, one is also tried every frame on only the
            last this many seconds [s] (besides the regular fits of the whole history), so that the
            estimate is there a few frames after the hand starts moving (a still hold in the
            history would dilute the motion for seconds).
        search_frames: the offsets searched span +- this many frame periods.
        smoothing: weight of a new fit against the current estimate (1 = take each fit).
        min_motion_px_s: a fit counts only if the markers move at least this fast across the
            epipolar lines (RMS) [px/s]; a still hand tells nothing.
        max_uncertainty_s: and only if its standard error is at most this [s].
        horizon_frames: :meth:`compensate` uses sightings at most this many frame periods old.

    Attributes:
        offset_s: the estimated clock offset (see the module), None until the first good fit.
        delay_s: the delay of the last frame pair [s] (None while unknown).
        last_fit: the last fit, good or not (None before the first).
        compensated: (N,) the rows the last :meth:`compensate` moved.
    """

    def __init__(
        self,
        rig: StereoRig,
        fixed_s: float | None = None,
        *,
        history_s: float = 2.0,
        min_history_s: float = 1.0,
        update_every: int = 10,
        search_frames: float = 1.1,
        smoothing: float = 0.5,
        min_motion_px_s: float = 20.0,
        max_uncertainty_s: float = 0.002,
        horizon_frames: float = 2.5,
        first_window_s: float = 0.3,
    ) -> None:
        if fixed_s is not None and not (
            isinstance(fixed_s, (int, float)) and math.isfinite(fixed_s) and abs(fixed_s) < 1.0
        ):
            raise InputError(f"the fixed camera delay must be a number of seconds within +-1 s, got {fixed_s!r}")
        for name, value in (
            ("history_s", history_s),
            ("search_frames", search_frames),
            ("max_uncertainty_s", max_uncertainty_s),
            ("horizon_frames", horizon_frames),
            ("first_window_s", first_window_s),
        ):
            if not (isinstance(value, (int, float)) and value > 0):
                raise InputError(f"{name} must be a positive number, got {value!r}")
        if not first_window_s <= history_s:
            raise InputError(f"first_window_s must be at most history_s ({history_s!r} s), got {first_window_s!r}")
        if not 0 <= min_history_s <= history_s:
            raise InputError(f"min_history_s must be in [0, history_s], got {min_history_s!r}")
        if isinstance(update_every, bool) or not isinstance(update_every, int) or update_every < 1:
            raise InputError(f"update_every must be a whole number of frames >= 1, got {update_every!r}")
        if not 0 < smoothing <= 1:
            raise InputError(f"smoothing must be in (0, 1], got {smoothing!r}")
        if not min_motion_px_s >= 0:
            raise InputError(f"min_motion_px_s must be >= 0 px/s, got {min_motion_px_s!r}")
        self.rig = rig
        self.fixed_s = None if fixed_s is None else float(fixed_s)
        self.history_s, self.min_history_s, self.update_every = float(history_s), float(min_history_s), update_every
        self.search_frames, self.smoothing = float(search_frames), float(smoothing)
        self.min_motion_px_s, self.max_uncertainty_s = float(min_motion_px_s), float(max_uncertainty_s)
        self.horizon_frames, self.first_window_s = float(horizon_frames), float(first_window_s)
        self.reset()

    def reset(self) -> None:
        """Forget the tracks and the estimate (a fixed delay stays)."""
        self._frames: deque[_Frame] = deque()
        self._count = 0
        self.offset_s: float | None = None
        self.last_fit: DelayFit | None = None
        self.compensated: BoolArray = np.zeros(0, bool)

    # ------------------------------------------------------------ the estimate
    @property
    def fixed(self) -> bool:
        """Whether the delay was given rather than estimated."""
        return self.fixed_s is not None

    @property
    def delay_s(self) -> float | None:
        """The delay of the right camera's exposure behind the left's in the last frame pair [s]."""
        if not self._frames:
            return self.fixed_s
        return self._delay_at(*self._frames[-1][:2])

    def _delay_at(self, t_left: float, t_right: float) -> float | None:
        """The delay [s] in a frame pair with these time stamps: the fixed one, or the stamps' plus the offset."""
        if self.fixed_s is not None:
            return self.fixed_s
        if self.offset_s is None:
            return None
        return float(t_right) - float(t_left) + self.offset_s

    @property
    def delay_ms(self) -> float | None:
        """:attr:`delay_s` in milliseconds (None while unknown)."""
        delay = self.delay_s
        return None if delay is None else 1e3 * delay

    @property
    def period_s(self) -> float | None:
        """The left camera's median frame period over the history [s] (None with under two frames)."""
        if len(self._frames) < 2:
            return None
        return float(np.median(np.diff([f[0] for f in self._frames])))

    def update(self, uv_left: ArrayLike, uv_right: ArrayLike, t_left: float, t_right: float) -> float | None:
        """Add one frame's chosen centroids ((N, 2) px each, NaN = none) and refit when due.

        Returns:
            :attr:`delay_s` after this frame.
        """
        raw_l = _points(uv_left, "uv_left")
        raw_r = _points(uv_right, "uv_right")
        if raw_l.shape != raw_r.shape:
            raise InputError(f"uv_left and uv_right must have the same shape, got {raw_l.shape} and {raw_r.shape}")
        tl, tr = float(t_left), float(t_right)
        if not (math.isfinite(tl) and math.isfinite(tr)):
            raise InputError(f"the frame's time stamps must be finite seconds, got {t_left!r}, {t_right!r}")
        if self._frames and (
            tl <= self._frames[-1][0] or tr <= self._frames[-1][1] or raw_l.shape != self._frames[-1][2].shape
        ):
            offset = self.offset_s
            self.reset()  # the time went back (a video restarted) or the markers changed: new tracks
            self.offset_s = offset
        self._frames.append(
            (tl, tr, raw_l, raw_r, self.rig.undistort(raw_l, "left"), self.rig.undistort(raw_r, "right"))
        )
        while self._frames[0][0] < tl - self.history_s:
            self._frames.popleft()
        self._count += 1
        span = tl - self._frames[0][0]
        if self.fixed_s is not None:
            return self.delay_s
        if self._count % self.update_every == 0 and span >= self.min_history_s:
            self._refit()
        if self.offset_s is None and span >= self.first_window_s:
            recent = [f for f in self._frames if f[0] >= tl - self.first_window_s]
            if self._moving(recent):
                self._refit(recent)  # no estimate yet: try the last moments alone too
        return self.delay_s

    def _moving(self, frames: list[_Frame]) -> bool:
        """Whether some marker moved across the left image over ``frames`` at ``min_motion_px_s`` or more.

        A cheap test before a fit (which costs milliseconds): the fit's own motion
        test counts only the motion across the epipolar lines, which is less.
        """
        if len(frames) < _MIN_FIT_FRAMES:  # a gap in the frames, or a low rate: too few to fit
            return False
        step = np.hypot(*(frames[-1][4] - frames[0][4]).T)
        step = step[np.isfinite(step)]
        return bool(len(step)) and float(step.max()) >= self.min_motion_px_s * (frames[-1][0] - frames[0][0])

    def _refit(self, frames: list[_Frame] | None = None) -> None:
        """Fit ``frames`` (default the whole history); take the fit if the motion was enough to tell."""
        period = self.period_s
        if period is None or not period > 0:
            return
        frames = list(self._frames) if frames is None else frames
        t_left = np.array([f[0] for f in frames])
        t_right = np.array([f[1] for f in frames])
        # offsets around the one the time stamps suggest: the delay itself within +- search_frames
        centre = -float(np.median(t_right - t_left))
        reach = self.search_frames * period
        fit = fit_delay(
            t_left,
            np.stack([f[4] for f in frames]),
            t_right,
            np.stack([f[5] for f in frames]),
            self.rig.F,
            (centre - reach, centre + reach),
        )
        self.last_fit = fit
        if fit is None or fit.motion_px_s < self.min_motion_px_s or not fit.uncertainty_s <= self.max_uncertainty_s:
            return  # a still hand, too few markers: keep the estimate
        if self.offset_s is None:
            self.offset_s = fit.offset_s
        else:
            self.offset_s += self.smoothing * (fit.offset_s - self.offset_s)

    # ------------------------------------------------------------ compensation
    def later(self, t_left: float, t_right: float) -> tuple[int, float] | None:
        """The later camera of a frame pair (0 left, 1 right) and the earlier one's exposure on its time line [s].

        None while the delay is unknown, or zero.
        """
        delay = self._delay_at(t_left, t_right)
        if delay is None or delay == 0.0:
            return None
        return (1, float(t_right) - delay) if delay > 0 else (0, float(t_left) + delay)

    @property
    def horizon_s(self) -> float:
        """The oldest sighting compensation uses [s before the frame]."""
        period = self.period_s
        return math.inf if period is None else self.horizon_frames * period

    def compensate(
        self, uv_left: ArrayLike, uv_right: ArrayLike, known: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """This frame's centroids, the later camera's brought to the earlier camera's exposure instant.

        Call it after :meth:`update` of the same frame, with the centroids to triangulate (e.g.
        after the occlusion fill-in). With a positive delay the right camera's centroids move back
        to the left camera's instant; with a negative one the left camera's move back to the right
        camera's. Markers the moving camera did not see in its recent frames stay as they are;
        :attr:`compensated` says which moved. With no estimate yet nothing moves.

        Args:
            uv_left: (N, 2) the left camera's centroids [px], NaN = none.
            uv_right: (N, 2) the right camera's.
            known: (N, 2) the later camera's centroids already brought to the earlier camera's
                instant (e.g. through their blobs' own frame before,
                :func:`compensate_candidates`), NaN rows = from the chosen centroids' history.
        """
        left = _points(uv_left, "uv_left").copy()
        right = _points(uv_right, "uv_right").copy()
        self.compensated = np.zeros(len(right), bool)
        if not self._frames:
            return left, right
        t_left, t_right = self._frames[-1][:2]
        later = self.later(t_left, t_right)
        frames = list(self._frames)[:-1]  # the earlier frames; the last is this one
        if later is None:
            return left, right
        camera, target = later
        moving = (left, right)[camera]
        if frames:
            hist = np.stack([f[2 + camera] for f in frames])
            times = np.array([f[camera] for f in frames])
            moving, self.compensated = compensate(
                moving, (t_left, t_right)[camera], hist, times, target, self.horizon_s
            )
        if known is not None:
            given = _points(known, "known")
            rows = np.isfinite(given).all(axis=1) & np.isfinite(moving).all(axis=1)
            moving[rows] = given[rows]
            self.compensated = self.compensated | rows
        return (moving, right) if camera == 0 else (left, moving)


class DelayPacing:
    """How the tracker uses a :class:`DelayEstimator`: its refits paced, small delays ignored, a wider assignment.

    Args:
        estimator: the estimator (its ``update_every`` is the pace until the estimate settles).
        min_s: an estimated delay under this [s] is taken as none (neither
            compensated nor widening the assignment's stereo checks).
        settle_frames: once an estimate has stood this many frames, the delay is
            refitted only every ``settled_every`` frames (or ``update_every`` if larger).
        settled_every: see ``settle_frames``.
    """

    def __init__(self, estimator: DelayEstimator, *, min_s: float, settle_frames: int, settled_every: int) -> None:
        self.estimator = estimator
        self.min_s = min_s
        self.settle_frames = settle_frames
        self.settled_every = settled_every
        self._every = estimator.update_every  # until the estimate settles
        self._since: int | None = None  # frame count when the estimate was first there

    def reset(self) -> None:
        """Forget the estimate (a fixed delay stays) and its pace."""
        self.estimator.reset()
        self.estimator.update_every, self._since = self._every, None

    def update(self, uv_left: FloatArray, uv_right: FloatArray, t_left: float, t_right: float, frame: int) -> None:
        """Feed the frame's chosen centroids to the estimator, then refit less often once settled."""
        delay = self.estimator
        delay.update(uv_left, uv_right, t_left, t_right)
        if delay.fixed or delay.offset_s is None:
            return
        if self._since is None:
            self._since = frame
        elif frame - self._since >= self.settle_frames:
            delay.update_every = max(self._every, self.settled_every)

    def delay(self) -> float:
        """The delay to compensate [s]: 0 with none known, or an estimate under ``min_s``."""
        delay = self.estimator.delay_s
        if delay is None or (not self.estimator.fixed and abs(delay) < self.min_s):
            return 0.0
        return delay

    def later(self, t_left: float, t_right: float) -> tuple[int, float] | None:
        """:meth:`DelayEstimator.later` of a frame pair; None while :meth:`delay` is 0."""
        return None if self.delay() == 0.0 else self.estimator.later(t_left, t_right)

    def allowance(self, last: Sequence[FloatArray], prev: Sequence[FloatArray], max_px: float) -> float:
        """How much further off its epipolar line a late camera's true pair may be [px], before compensation.

        The image motion of the fastest marker over the delay, from the chosen
        centroids of the last two frames (``last``, ``prev``: (N, 2) px per
        camera); at most ``max_px`` (a marker that jumped to another blob must
        not open the gate for all). The compensated pairs are to be checked
        again with the tracker's own thresholds.
        """
        delay = self.delay()
        period = None if delay == 0.0 else self.estimator.period_s
        if period is None or not period > 0:
            return 0.0
        steps = np.concatenate([a - b for a, b in zip(last, prev, strict=True)])
        speed = np.hypot(steps[:, 0], steps[:, 1])  # [px per frame]
        speed = speed[np.isfinite(speed)]
        if not len(speed):
            return 0.0
        return min(float(speed.max()) * abs(delay) / period, max_px)


def _points(uv: ArrayLike, name: str) -> FloatArray:
    """``uv`` as an (N, 2) float64 array, or :class:`InputError`."""
    array = np.asarray(uv, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"{name} must be (N, 2) pixels with a NaN row for a marker not seen, got shape {array.shape}")
    return array
