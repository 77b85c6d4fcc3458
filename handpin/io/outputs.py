"""Every file output by the extension of its path: ``.jsonl``, ``.csv`` (:mod:`~handpin.io.sinks`), ``.bvh``, ``.mcap``.

``track.py --out`` and ``convert.py`` open their outputs here; ``-`` (standard output) and a
non-regular file without a known extension (``/dev/null``) are JSONL. ``.mcap``
(:class:`~handpin.io.mcap_sink.McapSink`) also reads the tracked hand and its registration
at every frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from handpin.exceptions import InputError
from handpin.io.output_paths import is_regular_target
from handpin.io.sinks import CsvSink, JsonlSink, Sink
from handpin.types import PathLike

if TYPE_CHECKING:
    from handpin.io.mcap_sink import TrackedHand

OUTPUT_EXTENSIONS = (".jsonl", ".csv", ".bvh", ".mcap")


def output_format(path: PathLike) -> str:
    """The format of an output path, one of :data:`OUTPUT_EXTENSIONS`, or an InputError naming the valid ones."""
    suffix = Path(str(path)).suffix.lower()
    if suffix in OUTPUT_EXTENSIONS:
        return suffix
    if not is_regular_target(path):
        return ".jsonl"
    valid = ", ".join(OUTPUT_EXTENSIONS)
    raise InputError(f"output file {path} has extension {suffix or '(none)'!r}; valid extensions are {valid}")


def open_output(path: PathLike, fps: float | None = None, tracked: TrackedHand | None = None) -> Sink:
    """The sink of ``path``'s format; ``fps``: the BVH's frame rate (default: the header's); ``tracked``: for .mcap.

    ``tracked`` is the tracker (anything with ``hand`` and ``registration``), which an
    ``.mcap`` output reads at every frame; without it (``convert.py``) the file's header and
    registration records say the hand and registration.
    """
    kind = output_format(path)
    if kind == ".mcap":
        from handpin.io.mcap_sink import McapSink  # the optional extra handpin[ros], imported when asked for

        return McapSink(path, tracked)
    if kind == ".bvh":
        from handpin.io.bvh import BvhSink

        return BvhSink(path, fps=fps)
    if kind == ".csv":
        return CsvSink(path)
    return JsonlSink(path)
