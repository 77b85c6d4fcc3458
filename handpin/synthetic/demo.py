"""The built-in demo: the tracker on the synthetic stereo scene, scored against its ground truth.

``track.py --demo`` renders natural hand motions through the virtual rig (see
:mod:`handpin.synthetic`), frame by frame as the tracker asks for them, and at
the end reports how far the tracked pose was from the truth and how much the
pose jitters at rest with and without the One Euro filter.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterator

import numpy as np

from handpin.io.capture import MemoryStereoSource
from handpin.synthetic.evaluation import accuracy, jitter_at_rest
from handpin.synthetic.scene import FrameTruth, SyntheticScene, demo_sequence

if TYPE_CHECKING:
    from handpin.io.frame import FrameRecord
    from handpin.model import HandModel
    from handpin.tracker import SmoothingConfig
    from handpin.types import FloatArray, Image

DEMO_FPS = 30.0
NEUTRAL_HOLD = 1.5  # [s] registration needs the tracker's hold_frames of it (20 frames by default)
FINAL_REST = 2.0  # [s] the hand rests in its last pose at the end: jitter at rest is measured there
SETTLE_FRAMES = 15  # frames of the final rest before jitter is measured (the IK settles)


class DemoRun:
    """One demo sequence: its rig, a frame source, and the truth to score against.

    Args:
        hand: the model (also the model the scene is rendered from).
        seconds: length of the motion after the neutral hold [s].
        seed: seeds the motions, the background, the light and the noise.

    The sequence is ``seconds`` of motion (starting with the neutral hold) and
    then :data:`FINAL_REST` s at rest.
    """

    def __init__(self, hand: HandModel, seconds: float = 20.0, seed: int = 0) -> None:
        self.hand = hand
        self.scene = SyntheticScene(hand, seed=seed)
        self.rig = self.scene.rig
        motion = demo_sequence(hand, seconds, DEMO_FPS, seed=seed, neutral_hold=NEUTRAL_HOLD)
        self.rest_start = len(motion) + SETTLE_FRAMES
        self.q_true = np.vstack([motion, np.repeat(motion[-1:], int(FINAL_REST * DEMO_FPS), axis=0)])
        self._truth: list[FrameTruth] = []
        self._observed: dict[int, tuple[float, FloatArray, FloatArray, bool]] = {}  # t, q_raw, errors, tracked

    def source(self) -> MemoryStereoSource:
        """The rendered frames, produced as they are read."""
        return MemoryStereoSource(_RenderedPairs(self), fps=DEMO_FPS)

    def observe(self, record: FrameRecord, q_raw: FloatArray) -> None:
        """Keep what the tracker reported for a frame (``q_raw``: before any output filter)."""
        self._observed[record.frame] = (
            record.t,
            q_raw.copy(),
            record.marker_error.copy(),
            bool(np.isfinite(record.markers).any()),
        )

    def report(self, smoothing: SmoothingConfig | None = None) -> str:
        """A few lines: accuracy against the truth over the tracked frames, and jitter at rest."""
        from handpin.tracker import SmoothingConfig

        frames = sorted(i for i, obs in self._observed.items() if obs[3])
        if not frames:
            return "demo: no frame was tracked (the hand was never registered)"
        truth = [self._truth[i] for i in frames]
        q_raw = np.stack([self._observed[i][1] for i in frames])
        t = np.array([self._observed[i][0] for i in frames])
        errors = np.stack([self._observed[i][2] for i in frames])
        q_true = np.stack([tr.q for tr in truth])
        acc = accuracy(self.hand, q_raw, q_true, np.stack([tr.keypoints for tr in truth]), errors)
        rest = np.array(frames) >= self.rest_start
        raw, filtered = jitter_at_rest(q_raw, t, rest, smoothing or SmoothingConfig())
        jitter = (
            f"  jitter at rest {raw:.2f} deg RMS raw, {filtered:.2f} deg RMS with the One Euro filter"
            if np.isfinite(raw)
            else "  jitter at rest not measured (the run stopped before the final rest)"
        )
        return "\n".join(
            [
                f"demo: {acc.frames} of {len(self._observed)} frames tracked against ground truth:",
                f"  keypoint error {acc.keypoint_mm:.1f} mm mean (fingertips {acc.tip_mm:.1f} mm), "
                f"joint angles {acc.joint_deg:.1f} deg mean, marker residual {acc.marker_mm:.1f} mm median",
                jitter,
            ]
        )


class _RenderedPairs:
    """The demo's (left, right) pairs, rendered on demand; sized, so the status shows progress."""

    def __init__(self, run: DemoRun) -> None:
        self.run = run

    def __len__(self) -> int:
        return len(self.run.q_true)

    def __iter__(self) -> Iterator[tuple[Image, Image]]:
        for _, _, left, right, truth in self.run.scene.frames(self.run.q_true, DEMO_FPS):
            self.run._truth.append(truth)
            yield left, right
