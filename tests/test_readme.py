"""The README quotes only options the commands have."""

import re
from importlib import import_module
from pathlib import Path

from handpin.cli import ArgumentParser

ROOT = Path(__file__).resolve().parent.parent


def _parsers():
    from benchmarks import SUBCOMMANDS as BENCHMARKS
    from handpin.cli import export_urdf, plot, render_scene, track, view, view_model
    from handpin.cli.calibrate import SUBCOMMANDS as CALIBRATE

    parsers = [track.build_parser(), export_urdf.build_parser(), view_model.build_parser(), render_scene.build_parser()]
    parsers += [plot.build_parser(), view.build_parser()]
    for module_path, _ in [*CALIBRATE.values(), *BENCHMARKS.values()]:
        parser = ArgumentParser(prog=module_path)
        import_module(module_path).add_arguments(parser)
        parsers.append(parser)
    return parsers


def test_every_option_the_readme_quotes_is_an_option_of_a_command():
    known = {option for parser in _parsers() for action in parser._actions for option in action.option_strings}
    quoted = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", (ROOT / "README.md").read_text()))
    assert quoted - known == set()
    assert {"--cams", "--keep-viewer", "--sample", "--square", "--after-frames"} <= quoted  # the test reads them


def _make_dry_run(target, tmp_path):
    import shutil
    import subprocess

    import pytest

    if shutil.which("make") is None:
        pytest.skip("no make")
    done = subprocess.run(
        ["make", "--no-print-directory", "-n", "-B", target, f"VENV={tmp_path / 'venv'}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.splitlines()


def test_make_demo_installs_only_what_the_demo_needs_and_keeps_the_viewer(tmp_path):
    demo = _make_dry_run("demo", tmp_path)
    installs = [line for line in demo if "pip install" in line and "--upgrade pip" not in line]
    assert installs and all(line.endswith("-e .") for line in installs)  # no test or lint extras
    assert demo[-1].endswith("scripts/track.py --demo --keep-viewer")
    # lint: mypy checks the code that imports the tests' optional packages, so it installs them too
    for target, extras_wanted in (
        ("test", {".", "'.[test]'"}),
        ("test-fast", {".", "'.[test]'"}),
        ("lint", {".", "'.[test]'", "'.[lint]'"}),
    ):
        lines = _make_dry_run(target, tmp_path)
        extras = {line.rsplit(" ", 1)[1] for line in lines if "pip install" in line and "--upgrade pip" not in line}
        assert extras == extras_wanted, target
