"""ColorLUT: the default colours, tables from samples, exact fast labelling, files."""

import numpy as np
import pytest

import handpin
from handpin.exceptions import CalibrationError, InputError
from handpin.synthetic import images
from handpin.vision import lut as lut_module
from handpin.vision.lut import MARKER_NAMES, ColorLUT


@pytest.fixture(scope="module")
def every_color():
    """A 4096 x 4096 BGR image holding each of the 2^24 colours once."""
    c = np.arange(2**24, dtype=np.uint32)
    return np.stack([c & 255, (c >> 8) & 255, c >> 16], axis=-1).astype(np.uint8).reshape(4096, 4096, 3)


def label_of(lut, bgr):
    return int(lut.table[bgr[2], bgr[1], bgr[0]])


def test_public_name_and_shape():
    lut = handpin.ColorLUT.default()
    assert handpin.ColorLUT is ColorLUT
    assert lut.table.shape == (256, 256, 256) and lut.table.dtype == np.uint8
    assert set(np.unique(lut.table)) == set(range(7))
    assert lut.names == ("wrist", "thumb", "index", "middle", "ring", "little")


def test_the_default_table_is_built_once_and_then_cached():
    lut_module._default_full.cache_clear()
    first = ColorLUT.default()
    built = lut_module._default_full.cache_info()
    second = ColorLUT.default()
    again = lut_module._default_full.cache_info()
    assert (built.misses, again.misses, again.hits) == (1, 1, built.hits + 1)  # no second build
    assert np.array_equal(first.table, second.table)


@pytest.mark.parametrize("brightness", [1.0, 0.8, 0.6, 0.45])
def test_default_labels_marker_paints_under_shading(brightness):
    lut = ColorLUT.default()
    for k, bgr in enumerate(images.MARKER_BGR, start=1):
        if k == 1 and brightness < 0.85:
            continue  # white turns grey in the shade: only its lit core is white
        shaded = tuple(int(c * brightness) for c in bgr)
        assert label_of(lut, shaded) == k, f"{MARKER_NAMES[k - 1]} at {brightness}"


def test_default_leaves_near_colors_skin_and_highlights_alone():
    lut = ColorLUT.default()
    for bgr in images.DECOY_BGR:
        assert label_of(lut, bgr) == 0, bgr
    for value in np.linspace(0.3, 1.0, 15):  # skin from shade to fully lit
        for sat in (0.2, 0.3, 0.45, 0.6):
            assert label_of(lut, images.hsv_to_bgr(22, sat, value)) == 0
    assert label_of(lut, images.hsv_to_bgr(30, 0.2, 1.0)) == 0  # a warm highlight on skin
    assert label_of(lut, (250, 250, 250)) == 1 and label_of(lut, (120, 120, 120)) == 0


def test_cyan_blue_green_are_separated():
    lut = ColorLUT.default()
    hues = {"middle": 125, "ring": 183, "thumb": 232}
    for name, hue in hues.items():
        assert label_of(lut, images.hsv_to_bgr(hue, 0.8, 0.8)) == MARKER_NAMES.index(name) + 1
    for hue in (155, 162, 200, 206):  # between them: nobody's
        assert label_of(lut, images.hsv_to_bgr(hue, 0.8, 0.8)) == 0


def test_fast_labels_equal_full_table_on_every_color(every_color):
    lut = ColorLUT.default()
    assert lut.cell == 4
    np.testing.assert_array_equal(lut.label(every_color), lut.label_reference(every_color))


@pytest.mark.slow
def test_a_table_that_is_not_cell_constant_is_still_labelled_exactly(every_color):
    table = ColorLUT.default().table.copy()
    table[200, 10, 10] = 0  # one colour in a red cell
    table[0, 255, 1] = 5
    lut = ColorLUT(table)
    assert lut.cell == 1
    labels = lut.label(every_color)
    np.testing.assert_array_equal(labels, lut.label_reference(every_color))
    assert labels.ravel()[(200 << 16) | (10 << 8) | 10] == 0  # pixel index == colour r << 16 | g << 8 | b
    assert labels.ravel()[(0 << 16) | (255 << 8) | 1] == 5
    assert labels.ravel()[(200 << 16) | (10 << 8) | 11] == 3


@pytest.mark.slow
def test_color_boxes_hold_every_labelled_color(every_color):
    lut = ColorLUT.default()
    labels = lut.label_reference(every_color).ravel()
    pixels = every_color.reshape(-1, 3)
    for k in range(1, 7):
        lo, hi = lut.color_boxes[k - 1]
        px = pixels[labels == k]
        assert (px >= lo).all() and (px <= hi).all()


def _shaded_samples(rng, bgr, n=400):
    """Pixels of one lit marker: brightness 0.75..1 and sensor noise."""
    light = rng.uniform(0.75, 1.0, (n, 1))
    return np.clip(np.asarray(bgr) * light + rng.normal(0, 2.0, (n, 3)), 0, 255).astype(np.uint8)


def test_from_samples_labels_the_sampled_colors_and_separates_them(every_color):
    rng = np.random.default_rng(3)
    paints = [
        images.hsv_to_bgr(h, s, v)
        for h, s, v in (
            (40, 0.05, 0.95),
            (280, 0.7, 0.7),
            (20, 0.9, 0.9),
            (100, 0.8, 0.6),
            (200, 0.8, 0.8),
            (60, 0.9, 0.9),
        )
    ]
    samples = {name: _shaded_samples(rng, bgr) for name, bgr in zip(MARKER_NAMES, paints, strict=True)}
    lut = ColorLUT.from_samples(samples)
    for k, name in enumerate(MARKER_NAMES, start=1):
        fresh = _shaded_samples(rng, paints[k - 1])
        labels = lut.table[fresh[:, 2], fresh[:, 1], fresh[:, 0]]
        assert np.mean(labels == k) > 0.98, name
    assert label_of(lut, images.hsv_to_bgr(150, 0.8, 0.7)) == 0  # far from every sample
    assert lut.meta["samples"]["thumb"] == 400
    np.testing.assert_array_equal(lut.label(every_color), lut.label_reference(every_color))


def test_from_samples_background_pixels_stay_unlabelled():
    rng = np.random.default_rng(4)
    samples = {name: _shaded_samples(rng, bgr) for name, bgr in zip(MARKER_NAMES, images.MARKER_BGR, strict=True)}
    near_red = np.array([images.hsv_to_bgr(5, 0.75, 0.8)] * 20, np.uint8)
    assert label_of(ColorLUT.from_samples(samples), near_red[0]) == 3
    lut = ColorLUT.from_samples({**samples, "background": near_red})
    assert label_of(lut, near_red[0]) == 0
    assert label_of(lut, images.MARKER_BGR[2]) == 3


def test_from_samples_rejects_unknown_and_missing_names():
    px = np.full((5, 3), 128, np.uint8)
    with pytest.raises(CalibrationError, match="unknown marker name.*pinky"):
        ColorLUT.from_samples({**{m: px for m in MARKER_NAMES}, "pinky": px})
    with pytest.raises(CalibrationError, match="no samples for marker.*ring, little"):
        ColorLUT.from_samples({m: px for m in MARKER_NAMES[:4]})
    with pytest.raises(CalibrationError, match=r"'thumb' must be an \(N, 3\) uint8"):
        ColorLUT.from_samples({**{m: px for m in MARKER_NAMES}, "thumb": px.astype(float)})


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    samples = {n: _shaded_samples(rng, c) for n, c in zip(MARKER_NAMES, images.MARKER_BGR, strict=True)}
    lut = ColorLUT.from_samples(samples)
    path = lut.save(tmp_path / "colors.npz")
    assert path.stat().st_size < 2_000_000  # compressed
    back = ColorLUT.load(path)
    np.testing.assert_array_equal(back.table, lut.table)
    assert back.meta == lut.meta and back.cell == 4


def test_load_rejects_wrong_files(tmp_path):
    wrong_shape = tmp_path / "small.npz"
    np.savez(wrong_shape, table=np.zeros((64, 64, 64), np.uint8))
    with pytest.raises(
        CalibrationError,
        match=r"small.npz: 'table' must be a \(256, 256, 256\) uint8 array, "
        r"got shape \(64, 64, 64\) uint8",
    ):
        ColorLUT.load(wrong_shape)
    wrong_dtype = tmp_path / "float.npz"
    np.savez(wrong_dtype, table=np.zeros((256, 256, 256), np.float32))
    with pytest.raises(CalibrationError, match="float.npz.*float32"):
        ColorLUT.load(wrong_dtype)
    text = tmp_path / "notes.npz"
    text.write_text("not a table\n")
    with pytest.raises(CalibrationError, match="notes.npz is not a colour table") as exc:
        ColorLUT.load(text)
    assert "pickle" not in str(exc.value)  # not numpy's advice to load it unsafely
    single = tmp_path / "table.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(CalibrationError, match="table.npy is not a colour table"):
        ColorLUT.load(single)
    no_table = tmp_path / "other.npz"
    np.savez(no_table, lut=np.zeros(3))
    with pytest.raises(CalibrationError, match="other.npz: expected an .npz with a 'table'"):
        ColorLUT.load(no_table)
    with pytest.raises(CalibrationError, match="missing.npz does not exist"):
        ColorLUT.load(tmp_path / "missing.npz")
    bad_labels = tmp_path / "labels.npz"
    np.savez(bad_labels, table=np.full((256, 256, 256), 9, np.uint8))
    with pytest.raises(CalibrationError, match="labels.npz: colour table labels must be 0..6, got 9"):
        ColorLUT.load(bad_labels)


def test_label_checks_the_image():
    lut = ColorLUT.default()
    with pytest.raises(InputError, match=r"image must be a \(H, W, 3\) uint8 BGR image, got shape \(480, 640\)"):
        lut.label(np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError, match="got dtype float32"):
        lut.label(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(InputError, match="got list"):
        lut.label([[0, 0, 0]])
