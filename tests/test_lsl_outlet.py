"""``--lsl NAME``: a real pylsl inlet on the loopback receives the outlet's samples, labels and units."""

import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.io.frame import FrameRecord
from handpin.io.sinks import read_jsonl
from handpin.model import KEYPOINT_NAMES
from handpin.registration.similarity import Registration

pylsl = pytest.importorskip("pylsl")
from handpin.io.lsl_outlet import LslSink, channel_labels  # noqa: E402 - after the skip

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "track.py"
TIMEOUT = 20.0  # [s] for resolving, connecting and receiving; a loopback stream takes milliseconds
N_CHANNELS = 27 + 3 * len(KEYPOINT_NAMES)


def _name():
    return f"handpin-test-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _inlet(name):
    streams = pylsl.resolve_byprop("name", name, 1, TIMEOUT)
    assert streams, f"no LSL stream {name} resolved within {TIMEOUT} s"
    inlet = pylsl.StreamInlet(streams[0], max_buflen=360, recover=False)
    inlet.open_stream(TIMEOUT)
    return inlet


def _channels(inlet):
    """(label, unit, type) of each channel in the stream's metadata, as the consumer reads it."""
    info = inlet.info(TIMEOUT)
    channel = info.desc().child("channels").child("channel")
    out = []
    while not channel.empty():
        out.append((channel.child_value("label"), channel.child_value("unit"), channel.child_value("type")))
        channel = channel.next_sibling()
    return info, out


def _pull(inlet, n, deadline):
    """Up to ``n`` samples and their timestamps, until the deadline or the outlet is gone."""
    samples, stamps = [], []
    while len(samples) < n and time.monotonic() < deadline:
        try:
            chunk, times = inlet.pull_chunk(timeout=0.2)
        except pylsl.util.LostError:  # the outlet closed: everything it sent has arrived
            break
        samples += chunk
        stamps += times
    return np.array(samples, dtype=float).reshape(-1, N_CHANNELS), np.array(stamps)


def _records(hand, n):
    """``n`` frames at 30 fps from t = 5 s; registered from frame 10."""
    rng = np.random.default_rng(3)
    registration = Registration(1.0, np.eye(3), np.array([0.0, 0.0, -0.6]))
    for k in range(n):
        q = hand.random_q(rng, 0.5)
        t = 5.0 + k / 30.0
        registered = k >= 10
        yield FrameRecord(
            frame=k,
            t=t,
            q=q,
            joint_names=hand.joint_names,
            markers=np.full((6, 3), np.nan),
            marker_error=np.full(6, np.nan),
            ms={"latency": 12.0},
            registered=registered,
            t_cams=(t, t + 0.003),
            keypoints=registration.inverse_apply(hand.keypoint_positions(q)) if registered else None,
        )


def test_an_inlet_receives_every_sample_of_300_frames_with_labels_units_and_camera_times(hand):
    name = _name()
    records = list(_records(hand, 300))
    with LslSink(name, hand.joint_names, fps=30.0) as sink:
        inlet = _inlet(name)
        info, channels = _channels(inlet)
        assert info.channel_count() == N_CHANNELS and info.nominal_srate() == 30.0
        assert channels == channel_labels(hand.joint_names)
        assert channels[0] == (hand.joint_names[0], "radians", "JointAngle")
        assert channels[27] == ("kp_wrist_x", "meters", "PositionX") and channels[-1][0] == "kp_little_tip_z"
        before = pylsl.local_clock()
        for record in records:
            sink.write(record)
        samples, stamps = _pull(inlet, len(records), time.monotonic() + TIMEOUT)
    assert len(samples) >= 0.99 * len(records)
    assert len(samples) == len(records)  # on the loopback, nothing is lost
    assert np.isnan(samples[:10]).all()  # not registered: NaN
    for row, record in zip(samples[10:], records[10:], strict=True):
        np.testing.assert_allclose(row[:27], record.q, atol=1e-12)
        np.testing.assert_allclose(row[27:], record.keypoints.ravel(), atol=1e-12)
    # the camera's clock on LSL's: its steps kept, the first frame captured `latency` before it was pushed
    np.testing.assert_allclose(np.diff(stamps), 1 / 30.0, atol=1e-6)
    assert before - 0.012 - 0.05 < stamps[0] <= before - 0.012 + 1e-3


def test_a_consumer_pulling_as_it_goes_gets_the_last_samples_of_a_run_that_closes_at_once(hand):
    name = _name()
    received = []
    with LslSink(name, hand.joint_names, fps=30.0) as sink:
        inlet = _inlet(name)
        puller = threading.Thread(target=lambda: received.append(_pull(inlet, 300, time.monotonic() + TIMEOUT)))
        puller.start()
        for record in _records(hand, 300):
            sink.write(record)
    # closed right after the last sample: the outlet lingers while a consumer is connected
    puller.join(TIMEOUT + 5)
    assert len(received[0][0]) == 300


def test_an_empty_name_or_other_joints_are_one_line_errors(hand):
    with pytest.raises(InputError, match="stream name"):
        LslSink(" ", hand.joint_names)
    record = next(_records(hand, 1))
    with LslSink(_name(), hand.joint_names[::-1]) as sink, pytest.raises(InputError, match="other joint names"):
        sink.write(record)


def test_without_pylsl_the_error_names_the_extra(hand, monkeypatch):
    monkeypatch.setitem(sys.modules, "pylsl", None)
    with pytest.raises(InputError, match=r"pip install 'handpin\[lsl\]'"):
        LslSink(_name(), hand.joint_names)


@pytest.mark.slow
def test_a_300_frame_track_run_reaches_an_inlet(tmp_path):
    name, jsonl, log = _name(), tmp_path / "p.jsonl", tmp_path / "stderr.txt"
    argv = ["--demo", "--no-viz", "--seconds", "10", "--max-frames", "300", "--out", str(jsonl)]
    argv += ["--lsl", name, "--lsl-wait", "120"]
    with open(log, "w") as stderr:
        proc = subprocess.Popen([sys.executable, str(SCRIPT), *argv], stderr=stderr)
        try:
            inlet = _inlet_within(name, proc, 120.0)
            info, channels = _channels(inlet)
            samples, _ = _pull(inlet, 300, time.monotonic() + 240.0)
            proc.wait(timeout=60)
        finally:
            proc.kill()
    assert proc.returncode == 0, log.read_text()
    records = [r for r in read_jsonl(jsonl) if "type" not in r]  # the frames, not the header and registration
    assert len(records) == 300
    assert info.channel_count() == N_CHANNELS and len(channels) == N_CHANNELS
    assert [c[0] for c in channels[:27]] == list(next(r["q"] for r in records if r["q"]))
    assert len(samples) >= 0.99 * len(records), f"{len(samples)} of {len(records)} samples received"
    for row, record in zip(samples, records, strict=False):  # in order; none lost on the loopback
        if record["q"] is not None:
            np.testing.assert_allclose(row[:27], list(record["q"].values()), atol=1e-6)
        else:
            assert np.isnan(row).all()


def _inlet_within(name, proc, seconds):
    """The inlet of the run's stream once the run has opened it (the run waits for us with --lsl-wait)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert proc.poll() is None, "track.py ended before its LSL stream was found"
        streams = pylsl.resolve_byprop("name", name, 1, 1.0)
        if streams:
            inlet = pylsl.StreamInlet(streams[0], max_buflen=360, recover=False)
            inlet.open_stream(TIMEOUT)
            return inlet
    pytest.fail(f"track.py opened no LSL stream {name} within {seconds} s")
