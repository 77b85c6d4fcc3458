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


HELPS = [
    ("handpin.cli.track", [], "handpin-track"),
    ("handpin.cli.calibrate", [], "handpin-calibrate"),
    ("handpin.cli.calibrate", ["stereo"], "handpin-calibrate"),
    ("handpin.cli.calibrate", ["hand"], "handpin-calibrate"),
    ("handpin.cli.calibrate", ["colors"], "handpin-calibrate"),
    ("handpin.cli.export_urdf", [], "handpin-export-urdf"),
    ("handpin.cli.view_model", [], "handpin-view-model"),
    ("handpin.cli.render_scene", [], "handpin-render-scene"),
]


@pytest.mark.parametrize("module, argv, entry_point", HELPS)
def test_help_is_plain_text_and_names_the_command_as_typed(module, argv, entry_point, monkeypatch, capsys):
    main = importlib.import_module(module).main
    monkeypatch.setattr("sys.argv", [f"/usr/local/bin/{entry_point}"])
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: {' '.join([entry_point, *argv])} ")
    for markup in ("`", ":class:", ":func:", ":data:", ":meth:", ":mod:", ":attr:", "::\n"):
        assert markup not in text, markup
    monkeypatch.setattr("sys.argv", ["scripts/x.py"])  # from a checkout: the script's own name
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    assert ".py" in capsys.readouterr().out.splitlines()[0]


def test_an_error_through_the_entry_point_names_it(monkeypatch, capsys):
    from handpin.cli.track import main

    monkeypatch.setattr("sys.argv", ["/usr/local/bin/handpin-track"])
    with pytest.raises(SystemExit):
        main(["--demo", "--seed", "-1"])
    assert capsys.readouterr().err.startswith("handpin-track: error: argument --seed")
    assert main(["--demo", "--no-viz", "--fast", "--seconds", "8", "--max-frames", "3"]) == 1  # too short
    said = [line for line in capsys.readouterr().err.splitlines() if not line.startswith(("[", "registering", "demo"))]
    assert said and all(line.startswith("handpin-track: ") for line in said), said


class _FakeViewer:
    """Stands in for HandViewer: no server, no drawing process."""

    url = "http://127.0.0.1:7000/static/"
    running = False

    def __init__(self, hand, url=None):
        self.closed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.closed = True

    def start(self):
        return self

    def submit(self, q, targets=None):
        return 0


def test_keep_viewer_holds_the_viewer_after_a_complete_run_until_ctrl_c_then_exits_0(monkeypatch, capsys, tmp_path):
    import handpin.cli.track_run as track_run
    import handpin.viz.viewer
    from handpin.cli.track import main

    monkeypatch.setattr(handpin.viz.viewer, "HandViewer", _FakeViewer)
    waited = []

    def sleep(seconds):
        waited.append(seconds)
        if len(waited) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(track_run.time, "sleep", sleep)
    out = tmp_path / "poses.jsonl"
    argv = ["--demo", "--fast", "--seconds", "8", "--max-frames", "40", "--out", str(out)]
    assert main([*argv, "--keep-viewer"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(waited) == 3  # held open until Ctrl-C
    frames = [line for line in out.read_text().splitlines() if '"type"' not in line]  # header, registration aside
    assert len(frames) == 40  # written and closed before the wait
    held = next(i for i, line in enumerate(err) if "the viewer stays open at http://127.0.0.1:7000/static/" in line)
    assert "Ctrl-C" in err[held] and "run is complete" in err[held]
    assert err[held + 1].endswith("the run was complete, so this is not an interruption (exit 0)")
    waited.clear()
    assert main([*argv[:-1], str(tmp_path / "again.jsonl")]) == 0 and not waited  # without it the run just ends


def test_keep_viewer_without_a_viewer_is_a_one_line_error(capsys):
    from handpin.cli.track import main

    assert main(["--demo", "--no-viz", "--keep-viewer"]) == EXIT_USAGE
    assert "--keep-viewer" in capsys.readouterr().err
