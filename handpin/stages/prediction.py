"""Where each marker should be in the next frame: the motion history of the triangulated markers.

:class:`MarkerPredictor` owns that history (the last two frames' points, when
each marker was last triangulated, the last few frames for "is the hand
moving"). The prediction and its gates are described in ``docs/tracking.md``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.types import BoolArray, FloatArray

# How far from its prediction a marker may be (docs/tracking.md): GATE_M when it was triangulated in the
# previous frame, growing by GATE_GROWTH_M per frame it was not, up to GATE_MAX_M.
GATE_M = 0.04
GATE_GROWTH_M = 0.005
GATE_MAX_M = 0.06
# A marker lost for more than REACH_AFTER frames may also reappear anywhere within reach of its finger: within the
# finger's straight length (base joint to marker) plus REACH_MARGIN_M of the finger's base on the model.
REACH_AFTER = 3
REACH_MARGIN_M = 0.015
REACH_BASES = {"wrist": "wrist", "thumb": "thumb_cm"}  # the others: the finger's "<name>_mp" keypoint
REACQUIRE_FRAMES = 15  # [frames] with no marker triangulated: look for a hand-like group again, not the prediction
MOVING_FRAMES = 5  # [frames] over which the hand must have moved ...
MOVING_M = 0.005  # ... this far (some marker) for the background memory to learn


@dataclass(frozen=True)
class Prediction:
    """Where the markers should be this frame.

    Attributes:
        points: (6, 3) [m, left camera], or None: no prediction (not registered, or
            no marker for ``REACQUIRE_FRAMES`` frames): look for a hand-like group.
        gate_m: (6,) how far from its prediction each marker may be [m].
        reach: ``(centres, radii)`` of the markers lost for more than
            ``REACH_AFTER`` frames (NaN rows for the others), or None.
        template: (6, 3) [m, model frame] with no prediction: the hand-like group
            to look for (the neutral pose until registered, then the last pose).
    """

    points: FloatArray | None
    gate_m: FloatArray
    reach: tuple[FloatArray, FloatArray] | None = None
    template: FloatArray | None = None


class MarkerPredictor:
    """The triangulated markers' recent motion, and from it each marker's prediction and gate.

    Args:
        hand: the model, for the markers of the last solution and the fingers' reach.
    """

    def __init__(self, hand: HandModel) -> None:
        self.use_hand(hand)
        self.reset()

    def use_hand(self, hand: HandModel) -> None:
        """Predict with this model from now on (the hand's proportions, once registered); the history stays."""
        self.hand = hand
        q0 = np.zeros(hand.model.nq)
        self.template = hand.marker_positions(q0)  # the neutral pose, what the hold looks for
        self._reach_bases = [
            hand.keypoint_names.index(REACH_BASES.get(name, f"{name}_mp")) for name in hand.marker_names
        ]
        self._reach_m = (
            np.linalg.norm(self.template - hand.keypoint_positions(q0)[self._reach_bases], axis=1) + REACH_MARGIN_M
        )

    def reset(self) -> None:
        """Forget where the markers were."""
        n = len(self.hand.marker_names)
        self.frames = 0  # frames remembered since the last reset: the index of the frame being processed
        self._last_cam = np.full((n, 3), np.nan)  # triangulated in the previous frame [m, left camera]
        self._prev_cam = np.full((n, 3), np.nan)  # and in the one before
        self._last_seen = np.full(n, -(10**9))  # frame count when each marker was last triangulated
        self._seen_before = self._last_seen.copy()  # ... and before the last frame remembered
        self._last_any = -(10**9)  # when any marker was
        self._any_before = self._last_any  # ... and before the last frame remembered
        self._recent: deque[FloatArray] = deque(maxlen=MOVING_FRAMES + 1)

    def predict(self, registration: Registration | None, q: FloatArray) -> Prediction:
        """This frame's :class:`Prediction`, from the history and the last solution ``q``.

        A marker triangulated in the previous frame is predicted at constant
        velocity, any other at the model's marker at ``q``; its gate grows with
        the frames since it was last triangulated.
        """
        n = len(self.hand.marker_names)
        if registration is None or self.frames - self._last_any > REACQUIRE_FRAMES:
            template = self.template if registration is None else self.hand.marker_positions(q)
            return Prediction(None, np.full(n, GATE_M), template=template)
        since = self.frames - self._last_seen  # 1 = triangulated in the previous frame
        velocity = np.where(np.isfinite(self._prev_cam), self._last_cam - self._prev_cam, 0.0)
        predicted = self._last_cam + velocity
        stale = since > 1
        reach = None
        if stale.any():
            model = registration.inverse_apply(self.hand.marker_positions(q))
            predicted[stale] = model[stale]
            lost = since > REACH_AFTER
            if lost.any():
                bases = registration.inverse_apply(self.hand.keypoint_positions(q)[self._reach_bases])
                bases[~lost] = np.nan
                reach = (bases, self._reach_m / registration.scale)
        gate = np.minimum(GATE_M + GATE_GROWTH_M * (since - 1), GATE_MAX_M)
        return Prediction(predicted, gate, reach)

    def remember(self, points_cam: FloatArray, valid: BoolArray) -> None:
        """Keep this frame's triangulated markers (NaN rows where not ``valid``) and move to the next frame."""
        self._prev_cam, self._last_cam = self._last_cam, points_cam
        self._seen_before = self._last_seen.copy()
        self._any_before = self._last_any
        self._last_seen[valid] = self.frames
        if valid.any():
            self._last_any = self.frames
        self._recent.append(points_cam)
        self.frames += 1

    def outside_gate(self, prediction: Prediction | None, points_cam: FloatArray) -> BoolArray:
        """(6,) the ``points_cam`` [m, left camera] farther from their ``prediction`` than its gate (taken in reach)."""
        if prediction is None or prediction.points is None:
            return np.zeros(len(points_cam), bool)
        d = np.linalg.norm(points_cam - prediction.points, axis=1)
        out: BoolArray = d > prediction.gate_m  # NaN compares False
        return out

    def forget_lost(self, markers: BoolArray) -> None:
        """Take back the last frame's points of those ``markers`` (6,) the model refused that were lost before it.

        A refused marker triangulated in the frame before stays in the history (a fast finger's fill-in: forgetting
        it made other_hand+shape 0.8 mm worse); one found again after it was lost (a wall's blob within its
        finger's reach, or a fill-in from that blob's track) stays lost, so its reach, not the blob, is searched.
        """
        lost = markers & (self._seen_before < self.frames - 2)
        if not lost.any():
            return
        self._last_cam = self._last_cam.copy()  # the caller's array (and the history's) stays as given
        self._last_cam[lost] = np.nan
        self._last_seen[lost] = self._seen_before[lost]
        if not (self._last_seen == self.frames - 1).any():  # nothing else was seen: the hand was not either
            self._last_any = self._any_before

    def moving(self) -> bool:
        """Some marker moved more than ``MOVING_M`` over the last ``MOVING_FRAMES`` frames."""
        moved = np.linalg.norm(self._recent[-1] - self._recent[0], axis=1)
        return bool(np.any(moved > MOVING_M))  # NaN (not seen at both ends) compares False
