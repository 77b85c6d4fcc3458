"""The README quotes only options the commands have."""

import re
from importlib import import_module
from pathlib import Path

from handpin.cli import ArgumentParser

ROOT = Path(__file__).resolve().parent.parent


def _parsers():
    from benchmarks import SUBCOMMANDS as BENCHMARKS
    from handpin.cli import export_urdf, render_scene, track, view_model
    from handpin.cli.calibrate import SUBCOMMANDS as CALIBRATE

    parsers = [track.build_parser(), export_urdf.build_parser(), view_model.build_parser(), render_scene.build_parser()]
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
