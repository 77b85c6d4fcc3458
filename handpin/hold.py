"""Detecting the neutral-pose hold at the start of a run, for registration (paper 3.3).

The user holds the hand still in the neutral pose (q = 0: forearm and hand flat,
fingers straight). :class:`NeutralHold` collects the triangulated markers of
consecutive frames in which all six are seen and keeps a window of the most
recent ones; once the window is full and still (every marker within
``max_spread`` of its median), the hold is complete.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.types import FloatArray


class NeutralHold:
    """A sliding window of still, complete marker sets.

    Args:
        frames: how many still frames make a hold (e.g. 20 = 2/3 s at 30 fps).
        max_spread: largest distance of a marker from its window median [m].
    """

    def __init__(self, frames: int = 20, max_spread: float = 0.004) -> None:
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise InputError(f"registration hold must be an integer number of frames >= 1, got {frames!r}")
        if not max_spread > 0:
            raise InputError(f"max_spread must be a positive distance in metres, got {max_spread!r}")
        self.frames = int(frames)
        self.max_spread = float(max_spread)
        self._window: deque[FloatArray] = deque(maxlen=self.frames)

    @property
    def collected(self) -> int:
        """Frames in the current window."""
        return len(self._window)

    def add(self, points_cam: FloatArray) -> bool:
        """Add one frame's (6, 3) camera-frame markers; True once the hold is complete.

        A frame with a missing marker restarts the window (the hold must be unbroken);
        a window that is full but not still drops its oldest frames until it is.
        """
        if not np.isfinite(points_cam).all():
            self._window.clear()
            return False
        self._window.append(np.array(points_cam, dtype=float))
        if len(self._window) < self.frames:
            return False
        samples = np.stack(self._window)
        spread = np.linalg.norm(samples - np.median(samples, axis=0), axis=2).max()
        if spread > self.max_spread:
            self._window.popleft()
            return False
        return True

    def samples(self) -> FloatArray:
        """(F, 6, 3) the frames of the hold [m, camera frame]."""
        return np.stack(self._window) if self._window else np.zeros((0, 6, 3))

    def reset(self) -> None:
        """Forget the frames collected so far."""
        self._window.clear()
