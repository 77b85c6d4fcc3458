"""Marker candidates: the physical gate, several blobs per colour, windows == whole frame."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic.images import MARKER_BGR, SKIN_BGR
from handpin.vision import candidates
from handpin.vision.candidate import CameraCandidates, Candidate
from handpin.vision.candidates import CandidateDetector
from handpin.vision.marker_gate import BLUR_GROWTH, MIN_VISIBLE, MarkerGate
from handpin.vision.stereo import StereoRig

F = 1200.0  # [px] focal length of the test camera
D = 0.01  # [m] marker diameter
Z = 0.6  # [m] where the test markers are: F * D / Z = 20 px across
R = F * D / Z / 2  # [px] their radius
GREY = (128, 128, 128)
BLUE = 1  # the thumb's colour


@pytest.fixture(scope="module")
def gate():
    return MarkerGate(D, F)


def canvas(size=(640, 480)):
    return np.full((size[1], size[0], 3), GREY, np.uint8)


def disc(image, center, radius, marker=BLUE):
    cv2.circle(image, (int(center[0]), int(center[1])), int(round(radius)), MARKER_BGR[marker], -1, cv2.LINE_AA)
    return image


def whole(lut, gate, **kwargs):
    """A detector that searches the whole frame (no prediction, no windows to learn)."""
    return CandidateDetector(lut, gate, refresh_every=0, **kwargs)


def only(cands: CameraCandidates, marker=BLUE) -> Candidate:
    assert len(cands.accepted[marker]) == 1, cands
    return cands.accepted[marker][0]


def rejected_reasons(cands: CameraCandidates, marker=BLUE):
    return [c.reason for c in cands.rejected if c.marker == marker]


# -- the gate -----------------------------------------------------------------------------------


def test_gate_areas_follow_the_focal_length_and_the_working_range():
    gate = MarkerGate(D, F, (0.25, 1.5))
    far, near = F * D / 1.5, F * D / 0.25  # [px] apparent diameters at the ends of the range
    assert gate.diameter_px(Z) == pytest.approx(2 * R)
    assert gate.min_area == math.ceil(MIN_VISIBLE * math.pi / 4 * far**2)
    assert gate.max_area == math.floor(BLUR_GROWTH * math.pi / 4 * near**2)
    narrow = MarkerGate(D, F, (0.4, 0.8))
    assert narrow.min_area > gate.min_area and narrow.max_area < gate.max_area
    assert MarkerGate(2 * D, F).max_area > gate.max_area  # a bigger ball may look bigger


def test_gate_for_camera_uses_that_cameras_focal_length():
    K1 = [[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]
    K2 = [[1600.0, 0, 320], [0, 1600.0, 240], [0, 0, 1]]
    rig = StereoRig((640, 480), K1, np.zeros(5), K2, np.zeros(5), np.eye(3), [-0.1, 0, 0])
    left, right = (MarkerGate.for_camera(rig, cam, D, (0.3, 1.0)) for cam in ("left", "right"))
    assert left.focal_px == pytest.approx(900.0) and right.focal_px == pytest.approx(1600.0)
    assert left.working_range == (0.3, 1.0)
    with pytest.raises(InputError, match="camera"):
        MarkerGate.for_camera(rig, "middle", D)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(diameter_m=0.0, focal_px=F),
        dict(diameter_m=D, focal_px=-1.0),
        dict(diameter_m=D, focal_px=F, working_range=(1.0, 0.5)),
        dict(diameter_m=D, focal_px=F, working_range=(0.0, 1.0)),
        dict(diameter_m=D, focal_px=F, working_range="near"),
    ],
)
def test_gate_rejects_bad_arguments(kwargs):
    with pytest.raises(InputError):
        MarkerGate(**kwargs)


def test_a_marker_sized_disc_is_accepted_with_its_measures(lut, gate):
    image = disc(canvas(), (300.0, 200.0), R)
    c = only(whole(lut, gate).detect(image))
    assert c.reason is None and c.marker == BLUE and c.name == "thumb"
    assert c.uv == pytest.approx((300.0, 200.0), abs=0.3)
    assert c.area == pytest.approx(math.pi * (R + 0.5) ** 2, rel=0.1)  # antialiased: half a pixel more
    x, y, w, h = c.box
    assert x <= 300 - R + 1 and x + w >= 300 + R - 1 and y <= 200 - R + 1 and y + h >= 200 + R - 1
    assert c.fill > 0.85 and c.elongation < 1.1 and c.solidity > 0.9 and c.holes < 0.05
    assert c.color_distance < 1.5


def test_color_distance_grows_away_from_the_marker_colour(lut, gate):
    image = disc(canvas(), (200.0, 200.0), R)
    b, g, r = MARKER_BGR[BLUE]
    cv2.circle(image, (400, 200), int(R), (b, int(g * 0.45), int(r * 0.45)), -1)  # paler and darker: still blue
    cands = whole(lut, gate).detect(image).accepted[BLUE]
    assert len(cands) == 2
    paint, off = sorted(cands, key=lambda c: c.uv[0])
    assert off.color_distance > paint.color_distance + 0.5


def draw_too_large(image):
    return disc(image, (320, 240), 2.5 * F * D / 0.25 / 2)  # 2.5 x a marker at 0.25 m across


def draw_too_small(image):
    image[200:203, 300:303] = MARKER_BGR[BLUE]  # 9 px; a third of a marker at 1.5 m is 17 px
    return image


def draw_bar(image):
    cv2.ellipse(image, (320, 240), (int(3.6 * R), int(0.6 * R)), 30, 0, 360, MARKER_BGR[BLUE], -1, cv2.LINE_AA)
    return image


def draw_ring(image):
    disc(image, (320, 240), 1.6 * R)
    cv2.circle(image, (320, 240), int(1.0 * R), GREY, -1, cv2.LINE_AA)  # inner radius 0.62 of the outer
    return image


@pytest.mark.parametrize(
    "draw, reason",
    [(draw_too_large, "too large"), (draw_too_small, "too small"), (draw_bar, "elongated"), (draw_ring, "hollow")],
)
def test_what_cannot_be_a_marker_is_rejected_with_the_reason(lut, gate, draw, reason):
    cands = whole(lut, gate).detect(draw(canvas()))
    assert cands.accepted[BLUE] == ()
    assert rejected_reasons(cands) == [reason]
    assert all(not a for a in cands.accepted)


def draw_smeared_ellipse(image):  # the marker's outline smeared to aspect 3
    cv2.ellipse(image, (320, 240), (int(3 * R), int(R)), -20, 0, 360, MARKER_BGR[BLUE], -1, cv2.LINE_AA)
    return image


def draw_motion_blur(image):  # 1 m/s for half a frame at 30 Hz: 17 mm at 0.6 m = 34 px
    disc(image, (320, 240), R)
    side = int(round(F * 0.017 / Z / math.sqrt(2)))  # diagonal
    kernel = np.zeros((side, side), np.float32)
    cv2.line(kernel, (0, 0), (side - 1, side - 1), 1.0)
    return cv2.filter2D(image, -1, kernel / kernel.sum())


def draw_half_covered(image):  # a finger's side covers half the ball
    disc(image, (320, 240), R)
    image[:, 320:] = SKIN_BGR
    return image


def draw_third_behind_fingertip(image):  # a round fingertip 1.6 times as wide leaves a third
    disc(image, (320, 240), R)
    cv2.circle(image, (int(320 + 1.3 * R), 240), int(1.6 * R), SKIN_BGR, -1, cv2.LINE_AA)
    return image


def draw_marker_at_the_far_end(image):
    return disc(image, (320, 240), F * D / 1.5 / 2)


def draw_marker_at_the_near_end(image):
    return disc(image, (320, 240), F * D / 0.25 / 2)


@pytest.mark.parametrize(
    "draw",
    [
        draw_smeared_ellipse,
        draw_motion_blur,
        draw_half_covered,
        draw_third_behind_fingertip,
        draw_marker_at_the_far_end,
        draw_marker_at_the_near_end,
    ],
)
def test_blurred_partly_covered_near_and_far_markers_pass(lut, gate, draw):
    image = draw(canvas())
    cands = whole(lut, gate).detect(image)
    c = only(cands)
    assert c.reason is None
    assert rejected_reasons(cands) == []


@pytest.mark.parametrize("draw, visible", [(draw_half_covered, 0.5), (draw_third_behind_fingertip, 0.34)])
def test_the_partly_covered_test_markers_show_what_they_claim(lut, draw, visible):
    full = np.count_nonzero(lut.label(disc(canvas(), (320, 240), R)) == BLUE + 1)
    assert np.count_nonzero(lut.label(draw(canvas())) == BLUE + 1) == pytest.approx(visible * full, rel=0.1)


def test_the_gate_reason_order_and_nan_measures(gate):
    assert gate.reason(gate.min_area - 1, math.nan, math.nan) == "too small"
    assert gate.reason(gate.max_area + 1, 1.0, 1.0) == "too large"
    assert gate.reason(gate.min_area, math.nan, math.nan) is None  # not measured: not held against it
    assert gate.reason(100, 0.9, 5.0) == "elongated"
    assert gate.reason(100, 0.1, 1.5) == "elongated"
    assert gate.reason(100, 0.9, 1.0, solidity=0.95, holes=0.4) == "hollow"
    assert gate.reason(100, 0.9, 1.0, solidity=0.3, holes=0.0) == "hollow"


# -- several candidates ---------------------------------------------------------------------------


def spread_discs(image, radii, marker=BLUE, y=150):
    centers = [(60.0 + 100 * i, float(y)) for i in range(len(radii))]
    for center, radius in zip(centers, radii, strict=True):
        disc(image, center, radius, marker)
    return centers


def test_several_blobs_of_one_colour_are_all_kept_largest_first_and_capped(lut, gate):
    rng = np.random.default_rng(3)
    radii = rng.permutation(np.arange(7.0, 13.0))  # six discs, all marker-like
    image = canvas()
    centers = spread_discs(image, radii)
    # no marker's size known yet: twice the cap (a room's largest blobs of a colour may all be wall objects)
    cands = whole(lut, gate, max_per_marker=2).detect(image)
    best = cands.accepted[BLUE]
    assert len(best) == 4
    assert [c.area for c in best] == sorted((c.area for c in best), reverse=True)
    want = [centers[i] for i in np.argsort(-radii)[:4]]
    np.testing.assert_allclose(cands.uv(BLUE), want, atol=0.3)
    assert cands.uv(BLUE).shape == (4, 2) and cands.uv(0).shape == (0, 2)
    surplus = [c for c in cands.rejected if c.reason == "too many"]
    assert len(surplus) == 2 and max(c.area for c in surplus) <= min(c.area for c in best)
    assert len(whole(lut, gate).detect(image).accepted[BLUE]) == 6  # the default cap of 4, doubled
    one = whole(lut, gate, max_per_marker=1).detect(image)
    assert one.accepted[BLUE] == best[:2]
    # once a marker's blob is chosen its size is known, and the cap is max_per_marker
    detector = whole(lut, gate, max_per_marker=2)
    detector.detect(image)
    chosen = np.full((6, 2), np.nan)
    chosen[BLUE] = best[0].uv
    detector.confirm(chosen, learning=False)
    assert len(detector.detect(image).accepted[BLUE]) == 2


def test_each_colour_has_its_own_candidates(lut, gate):
    image = canvas()
    for k in range(6):
        disc(image, (60.0 + 100 * k, 100.0), R, k)
        disc(image, (60.0 + 100 * k, 300.0), R - 3, k)
    cands = whole(lut, gate).detect(image)
    for k in range(6):
        assert [c.marker for c in cands.accepted[k]] == [k, k]
        np.testing.assert_allclose(cands.uv(k), [(60.0 + 100 * k, 100.0), (60.0 + 100 * k, 300.0)], atol=0.5)
    assert cands.rejected == ()


# -- windows and whole-frame searches -------------------------------------------------------------


def cluster_image():
    """A marker with same-coloured neighbours, one reaching beyond the first window, and one far away."""
    image = canvas()
    disc(image, (300.0, 240.0), R)
    disc(image, (335.0, 255.0), 7.0)
    cv2.ellipse(image, (270, 205), (26, 9), 40, 0, 360, MARKER_BGR[BLUE], -1, cv2.LINE_AA)  # crosses the edge
    image[262:265, 300:303] = MARKER_BGR[BLUE]  # a speck
    disc(image, (560.0, 420.0), 9.0)  # far away
    return image


def same(a: Candidate, b: Candidate):
    assert a.uv == pytest.approx(b.uv, abs=1e-9)
    assert dataclasses.replace(a, uv=(0, 0)) == dataclasses.replace(b, uv=(0, 0))


@pytest.mark.parametrize("others", [np.nan, 40.0])  # the other markers unknown (frame labelled once) or not
def test_a_window_gives_the_candidates_of_the_whole_frame_near_the_prediction(lut, gate, others):
    image = cluster_image()
    full = whole(lut, gate, max_per_marker=8).detect(image)
    windowed = CandidateDetector(lut, gate, max_per_marker=8, refresh_every=0)
    predicted = np.full((6, 2), others)
    predicted[BLUE] = 303.0, 238.0
    near = windowed.detect(image, predicted)
    assert not windowed.searched[BLUE] and windowed.searched[0]  # nothing white near (40, 40): whole frame
    far = [c for c in full.accepted[BLUE] if c.uv[0] > 500]
    assert len(far) == 1
    expected = [c for c in full.accepted[BLUE] if c.uv[0] < 500]
    assert len(expected) == 3  # the marker, its neighbour and the ellipse the window grew to hold
    assert len(near.accepted[BLUE]) == len(expected)
    for a, b in zip(near.accepted[BLUE], expected, strict=True):
        same(a, b)
    for a, b in zip(near.rejected, [c for c in full.rejected if c.marker == BLUE], strict=True):
        same(a, b)


def test_a_prediction_with_nothing_near_it_searches_the_whole_frame(lut, gate):
    image = disc(canvas(), (500.0, 400.0), R)
    detector = CandidateDetector(lut, gate, refresh_every=0)
    predicted = np.full((6, 2), np.nan)
    predicted[BLUE] = 100.0, 100.0
    cands = detector.detect(image, predicted)
    assert detector.searched[BLUE]
    assert only(cands).uv == pytest.approx((500.0, 400.0), abs=0.3)


def test_with_bounds_a_missed_marker_is_looked_for_only_where_it_may_be_paired(lut, gate):
    image = disc(disc(canvas(), (500.0, 400.0), R), (300.0, 120.0), R)
    predicted = np.full((6, 2), np.nan)
    predicted[BLUE] = 100.0, 100.0  # nothing there
    detector = CandidateDetector(lut, gate, refresh_every=0)
    cands = detector.detect(image, predicted, bounds=lambda k: (250, 80, 350, 160) if k == BLUE else None)
    assert not detector.searched[BLUE]  # not the whole frame ...
    assert only(cands).uv == pytest.approx((300.0, 120.0), abs=0.3)  # ... the disc inside the bounds, not the other
    nowhere = detector.detect(image, predicted, bounds=lambda k: (0, 300, 100, 380))
    assert nowhere.accepted[BLUE] == () and not detector.searched[BLUE]
    anywhere = detector.detect(image, predicted, bounds=lambda k: None)
    assert detector.searched[BLUE] and len(anywhere.accepted[BLUE]) == 2


def test_every_refresh_the_whole_frame_is_searched(lut, gate):
    image = disc(disc(canvas(), (200.0, 200.0), R), (500.0, 400.0), R)
    predicted = np.full((6, 2), np.nan)
    predicted[BLUE] = 200.0, 200.0
    for offset in (0, 2):
        detector = CandidateDetector(lut, gate, refresh_every=5, refresh_offset=offset)
        counts = [len(detector.detect(image, predicted).accepted[BLUE]) for _ in range(11)]
        assert counts == [2 if (i + offset) % 5 == 0 else 1 for i in range(11)]


def test_detect_and_confirm_check_their_arguments(lut, gate):
    detector = CandidateDetector(lut, gate)
    with pytest.raises(InputError, match="predicted_uv"):
        detector.detect(canvas(), np.zeros((5, 2)))
    with pytest.raises(InputError, match="image"):
        detector.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="chosen_uv"):
        detector.confirm(np.zeros(6), True)
    with pytest.raises(InputError, match="gate"):
        CandidateDetector(lut, 20.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="max_per_marker"):
        CandidateDetector(lut, gate, max_per_marker=0)


def test_an_empty_frame_has_no_candidates(lut, gate):
    cands = CandidateDetector(lut, gate).detect(canvas())
    assert cands == CameraCandidates.empty()
    assert len(cands.accepted) == 6


def test_a_candidate_given_another_reason_keeps_every_other_field():
    c = Candidate(3, (1.5, 2.5), 40, (1, 2, 7, 8), 0.8, 1.3, 2.5, None, 0.9, 0.05, True)
    assert candidates._with_reason(c, "too many") == dataclasses.replace(c, reason="too many")
    assert {f.name for f in dataclasses.fields(Candidate)} == {
        "marker",
        "uv",
        "area",
        "box",
        "fill",
        "elongation",
        "color_distance",
        "reason",
        "solidity",
        "holes",
        "core",
    }
