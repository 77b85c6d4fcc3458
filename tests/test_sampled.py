"""Detection at a sampling step: the step from the physics, the same candidates, centroids at full resolution."""

import cv2
import numpy as np
import pytest

from handpin.model import load_hand
from handpin.synthetic.images import MARKER_BGR
from handpin.synthetic.rig import rig_for_hand
from handpin.vision.candidates import CandidateDetector
from handpin.vision.lut import ColorLUT
from handpin.vision.marker_gate import MIN_SAMPLED_DIAMETER, MarkerGate
from handpin.vision.sampled_image import SampledImage, as_array

D = 0.01  # [m] the default hand's bead


@pytest.mark.parametrize(("size", "step"), [((640, 480), 1), ((1280, 720), 1), ((1920, 1080), 2), ((3840, 2160), 4)])
def test_sampling_step_keeps_the_far_marker_wide_enough_for_the_gate(size, step):
    rig, _ = rig_for_hand(load_hand(), image_size=size)  # one field of view at every size
    gate = MarkerGate.for_camera(rig, "left", D)
    assert gate.sampling_step == step
    sampled = gate.sampled(step)
    assert step == 1 or sampled.diameter_px(gate.working_range[1]) >= MIN_SAMPLED_DIAMETER
    assert gate.sampled(step + 1).diameter_px(gate.working_range[1]) < MIN_SAMPLED_DIAMETER  # the largest step
    assert sampled.min_area * step**2 <= gate.min_area + step**2  # it admits what the full image's gate does
    assert sampled.max_area == pytest.approx(gate.max_area / step**2, rel=0.05)


def test_sampled_image_reads_every_step_th_pixel():
    image = np.random.default_rng(0).integers(0, 256, (101, 131, 3), dtype=np.uint8)
    sampled = SampledImage(image, 3)
    assert sampled.shape == (33, 43, 3)
    assert np.array_equal(sampled[5:20, 7:30], image[15:60:3, 21:90:3])
    assert np.array_equal(as_array(sampled), image[:99:3, :129:3])
    assert sampled[40:50, 0:5].shape == (0, 5, 3)  # past the edge: empty


def _scene(scale, rng):
    """Five coloured discs and a white one on grey, at ``scale`` times the pixels of a VGA view; their centres."""
    w, h = 640 * scale, 480 * scale
    image = np.full((h, w, 3), 110, np.uint8)
    centres = []
    for k in range(6):
        c = (rng.uniform(0.15, 0.85) * w, (0.1 + 0.14 * k) * h)
        cv2.circle(image, (round(c[0] * 16), round(c[1] * 16)), 6 * scale * 16, MARKER_BGR[k], -1, cv2.LINE_AA, 4)
        centres.append(c)
    return image, np.array(centres)


@pytest.mark.parametrize("scale", [2, 3])
def test_a_sampled_detector_finds_every_marker_at_full_resolution(lut, scale):
    image, centres = _scene(scale, np.random.default_rng(scale))
    gate = MarkerGate(D, 900.0 * scale)  # the far marker 6 px wide per step
    assert gate.sampling_step == scale
    for predicted in (None, centres + 3.0 * scale):  # whole frame, then windows near the markers
        found = CandidateDetector(lut, gate, refresh_every=0).detect(image, predicted)
        full = CandidateDetector(lut, gate, refresh_every=0, step=1).detect(image, predicted)
        for k in range(6):
            (c,), (f,) = found.accepted[k], full.accepted[k]
            assert np.hypot(*(np.array(c.uv) - centres[k])) < 0.25  # measured at full resolution
            assert abs(c.area - f.area) <= 0.05 * f.area
            assert c.box[0] <= centres[k][0] <= c.box[0] + c.box[2]


def test_window_margin_is_an_angle_and_in_samples():
    vga, hd = MarkerGate(D, 600.0), MarkerGate(D, 1800.0)
    assert vga.window_margin == 24  # what it was chosen as at 640x480
    assert hd.window_margin == pytest.approx(3 * vga.window_margin, abs=1)
    sampled = CandidateDetector(ColorLUT.default(), hd, refresh_every=0)
    assert sampled.step == 2 and sampled.margin == 36  # the same angle, in samples
