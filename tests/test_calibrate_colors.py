"""``calibrate.py colors`` through ``main(argv)``: a table from points and masks, and its errors."""

import re

import cv2
import numpy as np
import pytest

from handpin.cli.calibrate import main
from handpin.synthetic import images
from handpin.vision.lut import MARKER_NAMES, ColorLUT

# The user's own paints, none of them a default colour (HSV: hue [deg], saturation, value).
PAINTS = [images.hsv_to_bgr(h, s, v) for h, s, v in
          ((40, 0.08, 0.90), (275, 0.65, 0.75), (22, 0.90, 0.95), (80, 0.80, 0.70), (330, 0.70, 0.85),
           (150, 0.75, 0.55))]
CENTERS = np.array([(100.5, 80.0), (200.0, 80.25), (300.0, 80.0), (100.0, 180.0), (200.25, 180.5), (300.0, 180.0)])


@pytest.fixture
def shots(tmp_path):
    """Two 400 x 260 photos of the six markers (the second shifted by (+20, +10) px) and a ring mask."""
    rng = np.random.default_rng(2)
    paths = []
    for i, shift in enumerate(((0.0, 0.0), (20.0, 10.0))):
        image = images.gradient_background(rng, (400, 260))
        for k in range(6):
            images.draw_sphere(image, CENTERS[k] + shift, 11.0, PAINTS[k])
        path = tmp_path / f"shot{i}.png"
        cv2.imwrite(str(path), images.add_sensor_noise(image, rng, 2.0))
        paths.append(str(path))
    mask = np.zeros((260, 400), np.uint8)
    cv2.circle(mask, (220, 190), 6, 255, -1)  # the ring marker in shot1
    cv2.imwrite(str(tmp_path / "ring_mask.png"), mask)
    return paths, str(tmp_path / "ring_mask.png")


def points(names, shift=(0.0, 0.0)):
    return ";".join(f"{n}={CENTERS[MARKER_NAMES.index(n), 0] + shift[0]:g},"
                    f"{CENTERS[MARKER_NAMES.index(n), 1] + shift[1]:g}" for n in names)


def test_points_and_masks_over_two_images_make_a_table_that_finds_the_markers(shots, tmp_path, capsys):
    (shot0, shot1), ring_mask = shots
    out = tmp_path / "out" / "lut.npz"
    code = main(["colors", "--image", shot0, "--points", points(MARKER_NAMES[:3]) + ";background=20,20",
                 "--image", shot1, "--points", points(("middle", "little"), (20, 10)),
                 "--mask", f"ring={ring_mask}", "--radius", "3", "--out", str(out)])
    assert code == 0
    report = capsys.readouterr().out
    lut = ColorLUT.load(out)
    for shot, shift in ((shot0, (0, 0)), (shot1, (20, 10))):
        found = lut.detect(cv2.imread(shot))
        assert np.all(np.linalg.norm(found - (CENTERS + shift), axis=1) < 0.3)
        assert shot in report
    assert re.search(r"\nindex\s+29\s", report)  # a radius-3 disc around a pixel centre holds 29 pixels
    ring_pixels = int((cv2.imread(ring_mask, cv2.IMREAD_GRAYSCALE) > 0).sum())
    assert re.search(rf"\nring\s+{ring_pixels}\s", report)
    assert lut.meta["images"] == [shot0, shot1] and lut.meta["samples"]["ring"] == ring_pixels
    assert f"wrote {out}" in report


def error_of(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err.strip()
    return code, err


def test_user_mistakes_are_one_line_errors_with_exit_2(shots, tmp_path, capsys):
    (shot0, _), ring_mask = shots
    out = str(tmp_path / "lut.npz")
    everything = points(MARKER_NAMES)
    cases = [
        (["--image", str(tmp_path / "nope.png"), "--points", everything], "image .*nope.png does not exist"),
        (["--image", shot0, "--points", everything + ";pinky=10,10"], "unknown marker name 'pinky'"),
        (["--image", shot0, "--points", everything + ";thumb=400,10"],
         r"thumb=400,10 is outside image .*shot0.png \(400 x 260 px\)"),
        (["--image", shot0, "--points", "wrist=12"], r"expected NAME=X,Y"),
        (["--image", shot0, "--points", points(MARKER_NAMES[:5])], "no samples for marker.*little"),
        (["--image", shot0, "--points", everything, "--mask", f"ring={tmp_path / 'gone.png'}"],
         "mask .*gone.png does not exist"),
        (["--points", everything, "--image", shot0], "--points must follow the --image"),
        (["--points", everything], "--points must follow the --image"),
    ]
    for args, message in cases:
        code, err = error_of(["colors", *args, "--out", out], capsys)
        assert code == 2, args
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert re.search(message, err), (message, err)
    small = tmp_path / "small_mask.png"
    cv2.imwrite(str(small), np.full((10, 10), 255, np.uint8))
    code, err = error_of(["colors", "--image", shot0, "--points", everything, "--mask", f"ring={small}",
                          "--out", out], capsys)
    assert code == 2 and "small_mask.png is 10 x 10 px, expected the size of image" in err
    assert not (tmp_path / "lut.npz").exists()
