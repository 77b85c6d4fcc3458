"""The hand model: ``models/hand.urdf.xacro`` rendered to URDF and loaded into Pinocchio.

:func:`load_hand` is the entry point. The hand's geometry is a
:class:`~handpin.shape.hand.HandShape` (the default proportions scaled to a hand length,
or a person's own); the xacro reads it as a YAML file. The resulting
:class:`HandModel` owns the Pinocchio ``Model``/``Data`` pair, the shape, the joint
and marker names and the frame ids that later stages (IK, viewer, registration)
use, so nothing downstream parses the URDF again. All positions are metres in the
model frame (``base``: origin at the elbow, see the xacro's header).
"""

from __future__ import annotations

import functools
import numbers
import tempfile
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import pinocchio as pin

from handpin.exceptions import ModelError
from handpin.shape.hand import DIGITS as DIGITS  # the digit names live with the shape; re-exported here
from handpin.shape.hand import FINGERS as FINGERS
from handpin.shape.hand import HAND_LENGTH_RANGE as HAND_LENGTH_RANGE
from handpin.shape.hand import SIDES as SIDES
from handpin.shape.hand import HandShape, as_shape

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, IntArray, PathLike

T = TypeVar("T")

XACRO_PATH = Path(__file__).resolve().parent / "models" / "hand.urdf.xacro"

MARKER_NAMES = ("wrist", "thumb", "index", "middle", "ring", "little")

# Fujiki et al. 2004, Table 1 [deg]: joint -> (lower, upper).
JOINT_LIMITS_DEG = {
    "elbow_roll": (-60.0, 10.0),
    "elbow_pitch": (-50.0, 5.0),
    "elbow_yaw": (-100.0, 60.0),
    "wrist_pitch": (-90.0, 50.0),
    "wrist_yaw": (-30.0, 30.0),
    **{f"{f}_mp_pitch": (-90.0, 45.0) for f in FINGERS},
    **{f"{f}_mp_yaw": (-25.0, 25.0) for f in FINGERS},
    **{f"{f}_pip": (-100.0, 0.0) for f in FINGERS},
    **{f"{f}_dip": (-80.0, 0.0) for f in FINGERS},
    "thumb_cm_roll": (-60.0, 60.0),
    "thumb_cm_pitch": (-3.0, 55.0),
    "thumb_cm_yaw": (-32.0, 5.0),
    "thumb_mp_pitch": (-60.0, 5.0),
    "thumb_mp_yaw": (-60.0, 20.0),
    "thumb_ip": (-80.0, 0.0),
}

# Joints of each digit from the palm outward, and the joint groups of the arm.
DIGIT_JOINTS = {
    "thumb": ("thumb_cm_yaw", "thumb_cm_pitch", "thumb_cm_roll", "thumb_mp_yaw", "thumb_mp_pitch", "thumb_ip"),
    **{f: (f"{f}_mp_yaw", f"{f}_mp_pitch", f"{f}_pip", f"{f}_dip") for f in FINGERS},
}
ELBOW_JOINTS = ("elbow_yaw", "elbow_pitch", "elbow_roll")
WRIST_JOINTS = ("wrist_pitch", "wrist_yaw")

# Keypoints (the paper's Fig. 7) -> the model frame at that point. Joint keypoints
# are joint origins (Pinocchio JOINT frames); tips are the fixed <digit>_tip frames.
KEYPOINT_FRAMES = {
    "wrist": "wrist_pitch",
    "thumb_cm": "thumb_cm_yaw",
    "thumb_mp": "thumb_mp_yaw",
    "thumb_ip": "thumb_ip",
    "thumb_tip": "thumb_tip",
    **{
        k: v
        for f in FINGERS
        for k, v in (
            (f"{f}_mp", f"{f}_mp_yaw"),
            (f"{f}_pip", f"{f}_pip"),
            (f"{f}_dip", f"{f}_dip"),
            (f"{f}_tip", f"{f}_tip"),
        )
    },
}
KEYPOINT_NAMES = tuple(KEYPOINT_FRAMES)
TIP_KEYPOINTS = tuple(f"{d}_tip" for d in DIGITS)


@functools.lru_cache(maxsize=32)
def render_urdf(shape: HandShape) -> str:
    """The URDF text of the hand of this shape (cached per shape: a HandShape hashes by its values)."""
    import xacro  # the one place that needs it, and slow to import

    with tempfile.TemporaryDirectory(prefix="handpin-shape-") as folder:
        path = Path(folder) / "shape.yaml"
        shape.save(path)
        try:
            doc = xacro.process_file(str(XACRO_PATH), mappings={"shape": str(path)})
        except xacro.XacroException as exc:  # the xacro's own argument checks
            raise ModelError(f"{XACRO_PATH.name}: {str(exc).splitlines()[0].strip()}") from None
    return doc.toprettyxml(indent="  ")


class HandModel:
    """A hand loaded into Pinocchio, with names, limits and frame ids.

    Attributes:
        model, data: the Pinocchio ``Model`` and a ``Data`` for it.
        joint_names: the 27 joint names in q order.
        marker_names: ``MARKER_NAMES``; marker_frame_ids: their ``<name>_marker`` frames.
        keypoint_names, keypoint_frame_ids: the 21 keypoints of :data:`KEYPOINT_FRAMES`.
        lower, upper: (27,) joint limits [rad]; q_index: joint name -> index in q.
        urdf_xml: the URDF text the model was built from.
        shape: the :class:`~handpin.shape.hand.HandShape` it was built from; hand_length, side,
            forearm_length and marker_offset are the shape's.

    Objects derived from the model (IK schedules, prior terms, a renderer) are kept by
    :meth:`memo`, so they live exactly as long as the hand.
    """

    def __init__(
        self,
        urdf_xml: str,
        hand_length: float,
        side: str,
        forearm_length: float | None = None,
        marker_offset: float = 0.005,
        *,
        shape: HandShape | None = None,
    ) -> None:
        """``shape``: the shape ``urdf_xml`` was rendered from (None: the default proportions of the arguments)."""
        self.urdf_xml = urdf_xml
        self.model = pin.buildModelFromXML(urdf_xml)
        self.data = self.model.createData()
        names = tuple(self.model.names)[1:]
        if set(names) != set(JOINT_LIMITS_DEG) or self.model.nq != len(JOINT_LIMITS_DEG):
            raise ModelError(f"the URDF must have exactly the 27 joints of DESIGN.md, got {names}")
        self.joint_names = names
        self.nq = self.model.nq
        self.q_index = {name: self.model.joints[self.model.getJointId(name)].idx_q for name in names}
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.forearm_length = float(self.model.jointPlacements[self.model.getJointId("wrist_pitch")].translation[0])
        if shape is None:
            shape = HandShape.default(
                hand_length, side, forearm_length=self.forearm_length, marker_offset=marker_offset
            )
        self.shape = shape
        self.hand_length = shape.hand_length
        self.side = shape.side
        self.marker_offset = shape.marker_offset
        self.marker_names = MARKER_NAMES
        self.marker_frame_ids = np.array([self.frame_id(f"{m}_marker") for m in MARKER_NAMES])
        self.keypoint_names = KEYPOINT_NAMES
        self.keypoint_frame_ids = np.array([self.frame_id(k) for k in KEYPOINT_NAMES])
        self._memo: dict[Hashable, Any] = {}

    def __repr__(self) -> str:
        own = "" if self.shape.is_default() else ", own shape"
        return (
            f"HandModel(hand_length={self.hand_length}, side={self.side!r}, "
            f"forearm_length={self.forearm_length:.3f}, nq={self.nq}{own})"
        )

    def memo(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object stored under ``key``, made by ``build()`` on the first call and kept with this hand.

        The one cache of everything derived from a hand: the store is this instance's
        own, so nothing outlives the hand and nothing grows at module level. Keys are
        tuples (or strings) led by the using module's name, e.g. ``("ik.plan", ...)``;
        what is stored must not change afterwards.
        """
        try:
            return self._memo[key]
        except KeyError:
            value = self._memo[key] = build()
            return value

    # -- names and frames --------------------------------------------------------

    @property
    def frame_names(self) -> tuple[str, ...]:
        """All Pinocchio frame names of the model (links, joints, fixed frames)."""
        return tuple(f.name for f in self.model.frames)

    def frame_id(self, name: str) -> int:
        """The Pinocchio frame id of a keypoint name or a model frame name."""
        frame = KEYPOINT_FRAMES.get(name, name)
        if not isinstance(frame, str) or not self.model.existFrame(frame):
            valid = ", ".join(KEYPOINT_NAMES)
            raise ModelError(
                f"{name!r} is neither a keypoint ({valid}) nor a frame of the hand model (see HandModel.frame_names)"
            )
        return self.model.getFrameId(frame)

    def frame_ids(self, names: Iterable[str]) -> IntArray:
        """Frame ids for a sequence of keypoint or frame names."""
        if isinstance(names, str):
            raise ModelError(f"frames must be a sequence of names, got the string {names!r}")
        return np.array([self.frame_id(n) for n in names], dtype=int)

    def joint_indices(self, names: Iterable[str]) -> IntArray:
        """Indices into q of the given joint names."""
        try:
            return np.array([self.q_index[n] for n in names], dtype=int)
        except KeyError as exc:
            raise ModelError(f"{exc.args[0]!r} is not a joint; joints are {', '.join(self.joint_names)}") from None

    # -- configurations ----------------------------------------------------------

    def neutral(self) -> FloatArray:
        """Q = 0: the flat, open hand with the forearm along +x (the registration pose)."""
        return np.zeros(self.nq)

    def check_q(self, q: ArrayLike) -> FloatArray:
        """``q`` as a finite (27,) float array, or a ModelError saying what is wrong."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.nq,):
            raise ModelError(f"q must have shape ({self.nq},) joint angles in radians, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ModelError("q must be finite, got NaN or inf")
        return arr

    def clip(self, q: ArrayLike) -> FloatArray:
        """``q`` clipped into the joint limits."""
        return np.clip(q, self.lower, self.upper)

    def random_q(self, rng: np.random.Generator, scale: float = 1.0) -> FloatArray:
        """A uniform random q within the limits (``scale`` < 1 shrinks toward q = 0 where 0 is inside)."""
        q = rng.uniform(self.lower, self.upper)
        return self.clip(scale * q)

    # -- forward kinematics ------------------------------------------------------

    def forward(self, q: ArrayLike) -> pin.Data:
        """Run Pinocchio FK and frame placements at ``q`` into ``self.data``."""
        pin.framesForwardKinematics(self.model, self.data, self.check_q(q))
        return self.data

    def frame_positions(self, q: ArrayLike, frame_ids: Iterable[int]) -> FloatArray:
        """(K, 3) positions of the given frames at ``q`` [m, model frame]."""
        data = self.forward(q)
        return np.array([data.oMf[int(i)].translation for i in frame_ids])

    def marker_positions(self, q: ArrayLike) -> FloatArray:
        """(6, 3) marker centres at ``q`` in ``MARKER_NAMES`` order [m, model frame]."""
        return self.frame_positions(q, self.marker_frame_ids)

    def keypoint_positions(self, q: ArrayLike) -> FloatArray:
        """(21, 3) keypoints at ``q`` in ``KEYPOINT_NAMES`` order [m, model frame]."""
        return self.frame_positions(q, self.keypoint_frame_ids)

    def keypoints(self, q: ArrayLike) -> dict[str, FloatArray]:
        """Keypoint name -> (3,) position at ``q`` [m, model frame]."""
        return dict(zip(self.keypoint_names, self.keypoint_positions(q), strict=True))

    def frame_placement(self, q: ArrayLike, name: str) -> pin.SE3:
        """The placement ``oMf`` of a keypoint or frame at ``q``."""
        return self.forward(q).oMf[self.frame_id(name)].copy()

    # -- geometry for viewers ----------------------------------------------------

    @functools.cached_property
    def visual_model(self) -> pin.GeometryModel:
        """The skin (URDF visuals) as a Pinocchio GeometryModel."""
        return pin.buildGeomFromUrdfString(self.model, self.urdf_xml, pin.GeometryType.VISUAL)

    @functools.cached_property
    def collision_model(self) -> pin.GeometryModel:
        """The URDF collision geometry as a Pinocchio GeometryModel."""
        return pin.buildGeomFromUrdfString(self.model, self.urdf_xml, pin.GeometryType.COLLISION)


def load_hand(
    hand_length: float | None = None,
    side: str | None = None,
    shape: HandShape | PathLike | None = None,
    *,
    forearm_length: float | None = None,
    marker_offset: float | None = None,
) -> HandModel:
    """Build the hand model.

    Args:
        hand_length: wrist crease to middle fingertip [m]; None = 0.20 m, or the shape's.
        side: ``"right"`` or ``"left"`` (the mirror image); None = right, or the shape's.
        shape: a :class:`~handpin.shape.hand.HandShape` or the path of its YAML file: the
            person's own geometry. None = the default proportions scaled to ``hand_length``.
            With a shape, ``hand_length`` and ``side`` if given must agree with it.
        forearm_length: elbow to wrist centre [m]; None = 1.3 x hand_length, or the shape's.
        marker_offset: skin surface to marker centre [m]; None = 0.005, or the shape's.

    The URDF text is cached per shape (:func:`render_urdf`, at most 32 shapes), so loading
    again is fast; the :class:`HandModel` itself is new each call and not kept.
    """
    if shape is None:
        resolved = HandShape.default(
            0.20 if hand_length is None else hand_length,
            "right" if side is None else side,
            forearm_length=forearm_length,
            marker_offset=0.005 if marker_offset is None else marker_offset,
        )
    else:
        resolved = as_shape(shape)
        where = f" of {shape}" if not isinstance(shape, HandShape) else ""
        if side is not None and side not in SIDES:
            raise ModelError(f"side must be one of {SIDES}, got {side!r}")
        if side is not None and side != resolved.side:
            raise ModelError(
                f"side {side!r} disagrees with the {resolved.side} hand's shape{where} "
                f"(leave side out, or use the shape's mirrored())"
            )
        if hand_length is not None and not (
            isinstance(hand_length, numbers.Real) and abs(float(hand_length) - resolved.hand_length) <= 1e-9
        ):
            raise ModelError(
                f"hand_length {hand_length!r} disagrees with the shape{where}, "
                f"whose hand_length is {resolved.hand_length:g} m (leave hand_length out)"
            )
        changes = {
            k: v for k, v in (("forearm_length", forearm_length), ("marker_offset", marker_offset)) if v is not None
        }
        if changes:
            resolved = resolved.replace(**changes)
    return HandModel(
        render_urdf(resolved),
        resolved.hand_length,
        resolved.side,
        resolved.forearm_length,
        resolved.marker_offset,
        shape=resolved,
    )
