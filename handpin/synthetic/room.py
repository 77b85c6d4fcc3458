"""A room around the hand: objects in the markers' colours, placed in 3-D and seen by both cameras.

Real rooms hold things in the markers' colours: dark-blue books, maroon and
olive boxes, teal mugs, white paper, specks, a ball someone carries past.
:class:`RoomClutter` says what to put in the scene (seeded, optional: the
default scene has none); :class:`Room` places the objects in the left-camera
frame and projects them through the rig, so their two images are
epipolar-consistent as real objects' are. Objects on the wall (1.2-2 m away,
always behind the hand) are painted into each camera's background once;
balls at hand depth and the moving ball are drawn with the hand in one depth
order (:class:`~handpin.synthetic.render.Balls`), so each covers or is
covered by the hand as it should. :class:`~handpin.synthetic.room_objects.ClutterTruth`
says per frame where every object is in each image and how much of it is in sight. Sizes,
colours and placement rules are in ``docs/synthetic.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from handpin.exceptions import InputError
from handpin.synthetic.images import MARKER_BGR, hsv_to_bgr
from handpin.synthetic.render import MAX_BALLS, VISIBLE_COVERAGE, Balls
from handpin.synthetic.rig import project_camera_frame
from handpin.synthetic.room_objects import (
    BALL,
    BOX,
    DISC,
    RING,
    ClutterTruth,
    RoomObject,
    WallProjection,
    paint_object,
    shaded,
)

if TYPE_CHECKING:
    import pinocchio as pin

    from handpin.model import HandModel
    from handpin.synthetic.images import BGR
    from handpin.synthetic.render import View
    from handpin.types import FloatArray, Image, IntArray
    from handpin.vision.stereo import StereoRig

WALL, NEAR, MOVING = "wall", "near", "moving"
# Apparent radius (of the disc of the same outline area) of an object over a marker's at the hand's
# distance, per size class; "shaped" objects are rings and bars, about a marker's size but not a full disc.
SIZE_RATIOS = {
    "speck": (0.15, 0.3),
    "small": (0.35, 0.6),
    "marker": (0.75, 1.3),
    "large": (2.5, 8.0),
    "shaped": (1.2, 3.0),
}
_BAR_WIDTH = (0.7, 1.0)  # a bar's half width over a marker's radius (apparent)
_BAR_LENGTH = (3.0, 5.0)  # a bar's length over its width
_RING_HOLE = (0.55, 0.7)  # a ring's inner radius over its outer
# Darker, room versions of the marker colours (hue [deg], saturation, value), MARKER_NAMES order:
# off-white paper, dark blue, maroon, dark green, teal, olive. The default colour table labels each
# as its marker, as it labels such objects in a real room.
ROOM_HSV = (
    (40.0, 0.04, 0.98),
    (228.0, 0.85, 0.45),
    (354.0, 0.85, 0.47),
    (128.0, 0.80, 0.42),
    (184.0, 0.85, 0.52),
    (57.0, 0.85, 0.58),
)
ROOM_BGR: tuple[BGR, ...] = tuple(hsv_to_bgr(*hsv) for hsv in ROOM_HSV)
_SHADE = {0: (0.95, 1.0)}  # per marker: how much darker an object may be lit; default below
_DEFAULT_SHADE = (0.85, 1.0)
_MAX_TILT_DEG = 35.0  # a disc or box faces the left camera to within this angle


@dataclass(frozen=True)
class RoomClutter:
    """What to put in the room; every count is per marker colour unless said otherwise.

    Attributes:
        small, like, large: objects on the wall smaller than, about as large as, and larger than a
            marker looks at the hand's distance (:data:`SIZE_RATIOS`); the marker-sized ones
            alternate between the marker's paint and a darker room colour (:data:`ROOM_BGR`), the
            large ones (books and plates) are dark.
        hollow, elongated: rings and bars (pens, cables) on the wall, about a marker's size: shapes a
            marker never has.
        specks: tiny objects on the wall, in all (not per colour).
        near: marker-sized balls at hand depth, in all, cycling through the colours.
        near_range: [m] how far a near ball is from the nearest marker of the neutral hand.
        wall_range: [m] depth (left-camera z) of the wall objects.
        moving: a marker-sized ball that crosses the view again and again, a different colour each time.
        moving_depth: [m] its depth range (left-camera z).
        crossing_s: [s] its time across the view; it waits half as long out of view between crossings.
        seed: seeds the placement; None = the scene's seed.
    """

    small: int = 1
    like: int = 2
    large: int = 1
    hollow: int = 1
    elongated: int = 1
    specks: int = 6
    near: int = 6
    near_range: tuple[float, float] = (0.10, 0.40)
    wall_range: tuple[float, float] = (1.2, 2.0)
    moving: bool = True
    moving_depth: tuple[float, float] = (0.75, 1.0)
    crossing_s: float = 3.0
    seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("small", "like", "large", "hollow", "elongated", "specks", "near"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise InputError(f"RoomClutter.{name} must be a whole number >= 0, got {value!r}")
        for name in ("near_range", "wall_range", "moving_depth"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi <= 10.0:
                raise InputError(
                    f"RoomClutter.{name} must be (low, high) metres with 0 < low <= high <= 10, "
                    f"got {getattr(self, name)!r}"
                )
        if not self.crossing_s > 0:
            raise InputError(f"RoomClutter.crossing_s must be a positive number of seconds, got {self.crossing_s!r}")
        per_color = self.small + self.like + self.large + self.hollow + self.elongated
        if self.near + int(self.moving) > MAX_BALLS or 6 * per_color + self.specks > 250:
            raise InputError(f"RoomClutter asks for too many objects (at most 250 on the wall and {MAX_BALLS} balls)")


class Room:
    """The objects of a :class:`RoomClutter` around a hand in front of a rig.

    Args:
        config: what to put in the room.
        hand, rig, cMm: the scene's hand (its neutral pose is where "the hand" is), rig, and the
            model's placement in the left camera.
        seed: the scene's seed (used if ``config.seed`` is None).
    """

    def __init__(self, config: RoomClutter, hand: HandModel, rig: StereoRig, cMm: pin.SE3, seed: int = 0) -> None:
        self.config = config
        self.rig = rig
        self.cMm = cMm
        self._rng = np.random.default_rng([int(seed if config.seed is None else config.seed), 0x524F4F4D])
        self._poses = ((np.eye(3), np.zeros(3)), (np.asarray(rig.R, float), np.asarray(rig.T, float).ravel()))
        self._K = (np.asarray(rig.K1, float), np.asarray(rig.K2, float))
        self._D = (np.asarray(rig.D1, float).ravel(), np.asarray(rig.D2, float).ravel())
        markers_c = hand.marker_positions(hand.neutral()) @ cMm.rotation.T + cMm.translation
        self.hand_markers = markers_c  # (6, 3) the neutral hand's markers [m, left-camera frame]
        f = float(self._K[0][0, 0])
        self.focal_px = f
        self.marker_radius_px = f * hand.marker_offset / float(np.linalg.norm(markers_c, axis=1).mean())
        wall = self._wall_objects()
        near = self._near_balls(hand.marker_offset)
        moving = self._moving_ball()
        self.objects: tuple[RoomObject, ...] = tuple(wall + near + moving)
        self.n_wall = len(wall)
        self._ball_objects = tuple(near + moving)
        if moving:
            self._moving_path = self._path(moving[0])
            self._moving_colors = [int(k) for k in self._rng.permutation(6)]
        self._projections: tuple[list[WallProjection], list[WallProjection]] = ([], [])
        # per camera: the flat index of each pixel a wall object owns, and that object's index
        self._ids: tuple[tuple[IntArray, IntArray], tuple[IntArray, IntArray]] | None = None
        mMc = cMm.inverse()
        self._to_model = (np.asarray(mMc.rotation, float), np.asarray(mMc.translation, float))

    # -- placement ---------------------------------------------------------------

    def _size_px(self, size: str) -> float:
        lo, hi = SIZE_RATIOS[size]
        return float(self._rng.uniform(lo, hi)) * self.marker_radius_px

    def _color(self, marker: int, dark: bool) -> tuple[BGR, float]:
        lo, hi = _SHADE.get(marker, _DEFAULT_SHADE)
        return (ROOM_BGR if dark else MARKER_BGR)[marker], float(self._rng.uniform(lo, hi))

    def _inside(self, point: FloatArray, margin: float) -> bool:
        """The point projects at least ``margin`` px inside both images."""
        w, h = self.rig.image_size
        for (R, T), K, D in zip(self._poses, self._K, self._D, strict=True):
            uv = project_camera_frame((R @ point + T)[None], K, D)[0]
            if not (np.isfinite(uv).all() and margin <= uv[0] <= w - 1 - margin and margin <= uv[1] <= h - 1 - margin):
                return False
        return True

    def _facing_axes(self, center: FloatArray, roll: float) -> FloatArray:
        """(3, 3) axes of a flat object at ``center``: its normal toward the left camera, tilted a little."""
        normal = -center / np.linalg.norm(center)
        tilt = math.radians(float(self._rng.uniform(0.0, _MAX_TILT_DEG)))
        around = float(self._rng.uniform(0.0, 2 * math.pi))
        a = np.cross(normal, [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(normal, a)
        normal = math.cos(tilt) * normal + math.sin(tilt) * (math.cos(around) * a + math.sin(around) * b)
        x = np.cross([0.0, 1.0, 0.0], normal)
        x /= np.linalg.norm(x)
        y = np.cross(normal, x)
        c, s = math.cos(roll), math.sin(roll)
        return np.column_stack([c * x + s * y, -s * x + c * y, normal])

    def _wall_objects(self) -> list[RoomObject]:
        cfg, rng = self.config, self._rng
        w, h = self.rig.image_size
        K_inv = np.linalg.inv(self._K[0])
        plan: list[tuple[str, int, bool]] = []  # size, marker, dark
        for k in range(6):
            plan += [("small", k, False)] * cfg.small
            plan += [("marker", k, j % 2 == 1) for j in range(cfg.like)]
            plan += [("large", k, True)] * cfg.large
            plan += [("ring", k, j % 2 == 1) for j in range(cfg.hollow)]
            plan += [("bar", k, j % 2 == 0) for j in range(cfg.elongated)]
        plan += [("speck", int(rng.integers(6)), bool(rng.integers(2))) for _ in range(cfg.specks)]
        objects = []
        for size, marker, dark in plan:
            shape = size if size in ("ring", "bar") else None
            size = "shaped" if shape else size
            depth = float(rng.uniform(*cfg.wall_range))
            radius_px = self._size_px(size)
            if shape == "bar":
                width_px = float(rng.uniform(*_BAR_WIDTH)) * self.marker_radius_px
                radius_px = width_px * float(rng.uniform(*_BAR_LENGTH))
            for _ in range(100):
                u, v = rng.uniform(0.0, w - 1.0), rng.uniform(0.0, h - 1.0)
                center = depth * (K_inv @ np.array([u, v, 1.0]))
                if self._inside(center, margin=radius_px + 2.0):
                    break
            radius = radius_px * depth / self.focal_px
            if shape == "ring":
                kind = RING
            elif shape == "bar" or (size == "large" and rng.random() < 0.7):
                kind = BOX
            elif size == "marker" and rng.random() < 0.5:
                kind = BALL
            else:
                kind = DISC
            roll = float(rng.uniform(0.0, math.pi))
            axes = self._facing_axes(center, roll)
            half: tuple[float, float, float] = (0.0, 0.0, 0.0)
            if shape == "bar":  # a pen: thin, a marker wide
                width = width_px * depth / self.focal_px
                half = (radius, width, 0.5 * width)
            elif kind == BOX:  # a book: the front face radius x (0.4-0.8) radius, some depth behind it
                half = (radius, radius * float(rng.uniform(0.4, 0.8)), radius * float(rng.uniform(0.1, 0.3)))
            inner = radius * float(rng.uniform(*_RING_HOLE)) if kind == RING else 0.0
            bgr, shade = self._color(marker, dark)
            objects.append(
                RoomObject(kind, WALL, marker, size, dark, shaded(bgr, shade), center, radius, axes, half, inner)
            )
        return objects

    def _near_balls(self, marker_radius_m: float) -> list[RoomObject]:
        cfg, rng = self.config, self._rng
        lo, hi = cfg.near_range
        hand_uv = [
            project_camera_frame(self.hand_markers @ R.T + T, K, D)
            for (R, T), K, D in zip(self._poses, self._K, self._D, strict=True)
        ]
        objects = []
        for j in range(cfg.near):
            marker, dark = j % 6, (j // 6) % 2 == 1
            radius = marker_radius_m * float(rng.uniform(0.8, 1.25))
            center = self.hand_markers.mean(axis=0)
            for _ in range(400):
                d = rng.normal(size=3)
                candidate = self.hand_markers[int(rng.integers(6))] + float(rng.uniform(lo, hi)) * d / np.linalg.norm(d)
                gap = np.linalg.norm(self.hand_markers - candidate, axis=1).min()
                if not (lo <= gap <= hi and candidate[2] > 0.25 and self._inside(candidate, margin=12.0)):
                    continue
                clear = all(
                    np.linalg.norm(uv - project_camera_frame((R @ candidate + T)[None], K, D), axis=1).min()
                    > 4.0 * self.marker_radius_px + 6.0
                    for uv, (R, T), K, D in zip(hand_uv, self._poses, self._K, self._D, strict=True)
                )
                if clear:
                    center = candidate
                    break
            bgr, shade = self._color(marker, dark)
            objects.append(
                RoomObject(BALL, NEAR, marker, "marker", dark, shaded(bgr, shade), center, radius, np.eye(3))
            )
        return objects

    def _moving_ball(self) -> list[RoomObject]:
        cfg, rng = self.config, self._rng
        if not cfg.moving:
            return []
        depth = float(rng.uniform(*cfg.moving_depth))
        radius = self._size_px("marker") * depth / self.focal_px
        _, h = self.rig.image_size
        v = float(rng.uniform(0.2, 0.8)) * (h - 1)
        K_inv = np.linalg.inv(self._K[0])
        center = depth * (K_inv @ np.array([-0.5 * self.rig.image_size[0], v, 1.0]))
        return [RoomObject(BALL, MOVING, 0, "marker", False, MARKER_BGR[0], center, radius, np.eye(3))]

    def _path(self, ball: RoomObject) -> tuple[FloatArray, FloatArray]:
        """Start and end of the moving ball's crossing [m, left-camera frame]: well outside both views."""
        w, h = self.rig.image_size
        K = self._K[0]
        start = np.asarray(ball.center, float)
        depth = float(start[2])
        v = float((K @ start)[1] / depth) + float(self._rng.uniform(-0.15, 0.15)) * h
        end = depth * (np.linalg.inv(K) @ np.array([1.5 * w, v, 1.0]))
        end[0] += float(np.linalg.norm(self._poses[1][1]))  # the right camera sees it leave too
        return start, end

    # -- per frame -----------------------------------------------------------------

    def moving_state(self, t: float) -> tuple[FloatArray, int]:
        """The moving ball's centre [m, left-camera frame] and colour (marker index) at time ``t`` [s]."""
        cfg = self.config
        period = 1.5 * cfg.crossing_s
        crossing = int(math.floor(t / period))
        u = min((t - crossing * period) / cfg.crossing_s, 1.0)
        start, end = self._moving_path
        if crossing % 2:
            start, end = end, start
        return start + u * (end - start), self._moving_colors[crossing % len(self._moving_colors)]

    def centers(self, t: float) -> tuple[FloatArray, IntArray]:
        """(n, 3) every object's centre [m, left-camera frame] and (n,) its colour at time ``t`` [s]."""
        centers = np.array([o.center for o in self.objects]).reshape(-1, 3)
        markers = np.array([o.marker for o in self.objects], dtype=np.intp)
        if self.objects and self.objects[-1].place == MOVING:
            centers[-1], markers[-1] = self.moving_state(t)
        return centers, markers

    def balls(self, t: float) -> Balls | None:
        """The near and moving balls at time ``t`` [s], in the model frame, for the renderer."""
        if not self._ball_objects:
            return None
        centers, markers = self.centers(t)
        R, T = self._to_model
        colors = [o.bgr for o in self._ball_objects]
        if self._ball_objects[-1].place == MOVING:
            colors[-1] = MARKER_BGR[int(markers[-1])]
        return Balls(
            centers[self.n_wall :] @ R.T + T,
            np.array([o.radius for o in self._ball_objects]),
            tuple((float(b), float(g), float(r)) for b, g, r in colors),
        )

    def truth(self, t: float, views: Sequence[View]) -> ClutterTruth:
        """Where every object is in the two rendered ``views`` (left, right) of time ``t`` [s]."""
        if self._ids is None:
            raise InputError("paint the backgrounds (Room.paint) before asking for the truth of a frame")
        centers, markers = self.centers(t)
        n, n_wall = len(self.objects), self.n_wall
        per_camera = []
        for camera, view in enumerate(views):
            uv, radius, coverage = np.full((n, 2), np.nan), np.zeros(n), np.zeros(n)
            projections = self._projections[camera]
            if n_wall:
                uv[:n_wall] = [p.uv for p in projections]
                radius[:n_wall] = [p.radius_px for p in projections]
                area = np.array([p.area for p in projections])
                flat, index = self._ids[camera]
                if view.labels is None:
                    raise InputError("the views must carry their label images (HandRenderer does)")
                free = view.labels.reshape(-1)[flat] == 0
                seen = np.bincount(index[free], minlength=n_wall).astype(float)
                coverage[:n_wall] = np.where(area > 0, np.minimum(seen / np.maximum(area, 1e-9), 1.0), 0.0)
            if view.balls is not None:
                uv[n_wall:] = view.balls.uv
                radius[n_wall:] = view.balls.radius_px
                coverage[n_wall:] = view.balls.coverage
            per_camera.append((uv, radius, coverage))
        (uv_l, r_l, c_l), (uv_r, r_r, c_r) = per_camera
        return ClutterTruth(
            self.objects,
            centers,
            markers,
            uv_l,
            uv_r,
            r_l,
            r_r,
            c_l,
            c_r,
            c_l >= VISIBLE_COVERAGE,
            c_r >= VISIBLE_COVERAGE,
        )

    def owner(self, camera: int) -> Image:
        """(H, W) uint8: which wall object each pixel of camera ``camera``'s (0 left, 1 right) background shows.

        0 for none, ``j + 1`` for object ``j``; AA rims are not included.
        """
        if self._ids is None:
            raise InputError("paint the backgrounds (Room.paint) first")
        w, h = self.rig.image_size
        owner = np.zeros(h * w, np.uint8)
        flat, index = self._ids[camera]
        owner[flat] = index + 1
        return owner.reshape(h, w)

    # -- the wall ------------------------------------------------------------------

    def paint(self, backgrounds: Sequence[Image]) -> tuple[Image, Image]:
        """The two backgrounds (left, right) with the wall objects painted on (copies)."""
        painted = []
        ids_per_camera = []
        for camera, background in enumerate(backgrounds):
            image = np.array(background, dtype=np.uint8, copy=True)
            ids = np.zeros(image.shape[:2], np.uint8)
            R, T = self._poses[camera]
            K, D = self._K[camera], self._D[camera]
            wall = self.objects[: self.n_wall]
            depth = [float(np.linalg.norm(R @ o.center + T)) for o in wall]
            projections: list[WallProjection | None] = [None] * len(wall)
            for j in np.argsort(depth)[::-1].tolist():  # far to near
                projections[j] = paint_object(image, ids, wall[j], j + 1, R, T, K, D)
            self._projections[camera][:] = [p for p in projections if p is not None]
            painted.append(image)
            flat = np.flatnonzero(ids)
            ids_per_camera.append((flat, ids.reshape(-1)[flat].astype(np.intp) - 1))
        self._ids = (ids_per_camera[0], ids_per_camera[1])
        return painted[0], painted[1]
