"""A one-image marker's depth from its blob's size: the range, calibrated on paired views, and its use on the ray."""

import math

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.ik.ccd import solve_ccd
from handpin.model import DIGIT_JOINTS, load_hand
from handpin.stages import blob_depth
from handpin.stages.blob_depth import MIN_VIEWS, BlobDepth
from handpin.stages.one_image import one_image_rays
from handpin.synthetic.images import draw_sphere
from handpin.synthetic.rig import virtual_rig
from handpin.vision.candidate import Candidate
from handpin.vision.marker_gate import blob_shape

F = 600.0  # [px] both cameras' focal length
SIZE = (640, 480)
D = 0.011  # [m] a bead size none of the scenes uses


def _disc(z, covered=0.0, smear=0.0, at=(320.0, 240.0), diameter=D):
    """A marker's blob at depth z [m]: a disc, ``covered`` of it hidden (the enclosing circle kept), or smeared
    into a stadium ``smear`` diameters longer (its second moments: elongation sqrt(1 + 4/3 smear^2))."""
    d = F * diameter / z
    area = math.pi * d * d / 4 * (1.0 - covered) + smear * d * d
    circle = math.pi * (d / 2 + smear * d / 2) ** 2
    elongation = math.sqrt(1.0 + 4.0 / 3.0 * smear**2) if not covered else 1.0 + covered
    box = (int(at[0] - d), int(at[1] - d), int(2 * d), int(2 * d))
    return Candidate(0, at, int(round(area)), box, min(1.0, 0.88 * area / circle), elongation, 0.3)


def _calibrated(rng, views=3 * MIN_VIEWS, smear=0.0):
    """A BlobDepth that learnt from paired views (2 % noise on the diameter) between 0.25 and 0.5 m."""
    depth = BlobDepth()
    for _ in range(views // 12):
        z = rng.uniform(0.25, 0.5, 6)
        noisy = [D * (1 + 0.02 * rng.standard_normal()) for _ in z]
        blobs = tuple([_disc(zk, smear=smear, diameter=dk) for zk, dk in zip(z, noisy, strict=True)] for _ in range(2))
        depth.learn((z, z), blobs, (F, F), SIZE, D)
    return depth


def test_a_blobs_range_holds_its_depth_and_is_narrow_for_a_clean_disc():
    depth = _calibrated(np.random.default_rng(1))
    for z in (0.28, 0.35, 0.45):
        ranges = depth.ranges(([_disc(z)] * 6, [None] * 6), (F, F), SIZE, D)
        assert ranges is not None
        low, high = ranges[0][0]
        assert low <= z <= high
        assert high - low < 0.2 * z  # a bound that catches a 50-90 mm error at 0.3 m
        assert np.isnan(ranges[1]).all()  # the right camera chose no blob


def test_a_covered_blob_still_holds_its_depth_and_a_smeared_one_in_a_run_that_smears():
    z = 0.33
    for depth, blob in (
        (_calibrated(np.random.default_rng(2)), _disc(z, covered=0.35)),  # the enclosing circle keeps the diameter
        (_calibrated(np.random.default_rng(2), smear=0.3), _disc(z, smear=0.3)),  # the run's pairs showed the smear
    ):
        ranges = depth.ranges(([blob] + [None] * 5, [None] * 6), (F, F), SIZE, D)
        assert ranges is not None
        low, high = ranges[0][0]
        assert low <= z <= high


def test_no_range_before_the_paired_views_or_for_a_blob_cut_by_the_border():
    rng = np.random.default_rng(3)
    assert BlobDepth().ranges(([_disc(0.3)] * 6, [None] * 6), (F, F), SIZE, D) is None
    depth = _calibrated(rng)
    edge = _disc(0.3, at=(2.0, 240.0))  # its box leaves the image
    ranges = depth.ranges(([edge] + [None] * 5, [None] * 6), (F, F), SIZE, D)
    assert ranges is not None and np.isnan(ranges[0]).all()
    depth.reset()
    assert depth.ranges(([_disc(0.3)] * 6, [None] * 6), (F, F), SIZE, D) is None


def test_a_drifted_prediction_keeps_a_sized_sighting_and_its_point_within_the_blobs_range():
    """Deep along the ray: the blob's range places the point; across the ray the one-image gate still holds."""
    rig = virtual_rig()[0]
    truth = np.array([[0.02, -0.03, 0.33]] * 6)
    uv_l = rig.project_camera(truth, "left")
    uv_r = np.full((6, 2), np.nan)
    ray = truth[0] / np.linalg.norm(truth[0])  # the left camera sits at the origin
    side = np.cross(ray, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    single, z = np.ones(6, bool), truth[0, 2]
    band = (np.tile([z - 0.005, z + 0.005], (6, 1)), np.full((6, 2), np.nan))
    drifted = truth + 0.06 * ray + 0.01 * side  # 60 mm deeper, 10 mm across the ray
    plain = one_image_rays(rig, uv_l, uv_r, single, drifted, np.full(6, 0.02))
    assert plain.valid.all() and np.all(plain.near[:, 2] > z + 0.05)  # without a range: at the drifted depth
    sized = one_image_rays(rig, uv_l, uv_r, single, drifted, np.full(6, 0.02), band, np.full(6, 0.08))
    assert sized.valid.all()
    assert np.all(np.abs(sized.near[:, 2] - z) <= 0.005 + 1e-9)  # kept in the blob's range, not at the prediction's
    assert np.all(sized.span[:, 0] < sized.span[:, 1])
    far_across = truth + 0.06 * ray + 0.025 * side  # a look-alike's ray, 25 mm off the prediction across
    assert not one_image_rays(rig, uv_l, uv_r, single, far_across, np.full(6, 0.02), band, np.full(6, 0.08)).valid.any()
    beyond = truth + 0.1 * ray  # the range's point 100 mm from the prediction: beyond its 80 mm gate
    assert not one_image_rays(rig, uv_l, uv_r, single, beyond, np.full(6, 0.02), band, np.full(6, 0.08)).valid.any()


def test_the_ik_ends_a_one_image_marker_within_its_span():
    """A known answer: the finger flexed otherwise puts the marker elsewhere on its ray; the span holds it at z."""
    hand = load_hand()
    rng = np.random.default_rng(5)
    truth = hand.random_q(rng, 0.4)
    markers = hand.marker_positions(truth)
    k = 2  # the index marker, seen by one camera 0.4 m away
    origin = markers[k] + np.array([0.05, -0.1, 0.38])
    distance = float(np.linalg.norm(markers[k] - origin))
    direction = (markers[k] - origin) / distance
    origins, directions = np.full((6, 3), np.nan), np.full((6, 3), np.nan)
    origins[k], directions[k] = origin, direction
    q0 = truth.copy()
    index = hand.joint_indices(DIGIT_JOINTS["index"])
    q0[index] = hand.clip(truth + 0.3)[index]
    targets = markers.copy()
    targets[k] = hand.marker_positions(q0)[k]
    z = distance + 0.015  # the depth the blob's size says, 15 mm beyond where the model meets the ray
    free = solve_ccd(hand, targets, q0=q0, q_prev=q0, rays=(origins, directions))
    assert abs((free.targets[k] - origin) @ direction - z) > 0.01  # the priors alone leave it off
    span = np.full((6, 2), np.nan)
    span[k] = z - 0.002, z + 0.002
    held = solve_ccd(hand, targets, q0=q0, q_prev=q0, rays=(origins, directions), ray_span=span)
    along = (held.targets[k] - origin) @ direction
    assert z - 0.002 - 1e-9 <= along <= z + 0.002 + 1e-9  # the target ended within the span
    assert 1e3 * held.marker_error[k] < 3.0  # and the model's marker reached it
    with pytest.raises(InputError, match=r"ray_span must be \(6, 2\)"):
        solve_ccd(hand, targets, q0=q0, rays=(origins, directions), ray_span=span[:, :1])


# A fast run drawn by the project's own sphere renderer: a blob is the mean of SUBFRAMES spheres along its smear (an
# exposure of half a frame: a smear of half the frame's motion), cut where it is half as bright as the unlit rim
SUBFRAMES = 8
EXPOSURE = 0.5  # [frames]


def _rendered(z, smear, cover, rng):
    """A blob of a ball at depth z [m] smeared over ``smear`` diameters in a random direction, ``cover`` of its disc
    hidden behind a straight edge (more than 0.5: a sliver), measured as the detector measures it."""
    d = F * D / z
    angle = rng.uniform(0.0, math.pi)
    step = smear * d * np.array([math.cos(angle), math.sin(angle)])
    half = int(math.ceil(d / 2 + smear * d / 2)) + 3
    centre = np.array([half, half]) + rng.uniform(-0.5, 0.5, 2)
    exposure = np.zeros((2 * half, 2 * half))
    for t in np.linspace(-0.5, 0.5, SUBFRAMES):
        frame = np.zeros((2 * half, 2 * half, 3), np.uint8)
        draw_sphere(frame, tuple(centre + t * step), d / 2, (0, 0, 255))
        exposure += frame[..., 2]
    mask = exposure / SUBFRAMES > 0.5 * 0.45 * 255
    if cover:
        normal = rng.normal(size=2)
        ys, xs = np.mgrid[0 : 2 * half, 0 : 2 * half]
        edge = (1 - 2 * cover) * d / 2 * np.hypot(*normal)
        mask &= (xs - centre[0]) * normal[0] + (ys - centre[1]) * normal[1] <= edge
    ys, xs = np.nonzero(mask)
    cut = np.ascontiguousarray(mask[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]).astype(np.uint8) * 255
    fill, elongation, solidity, holes = blob_shape(cut, len(xs))
    box = (300 + int(xs.min()), 220 + int(ys.min()), cut.shape[1], cut.shape[0])
    return Candidate(0, (300 + xs.mean(), 220 + ys.mean()), len(xs), box, fill, elongation, 0.3, None, solidity, holes)


def _fast_run(rng, covers, slivers, frames=40):
    """A BlobDepth that learnt from a fast run's paired views (left camera) between 0.25 and 0.5 m: markers moving up
    to two diameters a frame (smears of up to one), ``covers`` of the views partly covered, ``slivers`` of them
    covered more than half; and the run's last views, with their depths."""
    depth = BlobDepth()
    for _ in range(frames):
        z, smear, share = rng.uniform(0.25, 0.5, 6), rng.uniform(0.0, 1.0, 6), rng.random(6)
        cover = np.where(share < slivers, rng.uniform(0.6, 0.9, 6), 0.0)
        cover = np.where((share >= slivers) & (share < slivers + covers), rng.uniform(0.1, 0.4, 6), cover)
        blobs = [_rendered(*view, rng) for view in zip(z, smear, cover, strict=True)]
        moved = smear / EXPOSURE * F * D / z  # [px] per frame
        depth.learn((z, np.full(6, np.nan)), (blobs, [None] * 6), (F, F), SIZE, D, (moved, np.full(6, np.nan)))
    return depth


def _range(depth, blob, moved_px):
    motion = (np.array([moved_px] + [np.nan] * 5), np.full(6, np.nan))
    ranges = depth.ranges(([blob] + [None] * 5, [None] * 6), (F, F), SIZE, D, motion)
    assert ranges is not None
    return ranges[0][0]


def _circle_only(monkeypatch):
    """Every view's quantile for every blob: the enclosing circle's bound as it was before the like views."""
    monkeypatch.setattr(blob_depth, "FILL_BAND", math.inf)
    monkeypatch.setattr(blob_depth, "SPEED_SLACK", math.inf)


def test_a_fast_runs_smeared_one_image_blob_keeps_its_depth_in_a_tighter_range(monkeypatch):
    """The slivers of a fast run no longer set a smeared blob's near end: its like views (as full, as fast) do."""
    rng = np.random.default_rng(11)
    depth, z = _fast_run(rng, covers=0.08, slivers=0.04), 0.33
    smeared = [_rendered(z, 0.7, 0.0, rng) for _ in range(8)]
    moved = 0.7 / EXPOSURE * F * D / z
    ranges = np.array([_range(depth, blob, moved) for blob in smeared])
    assert np.all((ranges[:, 0] <= z) & (z <= ranges[:, 1]))
    missed = []  # the run's fresh views, smeared and covered as it was: the range stays a bound
    for zk, smear in zip(rng.uniform(0.25, 0.5, 80), rng.uniform(0.0, 1.0, 80), strict=True):
        cover = rng.uniform(0.1, 0.4) if rng.random() < 0.1 else 0.0
        low, high = _range(depth, _rendered(zk, smear, cover, rng), smear / EXPOSURE * F * D / zk)
        missed.append(not low <= zk <= high)
    assert np.mean(missed) <= 0.05
    _circle_only(monkeypatch)
    circle = np.array([_range(depth, blob, moved) for blob in smeared])
    assert np.all(ranges[:, 0] > circle[:, 0] + 0.05 * z)  # 16+ mm nearer at 0.33 m before


def test_a_still_covered_blob_in_a_fast_run_is_not_bounded_by_the_smeared_ones(monkeypatch):
    """A cover lowers the fill as a smear does but keeps the circle: the fast markers' smears of that fill, whose
    circles are wider, do not bound a still marker's covered blob (it keeps every view's bound)."""
    rng = np.random.default_rng(12)
    depth, z = _fast_run(rng, covers=0.0, slivers=0.0), 0.33
    covered = [_rendered(z, 0.0, 0.3, rng) for _ in range(8)]
    ranges = np.array([_range(depth, blob, 0.5) for blob in covered])
    assert np.all((ranges[:, 0] < 1.02 * z) & (z <= ranges[:, 1]))  # within the circle's half-pixel widening
    monkeypatch.setattr(blob_depth, "SPEED_SLACK", math.inf)  # like fill alone: the smeared blobs would set it
    like_fill = np.array([_range(depth, blob, 0.5) for blob in covered])
    _circle_only(monkeypatch)
    circle = np.array([_range(depth, blob, 0.5) for blob in covered])
    assert np.allclose(ranges, circle)
    assert np.all(like_fill[:, 0] > 1.1 * z)  # 10 % too far: the bound the motion keeps it from
