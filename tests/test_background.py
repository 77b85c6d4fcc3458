"""Static background memory: still same-coloured clutter is learnt, chosen markers never, moved clutter forgotten."""

import cv2
import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic.images import MARKER_BGR
from handpin.vision.background import FORGET_AFTER, LEARN_FRAMES, BackgroundMemory
from handpin.vision.candidates import CandidateDetector
from handpin.vision.marker_gate import MarkerGate

BLUE = 1  # the thumb's colour
CLUTTER = (500, 300)  # [px] where the static blue blob is
NONE = np.full((6, 2), np.nan)


@pytest.fixture(scope="module")
def gate():
    return MarkerGate(0.01, 1200.0)  # a marker 20 px across at 0.6 m


def frame(i, clutter=CLUTTER, marker=True):
    """A blue marker moving 4 px per frame, and a still blue blob of another size at ``clutter``."""
    image = np.full((480, 640, 3), 128, np.uint8)
    if marker:
        cv2.circle(image, (100 + 4 * (i % 60), 150), 10, MARKER_BGR[BLUE], -1, cv2.LINE_AA)
    if clutter is not None:
        cv2.circle(image, clutter, 8, MARKER_BGR[BLUE], -1, cv2.LINE_AA)
    return image


def detector(lut, gate, **kwargs):
    return CandidateDetector(lut, gate, refresh_every=0, **kwargs)


def chosen(cands, x_min=None, x_max=None):
    """(6, 2) with the blue candidate in [x_min, x_max) chosen, NaN elsewhere."""
    out = NONE.copy()
    for c in cands.accepted[BLUE]:
        if (x_min is None or c.uv[0] >= x_min) and (x_max is None or c.uv[0] < x_max):
            out[BLUE] = c.uv
    return out


def clutter_state(cands, at=CLUTTER):
    """'accepted', 'background' or None: what became of the blob at ``at``."""
    near = lambda c: abs(c.uv[0] - at[0]) < 3 and abs(c.uv[1] - at[1]) < 3  # noqa: E731
    if any(near(c) for c in cands.accepted[BLUE]):
        return "accepted"
    found = [c.reason for c in cands.rejected if c.marker == BLUE and near(c)]
    return found[0] if found else None


def run(det, frames, learning, choose_clutter=False, predicted=None):
    """Feed frames, confirm the moving marker (or the clutter) as chosen; the clutter's state per frame."""
    states = []
    for image in frames:
        cands = det.detect(image, predicted)
        states.append(clutter_state(cands))
        det.confirm(chosen(cands, x_min=400) if choose_clutter else chosen(cands, x_max=400), learning)
    return states


def test_a_still_blob_is_learnt_after_n_learning_frames_and_then_rejected_as_background(lut, gate):
    det = detector(lut, gate)
    states = run(det, [frame(i) for i in range(LEARN_FRAMES + 3)], learning=True)
    assert states == ["accepted"] * LEARN_FRAMES + ["background"] * 3
    assert len(det.background.learnt(BLUE)) == 1
    cands = det.detect(frame(0))
    assert len(cands.accepted[BLUE]) == 1 and cands.accepted[BLUE][0].uv[0] < 400  # the marker stays
    hidden = det.detect(frame(0, marker=False))  # the marker hidden, the look-alike in view
    assert hidden.accepted[BLUE] == ()


def test_nothing_is_learnt_while_learning_is_off(lut, gate):
    det = detector(lut, gate)
    states = run(det, [frame(i) for i in range(3 * LEARN_FRAMES)], learning=False)
    assert states == ["accepted"] * (3 * LEARN_FRAMES)
    assert det.background.learnt(BLUE) == [] and det.background.pending(BLUE) == []
    states = run(det, [frame(i) for i in range(LEARN_FRAMES + 1)], learning=True)
    assert states[-1] == "background"  # only learning frames count


def test_a_learnt_blob_that_moves_is_a_candidate_again_and_is_forgotten(lut, gate):
    det = detector(lut, gate)
    run(det, [frame(i) for i in range(LEARN_FRAMES)], learning=True)
    moved = (CLUTTER[0] + 12, CLUTTER[1])
    cands = det.detect(frame(0, clutter=moved))
    assert clutter_state(cands, moved) == "accepted"
    det.confirm(chosen(cands, x_max=400), False)
    for i in range(FORGET_AFTER):
        det.confirm(chosen(det.detect(frame(i, clutter=moved)), x_max=400), False)
    assert det.background.learnt(BLUE) == []
    assert clutter_state(det.detect(frame(0))) == "accepted"  # back at its old place: not background


def test_a_chosen_candidate_is_never_learnt(lut, gate):
    det = detector(lut, gate)
    states = run(det, [frame(i) for i in range(3 * LEARN_FRAMES)], learning=True, choose_clutter=True)
    assert states == ["accepted"] * (3 * LEARN_FRAMES)
    assert det.background.learnt(BLUE) == []
    assert [p for p in det.background.pending(BLUE) if p[0] > 400] == []  # the moving marker is pending


def test_a_slowly_moving_unchosen_blob_is_not_learnt(lut, gate):
    det = detector(lut, gate)
    frames = [frame(i, clutter=(CLUTTER[0], CLUTTER[1] + i // 2)) for i in range(3 * LEARN_FRAMES)]  # 0.5 px/frame
    for image in frames:
        cands = det.detect(image)
        assert any(c.uv[0] > 400 for c in cands.accepted[BLUE])
        det.confirm(chosen(cands, x_max=400), True)
    assert det.background.learnt(BLUE) == []


def test_without_background_nothing_is_ever_rejected_as_background(lut, gate):
    det = detector(lut, gate, background=False)
    assert det.background is None
    states = run(det, [frame(i) for i in range(2 * LEARN_FRAMES)], learning=True)
    assert states == ["accepted"] * (2 * LEARN_FRAMES)


def test_an_entry_outside_the_searched_windows_is_kept(lut, gate):
    det = detector(lut, gate)
    run(det, [frame(i) for i in range(LEARN_FRAMES)], learning=True)
    predicted = NONE.copy()
    for i in range(3 * FORGET_AFTER):  # the marker tracked in a window far from the clutter
        predicted[BLUE] = 100 + 4 * i, 150
        cands = det.detect(frame(i), predicted)
        assert not det.searched[BLUE] and clutter_state(cands) is None
        det.confirm(chosen(cands, x_max=400), False)
    assert len(det.background.learnt(BLUE)) == 1
    assert clutter_state(det.detect(frame(0))) == "background"


def test_reset_forgets_the_background(lut, gate):
    det = detector(lut, gate)
    run(det, [frame(i) for i in range(LEARN_FRAMES)], learning=True)
    det.reset()
    assert clutter_state(det.detect(frame(0))) == "accepted"


def test_memory_matches_within_its_tolerances_only():
    memory = BackgroundMemory(learn_frames=2)
    whole = [(0, 0, 640, 480)]
    for _ in range(2):
        memory.update(0, [(100.0, 100.0, 50)], None, whole, True)
    assert memory.learnt(0) == [(100.0, 100.0, 50.0)]
    assert memory.is_background(0, 101.0, 100.5, 55)
    assert not memory.is_background(0, 102.0, 100.0, 50)  # moved beyond 1.5 px
    assert not memory.is_background(0, 100.0, 100.0, 80)  # a different blob
    assert not memory.is_background(1, 100.0, 100.0, 50)  # another colour


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(learn_frames=0),
        dict(tolerance_px=0.0),
        dict(area_tolerance=-1.0),
        dict(forget_after=-1),
        dict(tolerance_px="1"),
    ],
)
def test_memory_rejects_bad_arguments(kwargs):
    with pytest.raises(InputError):
        BackgroundMemory(**kwargs)


def test_a_blob_being_learnt_starts_again_when_missed_where_it_was_searched():
    memory = BackgroundMemory(learn_frames=3)
    blob, here, elsewhere = [(100.0, 100.0, 50)], [(0, 0, 640, 480)], [(300, 300, 400, 400)]
    for _ in range(2):
        memory.update(0, blob, None, here, True)
    memory.update(0, [], None, elsewhere, True)  # not looked at: no harm
    assert memory.pending(0) == [(100.0, 100.0, 50.0, 2)]
    memory.update(0, [], None, here, True)  # looked at and not there
    assert memory.pending(0) == []
    for _ in range(3):
        memory.update(0, blob, None, here, True)
    assert memory.learnt(0) == [(100.0, 100.0, 50.0)]
