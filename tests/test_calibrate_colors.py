"""``calibrate.py colors`` through ``main(argv)``: a table from points and masks, and its errors."""

import re

import cv2
import numpy as np
import pytest

from handpin.cli.calibrate import main
from handpin.synthetic import images
from handpin.vision.lut import MARKER_NAMES, ColorLUT

# The user's own paints, none of them a default colour (HSV: hue [deg], saturation, value).
PAINTS = [
    images.hsv_to_bgr(h, s, v)
    for h, s, v in (
        (40, 0.08, 0.90),
        (275, 0.65, 0.75),
        (22, 0.90, 0.95),
        (80, 0.80, 0.70),
        (330, 0.70, 0.85),
        (150, 0.75, 0.55),
    )
]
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
    return ";".join(
        f"{n}={CENTERS[MARKER_NAMES.index(n), 0] + shift[0]:g},{CENTERS[MARKER_NAMES.index(n), 1] + shift[1]:g}"
        for n in names
    )


def test_points_and_masks_over_two_images_make_a_table_that_finds_the_markers(shots, tmp_path, capsys):
    (shot0, shot1), ring_mask = shots
    out = tmp_path / "out" / "lut.npz"
    code = main(
        [
            "colors",
            "--image",
            shot0,
            "--points",
            points(MARKER_NAMES[:3]) + ";background=20,20",
            "--image",
            shot1,
            "--points",
            points(("middle", "little"), (20, 10)),
            "--mask",
            f"ring={ring_mask}",
            "--radius",
            "3",
            "--out",
            str(out),
        ]
    )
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
        (
            ["--image", shot0, "--points", everything + ";thumb=400,10"],
            r"thumb=400,10 is outside image .*shot0.png \(400 x 260 px\)",
        ),
        (["--image", shot0, "--points", "wrist=12"], r"expected NAME=X,Y"),
        (["--image", shot0, "--points", points(MARKER_NAMES[:5])], "no samples for marker.*little"),
        (
            ["--image", shot0, "--points", everything, "--mask", f"ring={tmp_path / 'gone.png'}"],
            "mask .*gone.png does not exist",
        ),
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
    code, err = error_of(
        ["colors", "--image", shot0, "--points", everything, "--mask", f"ring={small}", "--out", out], capsys
    )
    assert code == 2 and "small_mask.png is 10 x 10 px, expected the size of image" in err
    assert not (tmp_path / "lut.npz").exists()


# ---------------------------------------------------------------- --check IMAGE
@pytest.fixture
def room(tmp_path):
    """A 640 x 480 photo: the six markers (default colours, 12 px across) and marker-coloured clutter."""
    rng = np.random.default_rng(0)
    image = images.gradient_background(rng, (640, 480))
    for k, bgr in enumerate(images.MARKER_BGR):
        images.draw_sphere(image, (100 + 80 * k, 240), 6.0, bgr)
    cv2.rectangle(image, (400, 50), (480, 130), tuple(int(v) for v in images.MARKER_BGR[1]), -1)  # a blue book
    cv2.rectangle(image, (100, 400), (160, 404), tuple(int(v) for v in images.MARKER_BGR[2]), -1)  # a red bar
    cv2.circle(image, (300, 380), 15, tuple(int(v) for v in images.MARKER_BGR[3]), 3)  # a green ring
    path = tmp_path / "room.png"
    cv2.imwrite(str(path), images.add_sensor_noise(image, rng, 2.0))
    return path


def _rows(report, name):
    """The table rows under ``name: ...`` in a --check report."""
    block = report.split(f"\n{name}: ", 1)[1].split("\n\n", 1)[0]
    return [line for line in block.splitlines()[2:]]


def test_check_prints_every_candidate_with_its_measures_and_draws_them(room, capsys):
    assert main(["colors", "--check", str(room)]) == 0
    report = capsys.readouterr().out
    assert "no --calib: assuming a focal length of 554 px (a 60 degree horizontal field of view" in report
    for k, name in enumerate(MARKER_NAMES):
        rows = _rows(report, name)
        accepted = [r for r in rows if r.rstrip().endswith("(the largest: drawn as chosen)")]
        assert len(accepted) == 1, (name, rows)
        x, y, area, fill, elongation, distance = accepted[0].split()[:6]
        assert (float(x), float(y)) == pytest.approx((100 + 80 * k, 240), abs=0.5)
        assert 60 < int(area) < 130 and float(fill) > 0.7 and float(elongation) < 1.2 and float(distance) < 3
    assert re.search(r"^\s+440\.0\s+90\.0\s+6561 .* rejected: too large$", "\n".join(_rows(report, "thumb")), re.M)
    assert re.search(r"^\s+130\.0\s+402\.0 .* rejected: elongated$", "\n".join(_rows(report, "index")), re.M)
    assert re.search(r"^\s+300\.0\s+380\.0 .* rejected: hollow$", "\n".join(_rows(report, "middle")), re.M)
    drawn = room.with_name("room_candidates.png")
    assert f"wrote {drawn}" in report
    before, after = cv2.imread(str(room)), cv2.imread(str(drawn))
    assert after.shape == before.shape
    changed = np.any(after != before, axis=2)
    assert changed[236:245, 84:92].any()  # the wrist's ring
    assert changed[48:52, 395:485].any() and not changed[200:230, 560:630].any()  # the book's box; empty wall


def test_check_takes_the_focal_length_from_calib(room, tmp_path, capsys):
    from handpin.vision.stereo import StereoRig

    K = [[4000.0, 0, 320], [0, 4000.0, 240], [0, 0, 1]]  # a long lens: a 12 px blob is too small for a marker
    StereoRig((640, 480), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0, 0]).save(tmp_path / "rig.yaml")
    out = tmp_path / "seen.png"
    assert (
        main(
            [
                "colors",
                "--check",
                str(room),
                "--calib",
                str(tmp_path / "rig.yaml"),
                "--camera",
                "right",
                "--out-image",
                str(out),
            ]
        )
        == 0
    )
    report = capsys.readouterr().out
    assert f"focal length 4000 px: the right camera of {tmp_path / 'rig.yaml'}" in report
    assert "assuming" not in report
    wrist = [r for r in _rows(report, "wrist") if re.match(r"^\s+(9\d|10\d)\.\d\s+2[34]\d\.\d\s", r)]
    assert len(wrist) == 1 and " rejected: too small" in wrist[0], wrist  # the 12 px white ball at (100, 240)
    # ... and the blue book, too large for a marker through a 60 degree lens, is marker-sized through this one
    assert re.search(r"^\s+440\.0\s+90\.0\s+6561 .* accepted \(the largest", "\n".join(_rows(report, "thumb")), re.M)
    assert "markers with a candidate: thumb; none for: wrist, index, middle, ring, little" in report
    assert out.is_file() and not room.with_name("room_candidates.png").exists()


def test_check_mistakes_are_one_line_errors_with_exit_2(room, shots, tmp_path, capsys):
    from handpin.vision.stereo import StereoRig

    (shot0, _), _ = shots
    K = [[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]]
    StereoRig((320, 240), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.1, 0, 0]).save(tmp_path / "small.yaml")
    cases = [
        (["--check", str(room), "--image", shot0], "--check looks at one image .* --image is for building"),
        (["--check", str(room), "--out", str(tmp_path / "lut.npz")], "--out is for building a new table"),
        (
            ["--image", shot0, "--points", points(MARKER_NAMES), "--colors", "lut.npz", "--out", "x.npz"],
            "--colors is for --check IMAGE",
        ),
        (["--check", str(tmp_path / "nope.png")], "image .*nope.png does not exist"),
        (
            ["--check", str(room), "--calib", str(tmp_path / "small.yaml")],
            r"room.png is 640x480 px but .*small.yaml was calibrated at 320x240",
        ),
        (["--check", str(room), "--working-range", "1.5", "0.25"], "working_range must be"),
        (["--check", str(room), "--out-image", str(tmp_path / "no" / "x.png")], "folder .* does not exist"),
        ([], "give --image PATH .* or --check IMAGE"),
        (["--image", shot0, "--points", points(MARKER_NAMES)], "--out LUT.npz is needed"),
    ]
    for args, message in cases:
        code, err = error_of(["colors", *args], capsys)
        assert code == 2, (args, err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert re.search(message, err), (message, err)
