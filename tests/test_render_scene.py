"""``scripts/render_scene.py``: the synthetic scene's render cost and what it shows, through main(argv)."""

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
