"""``--lsl NAME``: a Lab Streaming Layer outlet of the joint angles and keypoints, in step with EEG / EMG streams.

One sample per frame, 90 channels (``double64``): the 27 joint angles [rad] in the
records' joint order, then ``kp_<keypoint>_x``, ``_y``, ``_z`` for the 21
``KEYPOINT_NAMES`` [m, left camera frame]; NaN while not registered. The stream's
metadata (``desc/channels/channel``) gives each channel's ``label``, ``unit`` and
``type``. Each sample carries the left camera's timestamp of its frame on LSL's
clock: the offset between the two is fixed at the first frame, when that frame's
capture happened ``latency`` ms before ``local_clock()`` (docs/mcap_lsl.md).
Needs the optional extra ``handpin[lsl]`` (pylsl, which ships liblsl).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Callable

from handpin.exceptions import InputError
from handpin.io.sinks import Sink
from handpin.model import KEYPOINT_NAMES

if TYPE_CHECKING:
    from handpin.io.frame import FrameRecord

STREAM_TYPE = "MoCap"
ANGLE_UNIT = "radians"
POSITION_UNIT = "meters"
CLOSE_LINGER = 0.5  # [s] the stream stays open after the last sample while a consumer is connected


def import_pylsl() -> Any:
    """The ``pylsl`` module, or an InputError naming the extra to install."""
    try:
        import pylsl
    except (ImportError, RuntimeError) as exc:  # RuntimeError: pylsl without a loadable liblsl
        raise InputError(f"--lsl needs the optional package pylsl ({exc}): pip install 'handpin[lsl]'") from None
    return pylsl


def channel_labels(joint_names: Sequence[str]) -> list[tuple[str, str, str]]:
    """``(label, unit, type)`` of each channel: the joints, then the keypoints' x, y, z."""
    joints = [(name, ANGLE_UNIT, "JointAngle") for name in joint_names]
    points = [(f"kp_{k}_{axis}", POSITION_UNIT, f"Position{axis.upper()}") for k in KEYPOINT_NAMES for axis in "xyz"]
    return joints + points


class LslSink(Sink):
    """A Lab Streaming Layer outlet, one sample per frame.

    Args:
        name: the stream's name (what an inlet resolves, e.g. ``resolve_byprop("name", NAME)``).
        joint_names: the joints in q order (``HandModel.joint_names``); every record must have them.
        fps: the source's nominal rate [Hz], or None for an irregular stream.
        wait: seconds to wait for a consumer (e.g. LabRecorder) before the first frame; 0 = none.
        log: where a message goes (no consumer came within ``wait``).
    """

    def __init__(
        self,
        name: str,
        joint_names: Sequence[str],
        fps: float | None = None,
        wait: float = 0.0,
        log: Callable[[str], None] | None = None,
    ):
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"--lsl needs a stream name, got {name!r}")
        pylsl = import_pylsl()
        self.name = name
        self.joint_names = tuple(joint_names)
        self.labels = channel_labels(self.joint_names)
        self.sent = 0
        self._clock: Callable[[], float] = pylsl.local_clock
        self._offset: float | None = None  # LSL clock - camera clock [s]
        rate = float(fps) if fps and math.isfinite(fps) and fps > 0 else pylsl.IRREGULAR_RATE
        info = pylsl.StreamInfo(name, STREAM_TYPE, len(self.labels), rate, pylsl.cf_double64, f"handpin-{name}")
        desc = info.desc()
        desc.append_child("acquisition").append_child_value("manufacturer", "handpin")
        desc.append_child_value("reference_frame", "left camera: x right, y down, z forward (keypoints)")
        channels = desc.append_child("channels")
        for label, unit, kind in self.labels:
            channel = channels.append_child("channel")
            channel.append_child_value("label", label)
            channel.append_child_value("unit", unit)
            channel.append_child_value("type", kind)
        self._outlet = pylsl.StreamOutlet(info)
        if wait > 0 and not self._outlet.wait_for_consumers(wait) and log is not None:
            log(f"--lsl {name}: no consumer connected within {wait:g} s; streaming anyway")

    def write(self, record: FrameRecord) -> None:
        """Push the frame's sample, stamped with its left camera's timestamp on LSL's clock."""
        self._check_open(record)
        if record.joint_names != self.joint_names:
            raise InputError(f"--lsl {self.name}: frame {record.frame} has other joint names than the stream")
        t = record.t_cams[0] if record.t_cams is not None else record.t
        if self._offset is None:
            self._offset = self._clock() - record.ms.get("latency", 0.0) / 1e3 - t
        nan = math.nan
        values = record.q.tolist() if record.registered else [nan] * len(self.joint_names)
        if record.registered and record.keypoints is not None:
            values += record.keypoints.ravel().tolist()
        else:
            values += [nan] * (3 * len(KEYPOINT_NAMES))
        self._outlet.push_sample(values, t + self._offset, True)
        self.sent += 1

    def close(self) -> None:
        """Close the outlet (idempotent), after :data:`CLOSE_LINGER` if a consumer is connected; inlets see it end."""
        if not self.closed:
            self.closed = True
            if self._outlet.have_consumers():  # an inlet that pulls every few 100 ms gets the last samples too
                time.sleep(CLOSE_LINGER)
            del self._outlet

    def __repr__(self) -> str:
        return f"LslSink({self.name!r}, sent={self.sent})"
