"""The labels of :class:`~handpin.vision.chroma.ChromaModel`'s current regions, as one 64^3 colour table.

:class:`ChromaTable` holds what ``cv2.calcBackProject`` reads (a 3-D histogram of labels over 4-level
colour cells), each marker's colour box and the white's candidate cells. The chromatic labels are built
for the current hue offsets (:meth:`~ChromaTable.build_hues`), the white's cells for the current tint
(:meth:`~ChromaTable.build_white`), and a new white threshold relabels only the cells between the old
and the new one (:meth:`~ChromaTable.set_white`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

from handpin.vision.chroma_regions import BINS, CELL, CLIPPED, ChromaRegion, WhiteRegion, candidate_cells, cell_boxes

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image

__all__ = ["ChromaTable"]


class ChromaTable:
    """The labels, boxes and white cells of a set of regions at given hue offsets, tint and white threshold.

    Args:
        regions: the chromatic markers' regions, ``MARKER_NAMES[1:]`` order.
        white: the white marker's region.
    """

    def __init__(self, regions: tuple[ChromaRegion, ...], white: WhiteRegion) -> None:
        self.regions, self.white = regions, white
        # the cells each region may ever label (its floors met, its hue within the leash), once
        widest = max(white.sat_max, white.sat_max_balanced, white.sat_max_learnt)
        self._hue_cells, self._white_bgr = candidate_cells(regions, widest, white.floor)
        self.threshold = -1.0  # [8-bit] the white's current brightness threshold (-1: none yet)
        self._table: Image | None = None

    def build_hues(self, hue_offset: FloatArray) -> None:
        """The chromatic labels of the regions moved by ``hue_offset`` [deg] per marker; no white cell yet."""
        labels = np.zeros(BINS**3, np.uint8)
        self._white_cells = np.zeros(0, np.intp)
        best = np.full(BINS**3, np.inf, np.float32)
        labelled = []
        for k, (region, (idx, rel)) in enumerate(zip(self.regions, self._hue_cells, strict=True), start=1):
            d = np.abs(rel - np.float32(hue_offset[k])) * np.float32(1.0 / region.half_width)
            inside = (d <= 1.0) & (d < best[idx])
            cells = idx[inside]
            labels[cells] = k + 1
            best[cells] = d[inside]
            labelled.append(cells)
        self._white_free = labels[self._white_bgr[0]] == 0  # the white's candidates no chromatic marker took
        self._hist = labels.astype(np.float32).reshape(BINS, BINS, BINS)
        # a cell labelled in an overlap may have lost it to a nearer marker later: keep only its own
        own = [cells[labels[cells] == k + 2] for k, cells in enumerate(labelled)]
        self._boxes = cell_boxes([np.zeros(0, np.intp), *own])

    def build_white(self, tint: FloatArray, sat_max: float, threshold: float) -> None:
        """The white's candidate cells for ``tint`` and ``sat_max`` (the chromatic labels kept), its box, labelled."""
        idx, b, g, r = self._white_bgr
        bt, rt = b * np.float32(1.0 / tint[0]), r * np.float32(1.0 / tint[1])
        mxt = np.maximum(np.maximum(bt, g), rt)
        mnt = np.minimum(np.minimum(bt, g), rt)
        keep = np.float32(1.0 - sat_max)
        neutral = mnt >= keep * mxt
        # a colour with a clipped channel is as neutral as the camera shows it, whatever the balance
        mx = np.maximum(np.maximum(b, g), r)
        neutral |= (mx >= np.float32(CLIPPED)) & (np.minimum(np.minimum(b, g), r) >= keep * mx)
        white = self._white_free & neutral
        self._hist.reshape(-1)[self._white_cells] = 0.0  # the last build's white cells: none is chromatic
        self._white_cells = idx[white]
        self._white_mean = ((bt + g + rt) * np.float32(1.0 / 3.0))[white]
        floor = self._white_mean >= 255.0 * self.white.floor - CELL
        self._boxes[0] = cell_boxes([self._white_cells[floor]])[0]
        self._table = None
        self.set_white(threshold, force=True)

    def set_white(self, threshold: float, force: bool = False) -> None:
        """Label as white the candidate cells whose tint-corrected mean reaches ``threshold`` [8-bit]."""
        threshold = 2.0 * round(threshold / 2.0)  # coarser than that changes no cell of 4 levels much
        if threshold == self.threshold and not force:
            return
        flat = self._hist.reshape(-1)
        if force:
            flat[self._white_cells] = np.where(self._white_mean >= threshold, 1.0, 0.0)
            self._mat = cv2.Mat(self._hist, wrap_channels=False)  # a 3-D histogram, not an image of N channels
        else:  # only the cells whose mean lies between the old and the new threshold change (in place)
            lo, hi = sorted((self.threshold, threshold))
            flips = self._white_cells[(self._white_mean >= lo) & (self._white_mean < hi)]
            flat[flips] = 1.0 if threshold < self.threshold else 0.0
        self.threshold = threshold
        self._table = None

    def label_unchecked(self, image: Image) -> Image:
        """(H, W) uint8 labels of a (H, W, 3) uint8 BGR image or a window of one (not checked)."""
        # a uint8 image gives uint8 labels; the stub says any numeric Mat
        return cv2.calcBackProject([image], [0, 1, 2], self._mat, [0, 256, 0, 256, 0, 256], 1)  # type: ignore[return-value]

    def cell_labels(self) -> Image:
        """(64, 64, 64) uint8 labels of the 4-level colour cells, indexed [r, g, b] (a fresh array)."""
        return np.ascontiguousarray(self._hist.astype(np.uint8).transpose(2, 1, 0))

    @property
    def boxes(self) -> npt.NDArray[np.uint8]:
        """(6, 2, 3) uint8: per marker the lowest and highest BGR of every colour it may be labelled (read-only)."""
        boxes = self._boxes.view()
        boxes.flags.writeable = False
        return boxes

    @property
    def full(self) -> Image:
        """The labels as ColorLUT's full (256, 256, 256) ``table[r, g, b]`` (built on demand)."""
        if self._table is None:
            coarse = self._hist.astype(np.uint8).transpose(2, 1, 0)
            self._table = np.repeat(np.repeat(np.repeat(coarse, CELL, 0), CELL, 1), CELL, 2)
        return self._table
