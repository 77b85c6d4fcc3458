"""Static background memory of one camera: same-coloured blobs that stay put while the hand moves.

:class:`BackgroundMemory` is fed, after each frame, the candidate blobs of each marker colour the tracker did
not use. A blob that stays at one place (within ``tolerance_px``, with a similar area) for ``learn_frames``
frames in which learning is allowed becomes background: the detector then rejects it before measuring its
shape. A blob being learnt that is missed once where it was searched starts again; a learnt one not seen for
``forget_after`` frames in which its place was searched is forgotten. The reasoning behind the constants is in
``docs/vision.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from handpin.exceptions import InputError
from handpin.vision.blobs import check_count

__all__ = ["AREA_TOLERANCE", "FORGET_AFTER", "LEARN_FRAMES", "TOLERANCE_PX", "BackgroundMemory", "Region"]

# Half a second of learning frames at 30 Hz: a marker on a moving hand leaves 1.5 px long before, clutter
# seen before the hand comes into view is learnt well within a one-second neutral hold.
LEARN_FRAMES = 15
TOLERANCE_PX = 1.5  # [px] how far a static blob's centroid may wander (sensor noise, flicker of its rim)
AREA_TOLERANCE = 0.25  # relative change of area still "the same blob" (rim pixels come and go)
FORGET_AFTER = 10  # [searched frames] unseen before a learnt entry is dropped: a third of a second at 30 Hz

Region = tuple[int, int, int, int]
"""A searched rectangle ``(x0, y0, x1, y1)`` [px], ``x1``/``y1`` exclusive."""


@dataclass
class _Entry:
    """One static blob being learnt (``learnt`` False) or known as background."""

    x: float  # [px] where it was first seen: the anchor, so slow drift does not accumulate
    y: float
    area: float  # [px]
    hits: int = 1  # learning frames in which it was here
    missed: int = 0  # searched frames since it was last seen
    learnt: bool = False
    seen: bool = True  # matched in the current frame


class BackgroundMemory:
    """Learns the static blobs of each marker colour in one camera, and recognises them.

    Per frame: :meth:`is_background` for every blob the detector found, then
    :meth:`update` once per marker with the blobs that were not background.

    Args:
        n_markers: number of marker colours.
        learn_frames: learning frames a blob must stay put to become background.
        tolerance_px: how far [px] from where it was first seen a static blob may be.
        area_tolerance: relative area change of a static blob.
        forget_after: searched frames without a match before a learnt entry is forgotten.
    """

    def __init__(
        self,
        n_markers: int = 6,
        *,
        learn_frames: int = LEARN_FRAMES,
        tolerance_px: float = TOLERANCE_PX,
        area_tolerance: float = AREA_TOLERANCE,
        forget_after: int = FORGET_AFTER,
    ) -> None:
        self.n_markers = check_count("n_markers", n_markers, 1)
        self.learn_frames = check_count("learn_frames", learn_frames, 1)
        self.forget_after = check_count("forget_after", forget_after, 0)
        for what, value in (("tolerance_px", tolerance_px), ("area_tolerance", area_tolerance)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(f"{what} must be a positive number, got {value!r}")
        self.tolerance_px = float(tolerance_px)
        self.area_tolerance = float(area_tolerance)
        self._entries: list[list[_Entry]] = [[] for _ in range(self.n_markers)]

    def reset(self) -> None:
        """Forget everything learnt."""
        self._entries = [[] for _ in range(self.n_markers)]

    def learnt(self, marker: int) -> list[tuple[float, float, float]]:
        """``(x, y, area)`` [px] of the blobs of ``marker`` known as background."""
        return [(e.x, e.y, e.area) for e in self._entries[marker] if e.learnt]

    def pending(self, marker: int) -> list[tuple[float, float, float, int]]:
        """``(x, y, area, hits)`` of the blobs of ``marker`` being learnt."""
        return [(e.x, e.y, e.area, e.hits) for e in self._entries[marker] if not e.learnt]

    def is_background(self, marker: int, x: float, y: float, area: int) -> bool:
        """Whether a blob of ``marker`` at ``(x, y)`` [px] with ``area`` [px] is known background."""
        entry = self._match(marker, x, y, area, learnt=True)
        if entry is None:
            return False
        entry.seen = True
        return True

    def update(
        self,
        marker: int,
        observed: Sequence[tuple[float, float, int]],
        chosen: int | None,
        searched: Sequence[Region],
        learning: bool,
    ) -> None:
        """End of a frame for one marker colour.

        Args:
            marker: 0-based marker index.
            observed: ``(x, y, area)`` of this frame's blobs of the colour that are not background.
            chosen: index in ``observed`` of the blob the tracker used as the marker (never learnt), or None.
            searched: rectangles searched for the colour this frame; only entries inside can be missed.
            learning: blobs may be learnt now (they still age and are forgotten when False).
        """
        entries = self._entries[marker]
        if not entries and (not learning or len(observed) <= (chosen is not None)):
            return  # nothing to learn, nothing to age: the common frame of a clean scene
        for i, (x, y, area) in enumerate(observed):
            entry = self._match(marker, x, y, area, learnt=False)
            if i == chosen:
                if entry is not None:  # a marker is never background, however still it is held
                    entries.remove(entry)
                continue
            if entry is None:
                if learning:
                    entries.append(_Entry(float(x), float(y), float(area)))
                continue
            entry.seen = True
            if learning:
                entry.hits += 1
                entry.learnt = entry.hits >= self.learn_frames
        kept = []
        for entry in entries:
            if entry.seen:
                entry.missed = 0
            elif any(x0 <= entry.x < x1 and y0 <= entry.y < y1 for x0, y0, x1, y1 in searched):
                entry.missed += 1
            entry.seen = False
            if entry.missed <= (self.forget_after if entry.learnt else 0):  # learning needs it every frame
                kept.append(entry)
        self._entries[marker] = kept

    def _match(self, marker: int, x: float, y: float, area: float, *, learnt: bool) -> _Entry | None:
        """The nearest entry of that kind within the tolerances, or None."""
        best, best_d2 = None, self.tolerance_px**2
        for entry in self._entries[marker]:
            if entry.learnt != learnt or abs(area - entry.area) > self.area_tolerance * entry.area:
                continue
            d2 = (x - entry.x) ** 2 + (y - entry.y) ** 2
            if d2 <= best_d2:
                best, best_d2 = entry, d2
        return best
