"""Whether a command may write where it was told: no existing file or folder is replaced unless asked.

Every command that writes a file (``--out``, ``--save-registration``, ``calibrate.py ... --out``,
``export_urdf.py -o``) checks its target before it starts: an existing regular file is refused
unless ``--force`` is given, so a run that fails early cannot truncate an earlier result. ``-``
(standard output), ``/dev/null`` and other non-regular files (a FIFO, a terminal) are written as
asked. A folder that receives many files (``--record``, ``--debug-images``) must be new or empty
unless ``--force`` is given.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from handpin.exceptions import InputError
from handpin.types import PathLike

STDOUT = "-"


def is_regular_target(path: PathLike) -> bool:
    """True if writing ``path`` makes or replaces a regular file (False for ``-``, devices, FIFOs)."""
    if str(path) == STDOUT:
        return False
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return True  # a new file
    except OSError:
        return True  # cannot tell: open() will say
    return stat.S_ISREG(mode) or stat.S_ISDIR(mode)


def check_output_file(path: PathLike, option: str, force: bool = False) -> None:
    """InputError unless ``path`` may be written: new, ``-``, non-regular, or existing with ``force``.

    Args:
        path: the file the command will write.
        option: the option that named it (for the message), e.g. ``"--out"``.
        force: an existing regular file may be replaced.
    """
    text = str(path)
    if text == STDOUT:
        return
    target = Path(text)
    if target.is_dir():
        raise InputError(f"{option} {text} is a folder; give a file name")
    if target.is_file() and not force:
        raise InputError(f"{option} {text} exists; give --force to overwrite it, or another name")


def check_output_folder(path: PathLike, option: str, force: bool = False) -> None:
    """InputError unless ``path`` is a new or empty folder (any folder with ``force``); not created here."""
    target = Path(path)
    if not target.exists():
        return
    if not target.is_dir():
        raise InputError(f"cannot write {option} {path}: it exists and is not a folder")
    if not force and any(target.iterdir()):
        raise InputError(f"{option} {path} is not empty; give --force to write into it, or a new folder")


def check_distinct(paths: list[tuple[str, PathLike]]) -> None:
    """InputError if two options name the same regular file (the second would replace the first), or ``-`` twice."""
    seen: dict[str, str] = {}
    for option, path in paths:
        if path is not None and str(path) == STDOUT:
            if STDOUT in seen:
                raise InputError(f"{option} - is also given as {seen[STDOUT]}; standard output takes one output")
            seen[STDOUT] = f"{option} -"
        if path is None or str(path) == STDOUT or not is_regular_target(path):
            continue
        key = os.path.abspath(str(path))
        if key in seen:
            raise InputError(f"{option} {path} is also given as {seen[key]}; give each output its own file")
        seen[key] = f"{option} {path}"
