"""Header and registration records of JSONL and CSV poses files, and reading them back (old files too)."""

import json

import numpy as np
import pytest
from test_sinks import records as make_records

import handpin
from handpin.io.metadata import hand_from_metadata, header_record, registration_record
from handpin.io.poses_file import frame_record, read_poses
from handpin.io.sinks import CsvSink, JsonlSink, read_jsonl
from handpin.registration.similarity import Registration
from handpin.synthetic.population import random_shape


def _write(sink_type, path, hand, records, registration):
    with sink_type(path) as sink:
        sink.start(header_record(hand, shape_file="my_hand.yaml", rig_file="rig.yaml", fps=30.0, source="0 1"))
        sink.write(records[0])
        sink.registered(registration_record(registration, frame=records[1].frame, t=records[1].t))
        for record in records[1:]:
            sink.write(record)


@pytest.mark.parametrize("sink_type,suffix", [(JsonlSink, ".jsonl"), (CsvSink, ".csv")])
def test_header_and_registration_records_are_read_back_in_their_place(sink_type, suffix, tmp_path):
    hand = handpin.load_hand(shape=random_shape(np.random.default_rng(4), side="left"))
    records = make_records(4, seed=1)
    reg = Registration(1.02, np.eye(3), np.array([0.1, 0.0, -0.3]), hand.hand_length, "left")
    path = tmp_path / f"p{suffix}"
    _write(sink_type, path, hand, records, reg)
    poses = read_poses(path)
    assert poses.header["type"] == "header" and poses.header["rig"] == "rig.yaml" and poses.fps == 30.0
    assert poses.header["hand"]["shape_file"] == "my_hand.yaml" and poses.header["hand"]["side"] == "left"
    assert [e.get("type") for e in poses.events] == ["header", None, "registration", None, None, None]
    assert poses.registrations[0]["scale"] == 1.02 and poses.registrations[0]["proportions"] is None
    assert [f["frame"] for f in poses.frames] == [0, 1, 2, 3]
    # the frames are the records' own JSON objects (a CSV row turned back into one)
    for frame, record in zip(poses.frames, records, strict=True):
        expected = record.to_dict()
        assert frame["q"] == expected["q"] and frame["markers"] == expected["markers"]
        assert frame["t_cams"] == expected["t_cams"] and frame["keypoints"] == expected["keypoints"]
    # the header carries the whole shape: the model comes back exactly
    assert hand_from_metadata(poses.header).shape == hand.shape


def test_jsonl_header_is_the_first_line_and_frame_lines_have_no_type(tmp_path):
    hand = handpin.load_hand()
    path = tmp_path / "p.jsonl"
    _write(JsonlSink, path, hand, make_records(3), Registration.identity())
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[0]["type"] == "header" and lines[0]["joint_names"] == list(hand.joint_names)
    assert lines[0]["keypoint_names"] == list(handpin.KEYPOINT_NAMES) and lines[0]["units"]["q"] == "rad"
    assert [line.get("type") for line in lines[1:]] == [None, "registration", None, None]
    assert read_jsonl(path) == lines  # every line's object, header and registration included


def test_files_written_before_headers_read_with_no_header(tmp_path):
    records = make_records(3)
    for sink_type, suffix in ((JsonlSink, ".jsonl"), (CsvSink, ".csv")):
        path = tmp_path / f"old{suffix}"
        with sink_type(path) as sink:
            for record in records:
                sink.write(record)
        poses = read_poses(path)
        assert poses.header is None and poses.registrations == [] and len(poses.frames) == 3
    assert hand_from_metadata(None).shape == handpin.load_hand().shape


def test_a_registration_with_proportions_gives_the_proportioned_model():
    factors = (1.1, 0.9, 1.05, 0.95, 1.15, 0.9)
    reg = Registration(1.0, np.eye(3), np.zeros(3), 0.2, "right", factors)
    record = registration_record(reg)
    assert list(record["proportions"].values()) == list(factors)
    hand = hand_from_metadata(header_record(handpin.load_hand()), json.loads(json.dumps(record)))
    assert hand.shape != handpin.load_hand().shape
    assert hand.shape.digits["thumb"].lengths[0] == pytest.approx(
        1.1 * handpin.load_hand().shape.digits["thumb"].lengths[0]
    )


def test_frame_record_reads_a_frame_object_back():
    record = make_records(1, seed=2)[0]
    names = record.joint_names
    again = frame_record(json.loads(record.to_json()), names)
    assert again.to_dict() == record.to_dict()
    unregistered = frame_record({**record.to_dict(), "q": None, "registered": False}, names)
    assert not unregistered.registered and unregistered.to_dict()["q"] is None
    with pytest.raises(handpin.InputError, match="no angle of joint"):
        frame_record({**record.to_dict(), "q": {"elbow_yaw": 0.0}}, names)
