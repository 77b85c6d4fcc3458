"""Chessboard stereo calibration on boards rendered through a known rig, and its CLI."""

import re

import cv2
import numpy as np
import pytest
from helpers_stereo import make_rig, random_board_poses, render_pairs, rotation_angle_deg

from handpin.cli.calibrate_stereo import main
from handpin.exceptions import CalibrationError, InputError
from handpin.vision.calibration import Chessboard, calibrate_stereo, find_corners
from handpin.vision.stereo import StereoRig

BOARD = Chessboard(9, 6, 0.025)


@pytest.fixture(scope="module")
def truth():
    return make_rig(distortion=False)


@pytest.fixture(scope="module")
def pairs(truth):
    return render_pairs(truth, BOARD, 16, seed=0)


@pytest.fixture(scope="module")
def calibrated(pairs):
    return calibrate_stereo(pairs, BOARD)


def test_rendered_corners_are_found_where_the_camera_projects_them(truth, pairs):
    rvec, tvec = random_board_poses(truth, BOARD, 1, seed=0)[0]
    expected, _ = cv2.projectPoints(BOARD.object_points().astype(np.float64), rvec, tvec, truth.K1, truth.D1)
    found = find_corners(pairs[0][0], BOARD)
    assert np.abs(found.reshape(-1, 2) - expected.reshape(-1, 2)).max() < 0.15  # px


def test_calibration_recovers_the_known_rig(truth, calibrated):
    rig, report = calibrated
    for K_est, K_true in ((rig.K1, truth.K1), (rig.K2, truth.K2)):
        assert np.abs(np.diag(K_est)[:2] / np.diag(K_true)[:2] - 1).max() < 0.01  # focal lengths within 1 %
        assert np.abs(K_est[:2, 2] - K_true[:2, 2]).max() < 3.0  # principal point, px
    assert rig.baseline == pytest.approx(truth.baseline, rel=0.01)
    assert rotation_angle_deg(rig.R, truth.R) < 0.2
    assert rig.image_size == (640, 480)
    assert len(report.used) == 16 and report.rejected == []
    assert report.rms_left < 0.3 and report.rms_right < 0.3 and report.rms_stereo < 0.3  # px
    assert report.baseline == rig.baseline
    assert "stereo" in report.summary() and "baseline: 120" in report.summary()


def test_a_pair_without_the_board_or_with_a_flipped_camera_is_rejected_with_a_reason(pairs):
    blank = np.full_like(pairs[0][0], 150)
    upside_down = (pairs[1][0], cv2.rotate(pairs[1][1], cv2.ROTATE_180))
    used = [pairs[0], (blank, pairs[2][1]), upside_down] + pairs[3:8]
    labels = [f"p{i}" for i in range(len(used))]
    _, report = calibrate_stereo(used, BOARD, labels=labels)
    reasons = dict(report.rejected)
    assert set(reasons) == {"p1", "p2"}
    assert reasons["p1"] == "no 9x6 board found in the left image"
    assert "camera pose disagrees" in reasons["p2"]
    assert report.used == ["p0", "p3", "p4", "p5", "p6", "p7"]


def test_no_board_in_any_pair_is_a_clear_error():
    blank = np.full((480, 640), 150, np.uint8)
    with pytest.raises(CalibrationError, match=r"9x6 chessboard was usable in 0 of 4 image pairs; at least 3"):
        calibrate_stereo([(blank, blank)] * 4, BOARD)


def test_too_few_usable_pairs_is_an_error(pairs):
    with pytest.raises(CalibrationError, match="usable in 2 of 2 image pairs"):
        calibrate_stereo(pairs[:2], BOARD)


def test_images_of_different_sizes_are_an_error(pairs):
    small = cv2.resize(pairs[1][1], (320, 240))
    with pytest.raises(CalibrationError, match="pair 1: right image is 320x240 but earlier images are 640x480"):
        calibrate_stereo([pairs[0], (pairs[1][0], small)], BOARD)


def test_board_specs_are_parsed_and_checked():
    assert Chessboard.parse("9x6", 0.025) == Chessboard(9, 6, 0.025)
    assert Chessboard.parse(" 7X5 ", 0.03).pattern_size == (7, 5)
    for bad in ("9", "9x", "9x6x2", "nine by six", "-9x6"):
        with pytest.raises(InputError, match="board must be COLSxROWS inner corners, e.g. 9x6"):
            Chessboard.parse(bad, 0.025)
    with pytest.raises(InputError, match="at least 2x2 inner corners, got 1x6"):
        Chessboard.parse("1x6", 0.025)
    with pytest.raises(InputError, match="positive size in metres"):
        Chessboard(9, 6, 0.0)
    corners = BOARD.object_points()
    assert corners.shape == (54, 1, 3) and corners.dtype == np.float32
    assert np.allclose(corners[[0, 1, 9, 53], 0], [[0, 0, 0], [0.025, 0, 0], [0, 0.025, 0], [0.2, 0.125, 0]])


# ---------------------------------------------------------------- command line
@pytest.fixture(scope="module")
def board_files(pairs, tmp_path_factory):
    root = tmp_path_factory.mktemp("boards")
    for side in ("l", "r"):
        (root / side).mkdir()
    for i, (left, right) in enumerate(pairs[:6]):
        cv2.imwrite(str(root / "l" / f"{i:02d}.png"), left)
        cv2.imwrite(str(root / "r" / f"{i:02d}.png"), right)
    return root


def test_cli_calibrates_image_files_and_writes_a_loadable_rig(board_files, truth, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    code = main(
        [
            "--left",
            str(board_files / "l" / "*.png"),
            "--right",
            str(board_files / "r" / "*.png"),
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "pairs used: 6, rejected: 0" in printed and "RMS reprojection error" in printed
    assert StereoRig.load(out).baseline == pytest.approx(truth.baseline, rel=0.02)


def test_cli_prints_focal_lengths_and_baseline_and_no_warning_for_a_plausible_rig(board_files, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    assert (
        main(
            [
                "--left",
                str(board_files / "l" / "*.png"),
                "--right",
                str(board_files / "r" / "*.png"),
                "--board",
                "9x6",
                "--square",
                "0.025",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    focal = re.search(r"focal length: left ([\d.]+) x ([\d.]+) px, right ([\d.]+) x ([\d.]+) px", captured.out)
    assert focal, captured.out
    assert [float(v) for v in focal.groups()] == pytest.approx([600, 598, 612, 609], rel=0.01)
    assert re.search(r"baseline: 1[12]\d\.\d mm", captured.out)
    assert "warning" not in captured.err


@pytest.mark.parametrize(("square", "hint"), [("25", "give --square 0.025"), ("2.5", "give --square 0.025")])
def test_cli_refuses_a_square_in_millimetres_or_centimetres(board_files, tmp_path, capsys, square, hint):
    """A 1000 x too large square would write a rig with a 120 m baseline: refused before any work, one line."""
    out = tmp_path / "rig.yaml"
    argv = ["--left", str(board_files / "l" / "*.png"), "--right", str(board_files / "r" / "*.png")]
    assert main([*argv, "--board", "9x6", "--square", square, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("calibrate.py stereo: error: --square ")
    assert "--square is in metres" in err[0] and hint in err[0]
    assert not out.exists()


def test_swapped_image_sets_put_the_right_camera_at_negative_x(pairs, truth):
    """OpenCV's T (left-camera origin in the right camera's frame) has T[0] < 0 for a right camera at +x."""
    assert truth.T[0] < 0 and (-truth.R.T @ truth.T)[0] > 0  # the rendering rig: right camera at +x
    swapped, _ = calibrate_stereo([(right, left) for left, right in pairs[:8]], BOARD)
    assert swapped.T[0] > 0 and (-swapped.R.T @ swapped.T)[0] < 0
    assert swapped.baseline == pytest.approx(truth.baseline, rel=0.02)


def test_cli_reports_swapped_image_sets_with_the_fix(board_files, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    assert (
        main(
            [
                "--left",
                str(board_files / "r" / "*.png"),
                "--right",
                str(board_files / "l" / "*.png"),
                "--board",
                "9x6",
                "--square",
                "0.025",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    warnings = capsys.readouterr().err.strip().splitlines()
    assert len(warnings) == 1, warnings
    assert re.search(
        r"right camera sits 1[12]\d mm to the left of the left camera .*look swapped; "
        r"swap --left and --right and calibrate again",
        warnings[0],
    )
    assert out.is_file()  # still written: it works with the cameras in this order


def test_cli_accepts_file_lists_expanded_by_the_shell(board_files, tmp_path):
    left = sorted(str(p) for p in (board_files / "l").glob("*.png"))
    right = sorted(str(p) for p in (board_files / "r").glob("*.png"))
    out = tmp_path / "rig.yaml"
    assert main(["--left", *left, "--right", *right, "--board", "9x6", "--square", "0.025", "--out", str(out)]) == 0
    assert out.is_file()


def test_cli_captures_live_pairs_from_video_sources(pairs, tmp_path, capsys):
    videos = []
    for side, index in (("left", 0), ("right", 1)):
        path = tmp_path / f"{side}.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480), False)
        for pair in pairs[:5]:
            writer.write(pair[index])
        writer.release()
        videos.append(str(path))
    out = tmp_path / "rig.yaml"
    code = main(
        [
            "--cams",
            *videos,
            "--pairs",
            "4",
            "--interval",
            "0.001",
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert "captured pair 4/4" in capsys.readouterr().out
    assert StereoRig.load(out).image_size == (640, 480)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--left", "{d}/nothing/*.png", "--right", "{r}"], "--left '.*nothing/\\*.png' matches no files"),
        (["--left", "{l}", "--right", "{d}/r/00.png"], "--left matches 6 files but --right matches 1"),
        (["--left", "{l}", "--right", "{r}", "--board", "9by6"], "argument --board: board must be COLSxROWS"),
        (["--left", "{l}", "--right", "{r}", "--square", "-0.025"], "argument --square: expected a positive number"),
        (["--left", "{l}", "--right", "{r}", "--square", "0"], "argument --square: expected a positive number"),
        (["--left", "{l}", "--right", "{r}", "--board", "8x6"], "8x6 chessboard was usable in 0 of 6 image pairs"),
        (["--left", "{l}"], "give --left and --right image globs, or --cams"),
        (["--left", "{l}", "--right", "{r}", "--out", "{d}/no/such/dir/rig.yaml"], "folder .* does not exist"),
    ],
)
def test_cli_usage_errors_exit_2_with_one_line(board_files, capsys, args, message):
    fill = {"d": str(board_files), "l": str(board_files / "l" / "*.png"), "r": str(board_files / "r" / "*.png")}
    argv = [a.format(**fill) for a in args]
    for option, default in (("--board", "9x6"), ("--square", "0.025"), ("--out", str(board_files / "x.yaml"))):
        if option not in argv:
            argv += [option, default]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("calibrate.py stereo: error: ")
    assert re.search(message, lines[0]), lines[0]


def test_cli_reports_a_video_file_that_does_not_open(tmp_path, capsys):
    code = main(
        [
            "--cams",
            str(tmp_path / "no_left.avi"),
            str(tmp_path / "no_right.avi"),
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            str(tmp_path / "rig.yaml"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("no_left.avi (missing, not a video, or a codec this OpenCV build lacks)")


def test_the_calibrate_script_dispatches_to_stereo(board_files, tmp_path):
    pytest.importorskip("handpin.cli.calibrate_colors", reason="the colors subcommand is not written yet")
    from handpin.cli.calibrate import main as calibrate_main

    out = tmp_path / "rig.yaml"
    assert (
        calibrate_main(
            [
                "stereo",
                "--left",
                str(board_files / "l" / "*.png"),
                "--right",
                str(board_files / "r" / "*.png"),
                "--board",
                "9x6",
                "--square",
                "0.025",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert out.is_file()
