"""Detecting the neutral-pose hold at the start of a run, for registration (paper 3.3).

The user holds the hand still in the neutral pose (q = 0: forearm and hand flat,
fingers straight). :class:`NeutralHold` collects the triangulated markers of
consecutive frames and keeps a window of the most recent ones; once the window
is full and still (every marker within ``max_spread`` of its median), the hold
is complete. It may be allowed to do without one marker (a marker hidden, or
unsteady, for the whole hold): it then waits one more hold length for all of
them before it settles for the others.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.types import BoolArray, FloatArray


class NeutralHold:
    """A sliding window of still marker sets: complete ones, or with one marker short if allowed.

    Args:
        frames: how many still frames make a hold (e.g. 20 = 2/3 s at 30 fps).
        max_spread: largest distance of a marker from its window median [m].
        spare: how many markers the hold may do without (0 or 1). With 0 every
            frame must have every marker. With 1 a frame may lack one marker; a
            marker that is not triangulated in every frame of the window, or not
            still, is left out, but only after the window has been still in the
            others for half a hold more (``frames // 2`` frames) without a complete
            hold: time for the sixth to come into view, within a hold of 1.5 x
            ``frames`` (a user's 1 s at 30 fps for the default 20), where a whole
            extra hold let the hand move off before the five were taken.
    """

    def __init__(self, frames: int = 20, max_spread: float = 0.004, spare: int = 0) -> None:
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise InputError(f"registration hold must be an integer number of frames >= 1, got {frames!r}")
        if not max_spread > 0:
            raise InputError(f"max_spread must be a positive distance in metres, got {max_spread!r}")
        if spare not in (0, 1) or isinstance(spare, bool):
            raise InputError(f"spare must be 0 or 1 markers, got {spare!r}")
        self.frames = int(frames)
        self.max_spread = float(max_spread)
        self.spare = int(spare)
        self._window: deque[FloatArray] = deque(maxlen=self.frames)
        self._short = 0  # consecutive frames the full window was still in all markers but one
        self._steady: BoolArray | None = None  # per marker: in the completed hold

    @property
    def collected(self) -> int:
        """Frames in the current window."""
        return len(self._window)

    def add(self, points_cam: FloatArray) -> bool:
        """Add one frame's (6, 3) camera-frame markers; True once the hold is complete.

        A frame with more markers missing than ``spare`` restarts the window (the
        hold must be unbroken); a window that is full but not still (in more
        markers than ``spare``) drops its oldest frames until it is.
        """
        self._steady = None
        points = np.array(points_cam, dtype=float)
        finite = np.isfinite(points).all(axis=1)
        n = len(points)
        if int(finite.sum()) < n - self.spare:
            self.reset()
            return False
        self._window.append(points)
        if len(self._window) < self.frames:
            return False
        samples = np.stack(self._window)
        seen = np.isfinite(samples).all(axis=(0, 2))
        if seen.all():  # the usual case
            spread = np.linalg.norm(samples - np.median(samples, axis=0), axis=2)
            steady = (spread <= self.max_spread).all(axis=0)
        else:  # a marker missing in some frame of the window is not steady
            steady = np.zeros(n, np.bool_)
            kept = samples[:, seen]
            spread = np.linalg.norm(kept - np.median(kept, axis=0), axis=2)
            steady[seen] = (spread <= self.max_spread).all(axis=0)
        if steady.all():
            self._steady = steady
            return True
        if int(steady.sum()) < n - self.spare:
            self._window.popleft()
            self._short = 0
            return False
        self._short += 1
        if self._short <= self.frames // 2:  # wait half a hold more for all of them
            return False
        self._steady = steady
        return True

    @property
    def left_out(self) -> int | None:
        """The marker the completed hold does without (see ``spare``), else None."""
        if self._steady is None or self._steady.all():
            return None
        return int(np.flatnonzero(~self._steady)[0])

    def why_left_out(self) -> str:
        """Why the completed hold does without :attr:`left_out`, as a phrase (empty if it does not)."""
        k = self.left_out
        if k is None or not self._window:
            return ""
        track = np.stack(self._window)[:, k]
        seen = np.isfinite(track).all(axis=1)
        if not seen.all():
            return f"not triangulated in {int((~seen).sum())} of the {len(track)} frames of the hold"
        moved = 1000.0 * float(np.linalg.norm(track - np.median(track, axis=0), axis=1).max())
        return f"not still in the hold: {moved:.0f} mm from its median"

    def samples(self) -> FloatArray:
        """(F, 6, 3) the frames of the hold [m, camera frame]; NaN for a marker left out."""
        if not self._window:
            return np.zeros((0, 6, 3))
        samples = np.stack(self._window)
        k = self.left_out
        if k is not None:
            samples[:, k] = np.nan
        return samples

    def reset(self) -> None:
        """Forget the frames collected so far."""
        self._window.clear()
        self._short = 0
        self._steady = None
