"""BVH output: the hand model's joints as a BVH skeleton, one motion frame per tracked frame.

The skeleton has one BVH joint per point where the model's joints sit (the URDF joints that
share an origin become one BVH joint with their rotations combined): ``elbow`` (the root),
``wrist``, ``<finger>_mp``, ``_pip``, ``_dip``, ``thumb_cm``, ``thumb_mp``, ``thumb_ip``, and an
End Site at each tip, named as ``KEYPOINT_NAMES``. The rest pose is q = 0 with every joint's
axes along the model frame's, offsets in metres in the model frame; every joint has the channels
``Zrotation Yrotation Xrotation`` (degrees), the root also ``X/Y/Zposition``. The URDF origins'
fixed rotations and negative axes are folded into the channels: each BVH joint's rotation is its
links' rotation relative to the rest pose, in its parent's (see ``docs/bvh.md``), so the BVH's
joint positions are the model's forward kinematics of ``q``.

:class:`BvhSink` keeps the frames' joint angles and writes the file on ``close`` (through a
temporary file and a rename, so the file is whole, with the right ``Frames:`` count, after
Ctrl-C or SIGTERM too): the skeleton is the model tracked with at the end (the header's shape, or
the last registration's coarse proportions).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from handpin.exceptions import InputError
from handpin.io.frame import FrameRecord
from handpin.io.sinks import STDOUT, Sink
from handpin.model import KEYPOINT_FRAMES

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import FloatArray, PathLike

ROTATION_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
DEFAULT_FPS = 30.0
_SAME_POINT = 1e-9  # [m] a joint this close to its parent joint shares its BVH joint
_DECIMALS = 6  # offsets and positions to 1 um, angles to 1e-6 degree


@dataclass(frozen=True)
class BvhJoint:
    """One BVH joint: its model joints (Pinocchio indices, parent first), parent, rest offsets."""

    name: str
    joints: tuple[int, ...]
    parent: int | None  # index in the skeleton's joints, None for the root
    offset: tuple[float, float, float]  # [m] from the parent's origin at rest, model axes
    end_site: tuple[float, float, float] | None  # [m] the tip from this joint's origin, if it has one


class BvhSkeleton:
    """The BVH joints of a hand model, and the channel values of its joint angles.

    Args:
        hand: the model; its joints at q = 0 are the rest pose.
    """

    def __init__(self, hand: HandModel) -> None:
        import pinocchio as pin

        self.hand = hand
        model = hand.model
        data = model.createData()
        q0 = np.zeros(model.nq)
        pin.forwardKinematics(model, data, q0)
        pin.updateFramePlacements(model, data)
        self._rest_rotation = [data.oMi[i].rotation.copy() for i in range(model.njoints)]
        self._rest_position = [data.oMi[i].translation.copy() for i in range(model.njoints)]
        self.joints = self._group(model, data)

    def _group(self, model: Any, data: Any) -> tuple[BvhJoint, ...]:
        """Model joints sharing an origin as one BVH joint; an End Site at each tip frame."""
        children = [0] * model.njoints
        for i in range(1, model.njoints):
            children[model.parents[i]] += 1
        group_of: dict[int, int] = {}
        members: list[list[int]] = []
        parents: list[int | None] = []
        for i in range(1, model.njoints):
            parent = model.parents[i]
            shares = np.linalg.norm(model.jointPlacements[i].translation) < _SAME_POINT
            if parent > 0 and shares and children[parent] == 1:
                group_of[i] = group_of[parent]
                members[group_of[i]].append(i)
                continue
            group_of[i] = len(members)
            members.append([i])
            parents.append(None if parent == 0 else group_of[parent])
        names = {v: k for k, v in KEYPOINT_FRAMES.items()}
        tips = {
            model.frames[model.getFrameId(frame)].parentJoint: data.oMf[model.getFrameId(frame)].translation
            for name, frame in KEYPOINT_FRAMES.items()
            if name.endswith("_tip")
        }
        out = []
        for g, joints in enumerate(members):
            first, last = model.names[joints[0]], joints[-1]
            name = names.get(first) or first.rsplit("_", 1)[0]
            origin = self._rest_position[joints[0]]
            parent = parents[g]
            base = np.zeros(3) if parent is None else self._rest_position[members[parent][0]]
            tip = tips.get(last)
            out.append(
                BvhJoint(
                    name,
                    tuple(joints),
                    parent,
                    _triple(origin - base),
                    None if tip is None else _triple(tip - origin),
                )
            )
        return tuple(out)

    @property
    def channel_count(self) -> int:
        """Channels per frame: the root's 6, 3 for every other joint."""
        return 3 * len(self.joints) + 3

    def hierarchy(self) -> str:
        """The ``HIERARCHY`` section."""
        lines = ["HIERARCHY"]
        kids: dict[int | None, list[int]] = {}
        for k, joint in enumerate(self.joints):
            kids.setdefault(joint.parent, []).append(k)

        def emit(k: int, depth: int) -> None:
            joint, pad = self.joints[k], "  " * depth
            lines.append(f"{pad}{'ROOT' if joint.parent is None else 'JOINT'} {joint.name}")
            lines.append(f"{pad}{{")
            lines.append(f"{pad}  OFFSET {_fmt(joint.offset)}")
            channels = (*POSITION_CHANNELS, *ROTATION_CHANNELS) if joint.parent is None else ROTATION_CHANNELS
            lines.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
            for child in kids.get(k, []):
                emit(child, depth + 1)
            if joint.end_site is not None:
                lines.extend(
                    (f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_fmt(joint.end_site)}", f"{pad}  }}")
                )
            lines.append(f"{pad}}}")

        (root,) = kids[None]
        emit(root, 0)
        return "\n".join(lines) + "\n"

    def channels(self, q: FloatArray) -> FloatArray:
        """(F, 27) joint angles [rad] -> (F, :attr:`channel_count`) channel values (m, degrees), file order."""
        import pinocchio as pin

        model = self.hand.model
        data = model.createData()
        q = np.asarray(q, dtype=np.float64).reshape(-1, model.nq)
        order = self._file_order()
        out = np.empty((len(q), self.channel_count))
        for f, qf in enumerate(q):
            pin.forwardKinematics(model, data, qf)
            relative = []  # G_k = W_k(q) W_k(0)^T: each BVH joint's rotation from the rest pose, model axes
            for joint in self.joints:
                last = joint.joints[-1]
                relative.append(data.oMi[last].rotation @ self._rest_rotation[last].T)
            root = self.joints[order[0]]
            out[f, :3] = data.oMi[root.joints[0]].translation
            for n, k in enumerate(order):
                parent = self.joints[k].parent
                local = relative[k] if parent is None else relative[parent].T @ relative[k]
                out[f, 3 + 3 * n : 6 + 3 * n] = zyx_degrees(local)
        return out

    def _file_order(self) -> list[int]:
        """The joints in the order the hierarchy lists them (depth first), which the motion lines follow."""
        kids: dict[int | None, list[int]] = {}
        for k, joint in enumerate(self.joints):
            kids.setdefault(joint.parent, []).append(k)
        order: list[int] = []
        stack = list(reversed(kids[None]))
        while stack:
            k = stack.pop()
            order.append(k)
            stack.extend(reversed(kids.get(k, [])))
        return order


def zyx_degrees(R: FloatArray) -> tuple[float, float, float]:
    """(z, y, x) angles [deg] with ``R = Rz(z) @ Ry(y) @ Rx(x)`` (the channels ``Zrotation Yrotation Xrotation``)."""
    sy = max(-1.0, min(1.0, -float(R[2, 0])))
    y = math.asin(sy)
    if abs(sy) < 1.0 - 1e-12:
        z = math.atan2(R[1, 0], R[0, 0])
        x = math.atan2(R[2, 1], R[2, 2])
    else:  # gimbal lock: x folded into z
        z = math.atan2(-R[0, 1], R[1, 1])
        x = 0.0
    return math.degrees(z), math.degrees(y), math.degrees(x)


def write_bvh(file: IO[str], skeleton: BvhSkeleton, channels: FloatArray, frame_time: float) -> None:
    """The whole BVH text: hierarchy, ``MOTION``, ``Frames:``, ``Frame Time:`` and one line per frame."""
    file.write(skeleton.hierarchy())
    file.write(f"MOTION\nFrames: {len(channels)}\nFrame Time: {frame_time:.9f}\n")
    for row in channels:
        file.write(" ".join(f"{v:.{_DECIMALS}f}" for v in row) + "\n")


def _triple(v: FloatArray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _fmt(v: tuple[float, float, float]) -> str:
    return " ".join(f"{c:.{_DECIMALS}f}" for c in v)


class BvhSink(Sink):
    """A BVH file of the run: its frames' joint angles kept, the file written on ``close``.

    A frame without angles (not registered, or a NaN) repeats the last pose; before the first
    registered frame that is the rest pose (q = 0).

    Args:
        path: the file (``-``: standard output); written on close, through a temporary file
            beside it and a rename when it is a regular file.
        hand: the model whose skeleton to write; default: the one the header and the last
            registration record describe (:func:`~handpin.io.metadata.hand_from_metadata`).
        fps: the frame rate; default: the header's ``fps``, else :data:`DEFAULT_FPS`.
    """

    def __init__(self, path: PathLike, hand: HandModel | None = None, fps: float | None = None) -> None:
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise InputError(f"the BVH frame rate must be positive, got {fps!r}")
        self.path = Path(path)
        self._stdout = str(path) == STDOUT
        self.hand = hand
        self.fps = fps
        self.header: dict[str, Any] | None = None
        self.registration: dict[str, Any] | None = None
        self._q: list[FloatArray] = []
        self._last: FloatArray | None = None
        self.frames_written = 0

    def start(self, header: dict[str, Any]) -> None:
        """Keep the header: the model and the nominal rate."""
        self.header = header

    def registered(self, record: dict[str, Any]) -> None:
        """Keep the registration: its coarse proportions make the model."""
        self.registration = record

    def write(self, record: FrameRecord) -> None:
        """Keep the frame's joint angles (the last pose again if it has none)."""
        self._check_open(record)
        q = np.asarray(record.q, dtype=np.float64)
        if record.registered and np.all(np.isfinite(q)):
            self._last = q.copy()
        elif self._last is None:
            self._last = np.zeros(len(record.joint_names))
        self._q.append(self._last)
        self.frames_written += 1

    def close(self) -> None:
        """Write the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        from handpin.io.metadata import hand_from_metadata

        hand = self.hand or hand_from_metadata(self.header, self.registration)
        skeleton = BvhSkeleton(hand)
        q = np.array(self._q).reshape(-1, hand.model.nq)
        header_fps = (self.header or {}).get("fps")
        fps = self.fps or (float(header_fps) if header_fps else DEFAULT_FPS)
        channels = skeleton.channels(q)
        if self._stdout:
            write_bvh(sys.stdout, skeleton, channels, 1.0 / fps)
            sys.stdout.flush()
            return
        _write_file(self.path, lambda file: write_bvh(file, skeleton, channels, 1.0 / fps))

    def __repr__(self) -> str:
        return f"BvhSink({str(self.path)!r}, frames_written={self.frames_written})"


def _write_file(path: Path, write: Any) -> None:
    """``write(file)`` to ``path``: a regular file through a temporary one and a rename, others directly."""
    from handpin.io.output_paths import is_regular_target

    try:
        if not is_regular_target(path):
            with open(path, "w", encoding="utf-8") as file:
                write(file)
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(temporary, "w", encoding="utf-8") as file:
                write(file)
            os.replace(temporary, path)
        finally:
            temporary.unlink(missing_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write output file {path}: {exc.strerror or exc}") from None
