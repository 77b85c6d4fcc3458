"""A search window around a prediction, grown until no blob that may be the marker touches its edge."""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from handpin.vision.background import Region
    from handpin.vision.candidate import Candidate

__all__ = ["MAX_GROWTH", "grow_window"]

MAX_GROWTH = 6  # window enlargements before the colour is searched for in the whole frame

Blobs = Callable[[int, int, int, int], tuple[list["Candidate"], list["Candidate"]]]


def grow_window(
    rect: Region, size: tuple[int, int], blobs: Blobs, max_area: int, margin: int
) -> tuple[list[Candidate], list[Candidate], Region] | None:
    """(accepted, rejected, the final window) of the blobs in ``rect``, or None if the window keeps growing.

    Args:
        rect: (x0, y0, x1, y1) [px] the first window (clipped to the image).
        size: (width, height) [px] of the image.
        blobs: the (accepted, rejected) candidates in a window (x0, y0, x1, y1).
        max_area: [px] a blob larger than this where the window cuts it stays too large whole: not grown for.
        margin: [px] how far the window reaches beyond a blob it grows around.
    """
    width, height = size
    x0, y0, x1, y1 = rect
    for _ in range(MAX_GROWTH):
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if x0 >= x1 or y0 >= y1:
            return [], [], (x0, y0, x1, y1)
        ok, bad = blobs(x0, y0, x1, y1)
        clipped = [
            c.box
            for c in ok + bad
            if c.area <= max_area
            and (
                (c.box[0] == x0 and x0 > 0)
                or (c.box[1] == y0 and y0 > 0)
                or (c.box[0] + c.box[2] == x1 and x1 < width)
                or (c.box[1] + c.box[3] == y1 and y1 < height)
            )
        ]
        if not clipped:
            return ok, bad, (x0, y0, x1, y1)
        for bx, by, bw, bh in clipped:  # grow the window around each blob that touches its edge
            grow = margin + max(bw, bh) // 2
            x0, y0 = min(x0, bx - grow), min(y0, by - grow)
            x1, y1 = max(x1, bx + bw + grow), max(y1, by + bh + grow)
    return None
