"""The synthetic room: clutter in 3-D seen by both cameras, its truth, and the benchmark scenarios."""

import cv2
import numpy as np
import pytest

import handpin
from handpin.exceptions import InputError
from handpin.synthetic import Camera, HandRenderer, Lighting, SyntheticScene, demo_sequence, write_sequence
from handpin.synthetic.motions import random_sequence
from handpin.synthetic.render import Balls
from handpin.synthetic.room import MOVING, NEAR, ROOM_BGR, SIZE_RATIOS, WALL, RoomClutter
from handpin.synthetic.scenarios import Scenario, mirrored_hand, swap_cameras

STILL = Lighting(swing_deg=0.0, gain_amplitude=0.0)


@pytest.fixture(scope="module")
def room_scene(hand):
    """A noise-free room under constant light (labels and centroids are then exact)."""
    return SyntheticScene(hand, seed=3, noise_sigma=0.0, lighting=STILL, room=RoomClutter())


@pytest.fixture(scope="module")
def room_frames(hand, room_scene):
    qs = demo_sequence(hand, 8.0, fps=30.0, seed=3)[::12]
    return list(room_scene.frames(qs, fps=2.5))  # t = 0, 0.4, 0.8, ... s: the moving ball crosses


def test_the_default_scene_has_no_room(hand):
    scene = SyntheticScene(hand, seed=0)
    _, _, truth = scene.render(hand.neutral())
    assert scene.room is None and truth.clutter is None
    assert truth.radius_left.shape == truth.radius_right.shape == (6,)


def test_a_room_changes_only_the_pixels_of_its_objects(hand):
    """Same seed with and without a room: background, light and noise are the same stream."""
    config = RoomClutter(near=0, moving=False)
    clean, room = SyntheticScene(hand, seed=5), SyntheticScene(hand, seed=5, room=config)
    q = demo_sequence(hand, 8.0, fps=30.0, seed=5)[100]
    images_clean, images_room = clean.render(q, 7, 0.23)[:2], room.render(q, 7, 0.23)[:2]
    for camera, (a, b) in enumerate(zip(images_clean, images_room, strict=True)):
        objects = cv2.dilate((room.room.owner(camera) > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert objects.any() and not np.array_equal(a, b)
        assert np.array_equal(a[~objects], b[~objects])


def test_clutter_objects_are_where_the_rig_projects_them_in_both_cameras(room_scene, room_frames):
    rig = room_scene.rig
    checked = 0
    for *_, truth in room_frames:
        c = truth.clutter
        both = np.isfinite(c.uv_left).all(axis=1) & np.isfinite(c.uv_right).all(axis=1)
        points = rig.triangulate(c.uv_left[both], c.uv_right[both])
        assert np.abs(points - c.centers[both]).max() < 1e-6  # the two image centres give the 3-D centre
        checked += int(both.sum())
    assert checked > 100


def test_clutter_is_drawn_in_marker_colours_where_the_truth_says(room_scene, room_frames):
    """Round objects in full view: the default colour table labels them as their marker, centred on the truth.

    (A large tilted disc's centroid is off the projection of its centre by perspective, by a pixel or two.)
    """
    lut = handpin.ColorLUT.default()
    checked = 0
    for _, _, left, right, truth in room_frames[:4]:
        c = truth.clutter
        for image, uv, radius, visible in (
            (left, c.uv_left, c.radius_left, c.coverage_left),
            (right, c.uv_right, c.radius_right, c.coverage_right),
        ):
            labels = lut.label(image)
            for j, obj in enumerate(c.objects):
                if obj.kind == "box" or obj.size == "speck" or visible[j] < 0.99 or radius[j] < 2.5:
                    continue
                x, y = np.round(uv[j]).astype(int)
                if not (0 <= x < image.shape[1] and 0 <= y < image.shape[0]):
                    continue
                mask = (labels == c.markers[j] + 1).astype(np.uint8)
                _, components, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
                blob = components[y, x]
                if blob == 0 or stats[blob, cv2.CC_STAT_AREA] > 1.3 * np.pi * radius[j] ** 2:
                    continue  # covered at its centre, or merged with another object of its colour
                assert stats[blob, cv2.CC_STAT_AREA] > 0.6 * np.pi * radius[j] ** 2
                if obj.size != "large":
                    assert np.linalg.norm(centroids[blob] - uv[j]) < 0.6
                checked += 1
    assert checked >= 40


def test_every_marker_colour_comes_in_every_size_and_dark(room_scene):
    room = room_scene.room
    wall = [o for o in room.objects if o.place == WALL]
    for k in range(6):
        mine = [o for o in wall if o.marker == k]
        assert {"small", "marker", "large"} <= {o.size for o in mine}
        assert any(o.dark for o in mine) and any(not o.dark for o in mine)
        assert any(o.place == NEAR and o.marker == k for o in room.objects)
    assert any(o.size == "speck" for o in wall)
    assert ROOM_BGR[1][0] > 2 * ROOM_BGR[1][2] and max(ROOM_BGR[1]) < 140  # dark blue is blue, and dark


def test_clutter_sizes_relative_to_the_marker(room_scene, room_frames):
    room, truth = room_scene.room, room_frames[0][-1].clutter
    assert room.marker_radius_px == pytest.approx(float(np.mean(room_frames[0][-1].radius_left)), rel=0.25)
    for j, obj in enumerate(truth.objects):
        if obj.place != WALL:
            continue
        lo, hi = SIZE_RATIOS[obj.size]
        ratio = truth.radius_left[j] / room.marker_radius_px
        assert 0.8 * lo <= ratio <= 1.25 * hi, (obj.kind, obj.size, ratio)
    sizes = {
        s: [truth.radius_left[j] for j, o in enumerate(truth.objects) if o.place == WALL and o.size == s]
        for s in SIZE_RATIOS
    }
    assert max(sizes["speck"]) < min(sizes["marker"]) < max(sizes["marker"]) < min(sizes["large"])


def test_wall_objects_are_behind_the_hand_and_near_balls_are_near_it(room_scene):
    room = room_scene.room
    for obj in room.objects:
        if obj.place == WALL:
            assert 1.2 <= obj.center[2] <= 2.0
        elif obj.place == NEAR:
            gap = np.linalg.norm(room.hand_markers - obj.center, axis=1).min()
            assert 0.10 <= gap <= 0.40
            assert obj.size == "marker" and obj.radius == pytest.approx(0.005, rel=0.3)


def test_the_moving_ball_crosses_the_view(room_scene, room_frames):
    moving = [j for j, o in enumerate(room_scene.room.objects) if o.place == MOVING]
    assert len(moving) == 1
    j = moving[0]
    centers = np.array([truth.clutter.centers[j] for *_, truth in room_frames])
    seen = np.array([truth.clutter.visible_left[j] for *_, truth in room_frames])
    assert np.linalg.norm(np.diff(centers, axis=0), axis=1).max() > 0.05  # it moves
    assert seen.any() and not seen.all()  # comes into view and leaves it
    colours = {int(room_scene.room.moving_state(t)[1]) for t in np.arange(0.0, 30.0, 1.0)}
    assert len(colours) >= 3  # a different colour each crossing


def test_balls_are_drawn_in_depth_order_with_the_hand(hand, room_scene):
    """A ball between a camera and a marker hides it (the truth says so); one behind the palm is hidden by it."""
    renderer = HandRenderer(hand)
    camera = room_scene.cameras[0]
    q = hand.neutral()
    eye = camera.cMm.inverse().translation
    index = hand.marker_positions(q)[2]
    palm = hand.frame_placement(q, "palm").translation
    front = eye + 0.8 * (index - eye)  # on the line of sight, in front of the index marker
    behind = eye + 1.3 * (palm - eye)  # on the line of sight, behind the palm
    balls = Balls(np.array([front, behind]), np.array([0.004, 0.006]), ((0.0, 0.0, 200.0), (200.0, 0.0, 0.0)))
    plain = renderer.render(q, camera)
    view = renderer.render(q, camera, balls=balls)
    assert plain.coverage[2] > 0.99 and view.coverage[2] < 0.05
    assert view.balls.coverage[0] > 0.99 and view.balls.coverage[1] == 0.0
    assert np.allclose(view.balls.uv[0], Camera.project(camera, front[None])[0], atol=1e-6)
    assert np.array_equal(np.delete(view.coverage, 2), np.delete(plain.coverage, 2))


def test_lookalikes_are_marker_sized_objects_of_the_colour_in_view(room_frames):
    truth = room_frames[0][-1].clutter
    for k in range(6):
        for camera, visible in (("left", truth.visible_left), ("right", truth.visible_right)):
            found = truth.lookalikes(k, camera)
            assert all(truth.objects[j].size == "marker" and truth.markers[j] == k and visible[j] for j in found)
    assert sum(len(truth.lookalikes(k, "left")) for k in range(6)) >= 6


def test_mirrored_hand_is_the_other_side_of_the_same_size(hand, room_scene):
    left = mirrored_hand(hand)
    assert left.side == "left" and left.hand_length == hand.hand_length
    assert left.forearm_length == pytest.approx(hand.forearm_length)
    markers_r, markers_l = hand.marker_positions(hand.neutral()), left.marker_positions(left.neutral())
    assert np.allclose(markers_l, markers_r * [1.0, -1.0, 1.0], atol=1e-9)  # the mirror image in y
    assert mirrored_hand(left).side == "right"
    scene = SyntheticScene(left, seed=1)
    scenario = Scenario("mirrored", scene, demo_sequence(left, 8.0, seed=1)[:2], hand=hand)
    assert scenario.mirrored and scenario.tracked_hand is hand and scenario.scene.hand is left
    assert not Scenario("plain", room_scene, np.zeros((2, 27))).mirrored


def test_swapped_cameras_exchange_the_images_and_their_truth(hand, room_scene):
    qs = np.stack([hand.neutral(), hand.random_q(np.random.default_rng(4), scale=0.3)])
    plain = list(Scenario("plain", room_scene, qs).frames())
    swapped = list(Scenario("swapped", room_scene, qs, swap=True).frames())
    for (_, _, left, right, truth), (_, _, s_left, s_right, s_truth) in zip(plain, swapped, strict=True):
        assert np.array_equal(s_left, right) and np.array_equal(s_right, left)
        assert np.array_equal(s_truth.uv_left, truth.uv_right) and np.array_equal(s_truth.uv_right, truth.uv_left)
        assert np.array_equal(s_truth.coverage_left, truth.coverage_right)
        assert np.array_equal(s_truth.radius_right, truth.radius_left)
        assert np.array_equal(s_truth.clutter.uv_left, truth.clutter.uv_right)
        assert np.array_equal(s_truth.markers_camera, truth.markers_camera)
    left, right, truth = plain[0][2:]
    assert all(np.array_equal(a, b) for a, b in zip(swap_cameras(left, right, truth)[:2], (right, left), strict=True))


def test_random_sequence_is_smooth_within_the_limits_and_unlike_the_natural_motions(hand):
    qs = random_sequence(hand, 10.0, fps=30.0, rng=7)
    assert qs.shape == (300, 27) and np.all(qs[:30] == 0.0)  # the neutral hold first
    assert np.all(qs >= hand.lower - 1e-12) and np.all(qs <= hand.upper + 1e-12)
    assert np.abs(np.diff(qs, axis=0)).max() < 0.15  # [rad per frame]: smooth
    assert np.array_equal(qs, random_sequence(hand, 10.0, fps=30.0, rng=7))
    assert not np.array_equal(qs, random_sequence(hand, 10.0, fps=30.0, rng=8))
    pip, dip = qs[30:, hand.q_index["index_pip"]], qs[30:, hand.q_index["index_dip"]]
    assert np.abs(dip - 2 / 3 * pip).max() > 0.2  # no DIP/PIP coupling
    arm = hand.q_index["elbow_yaw"]
    assert np.abs(qs[:, arm]).max() <= 0.25 * max(-hand.lower[arm], hand.upper[arm]) + 1e-12
    with pytest.raises(InputError, match="reach"):
        random_sequence(hand, 10.0, reach=0.0)


def test_room_arguments_are_checked(hand):
    with pytest.raises(InputError, match="RoomClutter.near"):
        RoomClutter(near=-1)
    with pytest.raises(InputError, match="wall_range"):
        RoomClutter(wall_range=(2.0, 1.0))
    with pytest.raises(InputError, match="crossing_s"):
        RoomClutter(crossing_s=0.0)
    with pytest.raises(InputError, match="RoomClutter or None"):
        SyntheticScene(hand, room=True)
    with pytest.raises(InputError, match="radii"):
        Balls(np.zeros((2, 3)), np.array([0.01]), ((0.0, 0.0, 0.0),) * 2)


def test_room_placement_depends_on_the_seed_only(hand):
    a = SyntheticScene(hand, seed=2, room=RoomClutter(near=2))
    b = SyntheticScene(hand, seed=2, room=RoomClutter(near=2))
    c = SyntheticScene(hand, seed=2, room=RoomClutter(near=2, seed=9))
    centers = [np.array([o.center for o in s.room.objects]) for s in (a, b, c)]
    assert np.array_equal(centers[0], centers[1]) and not np.array_equal(centers[0], centers[2])
    assert all(np.array_equal(x, y) for x, y in zip(a.backgrounds, b.backgrounds, strict=True))


def test_write_sequence_keeps_the_clutter_truth(hand, room_scene, tmp_path):
    qs = demo_sequence(hand, 8.0, fps=30.0, seed=1)[:3]
    truth = np.load(write_sequence(tmp_path / "rec", room_scene, qs, fps=30.0))
    n = len(room_scene.room.objects)
    assert truth["clutter_uv_left"].shape == (3, n, 2) and truth["clutter_centers"].shape == (3, n, 3)
    assert truth["clutter_sizes"].shape == (n,) and truth["radius_left"].shape == (3, 6)
