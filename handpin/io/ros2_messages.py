"""ROS 2 message definitions as text, and the hand's transforms as robot_state_publisher would publish them.

The definitions are the ROS 2 ``.msg`` files with their dependencies appended, the
concatenated form ``ros2 bag`` writes into MCAP schemas (and mcap-ros2-support parses).
:func:`link_transforms` gives, for every URDF joint (fixed ones too), the child link's
placement in its parent link at ``q`` -- the ``/tf`` of robot_state_publisher. Nothing
here needs ROS or the mcap packages.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.exceptions import ModelError

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.types import ArrayLike, FloatArray

_SEPARATOR = "=" * 80 + "\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_DEPENDENCIES = {
    "builtin_interfaces/Time": _TIME,
    "std_msgs/Header": _HEADER,
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    ),
}


def _definition(text: str, dependencies: tuple[str, ...]) -> str:
    """A message's text followed by each dependency as ``MSG: pkg/Type`` after a separator line."""
    return text + "".join(f"{_SEPARATOR}MSG: {name}\n{_DEPENDENCIES[name]}" for name in dependencies)


JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
DEFINITIONS = {
    JOINT_STATE: _definition(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        ("std_msgs/Header", "builtin_interfaces/Time"),
    ),
    TF_MESSAGE: _definition(
        "geometry_msgs/TransformStamped[] transforms\n",
        (
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ),
    ),
    STRING: "string data\n",
}


def stamp(t: float) -> dict[str, int]:
    """A ``builtin_interfaces/Time`` of ``t`` seconds (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: its name, parent and child link, and the links' Pinocchio BODY frame ids."""

    name: str
    parent: str
    child: str
    parent_frame: int
    child_frame: int


def urdf_joints(hand: HandModel) -> tuple[UrdfJoint, ...]:
    """Every joint of the hand's URDF (revolute and fixed), in file order (kept with the hand)."""

    def build() -> tuple[UrdfJoint, ...]:
        root = ET.fromstring(hand.urdf_xml)
        joints = []
        for element in root.iter("joint"):
            parent, child = element.find("parent"), element.find("child")
            if parent is None or child is None:
                raise ModelError(f"URDF joint {element.get('name')!r} has no parent or child link")
            names = (parent.get("link", ""), child.get("link", ""))
            ids = [hand.model.getFrameId(n, pin.FrameType.BODY) for n in names]
            if any(i >= len(hand.model.frames) for i in ids):
                raise ModelError(f"URDF joint {element.get('name')!r}: links {names} are not frames of the model")
            joints.append(UrdfJoint(element.get("name", ""), *names, *ids))
        return tuple(joints)

    return hand.memo(("io.ros2_messages.urdf_joints",), build)


def root_link(hand: HandModel) -> str:
    """The URDF's root link (the model frame's origin)."""
    children = {j.child for j in urdf_joints(hand)}
    roots = [j.parent for j in urdf_joints(hand) if j.parent not in children]
    return roots[0]


def link_transforms(hand: HandModel, q: ArrayLike) -> list[tuple[str, str, FloatArray, FloatArray]]:
    """Per URDF joint ``(parent, child, translation (3,) m, quaternion (x, y, z, w))``: the child in its parent at q."""
    data = hand.forward(q)
    out = []
    for joint in urdf_joints(hand):
        placement = data.oMf[joint.parent_frame].actInv(data.oMf[joint.child_frame])
        out.append((joint.parent, joint.child, placement.translation.copy(), quaternion(placement.rotation)))
    return out


def camera_to_model(registration: Registration) -> tuple[FloatArray, FloatArray]:
    """The model frame's origin in the left camera frame and its orientation (x, y, z, w): the rigid part.

    ``p_model = s R p_cam + t`` puts the model's origin at ``-R^T t / s`` in the camera,
    turned by ``R^T``; the scale belongs to the hand drawn under it (see docs/mcap_lsl.md).
    """
    R = registration.rotation
    return -R.T @ registration.translation / registration.scale, quaternion(R.T)


def quaternion(rotation: ArrayLike) -> FloatArray:
    """A rotation matrix as a unit quaternion ``(x, y, z, w)``."""
    return np.asarray(pin.Quaternion(np.asarray(rotation, dtype=float)).normalized().coeffs(), dtype=float)
