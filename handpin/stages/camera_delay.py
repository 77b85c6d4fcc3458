"""The right camera's delay behind the left: its estimate and every compensation of it, in one stage.

:class:`DelayCorrection` owns the estimator and what compensation needs from
frame to frame: the last two frames' candidates (to bring the later camera's
candidates to the earlier camera's instant before the stereo assignment) and
the chosen centroids moved there (used again after the occlusion fill-in).
See ``docs/tracking.md``.
"""

from __future__ import annotations

import itertools
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from handpin.stages.prediction import GATE_MAX_M
from handpin.vision.delay import DelayEstimator, DelayPacing
from handpin.vision.delay_compensation import compensate_candidates

if TYPE_CHECKING:
    from collections.abc import Sequence

    from handpin.types import FloatArray
    from handpin.vision.assignment import Assignment
    from handpin.vision.blobs import Detection
    from handpin.vision.candidate import CameraCandidates
    from handpin.vision.stereo import StereoRig

    StereoCandidates = tuple[CameraCandidates, CameraCandidates]

# An estimated delay under this [s] is taken as none (neither compensated nor widening the assignment's stereo
# checks): compensating it would move the centroids by about their noise, and synchronised cameras (whose estimate
# comes out near 0) then track exactly as without the estimator.
DELAY_MIN_S = 0.001
# Once an estimate has stood this many frames (several fits, each moving it half-way), the delay is refitted only
# every DELAY_SETTLED_EVERY frames: the offset of two clocks does not change (their drift is in the time stamps),
# and a refit costs far more than a frame's update.
DELAY_SETTLE_FRAMES = 30
DELAY_SETTLED_EVERY = 60


class DelayCorrection:
    """The delay of the right camera's exposure behind the left one's: estimated or fixed, and compensated.

    Args:
        rig: the calibrated pair.
        delay: ``"estimate"``, ``"off"`` or a known delay [ms] (``TrackerConfig.delay``).
        near_m: the near end of the working range [m]: it bounds how far a blob may
            move between two frames of one camera and still be the same blob.
    """

    def __init__(self, rig: StereoRig, delay: str | float, near_m: float) -> None:
        self._pacing = (
            None
            if delay == "off"
            else DelayPacing(
                DelayEstimator(rig, fixed_s=None if delay == "estimate" else float(delay) / 1e3),
                min_s=DELAY_MIN_S,
                settle_frames=DELAY_SETTLE_FRAMES,
                settled_every=DELAY_SETTLED_EVERY,
            )
        )
        # the farthest a blob may move between two frames of one camera and still be taken for the same blob [px]:
        # the largest gate of the prediction, at the near end of the working range
        self._max_step_px = tuple(float(K[0, 0]) * GATE_MAX_M / near_m for K in (rig.K1, rig.K2))
        self.reset_motion()

    def reset_motion(self) -> None:
        """Forget the frames before (the estimate stays)."""
        # the candidates and time stamps of the last two frames, latest first
        self._found_before: deque[tuple[StereoCandidates, tuple[float, float]]] = deque(maxlen=2)
        self._known: FloatArray | None = None  # (6, 2) the later camera's chosen centroids at the earlier's instant
        self._late_camera = 1  # which camera _known is of (0 left, 1 right)

    def reset(self) -> None:
        """Forget the estimate and the frames before."""
        if self._pacing is not None:
            self._pacing.reset()
        self.reset_motion()

    @property
    def delay_ms(self) -> float | None:
        """The delay in use [ms]; None while there is no estimate (or with ``"off"``)."""
        return None if self._pacing is None else self._pacing.estimator.delay_ms

    def to_earlier_instant(
        self, found: StereoCandidates, t_cams: tuple[float, float] | None
    ) -> tuple[StereoCandidates, tuple[tuple[bool, ...], ...] | None]:
        """The candidates to assign: the later camera's at the earlier camera's instant, and which of them moved.

        Unchanged (and None) with no delay to compensate, no time stamps or no frame before.
        """
        before = list(self._found_before)
        if t_cams is None:
            self._found_before.clear()
        else:
            self._found_before.appendleft((found, t_cams))
        self._known = None
        if self._pacing is None or t_cams is None or not before:
            return found, None
        later = self._pacing.later(*t_cams)
        if later is None:
            return found, None
        late, target = later
        self._late_camera = late
        horizon = self._pacing.estimator.horizon_s
        frames = list(
            itertools.takewhile(
                lambda f: 0 < t_cams[late] - f[1] <= horizon, ((cands[late], t[late]) for cands, t in before)
            )
        )
        if not frames:
            return found, None
        moved_found, moved = compensate_candidates(found[late], t_cams[late], frames, target, self._max_step_px[late])
        return ((moved_found, found[1]) if late == 0 else (found[0], moved_found)), moved

    def allowance(self, last: Sequence[FloatArray], prev: Sequence[FloatArray], max_px: float) -> float:
        """How much wider [px] the assignment's stereo checks are for the delay (0 without one)."""
        return 0.0 if self._pacing is None else self._pacing.allowance(last, prev, max_px)

    def keep_chosen(
        self,
        result: Assignment,
        moved: tuple[tuple[bool, ...], ...] | None,
        detections: list[Detection],
        chosen_uv: list[FloatArray],
    ) -> None:
        """Keep the later camera's chosen centroids moved to the earlier instant; ``chosen_uv`` as detected.

        ``chosen_uv`` (left, right) is updated in place: the later camera's moved rows
        become the centroids of its blobs as detected.
        """
        if moved is None:
            return
        late = self._late_camera
        index = (result.index_left, result.index_right)[late]
        rows = np.array([i is not None and moved[k][i] for k, i in enumerate(index)])
        chosen_uv[late] = np.where(rows[:, None], detections[late].centroids, chosen_uv[late])
        if rows.any():
            self._known = np.where(rows[:, None], (result.uv_left, result.uv_right)[late], np.nan)

    def follow_correction(self, raw: tuple[FloatArray, FloatArray], corrected: tuple[FloatArray, FloatArray]) -> None:
        """A partly covered marker's corrected centre moves the kept centroid as its blob was moved."""
        if self._known is not None:
            late = self._late_camera
            self._known = np.where(
                corrected[late] == raw[late], self._known, self._known + (corrected[late] - raw[late])
            )

    def update(self, uv_left: FloatArray, uv_right: FloatArray, t_left: float, t_right: float, frame: int) -> None:
        """Feed the estimate this frame's chosen centroids (before any fill-in)."""
        if self._pacing is not None:
            self._pacing.update(uv_left, uv_right, t_left, t_right, frame)

    def compensate(self, uv_left: FloatArray, uv_right: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The later camera's centroids at the earlier one's instant (unchanged without a delay)."""
        if self._pacing is None or self._pacing.delay() == 0.0:
            return uv_left, uv_right
        return self._pacing.estimator.compensate(uv_left, uv_right, self._known)
