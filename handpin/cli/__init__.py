"""Command-line front ends; ``scripts/*.py`` are thin wrappers over these.

Each tool is a module with ``main(argv: Sequence[str] | None = None) -> int`` so
tests call it directly. :func:`run` turns handpin's own errors into a one-line
message on stderr and an exit code (:data:`EXIT_CODES`), never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, NoReturn, Sequence

from handpin.exceptions import HandpinError, HandpinRuntimeError, InputError

EXIT_OK = 0
EXIT_ERROR = 1  # a runtime failure: a camera that stops, a viewer or browser that cannot start
EXIT_USAGE = 2  # a user mistake: bad argument, bad file
EXIT_INTERRUPTED = 130  # Ctrl-C, after outputs were flushed

# handpin's error classes -> exit code; the first class that matches wins, so subclasses come first.
EXIT_CODES: tuple[tuple[type[HandpinError], int], ...] = (
    (HandpinRuntimeError, EXIT_ERROR),  # CaptureError, ViewerError, BrowserError
    (InputError, EXIT_USAGE),  # ModelError, CalibrationError
    (HandpinError, EXIT_USAGE),  # any other: the message names what to change
)


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) and exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` on one line and exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def exit_code(error: HandpinError) -> int:
    """The exit code of a handpin error: 1 for a runtime failure, 2 for a user mistake."""
    return next(code for cls, code in EXIT_CODES if isinstance(error, cls))


def run(prog: str, body: Callable[[], int]) -> int:
    """Call ``body`` and map handpin errors to a one-line message and an exit code (:data:`EXIT_CODES`)."""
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


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv`` (default: ``sys.argv[1:]``); usage errors exit 2 via SystemExit."""
    return parser.parse_args(None if argv is None else list(argv))
