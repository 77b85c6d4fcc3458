"""Annotated images of what the marker detector saw: candidates, rejections and the centroids chosen.

For ``track.py --debug-images`` and ``calibrate.py colors --check``. Every
candidate blob of a marker colour is drawn in that marker's display colour:
accepted ones as a thin circle of the blob's size, rejected ones as a grey box
with the marker's name and the reason; the centroid the tracker used for each
marker as a thick ring with the marker's name. Nothing here runs unless asked
for: drawing is far slower than detecting.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np

from handpin.model import MARKER_NAMES

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image
    from handpin.vision.candidate import CameraCandidates, Candidate

# BGR display colour per marker (MARKER_NAMES order), the default marker colours of DESIGN.md.
MARKER_BGR: tuple[tuple[int, int, int], ...] = (
    (255, 255, 255),  # wrist, white
    (255, 80, 0),  # thumb, blue
    (0, 0, 255),  # index, red
    (0, 200, 0),  # middle, green
    (255, 255, 0),  # ring, cyan
    (0, 255, 255),  # little, yellow
)
REJECTED_BGR = (200, 200, 200)
INK = (0, 0, 0)  # outline under every mark and label, so it reads on any background
FONT = cv2.FONT_HERSHEY_SIMPLEX
SMALL, LARGE = 0.4, 0.5  # font scales
CHOSEN_RADIUS = 9  # [px] ring around a chosen centroid with no candidate under it (a predicted marker)
PANEL_LINE = 16  # [px] height of one text line in the header and footer panels


def _text(
    image: Image, text: str, org: tuple[int, int], color: tuple[int, int, int], scale: float = SMALL, thickness: int = 1
) -> None:
    """``text`` at ``org`` (bottom-left) [px], outlined in :data:`INK`."""
    cv2.putText(image, text, org, FONT, scale, INK, thickness + 1 if scale < LARGE else thickness + 2, cv2.LINE_AA)
    cv2.putText(image, text, org, FONT, scale, color, thickness, cv2.LINE_AA)


def _circle(image: Image, center: tuple[int, int], radius: int, color: tuple[int, int, int], thickness: int) -> None:
    """An outlined circle."""
    cv2.circle(image, center, radius, INK, thickness + 2, cv2.LINE_AA)
    cv2.circle(image, center, radius, color, thickness, cv2.LINE_AA)


def _point(uv: Sequence[float]) -> tuple[int, int]:
    return int(round(float(uv[0]))), int(round(float(uv[1])))


def _radius(candidate: Candidate) -> int:
    """The radius of a disc of the candidate's area [px], at least 3."""
    return max(3, int(round(math.sqrt(candidate.area / math.pi))))


def draw_candidates(
    image: Image,
    candidates: CameraCandidates | None,
    chosen_uv: FloatArray | None,
    *,
    names: Sequence[str] = MARKER_NAMES,
) -> Image:
    """A copy of ``image`` (BGR) with every candidate drawn and each marker's chosen centroid ringed.

    Args:
        image: the camera's (H, W, 3) uint8 BGR image.
        candidates: that camera's candidates (None: only the chosen centroids are drawn).
        chosen_uv: (6, 2) centroids used per marker [px], NaN rows = none; None = none chosen.
        names: the marker names, in marker order.
    """
    out = np.ascontiguousarray(image).copy()
    chosen = np.full((len(names), 2), np.nan) if chosen_uv is None else np.asarray(chosen_uv, dtype=np.float64)
    ring = [CHOSEN_RADIUS] * len(names)
    if candidates is not None:
        for candidate in candidates.rejected:
            x, y, w, h = candidate.box
            cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), REJECTED_BGR, 1)
            cv2.drawMarker(out, _point(candidate.uv), MARKER_BGR[candidate.marker], cv2.MARKER_TILTED_CROSS, 5, 1)
            _text(out, f"{names[candidate.marker]}: {candidate.reason}", (x, max(y - 3, 10)), REJECTED_BGR)
        for k, accepted in enumerate(candidates.accepted):
            for candidate in accepted:
                radius = _radius(candidate)
                if np.all(np.isfinite(chosen[k])) and math.dist(candidate.uv, chosen[k]) < 1.5:
                    ring[k] = radius + 4
                    continue
                _circle(out, _point(candidate.uv), radius, MARKER_BGR[k], 1)
                _text(out, f"{names[k]}?", (int(candidate.uv[0]) + radius + 2, int(candidate.uv[1]) + 4), MARKER_BGR[k])
    for k, uv in enumerate(chosen):
        if not np.all(np.isfinite(uv)):
            continue
        center = _point(uv)
        _circle(out, center, ring[k], MARKER_BGR[k], 2)
        cv2.drawMarker(out, center, MARKER_BGR[k], cv2.MARKER_CROSS, 6, 1)
        _text(out, names[k], (center[0] + ring[k] + 3, center[1] + 5), MARKER_BGR[k], LARGE)
    return out


def _panel(width: int, lines: Sequence[tuple[str, tuple[int, int, int]]]) -> Image:
    """A black strip of ``width`` px holding one text line per entry."""
    panel = np.zeros((PANEL_LINE * len(lines) + 6, width, 3), np.uint8)
    for i, (text, color) in enumerate(lines):
        cv2.putText(panel, text, (6, PANEL_LINE * (i + 1)), FONT, LARGE, color, 1, cv2.LINE_AA)
    return panel


def draw_stereo(
    left: Image,
    right: Image,
    candidates: tuple[CameraCandidates, CameraCandidates] | None,
    uv_left: FloatArray | None,
    uv_right: FloatArray | None,
    *,
    reasons: Sequence[str | None] | None = None,
    names: Sequence[str] = MARKER_NAMES,
    title: str = "",
) -> Image:
    """Both cameras' :func:`draw_candidates` side by side, a title above and per marker what happened below.

    Args:
        left: the left camera's (H, W, 3) uint8 BGR image.
        right: the right camera's image, of the same size.
        candidates: (left, right) candidates, or None.
        uv_left: (6, 2) centroids the tracker used in the left image [px], NaN rows = none.
        uv_right: the same for the right image.
        reasons: per marker why it was not assigned (None = assigned), from the stereo assignment.
        names: the marker names, in marker order.
        title: the header line (frame number, time ...).
    """
    pair = (None, None) if candidates is None else candidates
    images = [
        draw_candidates(image, cands, uv, names=names)
        for image, cands, uv in ((left, pair[0], uv_left), (right, pair[1], uv_right))
    ]
    for image, label in zip(images, ("left", "right"), strict=True):
        _text(image, label, (8, image.shape[0] - 10), (255, 255, 255), LARGE)
    both = np.hstack(images)
    status: list[tuple[str, tuple[int, int, int]]] = []
    for k, name in enumerate(names):
        found = [
            side for side, uv in (("L", uv_left), ("R", uv_right)) if uv is not None and np.all(np.isfinite(uv[k]))
        ]
        reason = None if reasons is None else reasons[k]
        text = f"{name}: " + (
            reason
            if reason is not None
            else "assigned"
            if len(found) == 2
            else f"seen {found[0]} only"
            if found
            else "missing"
        )
        if candidates is not None:
            counts = [
                f"{side} {len(c.accepted[k])} (+{sum(r.marker == k for r in c.rejected)} rejected)"
                for side, c in zip(("L", "R"), candidates, strict=True)
            ]
            text = f"{text:<40s} candidates {', '.join(counts)}"
        status.append((text, MARKER_BGR[k]))
    footer = _panel(both.shape[1], status)
    header = _panel(both.shape[1], [(title, (255, 255, 255))])
    return np.vstack([header, both, footer])
