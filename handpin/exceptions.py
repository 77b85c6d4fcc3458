"""Every error handpin raises on purpose, under :class:`HandpinError`, in two families.

- :class:`InputError` (also a ``ValueError``): a user mistake -- an argument,
  array shape, file or option that is not what was expected. The command line
  tools exit with code 2.
- :class:`HandpinRuntimeError` (also a ``RuntimeError``): the input was fine but
  something failed while running -- a camera that stops, a viewer or browser
  that cannot start. The command line tools exit with code 1.

A message says what was wrong and what is valid, in one line, so the command
line tools can print it as it is.
"""


class HandpinError(Exception):
    """Base class of handpin's errors."""


class InputError(HandpinError, ValueError):
    """An argument, array shape, file or option that is not what was expected (a user mistake)."""


class ModelError(InputError):
    """The hand model cannot be built from the given arguments."""


class CalibrationError(InputError):
    """A calibration (stereo rig, colour table, registration) is missing or malformed."""


class HandpinRuntimeError(HandpinError, RuntimeError):
    """Valid input, but something failed while running (a device, a helper process)."""


class CaptureError(HandpinRuntimeError):
    """A camera or video source could not be opened or stopped delivering frames."""


class ViewerError(HandpinRuntimeError):
    """meshcat is missing, its server or the drawing process did not start, or a server stopped answering."""


class BrowserError(HandpinRuntimeError):
    """Chromium is missing, did not start, or the page did not become ready in time."""
