"""The Tracker with most of the hand out of one camera's view: the beads' size it learnt still holds."""

import numpy as np
import pytest

import handpin
from handpin.io.capture import StereoFrame
from handpin.synthetic import SyntheticScene
from handpin.tracker import Tracker


@pytest.fixture(scope="module")
def big_beads():
    """A scene of the default hand wearing beads of 13 mm (the tracker's nominal is 10 mm)."""
    return SyntheticScene(handpin.load_hand(marker_offset=0.0065), seed=3)


def _frame(scene, q, index, hidden=(), r=20):
    """Frame ``index``; the markers ``hidden`` painted over with the background in the right image."""
    left, right, truth = scene.render(q, index, index / 30.0)
    right = right.copy()
    for k in hidden:
        x, y = np.round(truth.uv_right[k]).astype(int)
        right[y - r : y + r, x - r : x + r] = scene.backgrounds[1][y - r : y + r, x - r : x + r]
    return StereoFrame(index, index / 30.0, left, right), truth


def test_markers_one_image_sees_keep_the_beads_size_when_two_pairs_are_left(hand, lut, big_beads):
    """Wrist, thumb, index and middle leave the right image: two pairs cannot measure the beads' size, so the size
    check holds the blobs to the size recent frames showed, not the nominal one. Every marker the left image sees
    is taken from it (``one``), on its ray; the two pairs stay paired."""
    tracker = Tracker(hand, big_beads.rig, lut, registration=big_beads.true_registration())
    q = hand.neutral()
    for i in range(4):
        record = tracker.step(_frame(big_beads, q, i)[0])
    assert record.marker_state == ("seen",) * 6
    gone = (0, 1, 2, 3)
    for i in range(4, 10):
        frame, truth = _frame(big_beads, q, i, gone)
        record = tracker.step(frame)
        assert tracker.stats.seen_left.all() and not tracker.stats.seen_right[list(gone)].any()
        assert record.marker_state == ("one",) * 4 + ("seen",) * 2
        for k in gone:  # on the left camera's true ray, to a mm
            placed, true = tracker.stats.points_cam[k], truth.markers_camera[k]
            assert 1e3 * np.linalg.norm(np.cross(placed, true)) / np.linalg.norm(true) < 1.0
