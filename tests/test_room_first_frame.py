"""The first frame in a cluttered room: no marker's size known yet, the wall's larger look-alikes do not win."""

import numpy as np
import pytest

from handpin.io.capture import StereoFrame
from handpin.synthetic import SyntheticScene
from handpin.synthetic.room import RoomClutter
from handpin.tracker import Tracker, TrackerConfig
from handpin.vision.candidates import MAX_PER_MARKER
from handpin.vision.colors import default_colors


def _first_frame(hand, seed):
    """The tracker after the first frame of the neutral hand in a room, and that frame's truth."""
    scene = SyntheticScene(hand, seed=seed, room=RoomClutter())
    left, right, truth = scene.render(hand.neutral())
    tracker = Tracker(hand, scene.rig, default_colors(), None, TrackerConfig(), log=lambda _: None)
    tracker.step(StereoFrame(0, 0.0, left, right))
    return tracker, truth


def _rank_of_marker(candidates, k, uv):
    """Where marker k's own blob (its centroid within 1 px of ``uv``) is among its accepted candidates; None."""
    ranks = [i for i, c in enumerate(candidates.accepted[k]) if np.hypot(*(np.subtract(c.uv, uv))) < 1.0]
    return ranks[0] if ranks else None


def test_a_marker_behind_larger_wall_look_alikes_is_still_found(hand):
    """Seed 1's room: some marker's own blob is not among the MAX_PER_MARKER largest of its colour in view."""
    tracker, truth = _first_frame(hand, 1)
    ranks = [_rank_of_marker(tracker.stats.candidates[0], k, truth.uv_left[k]) for k in range(6)]
    assert any(r is not None and r >= MAX_PER_MARKER for r in ranks), ranks  # the case: larger wall objects first
    for uv, true_uv in ((tracker.stats.uv_left, truth.uv_left), (tracker.stats.uv_right, truth.uv_right)):
        err = np.linalg.norm(np.asarray(uv) - true_uv, axis=1)
        found = np.isfinite(err)
        assert found.sum() >= 5 and (err[found] < 1.0).all(), err


@pytest.mark.parametrize("seed", [0, 2, 4, 6])
def test_in_other_rooms_the_first_frame_takes_only_the_markers(hand, seed):
    tracker, truth = _first_frame(hand, seed)
    for uv, true_uv in ((tracker.stats.uv_left, truth.uv_left), (tracker.stats.uv_right, truth.uv_right)):
        err = np.linalg.norm(np.asarray(uv) - true_uv, axis=1)
        found = np.isfinite(err)
        assert found.sum() >= 5 and (err[found] < 1.0).all(), err
