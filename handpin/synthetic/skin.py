"""The hand's skin and markers as point sets carried by the Pinocchio joints.

The renderer needs, for every pose, a handful of points per visual primitive
of the URDF (``HandModel.visual_model``): a sphere's centre, a cylinder's axis
ends and two rings of points on its end circles, a box's eight corners. They
are fixed in their parent joint's frame, so :class:`SkinGeometry` stores them
there once and moves them all with one batched product per pose:
``p_m = oMi[parent] * p_i``. The six marker centres (the ``<name>_marker``
frames) are carried the same way. All positions are metres in the model frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.exceptions import ModelError

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

SPHERE, CYLINDER, BOX = "sphere", "cylinder", "box"

# A box's faces: (corner indices in cyclic order, outward normal axis, sign); corners
# are indexed by bits (x, y, z) -> x + 2 y + 4 z, bit set = +half side.
BOX_FACES = (
    ((0, 2, 6, 4), 0, -1.0),
    ((1, 3, 7, 5), 0, 1.0),
    ((0, 1, 5, 4), 1, -1.0),
    ((2, 3, 7, 6), 1, 1.0),
    ((0, 1, 3, 2), 2, -1.0),
    ((4, 5, 7, 6), 2, 1.0),
)


@dataclass(frozen=True)
class Primitive:
    """One visual primitive: its rows in :attr:`SkinGeometry.local_points`.

    Rows from ``start``: a sphere has its centre; a cylinder (or a piece of
    one, named ``<visual>.<k>``) its centre, the two axis ends and then
    ``2 * ring`` points on the end circles; a box its centre and the 8 corners
    (:data:`BOX_FACES` order). ``radius`` [m] is the sphere's or cylinder's
    radius (0 for a box).
    """

    name: str
    kind: str
    start: int
    count: int
    radius: float


class SkinGeometry:
    """Points of every visual primitive and marker of a hand, per joint.

    Attributes:
        primitives: the visual primitives, URDF order.
        local_points: (M, 3) points in their parent joint's frame [m].
        parents: (M,) the parent joint index of each point.
        marker_rows: (6,) rows of the marker centres, ``MARKER_NAMES`` order.
    """

    def __init__(self, hand: HandModel, ring: int = 12, max_aspect: float = 2.5) -> None:
        if ring < 6:
            raise ModelError(f"ring must be at least 6 points per cylinder end circle, got {ring}")
        if not max_aspect > 0:
            raise ModelError(f"max_aspect must be a positive length / radius ratio, got {max_aspect!r}")
        self.hand = hand
        self.ring = ring
        self.max_aspect = float(max_aspect)
        self._data = hand.model.createData()  # our own, so hand.data is left alone
        points: list[FloatArray] = []
        parents: list[int] = []
        primitives: list[Primitive] = []
        for geom in hand.visual_model.geometryObjects:
            kind = self._kind(geom)
            for piece, local in enumerate(self._primitive_points(geom, kind)):
                name = geom.name if piece == 0 else f"{geom.name}.{piece}"
                primitives.append(
                    Primitive(name, kind, len(points), len(local), float(getattr(geom.geometry, "radius", 0.0)))
                )
                points.extend(geom.placement.act(p) for p in local)
                parents.extend([geom.parentJoint] * len(local))
        self.marker_rows = np.arange(len(points), len(points) + len(hand.marker_frame_ids))
        for fid in hand.marker_frame_ids:
            frame = hand.model.frames[int(fid)]
            points.append(frame.placement.translation.copy())
            parents.append(frame.parentJoint)
        self.primitives = tuple(primitives)
        self.local_points = np.array(points)
        self.parents = np.array(parents, dtype=int)

    @staticmethod
    def _kind(geom: pin.GeometryObject) -> str:
        kind = type(geom.geometry).__name__.lower()
        if kind not in (SPHERE, CYLINDER, BOX):
            raise ModelError(
                f"visual {geom.name!r} is a {type(geom.geometry).__name__}; the synthetic "
                f"renderer draws spheres, cylinders and boxes only"
            )
        return kind

    def _primitive_points(self, geom: pin.GeometryObject, kind: str) -> list[list[FloatArray]]:
        """The points of each piece of a primitive, in its own geometry frame (cylinder axis = local z).

        A cylinder longer than ``max_aspect`` radii is cut into equal pieces
        along its axis, so the painter's algorithm sorts the long forearm and
        palm cylinders by the depth of the piece near a marker, not of their
        far-away middle.
        """
        shape = geom.geometry
        if kind == SPHERE:
            return [[np.zeros(3)]]
        if kind == CYLINDER:
            r, h = shape.radius, shape.halfLength
            n = max(1, int(np.ceil(2.0 * h / (self.max_aspect * r))))
            angles = np.linspace(0.0, 2.0 * np.pi, self.ring, endpoint=False)
            pieces = []
            for z0, z1 in zip(np.linspace(-h, h, n + 1)[:-1], np.linspace(-h, h, n + 1)[1:], strict=True):
                rings = [np.array([r * np.cos(a), r * np.sin(a), z]) for z in (z0, z1) for a in angles]
                ends = [np.array([0.0, 0.0, (z0 + z1) / 2]), np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, z1])]
                pieces.append(ends + rings)
            return pieces
        half = np.asarray(shape.halfSide, dtype=float)
        corners = [half * np.array([1 if i & 1 else -1, 1 if i & 2 else -1, 1 if i & 4 else -1]) for i in range(8)]
        return [[np.zeros(3)] + corners]

    def points(self, q: ArrayLike) -> FloatArray:
        """(M, 3) all points at ``q`` [m, model frame]; rows as :attr:`local_points`."""
        q = self.hand.check_q(q)
        pin.forwardKinematics(self.hand.model, self._data, q)
        oMi = np.array([M.homogeneous for M in self._data.oMi])
        R, t = oMi[self.parents, :3, :3], oMi[self.parents, :3, 3]
        return np.einsum("mij,mj->mi", R, self.local_points) + t
