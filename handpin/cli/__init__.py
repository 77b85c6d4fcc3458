"""Command-line front ends; ``scripts/*.py`` are thin wrappers over these.

Each tool is a module with ``main(argv: Sequence[str] | None = None) -> int`` so
tests call it directly. :func:`run` turns handpin's own errors into a one-line
message on stderr and an exit code (:data:`EXIT_CODES`), never a traceback.
:func:`dispatch` runs a command whose subcommands live in their own modules.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from importlib import import_module
from types import FrameType, ModuleType
from typing import Any, Callable, NoReturn, Sequence

from handpin.exceptions import HandpinError, HandpinRuntimeError, InputError

EXIT_OK = 0
EXIT_ERROR = 1  # a runtime failure: a camera that stops, a viewer or browser that cannot start
EXIT_USAGE = 2  # a user mistake: bad argument, bad file
EXIT_INTERRUPTED = 130  # Ctrl-C, after outputs were flushed
EXIT_TERMINATED = 143  # SIGTERM, after outputs were flushed

# handpin's error classes -> exit code; the first class that matches wins, so subclasses come first.
EXIT_CODES: tuple[tuple[type[HandpinError], int], ...] = (
    (HandpinRuntimeError, EXIT_ERROR),  # CaptureError, ViewerError, BrowserError
    (InputError, EXIT_USAGE),  # ModelError, CalibrationError
    (HandpinError, EXIT_USAGE),  # any other: the message names what to change
)


def command_name(prog: str) -> str:
    """``prog`` as the user typed it: ``handpin-track`` for ``track.py`` when run through the entry point.

    ``scripts/track.py`` and the installed ``handpin-track`` are one program; the name the help
    and the errors use is the one in ``sys.argv[0]`` when it is an entry point (``handpin-*``).
    """
    invoked = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if not invoked.startswith("handpin-"):
        return prog
    _, sep, rest = prog.partition(" ")
    return invoked + sep + rest


def plain(text: str) -> str:
    """Docstring text without its reST markup, for ``--help``: ``x``, `x` and :func:`~a.b.x` become x, ``::`` ``:``."""
    text = re.sub(
        r":[a-z]+:`~?([^`]*?)`", lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text
    )
    text = re.sub(r"``([^`]+)``", r"\1", text)
    text = re.sub(r"`([^`\n]+)`", r"\1", text)  # reST's interpreted text, `track.py --demo`
    return re.sub(r"::$", ":", text, flags=re.M)


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) and exit 2, and whose help is plain text.

    ``prog`` is shown as the user typed the command (:func:`command_name`); the description, epilog and
    option help lose their reST markup (:func:`plain`).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        if isinstance(kwargs.get("prog"), str):
            kwargs["prog"] = command_name(kwargs["prog"])
        super().__init__(*args, **kwargs)

    def format_help(self) -> str:
        """The help text, plain."""
        return plain(super().format_help())

    def format_usage(self) -> str:
        """The usage line, plain."""
        return plain(super().format_usage())

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` on one line and exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


class Terminated(BaseException):
    """SIGTERM arrived; unwinds like Ctrl-C so every output is closed (install :func:`raise_terminated`)."""


def raise_terminated(signum: int, frame: FrameType | None) -> NoReturn:
    """A SIGTERM handler (``signal.signal(signal.SIGTERM, raise_terminated)``): raises :class:`Terminated`."""
    raise Terminated()


def doc_parser(prog: str, doc: str | None) -> ArgumentParser:
    """An :class:`ArgumentParser` for ``prog``: the docstring ``doc``'s first paragraph, then the rest as written."""
    paragraphs = (doc or "").split("\n\n")
    return ArgumentParser(
        prog=prog,
        description=paragraphs[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(paragraphs[1:]),
    )


def add_hand_size_options(p: argparse.ArgumentParser) -> None:
    """``--hand-length`` and ``--side``, defaulting to a ``--shape`` file's values (None when not given)."""
    p.add_argument(
        "--hand-length",
        type=positive_float,
        default=None,
        help="wrist crease to middle fingertip [m] (default 0.20, or the shape's)",
    )
    p.add_argument("--side", choices=("right", "left"), default=None, help="default right, or the shape's")


def exit_code(error: HandpinError) -> int:
    """The exit code of a handpin error: 1 for a runtime failure, 2 for a user mistake."""
    return next(code for cls, code in EXIT_CODES if isinstance(error, cls))


def run(prog: str, body: Callable[[], int]) -> int:
    """Call ``body`` and map handpin errors to a one-line message and an exit code (:data:`EXIT_CODES`)."""
    prog = command_name(prog)
    try:
        return body()
    except HandpinError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def positive_float(text: str) -> float:
    """Argparse type: a finite float > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def int_at_least(minimum: int, what: str = "whole number") -> Callable[[str], int]:
    """Argparse type: an integer >= ``minimum``; ``what`` names it in the error ("whole number of frames")."""

    def parse_int(text: str) -> int:
        value: int | None
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {what} >= {minimum}, got {text!r}")
        return value

    return parse_int


positive_int = int_at_least(1)  # argparse type: a whole number >= 1
seed_int = int_at_least(0, "seed (a whole number)")  # argparse type: a random seed, as numpy takes it


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv`` (default: ``sys.argv[1:]``); usage errors exit 2 via SystemExit."""
    return parser.parse_args(None if argv is None else list(argv))


def dispatch(prog: str, description: str, subcommands: dict[str, tuple[str, str]], argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run the chosen subcommand; ``subcommands``: name -> (module path, one-line help).

    Each subcommand module has ``add_arguments(parser)`` and ``run(args) -> int``. Only the chosen one is
    imported, which keeps ``--help`` fast and one subcommand's heavy imports out of another's way.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=ArgumentParser)
    module: ModuleType | None = None
    for name, (module_path, help_text) in subcommands.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = import_module(module_path)
            module.add_arguments(sub_parser)
    args = parse(parser, argv)
    assert module is not None  # parse() accepted a subcommand: the first argument that is not an option
    return run(f"{prog} {args.command}", lambda: module.run(args))
