"""A command whose subcommands live in their own modules, imported on use.

Each subcommand module has ``add_arguments(parser)`` and ``run(args) -> int``.
Only the chosen subcommand's module is imported, which keeps ``--help`` fast and
one subcommand's heavy imports (or its absence) out of another's way.
"""

from __future__ import annotations

import sys
from importlib import import_module
from types import ModuleType
from typing import Sequence

from handpin.cli import ArgumentParser, parse, run


def dispatch(prog: str, description: str, subcommands: dict[str, tuple[str, str]],
             argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run the chosen subcommand; ``subcommands``: name -> (module path, one-line help)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                parser_class=ArgumentParser)
    module: ModuleType | None = None
    for name, (module_path, help_text) in subcommands.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = import_module(module_path)
            module.add_arguments(sub_parser)
    args = parse(parser, argv)
    assert module is not None  # parse() accepted a subcommand: the first argument that is not an option
    return run(f"{prog} {args.command}", lambda: module.run(args))
