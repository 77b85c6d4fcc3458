"""Benchmark scenarios built on the synthetic scene: what is rendered, and what the tracker is told.

A :class:`Scenario` pairs a scene and its joint-angle sequence with the model
the tracker is given, which need not be the hand that was rendered: a
mirrored hand (:func:`mirrored_hand`: the scene shows a left hand, the
tracker has the right-hand model) and swapped cameras (``swap=True``: every
frame's left and right images exchanged, :func:`swap_cameras`) are the two
set-up mistakes a tracker must notice instead of tracking wrongly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterator

import numpy as np

from handpin.exceptions import InputError
from handpin.model import load_hand

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.synthetic.scene import FrameTruth, SyntheticScene
    from handpin.types import FloatArray, Image


def mirrored_hand(hand: HandModel) -> HandModel:
    """The other side's hand of the same size (a left hand for a right one, and back)."""
    side = "left" if hand.side == "right" else "right"
    return load_hand(
        hand_length=hand.hand_length, side=side, forearm_length=hand.forearm_length, marker_offset=hand.marker_offset
    )


def swap_cameras(left: Image, right: Image, truth: FrameTruth) -> tuple[Image, Image, FrameTruth]:
    """A frame as a rig with its cameras plugged in the wrong way round delivers it: (right, left, truth).

    The truth follows the images (:meth:`~handpin.synthetic.scene.FrameTruth.swapped`): its
    ``uv_left`` is where the markers are in the image now given as left.
    """
    return right, left, truth.swapped()


@dataclass(frozen=True, eq=False)
class Scenario:
    """One benchmark run's input.

    Attributes:
        name: a short label for tables.
        scene: what is rendered (its ``hand`` is the hand in the pictures).
        q: (F, 27) the rendered hand's joint angles [rad], the sequence to play.
        hand: the model the tracker is given (default: the scene's hand).
        swap: deliver every frame with its left and right images exchanged.
        fps: frame rate [Hz].
    """

    name: str
    scene: SyntheticScene
    q: FloatArray
    hand: HandModel | None = None
    swap: bool = False
    fps: float = 30.0

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.scene.hand.nq:
            raise InputError(f"Scenario.q must be (F, {self.scene.hand.nq}) joint angles [rad], got {q.shape}")
        object.__setattr__(self, "q", q)

    @property
    def tracked_hand(self) -> HandModel:
        """The model the tracker is given."""
        return self.scene.hand if self.hand is None else self.hand

    @property
    def mirrored(self) -> bool:
        """The tracker's model is the other side of the rendered hand."""
        return self.tracked_hand.side != self.scene.hand.side

    def frames(self) -> Iterator[tuple[int, float, Image, Image, FrameTruth]]:
        """Yield ``(index, t, left, right, truth)`` as the tracker receives them (swapped if ``swap``)."""
        for index, t, left, right, truth in self.scene.frames(self.q, self.fps):
            if self.swap:
                left, right, truth = swap_cameras(left, right, truth)
            yield index, t, left, right, truth
