"""``scripts/render_scene.py``: the synthetic scene's render cost and what it shows, through main(argv)."""

import pytest

from handpin.cli.render_scene import main


def test_render_scene_reports_the_cost_and_writes_the_sequence(tmp_path, capsys):
    assert main(["--seconds", "7", "--fps", "5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("35 frames (7 s at 5 Hz), seed 0\n")
    assert "ms per stereo pair" in out and "in sight of a camera: wrist" in out
    for name in ("left.avi", "right.avi", "timestamps.csv", "truth.npz", "rig.yaml"):
        assert (tmp_path / name).is_file(), name


def test_render_scene_refuses_a_sequence_too_short_for_the_demo(capsys):
    assert main(["--seconds", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("render_scene.py: error: ") and err.count("\n") == 1


def test_the_sample_is_not_written_over_a_folder_with_files(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["--sample", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("render_scene.py: error: --sample ") and "new or empty folder" in err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.slow
def test_the_sample_recording_is_tracked_as_the_readme_says(tmp_path, capsys):
    from handpin.cli.track import main as track
    from handpin.io.sinks import read_jsonl

    sample = tmp_path / "sample"
    assert main(["--sample", str(sample)]) == 0
    printed = capsys.readouterr().out
    assert (
        f"track.py --cams {sample} " in printed
        and f"calibrate.py hand --cams {sample} --start 1 --seconds 10" in printed
    )
    out = tmp_path / "poses.jsonl"
    assert track(["--cams", str(sample), "--no-viz", "--out", str(out)]) == 0
    records = [r for r in read_jsonl(out) if "type" not in r]  # the frames: header and registration lines aside
    assert len(records) == 330 and sum(r["registered"] for r in records) > 250
