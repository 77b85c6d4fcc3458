"""What the tracker's records say beyond the angles: keypoints in the camera frame, and how each marker was measured."""

import json

import numpy as np
import pytest

import handpin
from handpin.io.capture import StereoFrame
from handpin.io.sinks import CsvSink, read_jsonl
from handpin.synthetic import SyntheticScene
from handpin.tracker import Tracker, TrackerConfig


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=5)


def _frame(scene, q, index):
    left, right, truth = scene.render(q, index, index / 30.0)
    return StereoFrame(index, index / 30.0, left, right), truth


def _flexed(hand, amount):
    q = hand.neutral()
    for j in ("index_mp_pitch", "index_pip", "middle_pip", "wrist_pitch", "thumb_mp_pitch"):
        q[hand.q_index[j]] = -0.4 * amount
    return q


def _hide(image, background, uv, r=14):
    x, y = np.round(uv).astype(int)
    out = image.copy()
    out[y - r : y + r, x - r : x + r] = background[y - r : y + r, x - r : x + r]
    return out


def test_keypoints_are_null_until_registered_then_the_models_joints_in_the_left_camera(hand, scene, lut):
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    records, truths = [], []
    for i in range(30):
        frame, truth = _frame(scene, _flexed(hand, max(0, i - 10) / 20), i)
        records.append(tracker.step(frame))
        truths.append(truth)
    assert [r.to_dict()["keypoints"] is None for r in records[:9]] == [True] * 9 and records[9].registered
    for record in records[9:]:
        # exactly the output q's joints of the model tracked with (the coarse proportions fitted at registration),
        # through the registration, into the left camera's frame
        expected = tracker.registration.inverse_apply(tracker.hand.keypoint_positions(record.q))
        np.testing.assert_allclose(record.keypoints, expected, atol=1e-12)
    # and so, against the truth in the camera frame: within the tracker's accuracy
    cMm = scene.cMm
    errors = [
        np.linalg.norm(r.keypoints - (t.keypoints @ cMm.rotation.T + cMm.translation), axis=1).mean()
        for r, t in zip(records[9:], truths[9:], strict=True)
    ]
    assert 1e3 * max(errors) < 10.0, errors
    written = records[-1].to_dict()["keypoints"]
    assert handpin.KEYPOINT_NAMES == hand.keypoint_names and len(handpin.KEYPOINT_NAMES) == 21
    assert len(written) == 21 and np.allclose(written, records[-1].keypoints, atol=1e-6)


def test_marker_state_says_seen_one_predicted_or_null(hand, scene, lut):
    """Seen in both images; from one image (the other's view hidden); filled in while lost in both; then null."""
    k = hand.marker_names.index("ring")
    q = hand.neutral()
    ring = {}
    for hidden in ("right", "both"):
        tracker = Tracker(hand, scene.rig, lut, registration=scene.true_registration())
        states = []
        for i in range(12):
            frame, truth = _frame(scene, q, i)
            left, right = frame.left, frame.right
            if i >= 3:
                right = _hide(right, scene.backgrounds[1], truth.uv_right[k])
                if hidden == "both":
                    left = _hide(left, scene.backgrounds[0], truth.uv_left[k])
            record = tracker.step(StereoFrame(i, frame.t, left, right))
            states.append(record.to_dict()["marker_state"])  # FrameRecord holds it to the markers' nulls
        assert all(s[m] == "seen" for s in states for m in hand.marker_names if m != "ring")
        ring[hidden] = [s["ring"] for s in states]
    assert ring["right"] == ["seen"] * 3 + ["one"] * 9
    # both cameras' predictions fill it in for max_gap frames; then it is missing
    assert ring["both"] == ["seen"] * 3 + ["predicted"] * 3 + [None] * 6


def test_marker_state_is_null_before_registration_and_reaches_jsonl_and_csv(hand, scene, lut, tmp_path):
    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    records = [tracker.step(_frame(scene, hand.neutral(), i)[0]) for i in range(12)]
    assert records[0].marker_state == (None,) * 6 and records[-1].marker_state == ("seen",) * 6
    with CsvSink(tmp_path / "p.csv") as sink:
        for r in records:
            sink.write(r)
    (tmp_path / "p.jsonl").write_text("".join(r.to_json() + "\n" for r in records))
    objs = read_jsonl(tmp_path / "p.jsonl")
    assert objs[0]["marker_state"] == dict.fromkeys(hand.marker_names) and objs[0]["keypoints"] is None
    assert objs[-1]["marker_state"] == dict.fromkeys(hand.marker_names, "seen")
    lines = (tmp_path / "p.csv").read_text().splitlines()
    header, first, last = (line.split(",") for line in (lines[0], lines[1], lines[-1]))
    state = header.index("state_wrist")
    assert first[state : state + 6] == [""] * 6 and last[state : state + 6] == ["seen"] * 6
    kp = header.index("kp_little_tip_x")
    assert first[kp] == "" and float(last[kp]) == pytest.approx(records[-1].keypoints[-1, 0], abs=1e-6)
    assert json.loads(records[-1].to_json())["keypoints"][-1] == pytest.approx(records[-1].keypoints[-1], abs=1e-6)
