"""No command replaces an existing file or fills a non-empty folder unless --force is given."""

import os

import pytest

from handpin.cli.calibrate import main as calibrate_main
from handpin.cli.export_urdf import main as export_main
from handpin.exceptions import InputError
from handpin.io.output_paths import check_distinct, check_output_file, check_output_folder, is_regular_target


def test_existing_regular_files_are_refused_and_non_regular_ones_written(tmp_path):
    existing = tmp_path / "poses.jsonl"
    existing.write_text("x")
    with pytest.raises(InputError, match="exists; give --force"):
        check_output_file(existing, "--out")
    check_output_file(existing, "--out", force=True)
    check_output_file(tmp_path / "new.jsonl", "--out")
    for special in ("-", "/dev/null"):
        check_output_file(special, "--out")
        assert not is_regular_target(special)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    check_output_file(fifo, "--out")
    with pytest.raises(InputError, match="is a folder"):
        check_output_file(tmp_path, "--out", force=True)


def test_folders_must_be_new_or_empty_unless_forced(tmp_path):
    check_output_folder(tmp_path / "new", "--record")
    check_output_folder(tmp_path, "--record")  # empty
    (tmp_path / "frame_000000.png").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        check_output_folder(tmp_path, "--debug-images")
    check_output_folder(tmp_path, "--debug-images", force=True)
    with pytest.raises(InputError, match="not a folder"):
        check_output_folder(tmp_path / "frame_000000.png", "--record", force=True)


def test_two_options_naming_one_file_are_refused(tmp_path):
    with pytest.raises(InputError, match="also given"):
        check_distinct([("--out", tmp_path / "a.jsonl"), ("--out", tmp_path / "." / "a.jsonl")])
    check_distinct([("--out", "/dev/null"), ("--out", "/dev/null"), ("--out", "-")])
    with pytest.raises(InputError, match="standard output takes one"):
        check_distinct([("--out", "-"), ("--out", "-")])


def test_export_urdf_refuses_an_existing_file_unless_forced(tmp_path, capsys):
    out = tmp_path / "hand.urdf"
    out.write_text("mine")
    assert export_main(["-o", str(out)]) == 2
    assert capsys.readouterr().err.strip().endswith(f"-o {out} exists; give --force to overwrite it, or another name")
    assert out.read_text() == "mine"
    assert export_main(["-o", str(out), "--force"]) == 0 and out.read_text().startswith("<?xml")


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["stereo", "--left", "l/*.png", "--right", "r/*.png", "--board", "9x6", "--square", "0.025"], "rig.yaml"),
        (["hand", "--from-keypoints", "kp.npy"], "my_hand.yaml"),
        (["colors", "--image", "a.png", "--points", "red:1,2"], "lut.npz"),
    ],
    ids=["stereo", "hand", "colors"],
)
def test_calibrate_refuses_an_existing_out_before_doing_anything(argv, name, tmp_path, capsys):
    out = tmp_path / name
    out.write_text("mine")
    assert calibrate_main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"--out {out} exists; give --force to overwrite it, or another name") and "\n" not in err
    assert out.read_text() == "mine"
