"""ChromaModel: marker colours that hold under drifting exposure and white balance, online adaptation."""

import copy
import itertools

import cv2
import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.synthetic.images import MARKER_BGR, SKIN_BGR, add_sensor_noise, hsv_to_bgr
from handpin.synthetic.scene import SyntheticScene, demo_sequence
from handpin.vision import chroma_readings
from handpin.vision.chroma import BALANCE_EVERY, ChromaModel
from handpin.vision.chroma_regions import HUE_LEASH_DEG, TINT_LEASH, ChromaRegion, hsv, wrap_deg
from handpin.vision.lut import ColorLUT

SIZE = (320, 240)
RADIUS = 14
CENTERS = [(40 + 48 * k, 120) for k in range(6)]
# gain 0.75-1.25 and blue / red balance 0.88-1.12 (synthetic.cameras.AutoAdjust's defaults), corners and middle
SWEEP = list(itertools.product((0.75, 1.0, 1.25), (0.88, 1.0, 1.12), (0.88, 1.0, 1.12)))
BACKGROUNDS = {"skin": SKIN_BGR, "grey": (128, 128, 128), "light grey": (158, 158, 158)}


def discs(background, colors=MARKER_BGR, centers=CENTERS):
    """An image of flat marker discs on a plain background."""
    image = np.full((SIZE[1], SIZE[0], 3), background, np.uint8)
    for center, color in zip(centers, colors, strict=True):
        cv2.circle(image, center, RADIUS, tuple(int(c) for c in color), -1)
    return image


def drift(image, gain, blue, red):
    """What a camera with this gain and blue / red balance delivers (as synthetic.cameras.CameraDrift)."""
    return cv2.transform(image, np.diag([gain * blue, gain, gain * red]))


def disc_mask(center, radius):
    ys, xs = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    return (xs - center[0]) ** 2 + (ys - center[1]) ** 2 <= radius**2


def shares(labels, background_mask):
    """(share of each disc labelled as its marker, share of the background labelled as any marker)."""
    inside = [float(np.mean(labels[disc_mask(c, RADIUS - 1)] == k + 1)) for k, c in enumerate(CENTERS)]
    return inside, float(np.mean(labels[background_mask] > 0))


@pytest.mark.parametrize("background", sorted(BACKGROUNDS))
def test_every_marker_is_labelled_and_the_background_is_not_under_the_drift_sweep(background):
    rng = np.random.default_rng(12)
    base = discs(BACKGROUNDS[background])
    bg_mask = ~np.any([disc_mask(c, RADIUS + 2) for c in CENTERS], axis=0)
    model, old = ChromaModel.default(), ColorLUT.default()
    for gain, blue, red in SWEEP:
        image = add_sensor_noise(drift(base, gain, blue, red), rng, 2.0)
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        inside, outside = shares(model.label(image), bg_mask)
        old_inside, old_outside = shares(old.label(image), bg_mask)
        why = (
            f"gain {gain}, balance b {blue} r {red}: discs {np.round(inside, 2)}, background {outside:.4f} "
            f"(ColorLUT.default: {np.round(old_inside, 2)}, {old_outside:.4f})"
        )
        assert min(inside) >= 0.9, why
        assert outside < 0.01, why


def test_the_rendered_scene_under_the_drift_sweep(hand):
    scene = SyntheticScene(hand, seed=3, clutter=False)  # the plain grey room
    q = demo_sequence(hand, seconds=8.0, seed=1)[120]
    left, _, truth = scene.render(q)
    visible = truth.visible_left & (truth.coverage_left > 0.99)
    assert visible.sum() == 6
    ys, xs = np.mgrid[0 : left.shape[0], 0 : left.shape[1]]
    near = [(xs - u) ** 2 + (ys - v) ** 2 for u, v in truth.uv_left]
    model = ChromaModel.default()
    for gain, blue, red in SWEEP:
        image = drift(left, gain, blue, red)
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        labels = model.label(image)
        for k, (d2, r) in enumerate(zip(near, truth.radius_left, strict=True)):
            assert np.mean(labels[d2 <= (0.8 * r) ** 2] == k + 1) >= 0.9, (gain, blue, red, MARKER_NAMES[k])
        far = np.all([d2 > (r + 2) ** 2 for d2, r in zip(near, truth.radius_left, strict=True)], axis=0)
        assert np.mean(labels[far] > 0) < 0.01, (gain, blue, red)  # the hand's skin and the room


def test_adaptation_follows_a_slow_drift_out_of_the_default_window():
    rng = np.random.default_rng(5)
    model, static = ChromaModel.default(), ChromaModel.default()
    ring = MARKER_NAMES.index("ring")
    box = (CENTERS[ring][0] - RADIUS, CENTERS[ring][1] - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)
    frames = 300
    for i in range(frames + 1):
        colors = list(MARKER_BGR)
        colors[ring] = hsv_to_bgr(183.0 + 16.0 * i / frames, 0.8, 0.85)  # cyan slowly towards azure
        image = add_sensor_noise(discs((128, 128, 128), colors), rng, 2.0)
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        model.adapt(image, [(ring, box)])
        assert model.drifted() == [], i
    static.observe(image)
    inside = disc_mask(CENTERS[ring], RADIUS - 1)
    assert np.mean(static.label(image)[inside] == ring + 1) < 0.5  # the hue left the default window
    assert np.mean(model.label(image)[inside] == ring + 1) >= 0.9
    assert 0.0 < model.hue_offset[ring] <= HUE_LEASH_DEG
    np.testing.assert_array_equal(model.hue_offset[np.arange(6) != ring], 0.0)


def test_the_confirmed_markers_hues_measured_at_once_are_each_ones_own():
    # adapt() takes the medians of all confirmed markers' pixels in one pass: the same numbers as one marker at a time
    rng = np.random.default_rng(9)
    model = ChromaModel.default()
    image = add_sensor_noise(discs((128, 128, 128)), rng, 6.0)
    entries = [
        (k, chroma_readings.confirmed_pixels(image, (x - RADIUS, y - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)))
        for k, (x, y) in enumerate(CENTERS)
        if k
    ]
    entries.append((2, entries[0][1][:7]))  # a marker twice, an odd number of pixels
    entries.append((3, np.full((5, 3), 20.0)))  # too dark: nothing above the floors
    for k, pixels in entries:
        assert chroma_readings.hue_medians(model.regions, [(k, pixels)]) == [one_at_a_time(model, k, pixels)]
    medians = chroma_readings.hue_medians(model.regions, entries)
    assert medians == [one_at_a_time(model, k, pixels) for k, pixels in entries]
    assert medians[-1] is None
    for n in (1, 2, 1199, 1200):
        levels = rng.integers(0, 256, (1, n), dtype=np.uint8)
        assert chroma_readings.median_level(levels) == float(np.median(levels))


def test_a_new_white_threshold_relabels_only_the_cells_between_the_two_as_a_full_relabel_would():
    model = ChromaModel.default()
    base = discs(BACKGROUNDS["grey"])
    thresholds = []
    for gain in (1.0, 0.8, 1.25, 1.1, 0.75, 1.2, 1.0):  # the scene's level, and so the threshold, up and down
        model.observe(drift(base, gain, 1.0, 1.0))
        thresholds.append(model.white_threshold)
        full = copy.deepcopy(model)  # deepcopy builds the table afresh: every white cell written
        full._labels.set_white(model.white_threshold, force=True)
        np.testing.assert_array_equal(model.cell_labels(), full.cell_labels())
    assert len(set(thresholds)) >= 5


def one_at_a_time(model, k, pixels):
    """(median hue offset, median saturation) of one marker's pixels above its floors (upper medians), or None."""
    region = model.regions[k - 1]
    hue, sat, val = hsv(pixels)
    keep = (val >= region.val_min) & (sat * val >= region.chroma_min)
    if not keep.any():
        return None
    return float(chroma_readings.median(wrap_deg(hue[keep] - region.center))), float(chroma_readings.median(sat[keep]))


def test_adaptation_cannot_wander_onto_another_colour():
    model = ChromaModel.default()
    ring, thumb = MARKER_NAMES.index("ring"), MARKER_NAMES.index("thumb")
    image = discs((128, 128, 128))
    box = (CENTERS[thumb][0] - RADIUS, CENTERS[thumb][1] - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)
    for _ in range(600):  # a wrong confirmation, again and again: the blue disc given as the ring marker
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        model.adapt(image, [("ring", box)])
    assert model.hue_offset[ring] == pytest.approx(HUE_LEASH_DEG)
    labels = model.label(image)
    assert np.mean(labels[disc_mask(CENTERS[thumb], RADIUS - 1)] == thumb + 1) >= 0.9
    assert np.mean(labels[disc_mask(CENTERS[ring], RADIUS - 1)] == ring + 1) >= 0.9  # the ring is still cyan
    assert model.drifted() == ["ring"]


def test_a_white_learnt_among_warm_greys_takes_its_own_tint_and_stays_white():
    """The scene's greys are warm (R/G 1.21: beige walls, skin), the white marker is neutral: taken as the
    white's tint, the greys' balance would leave it more saturated than the learnt white's limit (0.15), and
    the white would be lost to a sliver of its disc, and no longer confirmed; learnt, its tint is its own."""
    model = ChromaModel.default()
    rng = np.random.default_rng(5)
    image = add_sensor_noise(discs((128, 128, 155), colors=((220, 220, 220), *MARKER_BGR[1:])), rng, 2.0)
    box = (CENTERS[0][0] - RADIUS, CENTERS[0][1] - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)
    white = disc_mask(CENTERS[0], RADIUS - 1)
    for _ in range(30):
        for _ in range(BALANCE_EVERY):
            model.observe(image)
        if np.mean(model.label(image)[white] == 1) >= 0.5:  # as the tracker: confirmed only when found
            model.adapt(image, [(0, box)])
    assert model.scene_tint[1] > 1.15  # the greys say warm
    np.testing.assert_allclose(model.tint, [1.0, 1.0], atol=0.03)
    assert np.mean(model.label(image)[white] == 1) >= 0.9


def test_white_adapts_its_tint_within_the_leash():
    model = ChromaModel.default()
    rng = np.random.default_rng(2)
    image = add_sensor_noise(drift(discs((128, 128, 128)), 0.8, 0.88, 1.12), rng, 2.0)
    box = (CENTERS[0][0] - RADIUS, CENTERS[0][1] - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)
    for _ in range(400):
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        model.adapt(image, [(0, box)])
    np.testing.assert_allclose(model.tint, [0.88, 1.12], atol=0.02)
    assert model.drifted() == []
    # learnt, the white is told from a pastel surface under the same balance, as the default table does in steady light
    cream = hsv_to_bgr(55, 0.25, 0.95)
    scene = discs((128, 128, 128))
    cv2.rectangle(scene, (0, 0), (SIZE[0] - 1, 60), cream, -1)
    scene = add_sensor_noise(drift(scene, 0.8, 0.88, 1.12), rng, 2.0)
    model.observe(scene)
    labels = model.label(scene)
    assert np.mean(labels[:61] == 1) < 0.01
    assert np.mean(labels[disc_mask(CENTERS[0], RADIUS - 1)] == 1) >= 0.9
    warm = drift(discs((128, 128, 128)), 0.7, 0.6, 1.4)  # beyond any auto white balance (and not clipped)
    for _ in range(400):
        model.observe(warm)
        model.adapt(warm, [(0, box)])
    assert np.all(model.tint >= 1.0 / TINT_LEASH - 1e-9) and np.all(model.tint <= TINT_LEASH + 1e-9)
    assert model.drifted() == ["wrist"]


def test_drifted_names_only_the_shifted_marker_and_forgets_markers_not_seen():
    model = ChromaModel.default()
    image = discs((128, 128, 128))
    boxes = [(u - RADIUS, v - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1) for u, v in CENTERS]
    model.observe(image)
    model.adapt(image, list(enumerate(boxes)))
    assert model.drifted() == []
    colors = list(MARKER_BGR)
    colors[MARKER_NAMES.index("little")] = hsv_to_bgr(80.0, 0.8, 0.85)  # yellow gone lime
    shifted = discs((128, 128, 128), colors)
    mask = disc_mask(CENTERS[5], RADIUS)
    model.adapt(shifted, [(k, mask if k == 5 else b) for k, b in enumerate(boxes)])
    assert model.drifted() == ["little"]
    for _ in range(40):
        model.adapt(image, [])
    assert model.drifted() == []


@pytest.mark.slow
def test_color_boxes_hold_every_labelled_colour_and_table_is_the_labels():
    c = np.arange(2**24, dtype=np.uint32)
    every = np.stack([c & 255, (c >> 8) & 255, c >> 16], axis=-1).astype(np.uint8).reshape(4096, 4096, 3)
    model = ChromaModel.default()
    boxes = model.color_boxes
    for level in (0, 128, 255):  # the white's threshold at its floor, in between and at its ceiling
        model.observe(np.full((48, 64, 3), level, np.uint8))
        labels = model.label(every)
        np.testing.assert_array_equal(model.color_boxes, boxes)
        for k in range(6):
            px = every[labels == k + 1]
            assert len(px) > 0
            assert np.all(px >= boxes[k, 0]) and np.all(px <= boxes[k, 1]), MARKER_NAMES[k]
    np.testing.assert_array_equal(model.table[every[..., 2], every[..., 1], every[..., 0]], labels)


def test_label_unchecked_on_a_window_is_the_window_of_the_labels():
    model = ChromaModel.default()
    image = add_sensor_noise(discs(SKIN_BGR), np.random.default_rng(0), 2.0)
    model.observe(image)
    labels = model.label(image)
    assert labels.shape == image.shape[:2] and labels.dtype == np.uint8
    np.testing.assert_array_equal(model.label_unchecked(image[100:140, 20:200]), labels[100:140, 20:200])
    centroids = model.detect(image)
    np.testing.assert_allclose(centroids, CENTERS, atol=0.05)


def test_bad_input_is_an_input_error():
    model = ChromaModel.default()
    image = discs((128, 128, 128))
    with pytest.raises(InputError):
        model.label(image[..., 0])
    with pytest.raises(InputError):
        model.observe(image.astype(np.float32))
    with pytest.raises(InputError):
        model.adapt(image, [("pinky", (0, 0, 5, 5))])
    with pytest.raises(InputError):
        model.adapt(image, [(6, (0, 0, 5, 5))])
    with pytest.raises(InputError):
        model.adapt(image, [(1, "here")])
    with pytest.raises(InputError):
        model.adapt(image, [(1, np.ones((5, 5), bool))])
    with pytest.raises(InputError):
        ChromaModel(regions={})
    with pytest.raises(InputError):
        ChromaModel(rate=0.0)
    with pytest.raises(InputError):
        ChromaModel(rebuild_every=0)
    with pytest.raises(InputError, match="rate must be in"):
        ChromaModel(rate="fast")
    with pytest.raises(InputError, match="white must be a WhiteRegion"):
        ChromaModel(white="white")
    with pytest.raises(InputError, match="wider than 0"):
        ChromaRegion(hue=(10.0, 10.0), sat_min=0.4)
    with pytest.raises(InputError, match="a confirmed marker is given by a box"):
        ChromaModel.default().adapt(np.zeros((8, 8, 3), np.uint8), [(1, (0, 0, float("inf"), 2))])


def test_the_scene_greys_give_the_camera_balance_and_skin_does_not():
    rng = np.random.default_rng(4)
    model = ChromaModel.default()
    for blue, red in ((1.1, 0.9), (0.88, 1.12), (1.0, 1.0)):  # a jump across the range, and back
        image = add_sensor_noise(drift(discs(BACKGROUNDS["grey"]), 1.0, blue, red), rng, 2.0)
        for _ in range(BALANCE_EVERY):  # the camera's balance is read every BALANCE_EVERY frames
            model.observe(image)
        np.testing.assert_allclose(model.scene_tint, [blue, red], atol=0.02)
    skin = add_sensor_noise(drift(discs(SKIN_BGR), 1.0, 1.1, 0.9), rng, 2.0)
    for _ in range(BALANCE_EVERY):
        model.observe(skin)  # no greys in view: the balance stays where the last greys put it
    np.testing.assert_allclose(model.scene_tint, [1.0, 1.0], atol=0.02)


def test_with_greys_in_view_a_pastel_surface_is_not_white_and_a_clipped_white_is_under_any_balance():
    base = discs(BACKGROUNDS["grey"])
    cv2.rectangle(base, (10, 10), (90, 60), tuple(int(c) for c in hsv_to_bgr(35, 0.2, 0.8)), -1)  # beige
    beige = np.zeros(base.shape[:2], bool)
    beige[12:59, 12:89] = True
    for gain, blue, red in ((1.0, 1.0, 1.0), (1.25, 0.88, 1.12), (1.25, 1.12, 0.88)):  # the last two clip the white
        model = ChromaModel.default()
        image = drift(base, gain, blue, red)
        for _ in range(BALANCE_EVERY):
            model.observe(image)
        labels = model.label(image)
        assert np.mean(labels[beige] == 1) < 0.01, (gain, blue, red)
        assert np.mean(labels[disc_mask(CENTERS[0], RADIUS - 1)] == 1) > 0.9, (gain, blue, red)


def test_a_clipped_white_teaches_no_tint_and_reset_forgets_the_scene_balance():
    model = ChromaModel.default()
    rng = np.random.default_rng(9)
    white = disc_mask(CENTERS[0], RADIUS - 2)
    for _ in range(30):  # a white clipped but for a few pixels noise pulled under the clip, red among them
        image = np.full((SIZE[1], SIZE[0], 3), 255, np.uint8)
        image[white & (rng.random(white.shape) < 0.05)] = (252, 240, 249)
        model.adapt(image, [("wrist", white)])
    np.testing.assert_allclose(model.tint, [1.0, 1.0])  # not moved by the few pixels under the clip
    assert np.isfinite(model.white_level) and model.drifted() == []
    # the scene's greys give a balance, and the white's narrower limit while they do; reset() forgets both
    model.reset()
    for _ in range(BALANCE_EVERY):
        model.observe(drift(discs(BACKGROUNDS["grey"]), 1.0, 1.1, 0.9))
    assert model._white_sat_max() == model.white.sat_max_balanced
    model.reset()
    assert model._white_sat_max() == model.white.sat_max and np.all(model.scene_tint == 1.0)
    assert np.isnan(model.level)


def test_a_learnt_white_follows_the_gain_and_balance_while_it_is_not_seen():
    """Learnt under one gain and balance, the white is lost; the camera then drifts (gain 0.8, blue and red +-10 %):
    its threshold and tint follow the scene's level and greys (a camera scales them all), so the white, when it
    shows again under the new settings, is labelled white from its first frame."""
    model = ChromaModel.default()
    rng = np.random.default_rng(5)
    base = discs((128, 128, 128), colors=[(215, 215, 215), *MARKER_BGR[1:]])  # a white under the clip
    box = (CENTERS[0][0] - RADIUS, CENTERS[0][1] - RADIUS, 2 * RADIUS + 1, 2 * RADIUS + 1)
    image = add_sensor_noise(base, rng, 2.0)
    for _ in range(40):
        for _ in range(BALANCE_EVERY):
            model.observe(image)
        model.adapt(image, [(0, box)])
    learnt_threshold, learnt_tint = model.white_threshold, model.tint.copy()
    hidden = base.copy()
    cv2.circle(hidden, CENTERS[0], RADIUS + 1, (128, 128, 128), -1)  # the white gone: nothing to learn from
    drifted = add_sensor_noise(drift(hidden, 0.8, 1.1, 0.9), rng, 2.0)
    for _ in range(3 * BALANCE_EVERY):
        model.observe(drifted)
    assert model.white_threshold == pytest.approx(0.8 * learnt_threshold, abs=3.0)
    np.testing.assert_allclose(model.tint, learnt_tint * [1.1, 0.9], atol=0.02)
    back = add_sensor_noise(drift(base, 0.8, 1.1, 0.9), rng, 2.0)
    model.observe(back)
    assert np.mean(model.label(back)[disc_mask(CENTERS[0], RADIUS - 1)] == 1) > 0.9
