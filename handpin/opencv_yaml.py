"""Small, strict reader and writer of OpenCV FileStorage YAML files.

The stereo rig and the registration are stored as OpenCV FileStorage YAML
(``!!opencv-matrix`` nodes for arrays), so that any OpenCV program can read
them. OpenCV's own API turns a missing node into an empty value and a wrong
node type into an assertion; :class:`YamlReader` turns each of those into a
one-line :class:`~handpin.exceptions.CalibrationError` naming the file, the
node and what was expected. Doubles are written with 17 significant digits,
so a save/load round trip is exact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import cv2
import numpy as np

from handpin.exceptions import CalibrationError
from handpin.types import FloatArray, PathLike

_ERRORS = (cv2.error, SystemError)  # a parse error surfaces as SystemError from the binding


class YamlReader:
    """Typed access to the top-level nodes of one FileStorage YAML file."""

    def __init__(self, path: PathLike, what: str):
        """Open ``path``; ``what`` names the content in errors (e.g. "stereo rig")."""
        self.path = Path(path)
        if not self.path.is_file():
            raise CalibrationError(f"{self.path}: no such {what} file")
        try:
            self._fs = cv2.FileStorage(str(self.path), cv2.FILE_STORAGE_READ)
            is_map = self._fs.isOpened() and self._fs.root().isMap()
        except _ERRORS as exc:
            raise CalibrationError(
                f"{self.path}: not a readable OpenCV YAML {what} file ({_first_line(exc)})"
            ) from None
        if not is_map:
            raise CalibrationError(f"{self.path}: not an OpenCV YAML {what} file (expected a map of named nodes)")

    def __enter__(self) -> YamlReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._fs.release()

    def has(self, name: str) -> bool:
        """True if the top-level node ``name`` exists."""
        return not self._fs.getNode(name).empty()

    def _node(self, name: str, expected: str) -> cv2.FileNode:
        """The top-level node ``name``, or a CalibrationError saying it is missing."""
        node = self._fs.getNode(name)
        if node.empty():
            raise CalibrationError(f"{self.path}: node '{name}' is missing (expected {expected})")
        return node

    def matrix(self, name: str, shapes: tuple[tuple[int, int], ...], expected: str) -> FloatArray:
        """The ``!!opencv-matrix`` node ``name`` as float64, its shape one of ``shapes``."""
        node = self._node(name, expected)
        raw = None
        if node.isMap():
            try:
                raw = node.mat()
            except _ERRORS:
                raw = None
        if raw is None:
            raise CalibrationError(f"{self.path}: node '{name}' is not an opencv-matrix (expected {expected})")
        value = np.asarray(raw, dtype=np.float64)
        if value.ndim == 1:  # OpenCV may hand back an N x 1 matrix as a 1-D array
            value = value.reshape(-1, 1)
        if value.shape not in shapes:
            rows, cols = value.shape
            raise CalibrationError(f"{self.path}: node '{name}' is {rows}x{cols} (expected {expected})")
        if not np.all(np.isfinite(value)):
            raise CalibrationError(f"{self.path}: node '{name}' has non-finite entries (expected {expected})")
        return value

    def real(self, name: str, expected: str) -> float:
        """The number node ``name`` as a finite float."""
        node = self._node(name, expected)
        if not (node.isReal() or node.isInt()):
            raise CalibrationError(f"{self.path}: node '{name}' is not a number (expected {expected})")
        value = float(node.real())
        if not np.isfinite(value):
            raise CalibrationError(f"{self.path}: node '{name}' is {value} (expected {expected})")
        return value

    def integer(self, name: str, expected: str) -> int:
        """The integer node ``name``."""
        node = self._node(name, expected)
        if not node.isInt():
            raise CalibrationError(f"{self.path}: node '{name}' is not an integer (expected {expected})")
        return int(node.real())

    def string(self, name: str, expected: str) -> str:
        """The string node ``name``."""
        node = self._node(name, expected)
        if not node.isString():
            raise CalibrationError(f"{self.path}: node '{name}' is not a string (expected {expected})")
        return node.string()


def write_yaml(path: PathLike, nodes: Mapping[str, object], what: str) -> None:
    """Write ``nodes`` (name -> int, float, str or 2-D float64 array) to ``path``.

    A 1-D array is written as a column (N x 1) matrix, as OpenCV does.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise CalibrationError(f"{path}: cannot write the {what} file, folder {path.parent} does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        opened = fs.isOpened()
    except _ERRORS as exc:
        raise CalibrationError(f"{path}: cannot write the {what} file ({_first_line(exc)})") from None
    if not opened:
        raise CalibrationError(f"{path}: cannot write the {what} file")
    try:
        for name, value in nodes.items():
            if isinstance(value, np.ndarray):
                array = np.asarray(value, dtype=np.float64)
                fs.write(name, array.reshape(-1, 1) if array.ndim == 1 else array)
            elif isinstance(value, (bool, np.bool_)):
                raise TypeError(f"node {name!r}: booleans are not stored, got {value!r}")
            elif isinstance(value, (int, np.integer)):
                fs.write(name, int(value))
            elif isinstance(value, (float, np.floating)):
                fs.write(name, float(value))
            elif isinstance(value, str):
                fs.write(name, value)
            else:
                raise TypeError(f"node {name!r}: cannot store a {type(value).__name__}")
    finally:
        fs.release()


def _first_line(exc: BaseException) -> str:
    """The informative part of an OpenCV error, on one line."""
    cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ else exc
    text = " ".join(str(cause).split())
    marker = "error: "
    return text.split(marker, 1)[-1] if marker in text else text
