"""The adaptive colour models learn from the markers the geometry confirmed (``docs/tracking.md``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from handpin.stages.stereo_markers import Sighting
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.colors import Colors

# An adaptive colour model learns from a marker only when the geometry confirms it: its blob was chosen by the
# stereo assignment in that camera, it was triangulated, and the IK fits it within this [m].
ADAPT_MAX_ERROR_M = 0.005


class ColorLearner:
    """Feeds each camera's adaptive colour model the boxes of its confirmed markers, the cameras in turn.

    Args:
        colors: (left, right) the cameras' colour models (fixed ones are left alone).
    """

    def __init__(self, colors: tuple[Colors, Colors]) -> None:
        self.colors = colors

    def learn(
        self, frame: int, images: tuple[Image, Image], sighting: Sighting, triangulated: BoolArray, errors: FloatArray
    ) -> None:
        """Let the camera whose turn ``frame`` is learn from this frame's confirmed markers.

        Confirmed (``ADAPT_MAX_ERROR_M``): the stereo assignment chose the blob in
        that camera, the pair was triangulated, and the IK fits the marker; a
        colour alone never confirms anything. A partly covered marker (its centre
        corrected) is left out: its box holds what covers it too.
        """
        found, chosen = sighting.candidates, sighting.assignment
        if found is None or chosen is None:
            return
        confirmed = triangulated & (errors <= ADAPT_MAX_ERROR_M)  # NaN compares False
        index = (chosen.index_left, chosen.index_right)
        for camera, colors in enumerate(self.colors):
            # the cameras take turns, one a frame: colours drift over seconds, and learning costs about what labelling
            if not colors.adaptive or frame % 2 != camera:
                continue
            covered, candidates = sighting.corrected[camera], found[camera]
            boxes = [
                (k, candidates.accepted[k][i].box)
                for k, i in enumerate(index[camera])
                if i is not None and confirmed[k] and not covered[k]
            ]
            colors.adapt(images[camera], boxes)
