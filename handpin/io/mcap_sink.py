"""``--out poses.mcap``: the tracked hand as ROS 2 messages in an MCAP file (Foxglove, ``ros2 bag``), no ROS needed.

Topics (docs/mcap_lsl.md):

- ``/hand/joint_states``: ``sensor_msgs/msg/JointState``, the URDF's joint names and q [rad];
- ``/tf``: ``tf2_msgs/msg/TFMessage``, the left camera -> the model's root link, then every
  URDF joint's parent -> child link at q, as robot_state_publisher publishes them;
- ``/robot_description``: ``std_msgs/msg/String``, the URDF (latched), at the first frame and
  again whenever the hand drawn changes (the tracker's coarse proportions, the registration's scale).

Messages are stamped (header and log time) with the left camera's timestamp of the frame,
the camera whose frame the keypoints are in. Frames without joint angles (before
registration) get no JointState and no ``/tf``. Needs the optional extra ``handpin[ros]``.

``track.py`` gives the tracker (:class:`TrackedHand`); ``convert.py`` gives nothing, and the
sink follows the file's header and registration records instead (:class:`RecordedHand`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

from handpin.exceptions import InputError
from handpin.io.ros2_messages import (
    DEFINITIONS,
    JOINT_STATE,
    STRING,
    TF_MESSAGE,
    camera_to_model,
    link_transforms,
    root_link,
    stamp,
)
from handpin.io.sinks import Sink

if TYPE_CHECKING:
    from handpin.io.frame import FrameRecord
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.types import PathLike

JOINT_STATES_TOPIC = "/hand/joint_states"
TF_TOPIC = "/tf"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
CAMERA_FRAME = "camera_left_optical_frame"  # x right, y down, z forward: the OpenCV / ROS optical convention
CHUNK_BYTES = 256 * 1024  # a chunk is written (compressed) to the file when it reaches this size
_FOREVER = "    sec: 2147483647\n    nsec: 4294967295\n"
# rosbag2's offered_qos_profiles: reliable, transient local (latched), keep last 1 -- as robot_state_publisher's.
LATCHED_QOS = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    f"  deadline:\n{_FOREVER}  lifespan:\n{_FOREVER}  liveliness: 1\n"
    f"  liveliness_lease_duration:\n{_FOREVER}  avoid_ros_namespace_conventions: false\n"
)


class RecordedHand:
    """The hand and registration a poses file's records describe: the header's model, each registration's."""

    def __init__(self) -> None:
        from handpin.model import load_hand

        self.hand: HandModel = load_hand()  # a file without a header: the default model
        self.registration: Registration | None = None
        self._header: dict[str, Any] | None = None

    def start(self, header: dict[str, Any]) -> None:
        """The header record: the model the file was tracked with."""
        from handpin.io.metadata import hand_from_metadata

        self._header = header
        self.hand = hand_from_metadata(header)

    def registered(self, record: dict[str, Any]) -> None:
        """A registration record: its similarity, and the model with its coarse proportions."""
        from handpin.io.metadata import hand_from_metadata, registration_from_record

        self.registration = registration_from_record(record)
        self.hand = hand_from_metadata(self._header, record)


class TrackedHand(Protocol):
    """What the sink reads each frame: the hand tracked with and the registration (a Tracker has both)."""

    @property
    def hand(self) -> HandModel:
        """The model ``q`` belongs to."""
        ...

    @property
    def registration(self) -> Registration | None:
        """The camera -> model similarity, or None before registration."""
        ...


def import_mcap() -> tuple[Any, Callable[[str, str], dict[str, Callable[[Any], bytes]]]]:
    """The mcap Writer and compression, and mcap-ros2-support's encoder factory; or an InputError naming the extra."""
    try:
        from mcap.writer import CompressionType, Writer
        from mcap_ros2._dynamic import serialize_dynamic  # what mcap_ros2.writer.Writer encodes with
    except ImportError as exc:
        raise InputError(
            f"writing .mcap needs the optional packages mcap and mcap-ros2-support ({exc}): pip install 'handpin[ros]'"
        ) from None
    return (Writer, CompressionType.ZSTD), serialize_dynamic


class McapSink(Sink):
    """ROS 2 messages of every frame in an MCAP file; ``close`` writes its index (a valid file on Ctrl-C too).

    Args:
        path: the ``.mcap`` file to write; missing parent directories are created.
        tracked: the tracker (or anything with ``hand`` and ``registration``), read at each frame;
            None: a :class:`RecordedHand` that ``start`` and ``registered`` feed (a recorded file).
    """

    def __init__(self, path: PathLike, tracked: TrackedHand | None = None):
        (writer_class, compression), serialize = import_mcap()
        self.path = Path(path)
        self._recorded = RecordedHand() if tracked is None else None
        self.tracked: TrackedHand = tracked if tracked is not None else self._recorded  # type: ignore[assignment]
        self.frames_written = 0
        self._drawn: tuple[object, float, HandModel] | None = None  # (shape, scale, the hand drawn)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None
        self._writer = writer_class(self._file, chunk_size=CHUNK_BYTES, compression=compression)
        self._writer.start(profile="ros2", library="handpin")
        self._channels: dict[str, tuple[int, Callable[[Any], bytes]]] = {}
        for topic, kind, metadata in (
            (ROBOT_DESCRIPTION_TOPIC, STRING, {"offered_qos_profiles": LATCHED_QOS}),
            (JOINT_STATES_TOPIC, JOINT_STATE, {}),
            (TF_TOPIC, TF_MESSAGE, {}),
        ):
            schema = self._writer.register_schema(kind, "ros2msg", DEFINITIONS[kind].encode())
            channel = self._writer.register_channel(topic, "cdr", schema, metadata)
            self._channels[topic] = (channel, serialize(kind, DEFINITIONS[kind])[kind])
        self._sequence = 0

    def start(self, header: dict[str, Any]) -> None:
        """The file's header record; used when no tracker was given (else the tracker's hand is the truth)."""
        if self._recorded is not None:
            self._recorded.start(header)

    def registered(self, record: dict[str, Any]) -> None:
        """A registration record; used when no tracker was given."""
        if self._recorded is not None:
            self._recorded.registered(record)

    def write(self, record: FrameRecord) -> None:
        """The frame's messages: the URDF if the hand drawn changed, JointState and TF once registered."""
        self._check_open(record)
        t = record.t_cams[0] if record.t_cams is not None else record.t
        if t < 0:
            raise InputError(f"{self.path}: frame {record.frame} has the timestamp {t} s; MCAP times start at 0")
        ns = int(round(t * 1e9))
        registration = self.tracked.registration if record.registered else None
        hand = self._hand_drawn(registration, ns)
        if registration is None:
            return
        header = {"stamp": stamp(t), "frame_id": ""}
        q = record.q.tolist()
        self._message(JOINT_STATES_TOPIC, ns, {"header": header, "name": list(record.joint_names), "position": q})
        origin, rotation = camera_to_model(registration)
        transforms = [_transform(t, CAMERA_FRAME, root_link(hand), origin, rotation)]
        transforms += [_transform(t, *link) for link in link_transforms(hand, q)]
        self._message(TF_TOPIC, ns, {"transforms": transforms})
        self.frames_written += 1

    def _hand_drawn(self, registration: Registration | None, ns: int) -> HandModel:
        """The hand as the camera sees it (the tracker's, scaled by 1 / registration scale); its URDF on change."""
        hand = self.tracked.hand
        scale = 1.0 if registration is None else registration.scale
        if self._drawn is not None and self._drawn[:2] == (hand.shape, scale):
            return self._drawn[2]
        drawn = hand
        if not math.isclose(scale, 1.0, rel_tol=1e-9, abs_tol=0.0):
            from handpin.model import load_hand
            from handpin.registration.proportions import scaled

            drawn = load_hand(shape=scaled(hand.shape, 1.0 / scale))
        self._drawn = (hand.shape, scale, drawn)
        self._message(ROBOT_DESCRIPTION_TOPIC, ns, {"data": drawn.urdf_xml})
        return drawn

    def _message(self, topic: str, ns: int, message: dict[str, Any]) -> None:
        channel, encode = self._channels[topic]
        self._sequence += 1
        try:
            self._writer.add_message(
                channel_id=channel, log_time=ns, publish_time=ns, data=encode(message), sequence=self._sequence
            )
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def flush(self) -> None:
        """Push the finished chunks to the operating system (the open chunk stays until it is full or closed)."""
        if not self.closed:
            self._file.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._file.close()
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None

    def __repr__(self) -> str:
        return f"McapSink({str(self.path)!r}, frames_written={self.frames_written})"


def _transform(t: float, parent: str, child: str, translation: Any, rotation: Any) -> dict[str, Any]:
    """A ``geometry_msgs/TransformStamped``: ``child``'s placement in ``parent`` at ``t`` seconds."""
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in rotation)
    return {
        "header": {"stamp": stamp(t), "frame_id": parent},
        "child_frame_id": child,
        "transform": {"translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}},
    }
