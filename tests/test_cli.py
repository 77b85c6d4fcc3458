"""The command lines: entry points, and exit codes (0 done, 1 runtime failure, 2 user mistake)."""

import importlib
from pathlib import Path

import pytest

from handpin.cli import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_USAGE, run
from handpin.exceptions import (
    BrowserError,
    CalibrationError,
    CaptureError,
    HandpinError,
    InputError,
    ModelError,
    ViewerError,
)

ROOT = Path(__file__).resolve().parent.parent
# handpin.cli.<name>.main
MAINS = ("track", "calibrate", "export_urdf", "view_model", "view", "render_scene", "convert", "plot")


def _entry_points() -> dict:
    tomllib = pytest.importorskip("tomllib", reason="tomllib comes with Python 3.11")
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def test_every_entry_point_is_a_main_whose_help_exits_0(capsys):
    scripts = _entry_points()
    assert set(scripts) == {"handpin-" + name.replace("_", "-") for name in MAINS}
    for name, target in scripts.items():
        module_name, _, attribute = target.partition(":")
        assert attribute == "main", name
        main = getattr(importlib.import_module(module_name), attribute)
        assert callable(main), name
        with pytest.raises(SystemExit) as exc:
            main(["--help"])
        assert exc.value.code == 0, name
        assert "usage:" in capsys.readouterr().out, name
        # scripts/<name>.py is the same command, a thin wrapper over the same main
        wrapper = ROOT / "scripts" / f"{module_name.rsplit('.', 1)[1]}.py"
        assert f"from {module_name} import main" in wrapper.read_text(), name


@pytest.mark.parametrize(
    "error, code",
    [
        (CaptureError("camera 1 stopped delivering frames"), EXIT_ERROR),
        (ViewerError("the viewer could not start"), EXIT_ERROR),
        (BrowserError("no Chromium found"), EXIT_ERROR),
        (InputError("--side must be right or left"), EXIT_USAGE),
        (ModelError("hand_length must be positive"), EXIT_USAGE),
        (CalibrationError("rig.yaml has no node K1"), EXIT_USAGE),
        (HandpinError("something else"), EXIT_USAGE),
        (KeyboardInterrupt(), EXIT_INTERRUPTED),
    ],
)
def test_run_maps_each_error_class_to_its_exit_code_and_one_line(error, code, capsys):
    def body() -> int:
        raise error

    assert run("tool.py", body) == code
    err = capsys.readouterr().err
    assert err.startswith("tool.py: ") and err.count("\n") == 1 and "Traceback" not in err


def _viewer_that_cannot_start(monkeypatch):
    from handpin.viz.viewer import HandViewer

    def start(self, timeout=None):
        raise ViewerError("the viewer could not start: no meshcat server came up")

    monkeypatch.setattr(HandViewer, "start", start)


@pytest.mark.parametrize("name, argv", [("track", ["--demo", "--max-frames", "1"]), ("view_model", ["--seconds", "1"])])
def test_a_viewer_that_cannot_start_exits_1(name, argv, monkeypatch, capsys):
    _viewer_that_cannot_start(monkeypatch)
    main = importlib.import_module(f"handpin.cli.{name}").main
    assert main(argv) == EXIT_ERROR
    err = capsys.readouterr().err.strip()
    assert "the viewer could not start" in err and len(err.splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("name", MAINS)
def test_a_bad_argument_exits_2_with_one_line(name, capsys):
    main = importlib.import_module(f"handpin.cli.{name}").main
    with pytest.raises(SystemExit) as exc:
        main(["--no-such-option"])
    assert exc.value.code == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ": error: " in err[0]
