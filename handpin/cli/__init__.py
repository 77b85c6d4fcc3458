"""Command-line front ends; ``scripts/*.py`` are thin wrappers over these.

Each tool is a module with ``main(argv: list[str] | None = None) -> int`` so
tests call it directly. :func:`run` turns handpin's own errors (user mistakes)
into a one-line message on stderr and an exit code, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from handpin.exceptions import CaptureError, HandpinError

EXIT_OK = 0
EXIT_ERROR = 1  # a runtime failure: a camera lost mid-run, a solver that cannot start
EXIT_USAGE = 2  # a user mistake: bad argument, bad file
EXIT_INTERRUPTED = 130  # Ctrl-C, after outputs were flushed


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) and exit 2."""

    def error(self, message):  # noqa: D102 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def run(prog: str, body: Callable[[], int]) -> int:
    """Call ``body`` and map handpin errors to a message and an exit code."""
    try:
        return body()
    except CaptureError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except HandpinError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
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
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {what} >= {minimum}, got {text!r}")
        return value

    return parse_int


positive_int = int_at_least(1)  # argparse type: a whole number >= 1


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None):
    """Parse ``argv`` (default: ``sys.argv[1:]``); usage errors exit 2 via SystemExit."""
    return parser.parse_args(None if argv is None else list(argv))
