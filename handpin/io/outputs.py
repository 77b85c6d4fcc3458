"""Output files chosen by their extension: the text sinks of :mod:`~handpin.io.sinks`, and those that read the hand.

:func:`open_output` is what ``--out`` calls: ``.jsonl`` and ``.csv`` go to
:func:`~handpin.io.sinks.sink_for_path`; ``.mcap`` (:class:`~handpin.io.mcap_sink.McapSink`)
also reads the tracked hand and its registration at every frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from handpin.io.sinks import Sink, sink_for_path

if TYPE_CHECKING:
    from handpin.io.mcap_sink import TrackedHand
    from handpin.types import PathLike


def open_output(path: PathLike, tracked: TrackedHand | None = None, flush_every: int = 1) -> Sink:
    """The sink of ``path``'s extension; ``tracked`` (the tracker: ``hand``, ``registration``) for ``.mcap``."""
    if Path(path).suffix.lower() == ".mcap":
        if tracked is None:
            raise TypeError("an .mcap output reads the tracked hand: give open_output(path, tracked)")
        from handpin.io.mcap_sink import McapSink  # the optional extra handpin[ros], imported when asked for

        return McapSink(path, tracked)
    return sink_for_path(path, flush_every)
