"""Output sinks: the JSONL/CSV files parse back to what was written, flushed, NaN as null; UDP on loopback."""

from __future__ import annotations

import csv
import errno
import json
import math
import socket
import time

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.io.frame import JSON_KEYS, FrameRecord
from handpin.io.sinks import CsvSink, JsonlSink, MultiSink, UdpSink, read_jsonl, sink_for_path
from handpin.model import KEYPOINT_NAMES, MARKER_NAMES

# Stand-in joint names: the sinks take names from the record, so the model is not needed here.
JOINTS = tuple(f"joint_{i:02d}" for i in range(27))
STAGES = ("detect", "triangulate", "ik")


def make_record(
    frame: int, rng: np.random.Generator, lost=("thumb",), registered: bool = True, predicted=("ring",)
) -> FrameRecord:
    markers = rng.uniform(-0.3, 0.3, (6, 3))
    error = rng.uniform(0, 0.004, 6)
    for name in lost:
        i = MARKER_NAMES.index(name)
        markers[i] = np.nan
        error[i] = np.nan
    state = tuple(None if n in lost else "predicted" if n in predicted else "seen" for n in MARKER_NAMES)
    return FrameRecord(
        frame=frame,
        t=frame / 30.0,
        q=rng.uniform(-1.5, 1.0, 27),
        joint_names=JOINTS,
        markers=markers,
        marker_error=error,
        ms={s: float(v) for s, v in zip(STAGES, rng.uniform(0.1, 9, 3), strict=True)},
        registered=registered,
        keypoints=rng.uniform(-0.3, 0.6, (21, 3)),
        marker_state=state,
    )


def records(n=5, seed=0):
    rng = np.random.default_rng(seed)
    return [make_record(i, rng) for i in range(n)]


def check_object(obj: dict, rec: FrameRecord):
    """A parsed JSON object holds the record's values (to the documented rounding)."""
    assert tuple(obj) == JSON_KEYS
    assert obj["frame"] == rec.frame and obj["t"] == pytest.approx(rec.t, abs=1e-6)
    assert obj["registered"] is rec.registered
    if not rec.registered:
        assert obj["q"] is None  # no joint angles before registration, not the neutral pose
    else:
        assert list(obj["q"]) == list(JOINTS)
        np.testing.assert_allclose(list(obj["q"].values()), rec.q, atol=1e-6)
    for i, name in enumerate(MARKER_NAMES):
        if np.isnan(rec.markers[i, 0]):
            assert obj["markers"][name] is None and obj["marker_error_mm"][name] is None
        else:
            np.testing.assert_allclose(obj["markers"][name], rec.markers[i], atol=1e-6)
            assert obj["marker_error_mm"][name] == pytest.approx(1e3 * rec.marker_error[i], abs=1e-3)
    assert obj["ms"] == pytest.approx(rec.ms, abs=1e-3)
    assert obj["t_cams"] == pytest.approx(list(rec.t_cams), abs=1e-6)
    assert obj["skew_ms"] == (None if rec.skew_ms is None else pytest.approx(rec.skew_ms, abs=1e-3))
    if not rec.registered or rec.keypoints is None:
        assert obj["keypoints"] is None  # no joint positions before registration either
    else:
        assert len(obj["keypoints"]) == len(KEYPOINT_NAMES)
        np.testing.assert_allclose(obj["keypoints"], rec.keypoints, atol=1e-6)
    if rec.marker_state is None:
        assert obj["marker_state"] is None
    else:
        assert obj["marker_state"] == dict(zip(MARKER_NAMES, rec.marker_state, strict=True))


def test_jsonl_round_trip_with_nan_as_null(tmp_path):
    recs = records()
    path = tmp_path / "out" / "poses.jsonl"  # the missing directory is created
    with JsonlSink(path) as sink:
        for r in recs:
            sink.write(r)
    text = path.read_text()
    assert "NaN" not in text and text.count("\n") == len(recs)
    objs = read_jsonl(path)
    assert len(objs) == len(recs)
    for obj, rec in zip(objs, recs, strict=True):
        check_object(obj, rec)


def test_jsonl_every_frame_is_on_disk_after_flush_before_close(tmp_path):
    path = tmp_path / "poses.jsonl"
    sink = JsonlSink(path, flush_every=1000)  # would otherwise hold frames in the buffer
    for r in records(7):
        sink.write(r)
    sink.flush()
    with open(path) as second_handle:
        objs = [json.loads(line) for line in second_handle]
    assert [o["frame"] for o in objs] == list(range(7))
    sink.close()


def test_jsonl_flushes_every_frame_by_default(tmp_path):
    path = tmp_path / "poses.jsonl"
    sink = JsonlSink(path)
    for r in records(3):
        sink.write(r)
        assert len(read_jsonl(path)) == r.frame + 1  # as if the process died right here
    sink.close()
    sink.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        sink.write(records(1)[0])


def write_csv(path, recs):
    """Write records through a CsvSink and read the file back as dict rows."""
    with CsvSink(path) as sink:
        for r in recs:
            sink.write(r)
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_csv_round_trip(tmp_path):
    recs = records()
    path = tmp_path / "poses.csv"
    rows = write_csv(path, recs)
    header = list(rows[0])
    assert header[:30] == ["frame", "t", "registered", *JOINTS]
    assert header[30:33] == ["wrist_x", "wrist_y", "wrist_z"]
    tail = 63 + 6  # the keypoints' and the marker states' columns come last
    assert header[-6 - tail : -3 - tail] == ["detect_ms", "triangulate_ms", "ik_ms"]
    assert header[-3 - tail : -tail] == ["t_left", "t_right", "skew_ms"]
    assert header[-69:-63] == [
        "kp_wrist_x",
        "kp_wrist_y",
        "kp_wrist_z",
        "kp_thumb_cm_x",
        "kp_thumb_cm_y",
        "kp_thumb_cm_z",
    ]
    assert header[-6:] == [f"state_{m}" for m in MARKER_NAMES]
    assert "little_error_mm" in header and "kp_little_tip_z" in header
    assert len(header) == 3 + 27 + 18 + 6 + 3 + 3 + 63 + 6
    assert len(rows) == len(recs)
    for row, rec in zip(rows, recs, strict=True):
        assert int(row["frame"]) == rec.frame and row["registered"] == "true"
        np.testing.assert_allclose([float(row[j]) for j in JOINTS], rec.q, atol=1e-6)
        assert row["thumb_x"] == row["thumb_y"] == row["thumb_z"] == row["thumb_error_mm"] == ""
        assert float(row["index_y"]) == pytest.approx(rec.markers[2, 1], abs=1e-6)
        assert float(row["ik_ms"]) == pytest.approx(rec.ms["ik"], abs=1e-3)
        k = KEYPOINT_NAMES.index("index_pip")
        assert [float(row[f"kp_index_pip_{a}"]) for a in "xyz"] == pytest.approx(rec.keypoints[k], abs=1e-6)
        assert (row["state_wrist"], row["state_thumb"], row["state_ring"]) == ("seen", "", "predicted")


def test_csv_flush_and_fixed_columns(tmp_path):
    path = tmp_path / "poses.csv"
    sink = CsvSink(path, flush_every=50)
    recs = records(4)
    for r in recs[:3]:
        sink.write(r)
    sink.flush()
    with open(path, newline="") as f:
        assert len(list(csv.DictReader(f))) == 3
    recs[3].ms["viewer"] = 1.0
    with pytest.raises(InputError, match=r"stage\(s\) \['viewer'\] that the CSV header lacks"):
        sink.write(recs[3])
    sink.close()


def test_unwritable_path_and_unknown_extension_are_input_errors(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match=r"cannot write output file .*file/poses.jsonl"):
        JsonlSink(blocker / "poses.jsonl")
    with pytest.raises(InputError, match=r"poses.txt has extension '.txt'; valid extensions are .jsonl, .csv"):
        sink_for_path(tmp_path / "poses.txt")
    assert isinstance(sink_for_path(tmp_path / "a.JSONL"), JsonlSink)
    assert isinstance(sink_for_path(tmp_path / "a.csv"), CsvSink)


def test_udp_sends_one_json_datagram_per_frame_on_loopback():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    port = receiver.getsockname()[1]
    recs = records(3)
    try:
        with UdpSink(f"127.0.0.1:{port}") as sink:
            for r in recs:
                sink.write(r)
        assert (sink.sent, sink.dropped) == (3, 0)
        for rec in recs:
            check_object(json.loads(receiver.recv(65536)), rec)
    finally:
        receiver.close()


def loopback_receiver() -> socket.socket:
    """A UDP socket on 127.0.0.1 with room for far more than the datagrams a test sends."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    return receiver


def received_frames(receiver: socket.socket, expected: int) -> list[int]:
    """The frame numbers of the datagrams that arrived: up to ``expected`` of them, and no more."""
    frames = []
    for _ in range(expected):
        try:
            frames.append(json.loads(receiver.recv(65536))["frame"])
        except TimeoutError:
            break
    receiver.settimeout(0.2)
    with pytest.raises(TimeoutError):  # nothing beyond what was sent
        receiver.recv(65536)
    return frames


def test_udp_without_a_listener_does_not_raise_or_block():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # now nobody listens on that port
    started = time.monotonic()
    with UdpSink(f"localhost:{port}") as sink:
        for r in records(20):
            sink.write(r)
    assert time.monotonic() - started < 1.0
    # Nobody listening is not an error: the operating system takes every datagram.
    assert (sink.sent, sink.dropped, sink.last_error) == (20, 0, None)


def test_udp_every_datagram_counted_as_sent_arrives():
    receiver = loopback_receiver()
    try:
        with UdpSink(f"127.0.0.1:{receiver.getsockname()[1]}") as sink:
            for r in records(20):
                sink.write(r)
        assert (sink.sent, sink.dropped) == (20, 0)
        assert received_frames(receiver, sink.sent) == list(range(20))
    finally:
        receiver.close()


class RefusingSocket:
    """A socket whose ``sendto`` fails like a full send buffer for the chosen calls (0-based)."""

    def __init__(self, real: socket.socket, refuse: set[int]):
        self.real, self.refuse, self.calls = real, refuse, 0

    def sendto(self, payload: bytes, address) -> int:
        call, self.calls = self.calls, self.calls + 1
        if call in self.refuse:
            raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
        return self.real.sendto(payload, address)

    def close(self) -> None:
        self.real.close()


def test_udp_a_datagram_the_os_refuses_is_dropped_counted_and_the_rest_arrive(monkeypatch):
    receiver = loopback_receiver()
    try:
        sink = UdpSink(f"127.0.0.1:{receiver.getsockname()[1]}")
        monkeypatch.setattr(sink, "_socket", RefusingSocket(sink._socket, refuse={3, 4, 11}))
        with sink:
            for r in records(20):
                sink.write(r)  # never raises: a refused datagram is lost, as UDP allows
        assert (sink.sent, sink.dropped) == (17, 3)
        assert sink.last_error == "BlockingIOError: Resource temporarily unavailable"
        assert received_frames(receiver, sink.sent) == [i for i in range(20) if i not in (3, 4, 11)]
    finally:
        receiver.close()


@pytest.mark.parametrize("spec", ["9870", "localhost", ":9870", "host:", "host:port", "host:70000", "host:0"])
def test_bad_udp_spec(spec):
    with pytest.raises(InputError, match=r"--udp must be HOST:PORT .*got"):
        UdpSink(spec)


def test_multisink_writes_to_all_and_closes_all(tmp_path):
    recs = records(3)
    with MultiSink([JsonlSink(tmp_path / "a.jsonl"), CsvSink(tmp_path / "a.csv")]) as sink:
        for r in recs:
            sink.write(r)
    assert all(s.closed for s in sink.sinks)
    assert len(read_jsonl(tmp_path / "a.jsonl")) == 3
    with open(tmp_path / "a.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 3


def test_frame_record_checks_shapes_and_names_the_field():
    rec = records(1)[0]
    with pytest.raises(InputError, match=r"FrameRecord.q must have shape \(27,\)"):
        FrameRecord(
            frame=0, t=0.0, q=np.zeros(26), joint_names=JOINTS, markers=rec.markers, marker_error=rec.marker_error
        )
    with pytest.raises(InputError, match=r"FrameRecord.markers must have shape \(6, 3\)"):
        FrameRecord(
            frame=0, t=0.0, q=rec.q, joint_names=JOINTS, markers=np.zeros((6, 2)), marker_error=rec.marker_error
        )
    with pytest.raises(InputError, match="FrameRecord.t must be finite"):
        FrameRecord(
            frame=0, t=math.nan, q=rec.q, joint_names=JOINTS, markers=rec.markers, marker_error=rec.marker_error
        )


def test_read_jsonl_names_the_bad_line(tmp_path):
    path = tmp_path / "p.jsonl"
    path.write_text('{"frame": 0}\n\n{"frame": 1\n')
    with pytest.raises(InputError, match=r"p.jsonl:3: not valid JSON"):
        read_jsonl(path)


def test_nan_anywhere_becomes_null_and_the_line_stays_valid_json(tmp_path):
    rec = records(1)[0]
    rec.q[4] = np.nan
    rec.markers[2, 1] = np.nan  # one NaN coordinate: the whole marker is null
    rec.ms["ik"] = math.inf
    obj = json.loads(rec.to_json())
    assert obj["q"]["joint_04"] is None and obj["markers"]["index"] is None and obj["ms"]["ik"] is None


def test_csv_header_with_the_hand_models_joint_names(tmp_path):
    import handpin

    hand = handpin.load_hand()
    rec = FrameRecord(
        frame=0,
        t=0.0,
        q=hand.neutral(),
        joint_names=hand.joint_names,
        markers=hand.marker_positions(hand.neutral()),
        marker_error=np.zeros(6),
        ms={"ik": 1.0},
    )
    with CsvSink(tmp_path / "p.csv") as sink:
        sink.write(rec)
    header = (tmp_path / "p.csv").read_text().splitlines()[0].split(",")
    assert header[3:30] == list(hand.joint_names) and "middle_z" in header and header[-4 - 69] == "ik_ms"
    assert header[-69:] == [f"kp_{k}_{a}" for k in hand.keypoint_names for a in "xyz"] + [
        f"state_{m}" for m in hand.marker_names
    ]
    row = (tmp_path / "p.csv").read_text().splitlines()[1].split(",")
    assert row[-69:] == [""] * 69  # no keypoints or marker states given: empty cells


# ---------------------------------------------------------------- registered or not
def mixed_records(seed=3):
    """Two frames before registration (q null in the outputs), then three after."""
    rng = np.random.default_rng(seed)
    return [make_record(i, rng, registered=i >= 2) for i in range(5)]


def test_jsonl_round_trip_of_registered_and_unregistered_records(tmp_path):
    recs = mixed_records()
    path = tmp_path / "poses.jsonl"
    with JsonlSink(path) as sink:
        for r in recs:
            sink.write(r)
    objs = read_jsonl(path)
    assert [o["registered"] for o in objs] == [False, False, True, True, True]
    for obj, rec in zip(objs, recs, strict=True):
        check_object(obj, rec)  # q null before registration; markers and times as written
    assert '"registered":false,"q":null' in path.read_text().splitlines()[0]


def test_csv_round_trip_of_registered_and_unregistered_records(tmp_path):
    recs = mixed_records()
    path = tmp_path / "poses.csv"
    rows = write_csv(path, recs)
    assert [row["registered"] for row in rows] == ["false", "false", "true", "true", "true"]
    for row, rec in zip(rows, recs, strict=True):
        if rec.registered:
            np.testing.assert_allclose([float(row[j]) for j in JOINTS], rec.q, atol=1e-6)
        else:
            assert all(row[j] == "" for j in JOINTS)  # empty cells, not the neutral pose
            assert all(row[f"kp_{k}_{a}"] == "" for k in KEYPOINT_NAMES for a in "xyz")
        assert float(row["index_x"]) == pytest.approx(rec.markers[2, 0], abs=1e-6)
        assert float(row["detect_ms"]) == pytest.approx(rec.ms["detect"], abs=1e-3)


def test_read_jsonl_reads_records_written_before_the_registered_field(tmp_path):
    old = records(2)[0].to_dict()
    del old["registered"], old["keypoints"], old["marker_state"]
    path = tmp_path / "old.jsonl"
    path.write_text(json.dumps(old) + "\n" + json.dumps({**old, "frame": 1, "q": None}) + "\n")
    first, second = read_jsonl(path)
    assert tuple(first) == JSON_KEYS
    assert first["registered"] is True and second["registered"] is False
    assert first["q"] == old["q"]


def test_frame_record_registered_must_be_a_bool():
    rec = records(1)[0]
    with pytest.raises(InputError, match="FrameRecord.registered must be True or False, got 'no'"):
        FrameRecord(
            frame=0,
            t=0.0,
            q=rec.q,
            joint_names=JOINTS,
            markers=rec.markers,
            marker_error=rec.marker_error,
            registered="no",
        )
    assert (
        FrameRecord(
            frame=0, t=0.0, q=rec.q, joint_names=JOINTS, markers=rec.markers, marker_error=rec.marker_error
        ).registered
        is True
    )  # callers that do not say


# ---------------------------------------------------------------- issue 12: each camera's time, delay, latency
def timed_records(seed=5):
    """Records as the tracker makes them from real cameras: both cameras' times, a delay once estimated, latency."""
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(4):
        rec = make_record(i, rng)
        rec.t_cams = (rec.t - 0.001, rec.t + 0.0125)
        rec.skew_ms = None if i < 2 else 13.4 + 0.1 * i
        rec.ms["latency"] = 20.0 + i
        recs.append(rec)
    return recs


def test_jsonl_records_carry_both_cameras_times_the_delay_and_the_latency(tmp_path):
    recs = timed_records()
    with JsonlSink(tmp_path / "p.jsonl") as sink:
        for r in recs:
            sink.write(r)
    objs = read_jsonl(tmp_path / "p.jsonl")
    for obj, rec in zip(objs, recs, strict=True):
        check_object(obj, rec)
        assert obj["t_cams"] == pytest.approx([rec.t - 0.001, rec.t + 0.0125], abs=1e-6)
        assert obj["ms"]["latency"] == pytest.approx(20.0 + rec.frame)
    assert [o["skew_ms"] for o in objs] == [None, None, pytest.approx(13.6), pytest.approx(13.7)]
    assert '"skew_ms":null' in (tmp_path / "p.jsonl").read_text().splitlines()[0]


def test_csv_rows_carry_both_cameras_times_the_delay_and_the_latency(tmp_path):
    recs = timed_records()
    rows = write_csv(tmp_path / "p.csv", recs)
    assert list(rows[0])[-4 - 69 : -69] == ["latency_ms", "t_left", "t_right", "skew_ms"]
    for row, rec in zip(rows, recs, strict=True):
        assert float(row["t_left"]) == pytest.approx(rec.t - 0.001, abs=1e-6)
        assert float(row["t_right"]) == pytest.approx(rec.t + 0.0125, abs=1e-6)
        assert float(row["latency_ms"]) == pytest.approx(20.0 + rec.frame)
        if rec.skew_ms is None:
            assert row["skew_ms"] == ""  # no estimate yet: an empty cell
        else:
            assert float(row["skew_ms"]) == pytest.approx(rec.skew_ms)


def test_a_record_without_camera_times_has_both_at_t_and_bad_ones_are_named():
    rec = records(1)[0]
    assert rec.t_cams == (rec.t, rec.t) and rec.skew_ms is None
    assert json.loads(rec.to_json())["t_cams"] == [rec.t, rec.t]
    with pytest.raises(InputError, match="FrameRecord.t_cams must be finite seconds"):
        FrameRecord(
            frame=0,
            t=0.0,
            q=rec.q,
            joint_names=JOINTS,
            markers=rec.markers,
            marker_error=rec.marker_error,
            t_cams=(0.0, math.nan),
        )
    with pytest.raises(InputError, match=r"FrameRecord.t_cams must be \(left, right\) seconds"):
        FrameRecord(
            frame=0, t=0.0, q=rec.q, joint_names=JOINTS, markers=rec.markers, marker_error=rec.marker_error, t_cams=0.0
        )
    with pytest.raises(InputError, match="FrameRecord.skew_ms must be milliseconds or None"):
        FrameRecord(
            frame=0,
            t=0.0,
            q=rec.q,
            joint_names=JOINTS,
            markers=rec.markers,
            marker_error=rec.marker_error,
            skew_ms="12",
        )


def test_read_jsonl_reads_records_written_before_the_cameras_had_their_own_times(tmp_path):
    old = records(1)[0].to_dict()
    del old["t_cams"], old["skew_ms"], old["keypoints"], old["marker_state"]
    path = tmp_path / "old.jsonl"
    path.write_text(json.dumps(old) + "\n")
    (obj,) = read_jsonl(path)
    assert tuple(obj) == JSON_KEYS
    assert obj["t_cams"] == [old["t"], old["t"]] and obj["skew_ms"] is None and "latency" not in obj["ms"]


# ---------------------------------------------------------------- issues 17 / 18: keypoints, marker_state
def test_read_jsonl_reads_records_written_before_keypoints_and_marker_state_as_unknown(tmp_path):
    old = records(1)[0].to_dict()
    assert old["keypoints"] is not None and old["marker_state"]["ring"] == "predicted"
    del old["keypoints"], old["marker_state"]
    path = tmp_path / "old.jsonl"
    other = {"type": "registration", "t": 1.5, "scale": 1.0}
    path.write_text(json.dumps(old) + "\n" + json.dumps(other) + "\n")
    obj, registration = read_jsonl(path)
    assert tuple(obj) == JSON_KEYS and obj["keypoints"] is None and obj["marker_state"] is None
    assert registration == other  # a line with a type is not a frame: left alone


def test_keypoints_are_null_while_not_registered_and_marker_state_null_when_not_given():
    rng = np.random.default_rng(7)
    rec = make_record(0, rng, registered=False)
    obj = rec.to_dict()
    assert obj["q"] is None and obj["keypoints"] is None  # kept in the record, not written
    assert rec.keypoints is not None and rec.keypoints.shape == (21, 3)
    rec.marker_state = None
    assert rec.to_dict()["marker_state"] is None


def test_frame_record_checks_keypoints_and_marker_state():
    rec = records(1)[0]
    kw = {"frame": 0, "t": 0.0, "q": rec.q, "joint_names": JOINTS, "markers": rec.markers}
    kw["marker_error"] = rec.marker_error
    with pytest.raises(InputError, match=r"FrameRecord.keypoints must have shape \(21, 3\)"):
        FrameRecord(**kw, keypoints=np.zeros((6, 3)))
    with pytest.raises(InputError, match="FrameRecord.marker_state must be one of seen / one / predicted or None"):
        FrameRecord(**kw, marker_state=("seen", None, "seen", "lost", "seen", "seen"))
    with pytest.raises(InputError, match="for each of the 6 markers"):
        FrameRecord(**kw, marker_state=("seen",) * 5)
    with pytest.raises(InputError, match="must be one state"):
        FrameRecord(**kw, marker_state=3)
    # thumb is NaN in the record: a state for it, or none for a measured marker, contradicts ``markers``
    with pytest.raises(InputError, match="None exactly where markers is NaN"):
        FrameRecord(**kw, marker_state=("seen",) * 6)
    with pytest.raises(InputError, match="None exactly where markers is NaN"):
        FrameRecord(**kw, marker_state=("seen", None, None, "seen", "seen", "seen"))
    ok = FrameRecord(**kw, marker_state=["one", None, "seen", "seen", "predicted", "seen"])
    assert ok.marker_state == ("one", None, "seen", "seen", "predicted", "seen")
