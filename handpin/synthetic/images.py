"""2-D synthetic images for tests, benchmarks and the synthetic renderer.

Images are OpenCV's ``(H, W, 3) uint8`` BGR; sizes are ``(width, height)``
[px]; pixel centres are at integer coordinates (OpenCV's convention), so a
disc drawn at ``(x, y)`` has its pixel centroid at ``(x, y)``. Everything
random takes a ``numpy.random.Generator``, so scenes are reproducible.

Colours: :data:`MARKER_BGR` are paints the default colour table labels as
their marker under shading down to ~45 % brightness; :data:`DECOY_BGR` are
colours *near* them (neighbouring hues, pastel, grey, dark) that it leaves
unlabelled, for realistic clutter.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence, Tuple, Union

import cv2
import numpy as np

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, Image

BGR = Tuple[int, int, int]
"""An 8-bit colour, OpenCV's order (blue, green, red)."""
Pixel = Union[Sequence[float], "FloatArray"]
"""A point (x, y) in an image [px], sub-pixel."""
__all__ = [
    "photo_background",
    "sample_photo",
    "MARKER_BGR",
    "DECOY_BGR",
    "SKIN_BGR",
    "hsv_to_bgr",
    "gradient_background",
    "cluttered_background",
    "draw_sphere",
    "draw_capsule",
    "draw_hand",
    "add_sensor_noise",
]


def hsv_to_bgr(hue_deg: float, sat: float, val: float) -> BGR:
    """One HSV colour (hue [deg], saturation and value in [0, 1]) as an 8-bit BGR tuple."""
    hsv = np.array([[[hue_deg % 360.0, sat, val]]], np.float32)
    b, g, r = (int(round(c)) for c in np.clip(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0] * 255.0, 0, 255))
    return b, g, r


# MARKER_NAMES order: wrist white, thumb blue, index red, middle green, ring cyan, little yellow.
MARKER_BGR = (
    (245, 245, 245),
    hsv_to_bgr(232, 0.80, 0.85),
    hsv_to_bgr(357, 0.85, 0.85),
    hsv_to_bgr(125, 0.75, 0.70),
    hsv_to_bgr(183, 0.80, 0.85),
    hsv_to_bgr(55, 0.85, 0.90),
)
DECOY_BGR = tuple(
    hsv_to_bgr(h, s, v)
    for h, s, v in (
        (28, 0.80, 0.90),  # orange, between red and yellow
        (77, 0.75, 0.80),  # lime, between yellow and green
        (159, 0.70, 0.60),  # teal, between green and cyan
        (204, 0.70, 0.85),  # azure, between cyan and blue
        (290, 0.60, 0.60),  # purple, between blue and red
        (230, 0.25, 0.90),  # pastel blue
        (350, 0.30, 0.95),  # pink
        (120, 0.25, 0.80),  # pale green
        (55, 0.25, 0.95),  # cream
        (0, 0.05, 0.62),  # light grey (not bright enough for white)
        (35, 0.25, 0.90),  # beige
        (0, 0.80, 0.17),  # dark red (too dark for red)
    )
)
SKIN_BGR = hsv_to_bgr(22, 0.42, 0.85)


def _check_size(size: Sequence[int]) -> tuple[int, int]:
    width, height = (int(v) for v in size)
    if width < 1 or height < 1:
        raise InputError(f"size must be (width, height) >= 1 px, got {size}")
    return width, height


def gradient_background(rng: np.random.Generator, size: Sequence[int] = (640, 480)) -> Image:
    """A smooth linear gradient between two muted colours: a wall or a table.

    Saturation <= 0.25 and value 0.2-0.65, so the default colour table leaves it unlabelled.
    """
    width, height = _check_size(size)
    c0, c1 = (
        np.array(hsv_to_bgr(rng.uniform(0, 360), rng.uniform(0.0, 0.25), rng.uniform(0.2, 0.65)), np.float32)
        for _ in range(2)
    )
    angle = rng.uniform(0, np.pi)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    t = (xs * np.cos(angle) + ys * np.sin(angle)).astype(np.float32)
    t = (t - t.min()) / max(float(t.max() - t.min()), 1.0)
    image = c0.astype(np.float32) + t[..., None] * (c1 - c0).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


def cluttered_background(rng: np.random.Generator, size: Sequence[int] = (640, 480), n_patches: int = 30) -> Image:
    """A gradient with soft texture, clutter in near-marker colours, and a slow illumination falloff.

    The clutter is ``n_patches`` rectangles, ellipses and bars in :data:`DECOY_BGR` and skin colours.
    """
    width, height = _check_size(size)
    image = gradient_background(rng, size).astype(np.float32)
    grid = (max(height // 24, 2), max(width // 24, 2))
    shade = rng.normal(0.0, 10.0, grid + (1,)) + rng.normal(0.0, 3.0, grid + (3,))  # mostly brightness
    image += cv2.resize(shade.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)
    image = np.clip(image, 0, 255).astype(np.uint8)
    palette = DECOY_BGR + (SKIN_BGR,)
    for _ in range(n_patches):
        color = palette[int(rng.integers(len(palette)))]
        cx, cy = int(rng.integers(width)), int(rng.integers(height))
        a, b = (int(v) for v in rng.integers(8, max(min(width, height) // 6, 9), 2))
        kind = int(rng.integers(3))
        if kind == 0:
            cv2.rectangle(image, (cx - a, cy - b), (cx + a, cy + b), color, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.ellipse(image, (cx, cy), (a, b), float(rng.uniform(0, 180)), 0, 360, color, -1, cv2.LINE_AA)
        else:
            end = (cx + int(rng.integers(-3 * a, 3 * a + 1)), cy + int(rng.integers(-3 * b, 3 * b + 1)))
            cv2.line(image, (cx, cy), end, color, max(a // 3, 2), cv2.LINE_AA)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    lx, ly = rng.uniform(0, width), rng.uniform(0, height)
    falloff = 1.0 - 0.25 * np.hypot(xs - lx, ys - ly) / np.hypot(width, height)
    return np.clip(image * falloff[..., None], 0, 255).astype(np.uint8)


def sample_photo(name: str) -> Image:
    """One of scikit-image's sample photographs (``skimage.data.<name>``, e.g. ``"coffee"``) as (h, w, 3) BGR.

    scikit-image is a test extra, imported here only: ImportError without it.
    """
    from skimage import data

    return np.ascontiguousarray(getattr(data, name)()[..., ::-1])  # RGB -> BGR


def photo_background(photo: Image, size: Sequence[int] = (640, 480), shift_px: int = 0) -> Image:
    """A (H, W, 3) BGR backdrop from a photograph: scaled to cover ``size`` (W, H), cut at its middle.

    ``shift_px`` moves the cut sideways (the second camera of a pair sees the backdrop shifted by its
    disparity). ``photo``: (h, w, 3) uint8 BGR, any size.
    """
    width, height = _check_size(size)
    if not (isinstance(photo, np.ndarray) and photo.ndim == 3 and photo.shape[2] == 3 and photo.dtype == np.uint8):
        raise InputError(
            f"a backdrop photo must be an (h, w, 3) uint8 BGR image, got {getattr(photo, 'shape', photo)!r}"
        )
    margin = abs(int(shift_px))
    scale = max((width + 2 * margin) / photo.shape[1], height / photo.shape[0])
    big = cv2.resize(
        photo, (math.ceil(photo.shape[1] * scale), math.ceil(photo.shape[0] * scale)), interpolation=cv2.INTER_AREA
    )
    x0 = (big.shape[1] - width) // 2 + int(shift_px)
    y0 = (big.shape[0] - height) // 2
    return np.ascontiguousarray(big[y0 : y0 + height, x0 : x0 + width])


def draw_sphere(
    image: Image,
    center_px: Pixel,
    radius_px: float,
    bgr: Sequence[float],
    *,
    light_dir: Sequence[float] = (0.0, 0.0, 1.0),
    ambient: float = 0.45,
    antialias: bool = True,
) -> Image:
    """Draw a Lambert-shaded sphere (a round marker) into ``image``, in place; returns it.

    center_px: (x, y) [px], sub-pixel; radius_px [px]; bgr: paint colour (0..255).
    light_dir: toward the light, in image axes (x right, y down, z toward the
    viewer); the default frontal light shades symmetrically, so the pixel
    centroid stays at ``center_px``. ambient: brightness of the unlit rim, 0..1.
    antialias: blend the rim pixels by their covered fraction.
    """
    height, width = image.shape[:2]
    cx, cy = float(center_px[0]), float(center_px[1])
    r = float(radius_px)
    if r <= 0:
        return image
    x0, y0 = max(int(np.floor(cx - r - 1)), 0), max(int(np.floor(cy - r - 1)), 0)
    x1, y1 = min(int(np.ceil(cx + r + 2)), width), min(int(np.ceil(cy + r + 2)), height)
    if x0 >= x1 or y0 >= y1:
        return image
    ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    dx, dy = (xs - cx) / r, (ys - cy) / r
    d = np.hypot(dx, dy)
    coverage = np.clip(r * (1.0 - d) + 0.5, 0.0, 1.0) if antialias else (d <= 1.0).astype(np.float32)
    light = np.asarray(light_dir, np.float32)
    light = light / np.linalg.norm(light)
    scale = np.where(d > 1.0, 1.0 / np.maximum(d, 1e-6), 1.0)  # rim pixels: normal at the rim
    nx, ny = dx * scale, dy * scale
    nz = np.sqrt(np.clip(1.0 - nx**2 - ny**2, 0.0, 1.0))
    shade = ambient + (1.0 - ambient) * np.clip(nx * light[0] + ny * light[1] + nz * light[2], 0.0, 1.0)
    color = shade[..., None] * np.asarray(bgr, np.float32)
    patch = image[y0:y1, x0:x1].astype(np.float32)
    a = coverage[..., None]
    image[y0:y1, x0:x1] = np.clip(a * color + (1.0 - a) * patch + 0.5, 0, 255).astype(np.uint8)
    return image


def draw_capsule(image: Image, p0: Pixel, p1: Pixel, radius_px: float, bgr: Sequence[float]) -> Image:
    """A flat, antialiased capsule (a finger segment) from ``p0`` to ``p1`` [px], in place."""
    a = (int(round(p0[0])), int(round(p0[1])))
    b = (int(round(p1[0])), int(round(p1[1])))
    cv2.line(image, a, b, tuple(int(c) for c in bgr), max(int(round(2 * radius_px)), 1), cv2.LINE_AA)
    return image


def draw_hand(
    image: Image,
    wrist_px: ArrayLike,
    tips_px: ArrayLike,
    *,
    finger_radius_px: float = 7.0,
    bgr: Sequence[float] = SKIN_BGR,
) -> Image:
    """A flat skin-coloured 2-D hand, in place: a palm and a capsule from it to each tip.

    wrist_px: (2,) [px]; tips_px: (5, 2) [px], thumb first. The palm is the ellipse
    between the wrist and the mean of the finger bases (halfway to the tips).
    """
    wrist = np.asarray(wrist_px, float)
    tips = np.asarray(tips_px, float).reshape(5, 2)
    bases = wrist + 0.5 * (tips - wrist)
    center = 0.5 * (wrist + bases.mean(axis=0))
    length = max(float(np.linalg.norm(bases.mean(axis=0) - wrist)), 1.0)
    width = max(float(np.linalg.norm(bases[1] - bases[4])), length * 0.6)
    angle = float(np.degrees(np.arctan2(*(bases.mean(axis=0) - wrist)[::-1])))
    cv2.ellipse(
        image,
        (int(round(center[0])), int(round(center[1]))),
        (int(round(0.6 * length)), int(round(0.55 * width))),
        angle,
        0,
        360,
        tuple(int(c) for c in bgr),
        -1,
        cv2.LINE_AA,
    )
    for base, tip in zip(bases, tips, strict=True):
        draw_capsule(image, base, tip, finger_radius_px, bgr)
    return image


def add_sensor_noise(image: Image, rng: np.random.Generator, sigma: float) -> Image:
    """A copy of ``image`` with independent Gaussian noise of ``sigma`` [8-bit levels] per channel."""
    noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(image.astype(np.float32) + noise + 0.5, 0, 255).astype(np.uint8)
