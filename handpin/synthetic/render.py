"""Render the hand model at any q as one camera would see it, with the truth of what is visible.

Every visual primitive of the URDF is projected with OpenCV's distortion model
and filled as a 2-D shape, back to front (the painter's algorithm), so fingers
and palm really cover the markers behind them; a label image of who owns each
pixel gives each marker's ``coverage``. ``cMm`` is the model frame's placement
in the camera frame (OpenCV axes). How the shapes are drawn is in
``docs/synthetic.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError
from handpin.synthetic.images import MARKER_BGR, SKIN_BGR, add_sensor_noise, draw_sphere
from handpin.synthetic.rig import Camera, project_camera_frame
from handpin.synthetic.skin import BOX, BOX_FACES, CYLINDER, SPHERE, SkinGeometry

if TYPE_CHECKING:
    import numpy.typing as npt

    from handpin.model import HandModel
    from handpin.types import ArrayLike, BoolArray, FloatArray, Image, IntArray
    from handpin.vision.stereo import StereoRig

NEAR = 0.02  # [m] primitives with a point nearer than this to the camera plane are not drawn
VISIBLE_COVERAGE = 0.5  # a marker with at least this fraction of its disc in sight is "visible"
_SHIFT = 4  # fixed-point bits of sub-pixel vertex positions for OpenCV drawing
_ONE = 1 << _SHIFT
_SKIN_LABEL = 255
_FIRST_BALL_LABEL = 7  # label of the first extra ball (after nobody 0 and the markers 1..6)
MAX_BALLS = _SKIN_LABEL - _FIRST_BALL_LABEL  # extra balls one render can draw (labels are uint8)


@dataclass(frozen=True)
class Light:
    """The illumination of one frame.

    Attributes:
        direction: from the scene toward the light, model frame (normalised on use).
        gain: overall brightness factor of the whole image (background too).
        ambient: brightness of skin facing away from the light, 0..1.
        marker_ambient: brightness of a marker's rim, 0..1. Markers are shaded
            symmetrically about their centre (lit from the camera side), so the
            pixel centroid of a marker stays on its true projection.
    """

    direction: tuple[float, float, float] = (0.3, 0.25, 1.0)
    gain: float = 1.0
    ambient: float = 0.4
    marker_ambient: float = 0.7

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.linalg.norm(d) > 0:
            raise InputError(f"Light.direction must be a non-zero 3-vector, got {self.direction!r}")
        if not 0.0 < self.gain <= 4.0:
            raise InputError(f"Light.gain must be a brightness factor in (0, 4], got {self.gain!r}")
        for name in ("ambient", "marker_ambient"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"Light.{name} must be in [0, 1], got {getattr(self, name)!r}")


@dataclass(frozen=True, eq=False)
class Balls:
    """Coloured balls drawn with the hand, in one depth order with it (clutter at hand depth).

    Attributes:
        centers: (n, 3) ball centres [m, model frame].
        radii: (n,) [m].
        colors: n BGR paints; balls are shaded like the markers.
    """

    centers: FloatArray
    radii: FloatArray
    colors: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers, dtype=float).reshape(-1, 3)
        radii = np.asarray(self.radii, dtype=float).ravel()
        if len(radii) != len(centers) or len(self.colors) != len(centers) or not np.all(radii > 0):
            raise InputError(
                f"Balls needs as many positive radii [m] and colours as centres, got {len(centers)} "
                f"centres, {len(radii)} radii, {len(self.colors)} colours"
            )
        if len(centers) > MAX_BALLS:
            raise InputError(f"at most {MAX_BALLS} extra balls per render, got {len(centers)}")
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "radii", radii)


@dataclass(frozen=True, eq=False)
class BallView:
    """Where the extra balls of a render are in its image.

    Attributes:
        uv: (n, 2) projected centres [px, distorted]; NaN if behind the camera.
        radius_px: (n,) apparent radii [px].
        coverage: (n,) fraction of each ball's disc in the image and not hidden by nearer skin or balls.
    """

    uv: FloatArray
    radius_px: FloatArray
    coverage: FloatArray


@dataclass(frozen=True, eq=False)
class View:
    """One rendered image and the truth about its markers (``MARKER_NAMES`` order).

    Attributes:
        image: (H, W, 3) uint8 BGR.
        uv: (6, 2) true marker centres [px, distorted]; NaN if behind the camera.
        coverage: (6,) fraction of each marker's disc in the image and not
            hidden by nearer skin (or nearer balls), 0..1.
        visible: (6,) ``coverage >= VISIBLE_COVERAGE``.
        radius_px: (6,) apparent marker radii [px].
        labels: (H, W) uint8, who owns each pixel: 0 nobody (the background),
            k + 1 marker k, 7 + j extra ball j, 255 skin.
        balls: where the extra balls are (None if none were drawn).
    """

    image: Image
    uv: FloatArray
    coverage: FloatArray
    visible: BoolArray
    radius_px: FloatArray | None = None
    labels: Image | None = None
    balls: BallView | None = None


def _radius_px(focal_px: float, radius_m: float | FloatArray, distance_m: FloatArray) -> FloatArray:
    """Apparent radius [px] of spheres of ``radius_m`` whose centres are ``distance_m`` from the camera."""
    return focal_px * radius_m / np.sqrt(np.maximum(distance_m**2 - np.square(radius_m), 1e-12))


def _project_balls(
    balls: Balls | None, camera: Camera, focal_px: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The extra balls seen by ``camera``; all four empty without balls.

    Returns:
        (B, 3) centres [m, camera frame], (B, 2) projections [px], (B,) distances [m], (B,) apparent radii [px].
    """
    if balls is None:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    b_pc = balls.centers @ camera.cMm.rotation.T + camera.cMm.translation
    b_uv = project_camera_frame(b_pc, camera.K, camera.D)
    b_dist = np.linalg.norm(b_pc, axis=1)
    return b_pc, b_uv, b_dist, _radius_px(focal_px, balls.radii, b_dist)


class HandRenderer:
    """Draws a hand (its skin and six markers) into camera images.

    Build one per hand (the primitive tables are made once) and call
    :meth:`render` or :meth:`render_stereo` per pose. ``ring``: points per
    cylinder end circle; ``draw_skin=False`` draws the markers alone (nothing
    hides them), e.g. to check their centres or to sample their colours.
    """

    def __init__(self, hand: HandModel, ring: int = 12, draw_skin: bool = True) -> None:
        self.hand = hand
        self.draw_skin = bool(draw_skin)
        self.skin = SkinGeometry(hand, ring=ring)
        prims = self.skin.primitives
        self._center_rows = np.array([p.start for p in prims])
        self._radii = np.array([p.radius for p in prims])
        self._kinds = [p.kind for p in prims]
        cyl = [i for i, p in enumerate(prims) if p.kind == CYLINDER]
        self._cyl = np.array(cyl, dtype=int)
        self._rows = [np.arange(p.start + (3 if p.kind == CYLINDER else 1), p.start + p.count) for p in prims]
        self._marker_colors = [tuple(float(c) for c in bgr) for bgr in MARKER_BGR]
        self._skin = np.array(SKIN_BGR, dtype=float)

    def render(
        self,
        q: ArrayLike,
        camera: Camera,
        background: Image | None = None,
        light: Light = Light(),
        balls: Balls | None = None,
    ) -> View:
        """The hand at ``q`` seen by ``camera`` over ``background`` (default: mid grey), with any extra ``balls``."""
        return self._draw(self.skin.points(q), camera, background, light, balls)

    def render_stereo(
        self,
        q: ArrayLike,
        cameras: Sequence[Camera],
        backgrounds: Sequence[Image | None] = (None, None),
        light: Light = Light(),
        balls: Balls | None = None,
    ) -> tuple[View, View]:
        """The hand at ``q`` in both cameras of a pair (forward kinematics once)."""
        points = self.skin.points(q)
        (left, right), (bg_left, bg_right) = cameras, backgrounds
        return self._draw(points, left, bg_left, light, balls), self._draw(points, right, bg_right, light, balls)

    # -- drawing -----------------------------------------------------------------

    def _draw(
        self, points_m: FloatArray, camera: Camera, background: Image | None, light: Light, balls: Balls | None = None
    ) -> View:
        w, h = camera.image_size
        image = self._canvas(background, (w, h))
        labels = np.zeros((h, w), np.uint8)  # who owns each pixel: 0 nobody, k + 1 marker k, 7 + j ball j, 255 skin
        R = camera.cMm.rotation
        pc = points_m @ R.T + camera.cMm.translation  # [m, camera frame]
        uv = project_camera_frame(pc, camera.K, camera.D)
        fixed = np.round(np.nan_to_num(uv, nan=-1e6).clip(-1e6, 1e6) * _ONE).astype(np.int32)
        light_c = R @ (np.asarray(light.direction, float) / np.linalg.norm(light.direction))
        f = float(camera.K[0, 0])

        dist = np.linalg.norm(pc[self._center_rows], axis=1)
        colors = self._shade(self._normals(pc, dist) @ light_c, light.ambient).tolist()
        radius_px = _radius_px(f, self._radii, dist)
        in_front = [
            bool(pc[rows, 2].min() > NEAR) if len(rows) else bool(pc[c, 2] > NEAR)
            for rows, c in zip(self._rows, self._center_rows, strict=True)
        ]
        m_rows = self.skin.marker_rows
        m_dist = np.linalg.norm(pc[m_rows], axis=1)
        m_radius_px = _radius_px(f, self.hand.marker_offset, m_dist)
        m_drawable = pc[m_rows, 2] > NEAR
        b_pc, b_uv, b_dist, b_radius_px = _project_balls(balls, camera, f)
        b_drawn = np.zeros(len(b_dist))

        n_prims, n_hand = len(dist), len(dist) + len(m_rows)
        drawn = np.zeros(len(m_rows))  # each marker's full disc area [px], 0 if not drawn
        for i in np.argsort(-np.concatenate([dist, m_dist, b_dist]), kind="stable").tolist():  # far to near
            if i >= n_hand:
                j = i - n_hand
                if balls is not None and b_pc[j, 2] > NEAR:
                    b_drawn[j] = self._draw_ball(
                        image,
                        labels,
                        b_uv[j],
                        b_radius_px[j],
                        balls.colors[j],
                        _FIRST_BALL_LABEL + j,
                        light.marker_ambient,
                    )
            elif i >= n_prims:
                k = i - n_prims
                if m_drawable[k]:
                    drawn[k] = self._draw_marker(image, labels, uv[m_rows[k]], m_radius_px[k], k, light)
            elif self.draw_skin and in_front[i]:
                self._draw_primitive(image, labels, i, pc, fixed, float(radius_px[i]), colors[i], light_c, light)
        coverage = self._coverage(labels, uv[m_rows], m_radius_px, drawn)
        ball_view = (
            None
            if balls is None
            else BallView(b_uv, b_radius_px, self._coverage(labels, b_uv, b_radius_px, b_drawn, _FIRST_BALL_LABEL))
        )
        if light.gain != 1.0:
            image = cv2.convertScaleAbs(image, alpha=light.gain)  # type: ignore[assignment]  # uint8 out; stubs: any
        return View(image, uv[m_rows], coverage, coverage >= VISIBLE_COVERAGE, m_radius_px, labels, ball_view)

    def _draw_primitive(
        self,
        image: Image,
        labels: Image,
        i: int,
        pc: FloatArray,
        fixed: npt.NDArray[np.int32],
        radius_px: float,
        color: Sequence[float],
        light_c: FloatArray,
        light: Light,
    ) -> None:
        """Skin primitive ``i`` (a sphere, a cylinder or a box) into ``image``, its skin label into ``labels``."""
        kind = self._kinds[i]
        if kind == SPHERE:
            c = tuple(fixed[self._center_rows[i]].tolist())
            r = int(round(radius_px * _ONE))
            cv2.circle(image, c, r, color, -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(labels, c, r, _SKIN_LABEL, -1, cv2.LINE_8, _SHIFT)
        elif kind == CYLINDER:
            hull = cv2.convexHull(fixed[self._rows[i]])
            cv2.fillConvexPoly(image, hull, color, cv2.LINE_AA, _SHIFT)
            cv2.fillConvexPoly(labels, hull, _SKIN_LABEL, cv2.LINE_8, _SHIFT)
        elif kind == BOX:
            self._draw_box(image, labels, pc, fixed, self._rows[i], light_c, light.ambient)

    def _normals(self, pc: FloatArray, dist: FloatArray) -> FloatArray:
        """(P, 3) one shading normal per primitive [camera frame].

        Toward the camera for a sphere, perpendicular to the axis and toward the camera for a cylinder.
        """
        normals = -pc[self._center_rows] / dist[:, None]
        if len(self._cyl):
            start = self._center_rows[self._cyl]
            axis = pc[start + 2] - pc[start + 1]
            axis /= np.linalg.norm(axis, axis=1)[:, None]
            n = normals[self._cyl]
            n = n - np.sum(n * axis, axis=1)[:, None] * axis
            normals[self._cyl] = n / np.maximum(np.linalg.norm(n, axis=1), 1e-12)[:, None]
        return normals

    @staticmethod
    def _canvas(background: object, size: tuple[int, int]) -> Image:
        w, h = size
        if background is None:
            return np.full((h, w, 3), 128, np.uint8)
        if not isinstance(background, np.ndarray) or background.shape != (h, w, 3) or background.dtype != np.uint8:
            got = getattr(background, "shape", type(background).__name__)
            raise InputError(f"background must be a ({h}, {w}, 3) uint8 BGR image for a {w}x{h} camera, got {got}")
        return background.copy()

    def _shade(self, cos_light: FloatArray, ambient: float) -> FloatArray:
        """(P, 3) BGR of skin with Lambert factor ``ambient + (1 - ambient) * max(0, n.l)``."""
        lam = ambient + (1.0 - ambient) * np.clip(cos_light, 0.0, 1.0)
        return lam[:, None] * self._skin[None]

    def _draw_box(
        self,
        image: Image,
        labels: Image,
        pc: FloatArray,
        fixed: npt.NDArray[np.int32],
        corner_rows: IntArray,
        light_c: FloatArray,
        ambient: float,
    ) -> None:
        """The faces of a box that face the camera, each with its own shade."""
        corners = pc[corner_rows]
        center = corners.mean(axis=0)
        for face, _, _ in BOX_FACES:
            fc = corners[list(face)].mean(axis=0)
            normal = fc - center
            normal /= np.linalg.norm(normal)
            if normal @ -fc <= 0:  # facing away from the camera
                continue
            quad = fixed[corner_rows[list(face)]]
            color = self._shade(np.array([normal @ light_c]), ambient)[0].tolist()
            cv2.fillConvexPoly(image, quad, color, cv2.LINE_AA, _SHIFT)
            cv2.fillConvexPoly(labels, quad, _SKIN_LABEL, cv2.LINE_8, _SHIFT)

    def _draw_marker(self, image: Image, labels: Image, uv: FloatArray, radius_px: float, k: int, light: Light) -> int:
        """Draw marker k; returns the pixel count of its full disc (inside the image or not)."""
        return self._draw_ball(image, labels, uv, radius_px, self._marker_colors[k], k + 1, light.marker_ambient)

    @staticmethod
    def _draw_ball(
        image: Image,
        labels: Image,
        uv: FloatArray,
        radius_px: float,
        color: Sequence[float],
        label: int,
        ambient: float,
    ) -> int:
        """Draw a shaded ball labelled ``label``; returns the pixel count of its full disc (inside the image or not)."""
        draw_sphere(image, uv, radius_px, color, ambient=ambient)
        c = (int(round(uv[0] * _ONE)), int(round(uv[1] * _ONE)))
        r = int(round(radius_px * _ONE))
        cv2.circle(labels, c, r, label, -1, cv2.LINE_8, _SHIFT)
        # the same disc on a scratch patch big enough to hold it whole: its unclipped area
        size = int(np.ceil(radius_px)) * 2 + 5
        ox, oy = int(np.floor(uv[0])) - size // 2, int(np.floor(uv[1])) - size // 2
        scratch = np.zeros((size, size), np.uint8)
        cv2.circle(scratch, (c[0] - ox * _ONE, c[1] - oy * _ONE), r, 1, -1, cv2.LINE_8, _SHIFT)
        return int(np.count_nonzero(scratch))

    @staticmethod
    def _coverage(
        labels: Image, uv: FloatArray, radius_px: FloatArray, drawn: FloatArray, first_label: int = 1
    ) -> FloatArray:
        """(n,) the fraction of each disc (marker k labelled ``first_label + k``) still labelled as it."""
        h, w = labels.shape
        coverage = np.zeros(len(uv))
        for k, ((x, y), r, area) in enumerate(zip(uv, radius_px, drawn, strict=True)):
            if area <= 0:
                continue
            x0, y0 = max(int(np.floor(x - r - 2)), 0), max(int(np.floor(y - r - 2)), 0)
            x1, y1 = min(int(np.ceil(x + r + 3)), w), min(int(np.ceil(y + r + 3)), h)
            if x0 < x1 and y0 < y1:
                coverage[k] = np.count_nonzero(labels[y0:y1, x0:x1] == first_label + k) / area
        return coverage


def renderer_for(hand: HandModel) -> HandRenderer:
    """The :class:`HandRenderer` of a hand model, made once and kept by the hand (``HandModel.memo``)."""
    return hand.memo("synthetic.renderer", lambda: HandRenderer(hand))


def render_view(
    hand: HandModel,
    q: ArrayLike,
    camera: Camera,
    background: Image | None = None,
    light: Light = Light(),
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Image:
    """(H, W, 3) uint8 BGR image of the hand at ``q`` seen by ``camera``.

    ``noise_sigma`` [8-bit levels] > 0 adds Gaussian sensor noise drawn from
    ``rng`` (:func:`handpin.synthetic.images.add_sensor_noise`, fresh noise per
    pixel; the scene's :class:`~handpin.synthetic.scene.SensorNoise` is the fast path).
    """
    image = renderer_for(hand).render(q, camera, background, light).image
    return _noisy(image, noise_sigma, rng)


def render_stereo(
    hand: HandModel,
    q: ArrayLike,
    rig: StereoRig,
    cMm: pin.SE3,
    backgrounds: Sequence[Image | None] = (None, None),
    light: Light = Light(),
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[Image, Image]:
    """(left, right) images of the hand at ``q`` through a stereo rig whose left camera sees the model at ``cMm``."""
    left, right = renderer_for(hand).render_stereo(q, Camera.stereo_pair(rig, cMm), backgrounds, light)
    return _noisy(left.image, noise_sigma, rng), _noisy(right.image, noise_sigma, rng)


def _noisy(image: Image, sigma: float, rng: np.random.Generator | None) -> Image:
    if sigma == 0:
        return image
    if not isinstance(rng, np.random.Generator) or not sigma > 0:
        raise InputError(
            f"sensor noise needs noise_sigma > 0 [8-bit levels] and a numpy Generator rng, "
            f"got noise_sigma={sigma!r}, rng={type(rng).__name__}"
        )
    return add_sensor_noise(image, rng, sigma)
