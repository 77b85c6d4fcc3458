"""A marker found again within its finger's reach: taken only where the model can meet it."""

import cv2
import numpy as np
import pytest

from handpin.io.capture import StereoFrame
from handpin.registration.similarity import Registration
from handpin.stages.prediction import GATE_M, GATE_MAX_M, REACH_MARGIN_M, REACQUIRE_FRAMES, MarkerPredictor
from handpin.synthetic import SyntheticScene
from handpin.tracker import Tracker, TrackerConfig


@pytest.fixture(scope="module")
def scene(hand):
    return SyntheticScene(hand, seed=5)


def _disc(image, uv, color, radius):
    out = image.copy()
    cv2.circle(out, tuple(int(round(v)) for v in uv), radius, color, -1, lineType=cv2.LINE_AA)
    return out


def _hide(image, background, uv, r=14):
    out = image.copy()
    x, y = (int(round(v)) for v in uv)
    out[y - r : y + r, x - r : x + r] = background[y - r : y + r, x - r : x + r]
    return out


def test_a_look_alike_in_a_lost_thumbs_reach_that_the_hand_cannot_meet_is_not_the_thumb(hand, scene, lut):
    """The thumb hidden through the hold: registered from the other five. Then a disc of the thumb's colour, of
    a bead's size at its distance, appears in both images within the thumb's reach of its CMC joint (the reach's
    sphere) but on the far side of the joint, where no thumb pose puts the marker (the room's wall blob of the
    clutter benchmark, seed 3, unseen room). The model cannot meet it, so it is refused: the thumb stays missing
    and the other markers' fit is not dragged (they were 40 mm off); once the thumb shows it is found again."""
    k = hand.marker_names.index("thumb")
    q0 = hand.neutral()
    first, _, truth0 = scene.render(q0, 0, 0.0)
    x, y = (int(round(v)) for v in truth0.uv_left[k])
    color = tuple(int(c) for c in first[y - 1 : y + 2, x - 1 : x + 2].reshape(-1, 3).mean(axis=0))
    base = hand.keypoint_positions(q0)[hand.keypoint_names.index("thumb_cm")]
    marker = hand.marker_positions(q0)[k]
    reach = np.linalg.norm(marker - base) + REACH_MARGIN_M
    beyond = base - 0.85 * reach * (marker - base) / np.linalg.norm(marker - base)  # [m, model]: behind the CMC
    look_alike = scene.cMm.rotation @ beyond + scene.cMm.translation
    uv_l, uv_r = scene.rig.project(look_alike[None])
    depth = truth0.markers_camera[k][2] / look_alike[2]
    radius = int(round(0.8 * float(truth0.radius_left[k]) * depth))  # a bead a little smaller than the thumb's

    def frame(i, disc):
        left, right, truth = scene.render(q0, i, i / 30.0)
        if disc:
            left = _disc(_hide(left, scene.backgrounds[0], truth.uv_left[k]), uv_l[0], color, radius)
            right = _disc(_hide(right, scene.backgrounds[1], truth.uv_right[k]), uv_r[0], color, radius)
        return StereoFrame(i, i / 30.0, left, right)

    tracker = Tracker(hand, scene.rig, lut, config=TrackerConfig(hold_frames=10))
    for i in range(15):
        left, right, truth = scene.render(q0, i, i / 30.0)
        left = _hide(left, scene.backgrounds[0], truth.uv_left[k])
        tracker.step(StereoFrame(i, i / 30.0, left, _hide(right, scene.backgrounds[1], truth.uv_right[k])))
    assert tracker.registered and not tracker.stats.triangulated[k]
    for i in range(15, 30):
        record = tracker.step(frame(i, disc=True))
        cands = tracker.stats.candidates
        assert any(np.hypot(*(np.array(c.uv) - uv_l[0])) < 1.5 for c in cands[0].accepted[k]), i  # a candidate
        assert record.marker_state[k] is None and not tracker.stats.triangulated[k], i
        assert np.nanmax(np.delete(record.marker_error, k)) < 3e-3, i
    for i in range(30, 33):
        record = tracker.step(frame(i, disc=False))
    assert record.marker_state[k] == "seen" and np.nanmax(record.marker_error) < 2e-3


def test_a_refused_marker_stays_lost_unless_it_was_seen_the_frame_before(hand):
    """The predictor takes back a refused point of a marker lost before it (the model's marker and the lost
    marker's gate are its prediction again, not the refused point), but keeps one of a marker triangulated in the
    frame before (a fast finger's fill-in: predicted where it was, with the one-frame gate)."""
    predictor = MarkerPredictor(hand)
    identity = Registration(1.0, np.eye(3), np.zeros(3))
    q0 = hand.neutral()
    points = hand.marker_positions(q0) + 0.1  # [m, camera = model frame]: 0.1 m from the model's markers
    thumb, index = hand.marker_names.index("thumb"), hand.marker_names.index("index")
    for _ in range(5):
        predictor.remember(points, np.arange(6) != thumb)
    predictor.remember(points, np.ones(6, bool))  # the thumb, lost for 5 frames, found; the others seen
    refused = np.isin(np.arange(6), [thumb, index])
    predictor.forget_lost(refused)
    prediction = predictor.predict(identity, q0)
    np.testing.assert_allclose(prediction.points[thumb], hand.marker_positions(q0)[thumb])  # lost again
    assert prediction.gate_m[thumb] == GATE_MAX_M and prediction.reach is not None
    np.testing.assert_allclose(prediction.points[index], points[index])  # seen before: kept
    assert prediction.gate_m[index] == GATE_M
    # a point is outside its gate when farther from the prediction than the gate
    moved = prediction.points.copy()
    moved[index] += (0.0, 0.0, 1.5 * GATE_M)
    moved[thumb] += (0.0, 0.0, 0.9 * GATE_MAX_M)
    assert predictor.outside_gate(prediction, moved).tolist() == [k == index for k in range(6)]
    assert not predictor.outside_gate(None, moved).any()


def test_a_refused_lone_marker_does_not_keep_a_lost_hand_seen(hand):
    """The whole hand lost, a wall blob in the thumb's reach taken and refused frame after frame: the hand counts as
    unseen since its last real sighting, so the hand-like group search comes back; the caller's points stay as given."""
    predictor = MarkerPredictor(hand)
    identity = Registration(1.0, np.eye(3), np.zeros(3))
    q0 = hand.neutral()
    points = hand.marker_positions(q0)
    thumb = hand.marker_names.index("thumb")
    predictor.remember(points, np.ones(6, bool))  # the hand seen once
    for _ in range(REACQUIRE_FRAMES + 2):
        predictor.remember(np.full((6, 3), np.nan), np.zeros(6, bool))  # then nothing
    wall = np.full((6, 3), np.nan)
    wall[thumb] = points[thumb] + 0.05
    given = wall.copy()
    for _ in range(3):  # the wall blob taken as the thumb, refused by the model, every frame
        predictor.remember(wall, np.arange(6) == thumb)
        predictor.forget_lost(np.arange(6) == thumb)
    np.testing.assert_array_equal(wall, given)  # the caller's array untouched
    assert predictor.predict(identity, q0).points is None  # a hand-like group is looked for again
