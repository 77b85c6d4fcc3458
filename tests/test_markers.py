"""Marker centroids: accuracy on clutter, robustness to specks, fast == full-table."""

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic import images
from handpin.vision.blobs import MIN_AREA, Blob, Detection, find_markers
from handpin.vision.lut import MARKER_NAMES, ColorLUT
from handpin.vision.markers import BOX_RETEST, FrameSearch, MarkerDetector

SIZE = (640, 480)  # (width, height) px


def grid_centers(rng):
    """Six non-overlapping sub-pixel centres [px], one per cell of a 3 x 2 grid."""
    cells = np.array([(x, y) for y in (140, 340) for x in (120, 320, 520)], float)
    return cells + rng.uniform(-40, 40, (6, 2))


def draw(background, centers, radii, present=(True,) * 6, rng=None, noise=2.5):
    image = background.copy()
    for k in range(6):
        if present[k]:
            images.draw_sphere(image, centers[k], radii[k], images.MARKER_BGR[k])
    return images.add_sensor_noise(image, rng, noise) if rng is not None else image


@pytest.mark.parametrize("seed", range(5))
def test_discs_on_clutter_are_found_within_0_3_px_and_an_absent_one_is_nan(lut, seed):
    rng = np.random.default_rng(seed)
    centers, radii = grid_centers(rng), rng.uniform(7, 14, 6)
    absent = seed % 6
    present = [k != absent for k in range(6)]
    image = draw(images.cluttered_background(rng, SIZE), centers, radii, present, rng)
    det = lut.detect_full(image)
    assert isinstance(det, Detection)
    assert det.centroids.shape == (6, 2) and det.centroids.dtype == np.float64
    assert np.isnan(det.centroids[absent]).all() and det.areas[absent] == 0 and not det.seen[absent]
    err = np.linalg.norm(det.centroids - centers, axis=1)
    assert np.all(err[present] < 0.3), err
    colored = [k for k in range(1, 6) if present[k]]  # white shows only its lit core
    assert np.all(det.areas[colored] > 0.7 * np.pi * radii[colored] ** 2)
    np.testing.assert_array_equal(lut.detect(image), det.centroids)


def test_specks_and_a_smaller_same_colored_blob_do_not_pull_the_centroid(lut):
    rng = np.random.default_rng(11)
    centers, radii = grid_centers(rng), np.full(6, 10.0)
    image = draw(images.cluttered_background(rng, SIZE), centers, radii)
    red = images.MARKER_BGR[2]
    ys, xs = rng.integers(0, SIZE[1], 300), rng.integers(0, SIZE[0], 300)
    image[ys, xs] = red  # 300 single-pixel specks of the exact marker colour
    images.draw_sphere(image, (600.0, 450.0), 5.0, red)  # a smaller red blob
    image = images.add_sensor_noise(image, rng, 2.5)
    det = lut.detect_full(image)
    assert np.linalg.norm(det.centroids[2] - centers[2]) < 0.3
    assert abs(det.areas[2] - np.pi * 10.0**2) < 40
    assert np.all(np.linalg.norm(det.centroids - centers, axis=1) < 0.3)


def test_a_blob_smaller_than_min_area_is_not_a_marker(lut):
    image = np.full((100, 100, 3), 90, np.uint8)
    images.draw_sphere(image, (50.0, 50.0), 1.6, images.MARKER_BGR[2], antialias=False)
    assert 0 < (lut.label(image) == 3).sum() < MIN_AREA
    assert np.isnan(lut.detect(image)[2]).all()
    assert lut.detect(image, min_area=1)[2] == pytest.approx([50.0, 50.0], abs=0.01)


def test_find_markers_on_a_known_label_image():
    labels = np.zeros((50, 60), np.uint8)
    labels[10:20, 30:36] = 4  # 60 px, centre (32.5, 14.5)
    labels[40:43, 5:8] = 4  # 9 px
    labels[0:4, 0:4] = 2
    det = find_markers(labels, min_area=10)
    assert det.centroids[3] == pytest.approx([32.5, 14.5], abs=1e-12)
    assert det.areas[3] == 60 and list(det.boxes[3]) == [30, 10, 6, 10]
    assert det.areas[1] == 16 and np.isnan(det.centroids[[0, 2, 4, 5]]).all()
    with pytest.raises(InputError, match=r"labels must be an \(H, W\) uint8 label image"):
        find_markers(labels.astype(np.int32))


def moving_sequence(rng, n_frames=60):
    """Frames of six markers that move, vanish, get half covered, leave the image and jump."""
    background = images.add_sensor_noise(images.cluttered_background(rng, SIZE), rng, 1.0)
    start = grid_centers(rng)
    rate, phase = rng.uniform(0.1, 0.3, 6), rng.uniform(0, 2 * np.pi, 6)  # up to ~15 px per frame
    for t in range(n_frames):
        angle = rate * t + phase
        centers = start + np.column_stack([50 * np.sin(angle), 35 * np.cos(1.3 * angle)])
        radii = 8 + 2 * np.sin(t / 5.0 + np.arange(6))
        centers[4, 0] = -30 + 25 * t if t < 20 else centers[4, 0]  # ring enters from the left edge
        if t >= 40:
            centers[1] = (80.0, 420.0)  # thumb jumps across the image
        if t == 50:
            radii[3] = 50.0  # middle suddenly fills a big window
        present = [not (10 <= t < 16 and k == 2) and not (t % 7 == 3 and k == 5) for k in range(6)]
        image = draw(background, centers, radii, present)
        if 25 <= t < 30:
            images.draw_sphere(image, centers[0] + (6.0, 0.0), 7.0, images.SKIN_BGR)  # wrist half covered
        yield images.add_sensor_noise(image, rng, 2.5)


@pytest.mark.slow
def test_fast_detector_gives_the_full_table_centroids_on_a_moving_sequence(lut):
    rng = np.random.default_rng(7)
    detector = MarkerDetector(lut)
    searched = []
    for t, image in enumerate(moving_sequence(rng)):
        fast, full = detector.detect_full(image), lut.detect_full(image)
        np.testing.assert_array_equal(fast.seen, full.seen, err_msg=f"frame {t}")
        np.testing.assert_array_equal(fast.areas, full.areas, err_msg=f"frame {t}")
        np.testing.assert_allclose(fast.centroids, full.centroids, rtol=0, atol=1e-9, err_msg=f"frame {t}")
        searched.append(detector.searched.copy())
        if t in (10, 16, 45):
            assert full.seen[2] == (t != 10) and full.seen[1]
    searched = np.array(searched)
    assert searched[0].all()  # nothing known yet: the whole frame
    assert searched[:, 2].sum() >= 6  # the lost index finger is searched for while it is gone
    assert searched[1:].mean() < 0.3  # otherwise the windows find the markers


def hide_and_return(lut, clutter_radius, refresh_every, n_frames=12):
    """(fast, full-table) little-finger centroids per frame: hidden in frames 1-2, with yellow clutter."""
    background = np.full((240, 320, 3), 80, np.uint8)
    images.draw_sphere(background, (40.0, 40.0), clutter_radius, images.MARKER_BGR[5], antialias=False)
    detector = MarkerDetector(lut, refresh_every=refresh_every)
    for t in range(n_frames):
        present = [False] * 5 + [not 1 <= t < 3]
        image = draw(background, np.tile([[200.0, 150.0]], (6, 1)), np.full(6, 9.0), present=present)
        yield t, detector.detect(image)[5], lut.detect(image)[5]


def test_a_small_blob_standing_in_for_a_hidden_marker_is_dropped_when_the_marker_returns(lut):
    for t, fast, full in hide_and_return(lut, clutter_radius=3.0, refresh_every=0):
        assert full == pytest.approx([40.0, 40.0] if 1 <= t < 3 else [200.0, 150.0], abs=0.05)
        np.testing.assert_allclose(fast, full, atol=1e-9, rtol=0)


@pytest.mark.parametrize("refresh_every", [0, 5])
def test_a_lock_on_to_clutter_as_big_as_the_marker_ends_at_the_next_refresh(lut, refresh_every):
    for t, fast, full in hide_and_return(lut, clutter_radius=7.5, refresh_every=refresh_every):
        if t < 3 or (refresh_every and t >= refresh_every):
            np.testing.assert_allclose(fast, full, atol=1e-9, rtol=0)
        else:  # still on the clutter it found while the marker was hidden
            assert fast == pytest.approx([40.0, 40.0], abs=0.05) and full == pytest.approx([200.0, 150.0], abs=0.05)


def test_fast_detector_follows_a_marker_out_of_the_image_and_back(lut):
    detector = MarkerDetector(lut, margin=8)
    background = np.full((240, 320, 3), 80, np.uint8)
    xs = [300, 312, 318, 330, 400, 316, 290, 40]
    for x in xs:
        image = draw(
            background,
            np.tile([[x, 100.0]], (6, 1)) + np.arange(6)[:, None] * [0, 25],
            np.full(6, 9.0),
            present=[False, False, True, False, False, False],
        )
        np.testing.assert_allclose(detector.detect(image), lut.detect(image), atol=1e-9, rtol=0)
    assert detector.detect(image)[2] == pytest.approx([40.0, 150.0], abs=0.01)


def test_fast_detector_resets_when_the_image_size_changes(lut):
    detector = MarkerDetector(lut)
    big = draw(np.full((480, 640, 3), 80, np.uint8), grid_centers(np.random.default_rng(0)), np.full(6, 9.0))
    detector.detect(big)
    small = np.ascontiguousarray(big[200:, 300:])
    np.testing.assert_allclose(detector.detect(small), lut.detect(small), atol=1e-9, rtol=0)
    assert detector.searched.all()


def test_detectors_reject_grayscale_and_wrong_dtype(lut):
    detector = MarkerDetector(lut)
    gray = np.zeros((480, 640), np.uint8)
    with pytest.raises(InputError, match=r"image must be a \(H, W, 3\) uint8 BGR image, got shape \(480, 640\)"):
        lut.detect(gray)
    with pytest.raises(InputError, match=r"got shape \(480, 640\)"):
        detector.detect(gray)
    with pytest.raises(InputError, match="got dtype float64"):
        detector.detect(np.zeros((480, 640, 3)))
    with pytest.raises(InputError, match="colors must be a ColorLUT"):
        MarkerDetector("lut.npz")
    with pytest.raises(InputError, match="min_area must be an integer >= 1, got 0"):
        MarkerDetector(lut, min_area=0)
    with pytest.raises(InputError, match="refresh_every must be an integer >= 0, got 2.5"):
        MarkerDetector(lut, refresh_every=2.5)


def test_a_table_from_samples_finds_markers_of_the_users_own_colors(lut):
    rng = np.random.default_rng(21)
    paints = [
        images.hsv_to_bgr(h, s, v)
        for h, s, v in (  # none of them a default colour:
            (40, 0.08, 0.90),  # cream white
            (275, 0.65, 0.75),  # violet thumb
            (22, 0.90, 0.95),  # orange index
            (80, 0.80, 0.70),  # lime middle
            (330, 0.70, 0.85),  # pink ring
            (150, 0.75, 0.55),
        )
    ]  # teal little
    centers, radii = grid_centers(rng), rng.uniform(8, 12, 6)
    background = images.gradient_background(rng, SIZE)
    image = background.copy()
    for k in range(6):
        images.draw_sphere(image, centers[k], radii[k], paints[k])
    image = images.add_sensor_noise(image, rng, 2.5)
    ys, xs = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    samples = {
        name: image[np.hypot(xs - cx, ys - cy) <= 4] for name, (cx, cy) in zip(MARKER_NAMES, centers, strict=True)
    }
    samples["background"] = images.add_sensor_noise(background, rng, 2.5)[::7, ::7].reshape(-1, 3)
    own = ColorLUT.from_samples(samples)
    err = np.linalg.norm(own.detect(image) - centers, axis=1)
    assert np.all(err < 0.3), err
    assert np.isnan(lut.detect(image)[1:]).all()  # the default table sees none of the coloured ones


def test_a_detection_from_blobs_holds_each_blob_in_its_row_and_nothing_elsewhere():
    blobs = [Blob(30, 10.5, 20.25, 5, 15, 10, 11), None, Blob(12, 1.0, 2.0, 0, 1, 3, 4)]
    det = Detection.from_blobs(blobs)
    expected = Detection.empty()  # filled one element at a time
    for k, blob in enumerate(blobs):
        if blob is not None:
            expected.centroids[k] = blob.cx, blob.cy
            expected.areas[k] = blob.area
            expected.boxes[k] = blob.x, blob.y, blob.w, blob.h
    for field in ("centroids", "areas", "boxes"):
        got, want = getattr(det, field), getattr(expected, field)
        assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True), field
    assert det.seen.tolist() == [True, False, True, False, False, False]
    with pytest.raises(InputError, match="at most one per marker"):
        Detection.from_blobs([None] * 7)


def test_a_frame_search_skips_a_box_test_that_bounded_nothing_and_finds_the_same_blob(lut):
    """A colour whose box holds most of the frame is labelled whole for BOX_RETEST searches, with the same blob."""
    rng = np.random.default_rng(3)
    k = 2  # the label searched for
    lo, hi = (v.astype(int) for v in lut.color_boxes[k - 1])
    inside = rng.integers(lo, hi + 1, (4000, 3)).astype(np.uint8)  # colours in the box that are not the marker's
    background = inside[lut.label(inside[None])[0] == 0][0]
    image = np.full((SIZE[1], SIZE[0], 3), background, np.uint8)
    images.draw_sphere(image, np.array([300.4, 200.7]), 9.0, images.MARKER_BGR[k - 1])
    expected = FrameSearch(lut, image, MIN_AREA).find(k)
    assert expected is not None
    memory = [0] * 6
    for left in (BOX_RETEST, BOX_RETEST - 1, BOX_RETEST - 2):
        search = FrameSearch(lut, image, MIN_AREA, memory)
        assert search.find(k) == expected
        assert memory[k - 1] == left
    # a colour absent from the frame (its box holds none of it) is still ruled out by its box, every time
    assert FrameSearch(lut, image, MIN_AREA, memory).region(6) is None and memory[5] == 0
