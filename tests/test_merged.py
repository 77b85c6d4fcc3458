"""The marker-sized disc inside a blob where a marker touches a blob of its colour (vision/merged.py)."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic.images import MARKER_BGR
from handpin.vision.candidates import CandidateDetector
from handpin.vision.marker_gate import MarkerGate
from handpin.vision.merged import expected_diameters, marker_core

F, D, Z = 1200.0, 0.01, 0.6  # [px], [m], [m]: the marker is 20 px across
R = F * D / Z / 2  # [px]
MARKER = (300.3, 200.6)  # [px] its centre
BLUE = 1  # the thumb's colour
GREY = (128, 128, 128)


def mask_disc(mask, center, radius):
    """A disc drawn at sub-pixel precision into a 0/255 mask."""
    cv2.circle(mask, (round(center[0] * 16), round(center[1] * 16)), round(radius * 16), 255, -1, shift=4)
    return mask


def core_of(mask, diameter=2 * R, near=MARKER):
    x, y, w, h = cv2.boundingRect(mask)
    return marker_core(mask[y : y + h, x : x + w], x, y, diameter, near)


@pytest.mark.parametrize(
    "patch_center, patch_radius",
    [
        ((MARKER[0] + 1.7 * R, MARKER[1] + 0.4 * R), 0.7 * R),  # a smaller wall disc beside it
        ((MARKER[0] + 2.4 * R, MARKER[1] - 0.5 * R), 1.6 * R),  # a larger patch
        ((MARKER[0] - 0.3 * R, MARKER[1] + 1.9 * R), R),  # a look-alike as large
    ],
)
def test_a_marker_touching_a_patch_of_its_colour_is_measured_on_its_own_disc(patch_center, patch_radius):
    mask = mask_disc(mask_disc(np.zeros((480, 640), np.uint8), MARKER, R), patch_center, patch_radius)
    assert cv2.connectedComponents(mask)[0] == 2  # one blob
    m = cv2.moments(mask, binaryImage=True)
    assert math.dist((m["m10"] / m["m00"], m["m01"] / m["m00"]), MARKER) > 2.0  # the blob's centroid is pulled
    core = core_of(mask, diameter=2 * R * 1.1)  # the expected size a little off
    assert core is not None
    assert math.dist(core.uv, MARKER) <= 1.0
    assert core.area <= math.pi * (1.1 * R) ** 2 + 1
    assert core.mask.shape == (core.mask.shape[0], core.mask.shape[1]) and core.mask.max() == 255


def test_a_marker_alone_a_smear_and_a_broad_overlap_are_left_whole():
    alone = mask_disc(np.zeros((480, 640), np.uint8), MARKER, R)
    assert core_of(alone) is None  # no larger than the marker
    assert core_of(alone, diameter=0.8 * 2 * R) is None  # larger than expected, but nothing pulls its centroid
    smear = np.zeros((480, 640), np.uint8)
    cv2.line(smear, (280, 190), (330, 215), 255, int(2 * R))  # a marker smeared along its motion
    assert core_of(smear, near=(300.0, 200.0)) is None
    overlap = mask_disc(alone.copy(), (MARKER[0] + 0.9 * R, MARKER[1]), 1.2 * R)  # no neck between the two
    assert core_of(overlap) is None
    assert core_of(alone, diameter=math.nan) is None


def test_of_two_places_the_one_nearest_the_prediction():
    mask = mask_disc(mask_disc(np.zeros((480, 640), np.uint8), MARKER, R), (MARKER[0] + 1.9 * R, MARKER[1]), R)
    other = (MARKER[0] + 1.9 * R, MARKER[1])
    assert math.dist(core_of(mask, near=(MARKER[0] - 3, MARKER[1])).uv, MARKER) <= 1.0
    assert math.dist(core_of(mask, near=(other[0] + 3, other[1])).uv, other) <= 1.0
    assert core_of(mask, near=(math.nan, math.nan)) is not None  # no prediction: the widest place


def test_expected_diameters_are_checked():
    assert np.isnan(expected_diameters(None, 6)).all()
    assert expected_diameters(np.arange(6.0), 6) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    with pytest.raises(InputError, match=r"expected_px must be \(6,\)"):
        expected_diameters(np.zeros(5), 6)


def image_with(*discs):
    image = np.full((480, 640, 3), GREY, np.uint8)
    for center, radius in discs:
        c = (round(center[0] * 16), round(center[1] * 16))
        cv2.circle(image, c, round(radius * 16), MARKER_BGR[BLUE], -1, cv2.LINE_AA, shift=4)
    return image


def detect(lut, image, expected):
    detector = CandidateDetector(lut, MarkerGate(D, F), refresh_every=0)
    predicted = np.full((6, 2), np.nan)
    predicted[BLUE] = MARKER[0] + 2, MARKER[1] - 1
    sizes = None if expected is None else np.where(np.arange(6) == BLUE, expected, np.nan)
    return detector.detect(image, predicted, expected_px=sizes).accepted[BLUE]


def test_the_detector_measures_a_merged_marker_on_its_disc_with_the_expected_size(lut):
    image = image_with((MARKER, R), ((MARKER[0] + 1.7 * R, MARKER[1] + 0.4 * R), 0.75 * R))
    (merged,) = detect(lut, image, None)
    assert math.dist(merged.uv, MARKER) > 2.0 and not merged.core
    (found,) = detect(lut, image, 2 * R)
    assert found.core and found.reason is None
    assert math.dist(found.uv, MARKER) <= 1.0
    assert found.area < merged.area and found.box[2] <= 2 * R + 3


def test_the_detector_leaves_a_lone_and_a_blurred_marker_alone(lut):
    (alone,) = detect(lut, image_with((MARKER, R)), 2 * R)
    assert not alone.core and math.dist(alone.uv, MARKER) <= 0.3
    image = image_with((MARKER, R))
    kernel = np.zeros((25, 25), np.float32)
    cv2.line(kernel, (0, 0), (24, 24), 1.0)  # smeared along its motion
    (blurred,) = detect(lut, cv2.filter2D(image, -1, kernel / kernel.sum()), 2 * R)
    assert not blurred.core and math.dist(blurred.uv, MARKER) <= 1.0


def test_the_markers_diameter_is_the_median_of_their_paired_views():
    from handpin.stages.blob_depth import chosen_blobs, paired_depths
    from handpin.stages.stereo_markers import _blob_diameter, _focals
    from handpin.vision.assignment import Assignment
    from handpin.vision.candidate import CameraCandidates, Candidate
    from tests.helpers_stereo import make_rig

    rig = make_rig(distortion=False)
    points = np.array([[0.02 * k - 0.05, 0.01, 0.5 + 0.02 * k] for k in range(6)])
    z_right = points @ rig.R[2] + rig.T[2]
    bead = 0.012  # [m]

    def view(k, focal, z, scale=1.0):
        return (Candidate(k, (0.0, 0.0), round(scale * math.pi / 4 * (focal * bead / z) ** 2), (0, 0, 1, 1), 1, 1, 0),)

    def cameras(scales_left):
        left = tuple(view(k, rig.K1[0, 0], points[k, 2], scales_left[k]) for k in range(6))
        right = tuple(view(k, rig.K2[0, 0], z_right[k]) for k in range(6))
        return CameraCandidates(left, ()), CameraCandidates(right, ())

    def _diameter(found, result):  # as the tracker measures it: each marker's chosen blobs at the pair's depths
        return _blob_diameter(chosen_blobs(found, result), paired_depths(rig, result), _focals(rig))

    chosen = Assignment(points[:, :2], points[:, :2], points, (0,) * 6, (0,) * 6, (None,) * 6)
    assert _diameter(cameras([1.0] * 6), chosen) == pytest.approx(bead, rel=0.02)
    # two markers merged in the left image (three times the area), one partly covered: the median holds
    assert _diameter(cameras([3.0, 3.0, 0.4, 1.0, 1.0, 1.0]), chosen) == pytest.approx(bead, rel=0.02)
    few = np.where(np.arange(6)[:, None] < 2, points, np.nan)
    assert _diameter(cameras([1.0] * 6), dataclasses.replace(chosen, points=few)) == 0.0
