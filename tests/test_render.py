"""The renderer: markers exactly where the rig projects them, occlusion in depth order, speed."""

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.exceptions import InputError
from handpin.synthetic import (
    Camera,
    HandRenderer,
    Light,
    SyntheticScene,
    demo_sequence,
    render_stereo,
    render_view,
    virtual_rig,
)
from handpin.synthetic.images import MARKER_BGR
from handpin.synthetic.skin import CYLINDER, SPHERE, SkinGeometry

DEG = np.pi / 180


@pytest.fixture(scope="module")
def rig_and_cMm():
    return virtual_rig()


@pytest.fixture(scope="module")
def cameras(rig_and_cMm):
    return Camera.stereo_pair(*rig_and_cMm)


@pytest.fixture(scope="module")
def renderer(hand):
    return HandRenderer(hand)


def closed_fist(hand):
    """All four fingers curled into the palm, the thumb folded over them [rad]."""
    q = hand.neutral()
    for f in ("index", "middle", "ring", "little"):
        q[hand.q_index[f"{f}_mp_pitch"]] = -80 * DEG
        q[hand.q_index[f"{f}_pip"]] = -95 * DEG
        q[hand.q_index[f"{f}_dip"]] = -65 * DEG
    for joint, deg in (("thumb_cm_pitch", 40), ("thumb_mp_pitch", -40), ("thumb_ip", -60)):
        q[hand.q_index[joint]] = deg * DEG
    return q


def test_skin_points_follow_pinocchio_geometry_placements(hand):
    skin = SkinGeometry(hand)
    q = hand.random_q(np.random.default_rng(1), scale=0.7)
    points = skin.points(q)
    assert np.allclose(points[skin.marker_rows], hand.marker_positions(q), atol=1e-12)
    data, gdata = hand.model.createData(), pin.GeometryData(hand.visual_model)
    pin.forwardKinematics(hand.model, data, q)
    pin.updateGeometryPlacements(hand.model, data, hand.visual_model, gdata)
    for i, geom in enumerate(hand.visual_model.geometryObjects):
        pieces = [p for p in skin.primitives if p.name.split(".")[0] == geom.name]
        centre = np.mean([points[p.start] for p in pieces], axis=0)  # equal pieces: their mean is the middle
        assert np.allclose(centre, gdata.oMg[i].translation, atol=1e-12), geom.name
        if pieces[0].kind == CYLINDER:  # the axis ends of the whole cylinder
            axis = gdata.oMg[i].rotation[:, 2] * geom.geometry.halfLength
            assert np.allclose(points[pieces[0].start + 1], gdata.oMg[i].translation - axis, atol=1e-12)
            assert np.allclose(points[pieces[-1].start + 2], gdata.oMg[i].translation + axis, atol=1e-12)


def test_long_cylinders_are_cut_for_the_depth_order(hand):
    skin = SkinGeometry(hand)
    forearm = [p.name for p in skin.primitives if p.name.startswith("forearm_1")]
    assert len(forearm) >= 2
    assert all(p.kind in (SPHERE, CYLINDER, "box") for p in skin.primitives)


def test_truth_centres_are_the_rig_projection_of_the_model_markers(hand, rig_and_cMm, cameras, renderer):
    rig, cMm = rig_and_cMm
    q = hand.random_q(np.random.default_rng(2), scale=0.4)
    left, right = renderer.render_stereo(q, cameras)
    p_c = hand.marker_positions(q) @ cMm.rotation.T + cMm.translation
    uv_l, uv_r = rig.project(p_c)
    assert np.abs(left.uv - uv_l).max() < 0.05
    assert np.abs(right.uv - uv_r).max() < 0.05


def test_drawn_markers_are_centred_on_their_projection(hand, cameras):
    """Markers alone on black: each one's brightness centroid is its projected centre (sub-pixel)."""
    markers_only = HandRenderer(hand, draw_skin=False)
    rng = np.random.default_rng(3)
    black = np.zeros((480, 640, 3), np.uint8)
    checked = 0
    for q in [hand.neutral()] + [hand.random_q(rng, scale=0.3) for _ in range(5)]:
        for camera in cameras:
            view = markers_only.render(q, camera, black)
            for k, (x, y) in enumerate(view.uv):
                if np.min(np.linalg.norm(np.delete(view.uv, k, 0) - view.uv[k], axis=1)) < 25:
                    continue  # another marker in the window
                x0, y0 = int(x) - 12, int(y) - 12
                weight = view.image[y0 : y0 + 25, x0 : x0 + 25].astype(float).sum(axis=2)
                ys, xs = np.mgrid[y0 : y0 + 25, x0 : x0 + 25]
                centroid = np.array([(weight * xs).sum(), (weight * ys).sum()]) / weight.sum()
                assert np.linalg.norm(centroid - view.uv[k]) < 0.05
                checked += 1
    assert checked >= 30


def test_markers_have_their_default_colours_and_the_marker_radius(hand, cameras):
    view = HandRenderer(hand, draw_skin=False).render(hand.neutral(), cameras[0], np.zeros((480, 640, 3), np.uint8))
    p_c = hand.marker_positions(hand.neutral()) @ cameras[0].cMm.rotation.T + cameras[0].cMm.translation
    for k, (x, y) in enumerate(view.uv):
        centre = view.image[int(round(y)), int(round(x))].astype(float)
        bgr = np.array(MARKER_BGR[k], float)
        assert np.allclose(centre / np.linalg.norm(centre), bgr / np.linalg.norm(bgr), atol=0.02)
        lit = np.count_nonzero(view.image[int(y) - 15 : int(y) + 16, int(x) - 15 : int(x) + 16].sum(axis=2))
        r_px = cameras[0].K[0, 0] * hand.marker_offset / p_c[k, 2]
        assert lit == pytest.approx(np.pi * r_px**2, rel=0.25)


def test_both_cameras_see_all_six_markers_at_q0(hand, cameras, renderer):
    for view in renderer.render_stereo(hand.neutral(), cameras):
        assert np.all(view.coverage > 0.99) and np.all(view.visible)
        assert np.all((view.uv > 10) & (view.uv < np.array([630, 470])))


def test_a_closed_fist_hides_fingertip_markers_and_the_flag_says_so(hand, cameras, renderer):
    q = closed_fist(hand)
    views = renderer.render_stereo(q, cameras, (np.full((480, 640, 3), 90, np.uint8),) * 2)
    hidden = np.array([~v.visible for v in views])
    assert hidden[:, 2:].sum() >= 4  # curled fingers hide their nails
    assert not hidden[:, 0].any()  # the dorsal wrist marker stays in sight
    lut = handpin.ColorLUT.default()
    for view in views:  # the picture agrees with the flag: what is fully hidden is not found
        found = np.isfinite(lut.detect(view.image)).all(axis=1)
        assert not np.any(found & (view.coverage == 0))
        assert np.all(found[view.coverage > 0.9])


def test_a_sphere_drawn_then_a_nearer_limb_drawn_over_it(hand, renderer):
    """Flexing the index finger until its tip passes under the palm hides its marker, and only then."""
    front = Camera.stereo_pair(*virtual_rig(elevation_deg=60.0, azimuth_deg=0.0))[0]  # straight ahead
    coverage = []
    for pip in np.linspace(0, -100, 11) * DEG:
        q = hand.neutral()
        q[hand.q_index["index_mp_pitch"]] = -80 * DEG
        q[hand.q_index["index_pip"]] = pip
        q[hand.q_index["index_dip"]] = 2 / 3 * pip
        coverage.append(renderer.render(q, front).coverage[2])
    coverage = np.array(coverage)
    assert coverage[0] > 0.99 and coverage[-1] == 0.0
    gone = np.flatnonzero(coverage == 0.0)[0]
    assert gone >= 3 and np.all(coverage[gone:] == 0.0)  # goes out of sight once, never comes back


def _ray_hits(origin, direction, geom, oMg):
    """Smallest ray parameter t > 0 (metres along a unit direction) at which the ray meets the primitive."""
    o, d = oMg.rotation.T @ (origin - oMg.translation), oMg.rotation.T @ direction
    shape, kind = geom.geometry, type(geom.geometry).__name__
    ts = []
    if kind == "Sphere":
        b, c = o @ d, o @ o - shape.radius**2
        if b * b >= c:
            ts.append(-b - np.sqrt(b * b - c))
    elif kind == "Cylinder":
        r, h = shape.radius, shape.halfLength
        a, b, c = d[0] ** 2 + d[1] ** 2, o[0] * d[0] + o[1] * d[1], o[0] ** 2 + o[1] ** 2 - r * r
        if a > 0 and b * b >= a * c:
            ts += [
                t
                for t in ((-b - np.sqrt(b * b - a * c)) / a, (-b + np.sqrt(b * b - a * c)) / a)
                if abs(o[2] + t * d[2]) <= h
            ]
        if d[2] != 0:
            ts += [t for t in ((-h - o[2]) / d[2], (h - o[2]) / d[2]) if np.hypot(*(o + t * d)[:2]) <= r]
    else:
        lo = (-np.asarray(shape.halfSide) - o) / d
        hi = (np.asarray(shape.halfSide) - o) / d
        t0, t1 = np.minimum(lo, hi).max(), np.maximum(lo, hi).min()
        if t0 <= t1:
            ts.append(t0)
    ts = [t for t in ts if t > 0]
    return min(ts) if ts else np.inf


@pytest.mark.slow
def test_painter_visibility_agrees_with_exact_ray_casting(hand):
    """Natural poses: a marker the renderer shows is not behind skin, and one it hides is."""
    scene = SyntheticScene(hand, seed=4, noise_sigma=0.0, clutter=False)
    qs = demo_sequence(hand, 10.0, fps=30.0, seed=4)[30::6]
    gdata = pin.GeometryData(hand.visual_model)
    data = hand.model.createData()
    decided = disagree = 0
    for index, q in enumerate(qs):
        _, _, truth = scene.render(q, index)
        pin.forwardKinematics(hand.model, data, q)
        pin.updateGeometryPlacements(hand.model, data, hand.visual_model, gdata)
        for camera, coverage in zip(scene.cameras, (truth.coverage_left, truth.coverage_right), strict=True):
            eye = camera.cMm.inverse().translation
            for k, p in enumerate(truth.markers):
                if 0.1 < coverage[k] < 0.9:
                    continue  # partly hidden: the centre ray may go either way
                ray = (p - eye) / np.linalg.norm(p - eye)
                front = np.linalg.norm(p - eye) - hand.marker_offset
                blocked = any(
                    _ray_hits(eye, ray, g, gdata.oMg[i]) < front
                    for i, g in enumerate(hand.visual_model.geometryObjects)
                )
                decided += 1
                disagree += blocked != (coverage[k] <= 0.1)
    assert decided > 400
    assert disagree / decided < 0.01


def test_lighting_gain_scales_the_image_and_bad_input_is_refused(hand, cameras, renderer):
    q = hand.neutral()
    base = renderer.render(q, cameras[0], light=Light(gain=1.0)).image.astype(float)
    dim = renderer.render(q, cameras[0], light=Light(gain=0.8)).image.astype(float)
    assert dim.mean() == pytest.approx(0.8 * base.mean(), rel=0.01)
    with pytest.raises(InputError, match="background"):
        renderer.render(q, cameras[0], np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(InputError, match="gain"):
        Light(gain=0.0)
    with pytest.raises(InputError, match="q must have shape"):
        renderer.render(np.zeros(5), cameras[0])


def test_render_view_and_render_stereo_functions(hand, rig_and_cMm, cameras):
    rig, cMm = rig_and_cMm
    q = hand.neutral()
    left, right = render_stereo(hand, q, rig, cMm)
    assert np.array_equal(left, render_view(hand, q, cameras[0]))
    assert np.array_equal(right, render_view(hand, q, cameras[1]))
    noisy = render_view(hand, q, cameras[0], noise_sigma=2.0, rng=np.random.default_rng(0))
    assert (noisy.astype(float) - left).std() == pytest.approx(2.0, rel=0.05)
    with pytest.raises(InputError, match="Generator"):
        render_view(hand, q, cameras[0], noise_sigma=2.0)


def test_a_view_carries_its_label_image_and_marker_radii(hand, cameras, renderer):
    q = closed_fist(hand)
    for camera in cameras:
        view = renderer.render(q, camera)
        assert view.labels.shape == (480, 640) and view.balls is None
        p_c = hand.marker_positions(q) @ camera.cMm.rotation.T + camera.cMm.translation
        assert np.allclose(view.radius_px, camera.K[0, 0] * hand.marker_offset / np.linalg.norm(p_c, axis=1), rtol=1e-3)
        for k in range(6):  # what the labels show of each marker is its coverage of the full disc
            own = np.count_nonzero(view.labels == k + 1)
            assert own == pytest.approx(view.coverage[k] * np.pi * view.radius_px[k] ** 2, rel=0.3, abs=3)
            assert (own == 0) == (view.coverage[k] == 0)
        assert np.count_nonzero(view.labels == 255) > 5000  # the skin
