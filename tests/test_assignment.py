"""Stereo assignment: the pair of each marker among distractors, the working volume, the prediction gate."""

import math

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.synthetic.rig import rig_for_hand
from handpin.vision.assignment import (
    FAR_HAND,
    FAR_PREDICTION,
    NO_EPIPOLAR,
    NOT_RIGHT,
    OUTSIDE,
    OVERSIZE,
    TAKEN,
    UNLIKE_HAND,
    AssignmentLimits,
    assign,
)
from handpin.vision.candidate import CameraCandidates, Candidate
from handpin.vision.candidate_pairs import MOTION_FRAMES, STILL_SMEAR, motion_smear
from handpin.vision.hand_group import place_template

N = 6
SIZED = AssignmentLimits(marker_diameter_m=0.01)  # with the size test of a 10 mm ball


@pytest.fixture(scope="module")
def setup(hand):
    """The virtual rig and the neutral hand's six markers in its left-camera frame [m]."""
    rig, cMm = rig_for_hand(hand)
    template = hand.marker_positions(hand.neutral())
    markers = template @ cMm.rotation.T + cMm.translation
    return rig, markers, template


def _candidate(k, uv, area=80):
    x, y = (int(v) for v in uv)
    return Candidate(
        marker=k,
        uv=(float(uv[0]), float(uv[1])),
        area=area,
        box=(x - 5, y - 5, 10, 10),
        fill=0.9,
        elongation=1.1,
        color_distance=0.3,
    )


def _cameras(per_marker_left, per_marker_right):
    """CameraCandidates of both images from per-marker lists of centroids [px], in the order given."""

    def build(lists):
        return CameraCandidates(tuple(tuple(_candidate(k, uv) for uv in lists[k]) for k in range(N)), ())

    return build(per_marker_left), build(per_marker_right)


def _views(rig, points):
    """Both images' centroids of (n, 3) left-camera points [px]."""
    return rig.project(np.asarray(points, dtype=float))


def test_the_epipolar_pair_is_chosen_among_distractors(setup):
    rig, markers, template = setup
    rng = np.random.default_rng(0)
    uv_l, uv_r = _views(rig, markers)
    width, height = rig.image_size
    left, right = [[] for _ in range(N)], [[] for _ in range(N)]
    for k in range(N):
        # three same-colour distractors per image, listed before the marker (as if larger), far off its line
        for side, uv in ((left, uv_l), (right, uv_r)):
            while len(side[k]) < 3:
                d = rng.uniform((0, 0), (width, height))
                if abs(d[1] - uv[k, 1]) > 30:
                    side[k].append(d)
        left[k].append(uv_l[k])
        right[k].append(uv_r[k])
    cams = _cameras(left, right)
    # some distractor pairs meet the epipolar constraint by chance; the neutral hand's shape (before
    # registration) or the prediction (after) tells them from the markers
    result = assign(rig, *cams, template=template)
    assert result.reasons == (None,) * N
    np.testing.assert_allclose(result.uv_left, uv_l)
    np.testing.assert_allclose(result.uv_right, uv_r)
    np.testing.assert_allclose(result.points, markers, atol=1e-6)
    assert result.index_left == (3,) * N and result.index_right == (3,) * N
    # with a prediction (registered) too
    predicted = markers + rng.normal(0, 0.005, markers.shape)
    with_prediction = assign(rig, *cams, predicted=predicted)
    np.testing.assert_allclose(with_prediction.points, markers, atol=1e-6)


def test_pairs_outside_the_working_volume_are_refused(setup):
    rig, markers, template = setup
    far = markers.copy()
    far[2] *= 2.5 / far[2, 2]  # the index marker's blobs: a consistent pair 2.5 m away
    near = markers.copy()
    near[3] *= 0.12 / near[3, 2]  # the middle marker's: 12 cm in front of the camera
    uv_l, uv_r = _views(rig, np.vstack([markers[:2], far[2:3], near[3:4], markers[4:]]))
    cams = _cameras([[uv] for uv in uv_l], [[uv] for uv in uv_r])
    result = assign(rig, *cams)
    assert result.reasons[2] == OUTSIDE and result.reasons[3] == OUTSIDE
    assert np.isnan(result.points[2:4]).all() and np.isnan(result.uv_left[2:4]).all()
    assert np.isfinite(np.delete(result.points, [2, 3], axis=0)).all()
    # a narrower working range drops the hand itself
    assert set(assign(rig, *cams, AssignmentLimits(working_range=(1.0, 2.0))).reasons) == {OUTSIDE}


def test_a_blob_is_never_two_markers(setup):
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    # a detector that lists the index marker's blob for the middle marker too (an ambiguous colour),
    # the middle marker's own blob hidden: the middle marker must stay missing
    left = [[uv] for uv in uv_l]
    right = [[uv] for uv in uv_r]
    left[3], right[3] = [uv_l[2]], [uv_r[2]]
    predicted = markers.copy()
    predicted[3] = markers[2] + (0.0, 0.0, 0.01)  # predicted right there, so the gate does not decide
    for kwargs in ({}, {"predicted": predicted}):
        result = assign(rig, *_cameras(left, right), **kwargs)
        owners = [k for k in range(N) if np.allclose(result.uv_left[k], uv_l[2])]
        assert len(owners) == 1, kwargs
        other = 5 - owners[0]  # 2 <-> 3
        assert np.isnan(result.points[other]).all() and result.reasons[other] == TAKEN
        keys = [tuple(np.round(uv, 2)) for uv in result.uv_left if np.isfinite(uv).all()]
        assert len(keys) == len(set(keys))


def test_a_hidden_marker_stays_missing_beside_a_look_alike(setup):
    rig, markers, template = setup
    rng = np.random.default_rng(1)
    k = 1  # the thumb is hidden; a thumb-coloured speck 15 cm away is seen by both cameras
    speck = markers[k] + (0.15, -0.05, 0.05)
    points = markers.copy()
    points[k] = speck
    uv_l, uv_r = _views(rig, points)
    cams = _cameras([[uv] for uv in uv_l], [[uv] for uv in uv_r])
    predicted = markers + rng.normal(0, 0.003, markers.shape)  # the tracker's prediction, registered
    result = assign(rig, *cams, predicted=predicted, gate_m=0.05)
    assert np.isnan(result.points[k]).all() and np.isnan(result.uv_left[k]).all() and np.isnan(result.uv_right[k]).all()
    assert result.reasons[k] == FAR_PREDICTION
    assert np.isfinite(np.delete(result.points, k, axis=0)).all()
    # before registration: the speck does not fit the neutral hand the other markers form
    unregistered = assign(rig, *cams, template=template)
    assert unregistered.reasons[k] == UNLIKE_HAND and np.isnan(unregistered.points[k]).all()
    assert np.isfinite(np.delete(unregistered.points, k, axis=0)).all()
    # with neither prediction nor template only the hand's span keeps it out, if far enough
    assert assign(rig, *cams).reasons[k] is None
    far_points = markers.copy()
    far_points[k] = markers[k] + (0.45, 0.0, 0.2)
    uv_l, uv_r = _views(rig, far_points)
    far = assign(rig, *_cameras([[uv] for uv in uv_l], [[uv] for uv in uv_r]))
    assert far.reasons[k] == FAR_HAND and np.isnan(far.points[k]).all()


def test_before_registration_the_hand_like_group_wins(setup):
    rig, markers, template = setup
    rng = np.random.default_rng(2)
    # one look-alike of every colour, each a consistent stereo pair in the working volume but far from the hand
    # and from one another; listed first (larger than the markers)
    looks = np.array(
        [[-0.35, -0.25, 1.2], [0.4, -0.2, 1.3], [-0.4, 0.2, 0.9], [0.35, 0.25, 1.0], [0.0, -0.3, 1.4], [0.1, 0.3, 1.35]]
    )
    looks += rng.normal(0, 0.01, looks.shape)
    ml, mr = _views(rig, markers)
    ll, lr = _views(rig, looks)
    assert np.isfinite(ll).all() and np.isfinite(lr).all()  # all in view
    cams = _cameras([[ll[k], ml[k]] for k in range(N)], [[lr[k], mr[k]] for k in range(N)])
    result = assign(rig, *cams)
    assert result.reasons == (None,) * N
    np.testing.assert_allclose(result.points, markers, atol=1e-6)
    # the marker of one colour hidden: its look-alike is not taken instead
    cams = _cameras(
        [[ll[k], ml[k]] if k != 4 else [ll[k]] for k in range(N)],
        [[lr[k], mr[k]] if k != 4 else [lr[k]] for k in range(N)],
    )
    result = assign(rig, *cams)
    assert result.reasons[4] == FAR_HAND and np.isnan(result.points[4]).all()
    np.testing.assert_allclose(np.delete(result.points, 4, axis=0), np.delete(markers, 4, axis=0), atol=1e-6)
    # fewer markers than a hand needs: nothing
    lone = _cameras([[ll[0]]] + [[] for _ in range(N - 1)], [[lr[0]]] + [[] for _ in range(N - 1)])
    assert np.isnan(assign(rig, *lone, AssignmentLimits(min_markers=3)).points).all()
    assert np.isfinite(assign(rig, *lone).points[0]).all()


def test_reasons_and_one_camera_markers(setup):
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    left, right = [[uv] for uv in uv_l], [[uv] for uv in uv_r]
    right[5] = []  # little: not in the right image
    right[4] = [uv_r[4] + (0.0, 40.0)]  # ring: off its epipolar line
    cams = _cameras(left, right)
    result = assign(rig, *cams)
    assert result.reasons[5] == NOT_RIGHT and result.reasons[4] == NO_EPIPOLAR
    assert np.isnan(result.uv_left[5]).all()  # no prediction: a one-camera marker is not taken
    # with a prediction the one candidate near it is taken in the camera that sees it, for the occlusion fill-in
    result = assign(rig, *cams, predicted=markers)
    np.testing.assert_allclose(result.uv_left[5], uv_l[5])
    assert np.isnan(result.uv_right[5]).all() and np.isnan(result.points[5]).all()
    assert result.index_left[5] == 0 and result.index_right[5] is None
    # the ring's pair is inconsistent in both cameras near the prediction: neither is taken
    assert np.isnan(result.uv_left[4]).all() and np.isnan(result.uv_right[4]).all()
    empty = CameraCandidates.empty()
    assert set(assign(rig, empty, empty).reasons) == {"not in either image"}


def test_bad_arguments_are_input_errors(setup):
    rig, markers, template = setup
    empty = CameraCandidates.empty()
    with pytest.raises(InputError, match="predicted"):
        assign(rig, empty, empty, predicted=np.zeros((5, 3)))
    with pytest.raises(InputError, match="gate_m"):
        assign(rig, empty, empty, gate_m=0.0)
    with pytest.raises(InputError, match="working_range"):
        AssignmentLimits(working_range=(1.0, 0.5))
    with pytest.raises(InputError, match="template"):
        assign(rig, empty, empty, template=np.zeros((6, 2)))
    with pytest.raises(InputError, match="hand_span_m"):
        AssignmentLimits(hand_span_m=-1.0)
    with pytest.raises(InputError, match="marker_diameter_m"):
        AssignmentLimits(marker_diameter_m=0.0)
    with pytest.raises(InputError, match="limits must be an AssignmentLimits"):
        assign(rig, empty, empty, (0.25, 1.5))


def test_the_template_is_placed_on_the_markers_found(setup):
    rig, markers, template = setup
    found = markers.copy()
    found[[1, 4]] = np.nan  # thumb and ring not found
    np.testing.assert_allclose(place_template(found, template), markers, atol=1e-9)
    found[[0, 2]] = np.nan
    assert place_template(found, template) is None  # two points place nothing


def test_a_blob_too_large_for_its_distance_is_not_the_marker(setup):
    """A marker merged with a blob of its colour behind it: far larger than the marker looks at that depth."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    f = rig.K1[0, 0]
    disc = np.pi / 4 * (f * 0.01 / markers[:, 2]) ** 2  # [px] a 10 mm ball's area at each marker's depth

    def cameras(area_left):
        def build(uvs, areas):
            return CameraCandidates(
                tuple((Candidate(k, tuple(uvs[k]), int(areas[k]), (0, 0, 10, 10), 0.9, 1.1, 0.3),) for k in range(N)),
                (),
            )

        return build(uv_l, area_left), build(uv_r, disc)

    areas = disc.copy()
    areas[2] *= 4.0  # the index blob in the left image: four times the disc
    result = assign(rig, *cameras(areas), SIZED)
    assert result.reasons[2] == OVERSIZE and np.isnan(result.points[2]).all()
    assert np.isfinite(np.delete(result.points, 2, axis=0)).all()
    assert assign(rig, *cameras(areas)).reasons[2] is None  # without the diameter no size test
    # a smeared marker (elongated, so larger) is still one
    smeared = CameraCandidates(
        tuple((Candidate(k, tuple(uv_l[k]), int(2.5 * disc[k]), (0, 0, 10, 10), 0.5, 2.5, 0.9),) for k in range(N)), ()
    )
    assert assign(rig, smeared, cameras(disc)[1], SIZED).reasons == (None,) * N


def test_an_elongated_blob_beside_a_round_one_is_not_a_smeared_marker(setup):
    """Both cameras see one motion's smear: elongated in one image and round in the other is a merged blob."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    disc_l = np.pi / 4 * (rig.K1[0, 0] * 0.01 / markers[:, 2]) ** 2  # [px] a 10 mm ball's area at each depth
    disc_r = np.pi / 4 * (rig.K2[0, 0] * 0.01 / markers[:, 2]) ** 2

    def camera(uvs, areas, elongation):
        return CameraCandidates(
            tuple(
                (Candidate(k, tuple(uvs[k]), int(areas[k]), (0, 0, 10, 10), 0.4, e, 0.3),)
                for k, e in enumerate(elongation)
            ),
            (),
        )

    round_ = [1.05] * N
    long_ = list(round_)
    long_[2] = 2.7  # the index blob: a marker merged with an elongated blob of its colour behind it
    merged = disc_l.copy()
    merged[2] *= 4.0
    result = assign(rig, camera(uv_l, merged, long_), camera(uv_r, disc_r, round_), SIZED)
    assert result.reasons[2] == OVERSIZE and np.isnan(result.points[2]).all()
    assert np.isfinite(np.delete(result.points, 2, axis=0)).all()
    # the same blob smeared alike in both images is a fast marker
    smeared_r = disc_r.copy()
    smeared_r[2] *= 3.5
    both = assign(rig, camera(uv_l, merged, long_), camera(uv_r, smeared_r, long_), SIZED)
    assert both.reasons == (None,) * N


def test_a_still_marker_claims_no_smear_and_a_moving_one_the_smear_of_its_motion(setup):
    """A smear is the motion during the exposure (at most a frame): elongated blobs of still markers are merged."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    d_l = rig.K1[0, 0] * 0.01 / markers[:, 2]  # [px] a 10 mm ball's diameter at each depth
    d_r = rig.K2[0, 0] * 0.01 / markers[:, 2]

    def camera(uvs, diameters, smear):  # the disc smeared over `smear` diameters, alike in both images
        e = math.sqrt(1 + (2 * smear) ** 2 / 3)  # the elongation of that smear (candidate_pairs._smear inverted)
        areas = np.pi / 4 * diameters**2 * (1 + 4 / np.pi * smear)
        return CameraCandidates(
            tuple((Candidate(k, tuple(uvs[k]), int(areas[k]), (0, 0, 10, 10), 0.5, e, 0.3),) for k in range(N)), ()
        )

    smeared = camera(uv_l, d_l, 2.0), camera(uv_r, d_r, 2.0)
    assert assign(rig, *smeared, SIZED).reasons == (None,) * N  # motion unknown: the smear is believed
    fast = (2.0 * d_l, 2.0 * d_r)  # [px] each marker moved two diameters in the last frame
    assert assign(rig, *smeared, SIZED, motion_px=fast).reasons == (None,) * N
    still = (np.zeros(N), np.zeros(N))
    result = assign(rig, *smeared, SIZED, motion_px=still)
    assert set(result.reasons) == {OVERSIZE} and np.isnan(result.points).all()
    assert motion_smear(math.nan, 10.0, 1.0) == math.inf
    assert motion_smear(0.0, 10.0, 1.0) == pytest.approx(STILL_SMEAR)
    assert motion_smear(20.0, 10.0, 1.0) == pytest.approx(STILL_SMEAR + 2 * MOTION_FRAMES)
    assert motion_smear(0.0, 10.0, math.cos(0.5)) > STILL_SMEAR  # off the axis a ball's outline is an ellipse


def _round_blobs(uvs, diameters, scale, elongation, fill):
    """One candidate per marker: at ``uvs``, ``scale`` x a disc of ``diameters`` [px] in area, of this elongation."""
    return CameraCandidates(
        tuple(
            (Candidate(k, tuple(uvs[k]), int(scale[k] * np.pi / 4 * diameters[k] ** 2), (0, 0, 9, 9), fill, e, 0.3),)
            for k, e in enumerate(elongation)
        ),
        (),
    )


def test_a_still_marker_merged_in_one_image_is_taken_from_the_other(setup):
    """The thumb in front of a disc of its colour in the right image: elongated and twice its area, round on the
    left. Still, no smear explains the blob: the thumb is placed from the left image alone."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    d_l = rig.K1[0, 0] * 0.01 / markers[:, 2]  # [px] a 10 mm ball's diameter at each depth
    d_r = rig.K2[0, 0] * 0.01 / markers[:, 2]

    def camera(uvs, diameters, scale, elongation):
        return _round_blobs(uvs, diameters, scale, elongation, fill=0.6)

    merged, long_ = [1.0] * N, [1.05] * N
    merged[1], long_[1] = 2.4, 1.4  # the thumb's blob in the right image
    left, right = camera(uv_l, d_l, [1.0] * N, [1.05] * N), camera(uv_r, d_r, merged, long_)
    believed = assign(rig, left, right, SIZED, predicted=markers)
    assert believed.reasons == (None,) * N  # the elongation claims a smear the round view allows (SMEAR_SLACK)
    still = assign(rig, left, right, SIZED, predicted=markers, motion_px=(np.zeros(N), np.zeros(N)))
    assert still.reasons[1] == OVERSIZE and np.isnan(still.points[1]).all()
    assert still.index_left[1] == 0 and still.index_right[1] is None  # placed on the left image's ray
    assert np.isfinite(np.delete(still.points, 1, axis=0)).all()


def test_markers_larger_than_the_nominal_size_pass_and_a_merged_one_still_fails(setup):
    """Beads of 14 mm for a nominal 10 mm: the frame's own markers give the size the check holds them to."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    disc_l = np.pi / 4 * (rig.K1[0, 0] * 0.014 / markers[:, 2]) ** 2  # [px] a 14 mm ball's area at each depth
    disc_r = np.pi / 4 * (rig.K2[0, 0] * 0.014 / markers[:, 2]) ** 2

    def camera(uvs, areas):
        return CameraCandidates(
            tuple((Candidate(k, tuple(uvs[k]), int(areas[k]), (0, 0, 10, 10), 0.9, 1.05, 0.3),) for k in range(N)), ()
        )

    assert assign(rig, camera(uv_l, disc_l), camera(uv_r, disc_r), SIZED).reasons == (None,) * N
    merged = disc_l.copy()
    merged[[0, 3]] *= 2.5  # two markers merged with blobs of their colour behind them
    result = assign(rig, camera(uv_l, merged), camera(uv_r, disc_r), SIZED)
    assert result.reasons[0] == OVERSIZE and result.reasons[3] == OVERSIZE
    assert np.isfinite(np.delete(result.points, [0, 3], axis=0)).all()
    # alone, a blob tells nothing of the markers' size: it is held to the nominal one
    alone = [CameraCandidates(tuple(c.accepted[k] if k == 2 else () for k in range(N)), ()) for c in
             (camera(uv_l, disc_l), camera(uv_r, disc_r))]  # fmt: skip
    assert assign(rig, *alone, SIZED).reasons[2] == OVERSIZE
    # far larger than the largest bead the nominal size allows: not a marker, however many there are
    huge = assign(rig, camera(uv_l, 4 * disc_l), camera(uv_r, 4 * disc_r), SIZED)
    assert all(r == OVERSIZE for r in huge.reasons)


def test_with_too_few_pairs_the_size_recent_frames_showed_holds_and_a_merged_blob_still_fails(setup):
    """14 mm beads, only the index in both images and the thumb in the left alone: the frame cannot measure the
    beads' size; the one recent frames showed (``shown_diameter_m``) is the size check's, for the pair and the
    one-image candidate alike, within the range of real beads."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    disc_l = np.pi / 4 * (rig.K1[0, 0] * 0.014 / markers[:, 2]) ** 2  # [px] a 14 mm ball's area at each depth
    disc_r = np.pi / 4 * (rig.K2[0, 0] * 0.014 / markers[:, 2]) ** 2

    def camera(uvs, areas, markers_in):
        return CameraCandidates(
            tuple(
                (Candidate(k, tuple(uvs[k]), int(areas[k]), (0, 0, 10, 10), 0.9, 1.05, 0.3),) if k in markers_in else ()
                for k in range(N)
            ),
            (),
        )

    left, right = camera(uv_l, disc_l, (1, 2)), camera(uv_r, disc_r, (2,))
    nominal = assign(rig, left, right, SIZED, predicted=markers)
    assert nominal.reasons[2] == OVERSIZE and np.isnan(nominal.uv_left[1]).all()  # held to 10 mm: neither
    shown = AssignmentLimits(marker_diameter_m=0.01, shown_diameter_m=0.014)
    result = assign(rig, left, right, shown, predicted=markers)
    assert result.reasons[2] is None and np.isfinite(result.points[2]).all()
    np.testing.assert_allclose(result.uv_left[1], uv_l[1])  # the thumb, from the left image
    assert result.index_right[1] is None
    # a blob of three times the beads' area is a merged one, whatever size recent frames claim (at most 1.6 x nominal)
    merged = camera(uv_l, 3.0 * disc_l, (1, 2))
    huge = AssignmentLimits(marker_diameter_m=0.01, shown_diameter_m=0.05)
    out = assign(rig, merged, right, huge, predicted=markers)
    assert out.reasons[2] == OVERSIZE and np.isnan(out.uv_left[1]).all()
    with pytest.raises(InputError, match="shown_diameter_m"):
        AssignmentLimits(marker_diameter_m=0.01, shown_diameter_m=-1.0)


def test_a_merged_blob_does_not_keep_the_other_camera_s_marker_out(setup):
    """No pair: the right blob is the marker merged with a blob of its colour (too large, centroid off).

    With the size check, the left candidate is the one taken from one image; without it, both cameras have a
    candidate near the prediction and neither is taken.
    """
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    disc = np.pi / 4 * (rig.K1[0, 0] * 0.01 / markers[2, 2]) ** 2  # [px] the index's 10 mm ball
    left = CameraCandidates(tuple((_candidate(k, uv_l[k], int(disc)),) for k in range(N)), ())
    merged = _candidate(2, uv_r[2] + (0.0, 6.0), int(3 * disc))
    right = CameraCandidates(tuple((merged,) if k == 2 else (_candidate(k, uv_r[k], int(disc)),) for k in range(N)), ())
    result = assign(rig, left, right, SIZED, predicted=markers)
    assert result.reasons[2] == NO_EPIPOLAR
    np.testing.assert_allclose(result.uv_left[2], uv_l[2])
    assert np.isnan(result.uv_right[2]).all() and result.index_right[2] is None
    unsized = assign(rig, left, right, predicted=markers)
    assert np.isnan(unsized.uv_left[2]).all() and np.isnan(unsized.uv_right[2]).all()


def test_the_camera_order_is_questioned_only_when_few_fit_as_given_and_nearly_all_exchanged():
    from handpin.stages.stereo_markers import SWAP_MIN_MARKERS, fits_only_swapped

    asked = []

    def exchanged(n):
        return lambda: asked.append(n) or n

    assert fits_only_swapped(6, 0, exchanged(5))  # all but one fit exchanged
    assert not fits_only_swapped(6, 0, exchanged(4))  # two do not: not the camera order
    assert fits_only_swapped(6, 2, exchanged(5)) and not fits_only_swapped(6, 2, exchanged(4))  # > 2 x as many
    assert not fits_only_swapped(6, 3, exchanged(6))  # half fit as given: never asked
    assert not fits_only_swapped(SWAP_MIN_MARKERS - 1, 0, exchanged(3))  # too few found to tell
    assert asked == [5, 4, 5, 4]


def test_a_merged_blob_beside_a_round_one_is_refused_where_the_two_views_move_alike(setup):
    """The run's first frames: the thumb in front of a marker-sized wall disc in the right image (2.3 times its
    disc, elongation 1.28), round on the left (1.02), its motion not known yet. Both views see one motion: where their
    image motions agree (or none is seen yet), the smears differ by no more than ``STILL_SMEAR``, and the merged
    blob is refused; views that moved apart (a motion in depth) still allow it."""
    rig, markers, template = setup
    uv_l, uv_r = _views(rig, markers)
    d_l = rig.K1[0, 0] * 0.01 / markers[:, 2]  # [px] a 10 mm ball's diameter at each depth
    d_r = rig.K2[0, 0] * 0.01 / markers[:, 2]

    def camera(uvs, diameters, scale, elongation):
        return _round_blobs(uvs, diameters, scale, elongation, fill=0.7)

    merged, long_, round_ = [1.0] * N, [1.05] * N, [1.05] * N
    merged[1], long_[1], round_[1] = 2.3, 1.28, 1.02
    left, right = camera(uv_l, d_l, [1.0] * N, round_), camera(uv_r, d_r, merged, long_)
    assert assign(rig, left, right, SIZED, predicted=markers).reasons == (None,) * N  # unknown: SMEAR_SLACK
    alike = assign(rig, left, right, SIZED, predicted=markers, views_differ_px=np.zeros(N))
    assert alike.reasons[1] == OVERSIZE and alike.index_right[1] is None
    assert np.isfinite(np.delete(alike.points, 1, axis=0)).all()
    apart = assign(rig, left, right, SIZED, predicted=markers, views_differ_px=d_l)  # a diameter apart in a frame
    assert apart.reasons == (None,) * N
