"""Bad input is worded the same in every command and exits 2: cameras that do not exist, a negative seed."""

import importlib

import pytest

from handpin.cli import EXIT_USAGE
from handpin.synthetic import virtual_rig

NO_CAMERAS = ["97", "98"]  # no machine has these device indices


@pytest.fixture
def rig_file(tmp_path):
    path = tmp_path / "rig.yaml"
    virtual_rig()[0].save(path)
    return path


def _commands(rig, tmp_path):
    return {
        "track.py": ("handpin.cli.track", ["--cams", *NO_CAMERAS, "--calib", str(rig), "--no-viz"]),
        "calibrate.py stereo": (
            "handpin.cli.calibrate",
            ["stereo", "--cams", *NO_CAMERAS, "--board", "9x6", "--square", "0.025", "--out", str(tmp_path / "r.yaml")],
        ),
        "calibrate.py hand": (
            "handpin.cli.calibrate",
            ["hand", "--cams", *NO_CAMERAS, "--calib", str(rig), "--out", str(tmp_path / "h.yaml")],
        ),
    }


def test_cameras_that_do_not_exist_are_bad_input_worded_the_same_in_every_command(rig_file, tmp_path, capsys):
    said = {}
    for prog, (module, argv) in _commands(rig_file, tmp_path).items():
        assert importlib.import_module(module).main(argv) == EXIT_USAGE, prog
        err = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
        assert len(err) == 1 and err[0].startswith(f"{prog}: error: "), (prog, err)
        said[prog] = err[0].removeprefix(f"{prog}: error: ")
    assert len(set(said.values())) == 1, said
    assert said["track.py"].startswith("camera 97 did not open: no such camera") and "--cams" in said["track.py"]


@pytest.mark.parametrize(
    "module, argv",
    [
        ("handpin.cli.track", ["--demo", "--no-viz", "--seed", "-1"]),
        ("handpin.cli.render_scene", ["--seed", "-3"]),
        ("benchmarks", ["e2e", "--seed", "-1"]),
        ("benchmarks", ["ik", "--seed", "-1"]),
        ("benchmarks", ["vision", "--seed", "-1"]),
        ("benchmarks", ["clutter", "--seed", "-1"]),
        ("benchmarks", ["cameras", "--seed", "-1"]),
        ("benchmarks", ["shape", "--seed", "-1"]),
    ],
)
def test_a_negative_seed_is_a_one_line_error(module, argv, capsys):
    with pytest.raises(SystemExit) as exc:
        importlib.import_module(module).main(argv)
    assert exc.value.code == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "argument --seed: expected a seed (a whole number) >= 0" in err[0], err
