"""``benchmark.py clutter``: which blobs count as used for a marker, and which of those are not the marker."""

import math

import numpy as np

from benchmarks.wrong_blobs import HIDDEN, LARGER, OFF, used_blobs, wrong_blobs
from handpin.synthetic import SyntheticScene
from handpin.synthetic.scene import visible_centroids
from handpin.tracker import FrameStats
from handpin.vision.candidate import CameraCandidates, Candidate

R = 6.0  # [px] every marker's apparent radius below
DISC = math.pi * R * R  # [px] its full disc's area


def _judge(uv, area, coverage=1.0, visible_uv=None):
    """The verdict on one used blob of marker 0 (true centre at (100, 100)), the five others unused."""
    uvs = np.full((6, 2), np.nan)
    uvs[0] = uv
    areas = np.full(6, np.nan)
    areas[0] = area
    true_uv = np.full((6, 2), 100.0)
    seen_uv = true_uv.copy() if visible_uv is None else np.array([visible_uv] * 6, float)
    verdicts = wrong_blobs(uvs, areas, true_uv, seen_uv, np.full(6, coverage), np.full(6, R))
    assert verdicts[1:] == [None] * 5  # no blob used: nothing wrong
    return verdicts[0]


def test_the_markers_own_blob_is_right_whole_or_a_fragment_or_with_a_rim_of_colour():
    assert _judge((100.2, 99.9), DISC) is None
    assert _judge((103.0, 102.0), 6) is None  # a few pixels of the marker: its own, off the centre but on the disc
    # a partly covered marker: its visible half's centroid is off the centre, and so is its blob's
    assert _judge((102.5, 100.0), 0.5 * DISC, coverage=0.5, visible_uv=(102.5, 100.0)) is None
    # MJPG's chroma spreads the colour all round: larger by a rim, the centroid stays
    assert _judge((100.3, 100.0), DISC + 4 * math.pi * R, visible_uv=(100.0, 100.0)) is None


def test_a_blob_that_is_not_the_marker_is_wrong_and_says_why():
    assert _judge((100.0, 100.0), DISC, coverage=0.0) == HIDDEN  # hidden in that image: whatever it is, not it
    assert _judge((100.0 + R + 2.0, 100.0), DISC) == OFF  # a look-alike beside it
    # merged with a blob of its colour behind it: twice as large and pulled 5 px toward the other one
    assert _judge((105.0, 100.0), 2 * DISC) == LARGER
    assert _judge((105.0, 100.0), math.nan) is None  # no area known (the paper's pipeline): only what uv tells


def _candidates(uv, area):
    found = [(), (Candidate(1, uv, area, (0, 0, 10, 10), 0.9, 1.0, 0.0),), (), (), (), ()]
    return CameraCandidates(tuple(found), ())


def test_used_blobs_are_each_cameras_own_sighting_of_a_measured_marker():
    stats = FrameStats()
    stats.uv_left[1], stats.uv_right[1] = (50.0, 60.0), (40.0, 61.0)
    stats.uv_left[2] = (70.0, 80.0)  # chosen, then dropped as a sliver: no sighting, and not measured
    stats.uv_right[3] = (90.0, 91.0)  # seen in the right image only, placed on its ray (marker_state "one")
    stats.seen_left[1] = stats.seen_right[1] = stats.seen_right[3] = True
    stats.triangulated[[1, 3]] = True
    stats.one[3] = True
    stats.candidates = (_candidates((50.0, 60.0), 120), _candidates((40.0, 61.0), 130))
    used = used_blobs(stats)
    np.testing.assert_array_equal(used.uv[0][1], (50.0, 60.0))
    np.testing.assert_array_equal(used.uv[1][1], (40.0, 61.0))
    assert used.area[0][1] == 120 and used.area[1][1] == 130
    assert np.isnan(used.uv[0][2]).all() and np.isnan(used.uv[0][3]).all()  # the sliver, and no left blob of 3
    np.testing.assert_array_equal(used.uv[1][3], (90.0, 91.0))
    assert np.isnan(used.area[1][3])  # not among the candidates: no area to judge
    assert np.isnan(used.uv[0][[0, 4, 5]]).all() and np.isnan(used.uv[1][[0, 4, 5]]).all()


def test_the_truth_knows_where_each_markers_visible_pixels_are_centred(hand):
    scene = SyntheticScene(hand, seed=2, noise_sigma=0.0, clutter=False)
    _, _, truth = scene.render(np.zeros(hand.nq))
    for uv, visible_uv, coverage in (
        (truth.uv_left, truth.visible_uv_left, truth.coverage_left),
        (truth.uv_right, truth.visible_uv_right, truth.coverage_right),
    ):
        whole = coverage >= 0.99
        assert whole.sum() >= 5  # the neutral pose shows its markers
        np.testing.assert_allclose(visible_uv[whole], uv[whole], atol=0.5)
        assert np.isnan(visible_uv[coverage <= 0.0]).all()
    swapped = truth.swapped()
    np.testing.assert_array_equal(swapped.visible_uv_left, truth.visible_uv_right)
    assert visible_centroids(scene.renderer.render(np.zeros(hand.nq), scene.cameras[0])).shape == (6, 2)
