"""Partly covered markers: the outline gives the centre back, or the marker is dropped."""

import numpy as np

from handpin.synthetic.images import MARKER_BGR, SKIN_BGR, draw_sphere
from handpin.vision.markers import MarkerDetector
from handpin.vision.partial import PartialMarkers

CENTER = np.array([320.3, 240.6])  # [px], sub-pixel on purpose
RADIUS = 9.0  # [px]
RED = 2  # index marker (label 3), row 2


def _image(cover_from_x=None):
    """A red ball on grey; optionally skin covering every column x >= cover_from_x."""
    image = np.full((480, 640, 3), 90, np.uint8)
    draw_sphere(image, CENTER, RADIUS, MARKER_BGR[RED], light_dir=(0, 0, 1), antialias=True)
    if cover_from_x is not None:
        image[:, int(cover_from_x) :] = SKIN_BGR
    return image


def _run(lut, images):
    detector, partial = MarkerDetector(lut), PartialMarkers(lut)
    out = []
    for image in images:
        det = detector.detect_full(image)
        out.append(
            (
                det.centroids[RED].copy(),
                partial.apply(image, det)[RED].copy(),
                partial.corrected[RED],
                partial.rejected[RED],
            )
        )
    return out


def test_a_complete_marker_keeps_its_centroid(lut):
    ((plain, fixed, corrected, rejected),) = _run(lut, [_image()])
    np.testing.assert_array_equal(plain, fixed)
    assert not corrected and not rejected
    assert np.linalg.norm(fixed - CENTER) < 0.3


def test_a_marker_a_third_covered_gets_its_center_back(lut):
    cover = CENTER[0] + RADIUS / 3  # the right third of the ball is under skin
    (_, _, _, _), (plain, fixed, corrected, _) = _run(lut, [_image(), _image(cover)])
    assert np.linalg.norm(plain - CENTER) > 1.5  # the centroid is pulled to the visible side
    assert corrected and np.linalg.norm(fixed - CENTER) < 0.6


def test_a_marker_two_thirds_covered_is_biased_less(lut):
    cover = CENTER[0] - RADIUS / 3  # two thirds hidden: the centre itself is covered
    (_, _, _, _), (plain, fixed, corrected, _) = _run(lut, [_image(), _image(cover)])
    assert corrected
    assert np.linalg.norm(fixed - CENTER) < 0.8 * np.linalg.norm(plain - CENTER)


def test_a_sliver_of_a_marker_is_dropped(lut):
    cover = CENTER[0] - 0.6 * RADIUS  # 85 % hidden
    (_, _, _, _), (plain, fixed, corrected, rejected) = _run(lut, [_image(), _image(cover)])
    assert np.all(np.isfinite(plain))  # the plain centroid would have been passed on, biased
    assert rejected and not corrected and np.all(np.isnan(fixed))


def test_without_a_complete_view_first_a_partial_marker_is_dropped(lut):
    ((plain, fixed, _, rejected),) = _run(lut, [_image(CENTER[0] + RADIUS / 3)])
    assert np.all(np.isfinite(plain)) and rejected and np.all(np.isnan(fixed))


def test_a_whole_marker_with_a_ragged_edge_keeps_its_centroid(lut):
    ragged = _image()
    # a few pixels of the marker's colour beside it (a neighbour's edge): the box grows, the fill drops, but the
    # blob has all the pixels the whole disc had, so nothing covers it
    x, y = int(CENTER[0] + RADIUS), int(CENTER[1])
    ragged[y - 1 : y + 2, x : x + 6] = MARKER_BGR[RED]
    (_, _, _, _), (plain, fixed, corrected, rejected) = _run(lut, [_image(), ragged])
    np.testing.assert_array_equal(plain, fixed)
    assert not corrected and not rejected
