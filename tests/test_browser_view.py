"""The viewer in a real browser: headless Chromium renders the meshcat page, we check its pixels.

Skipped, with how to install it, when no Chromium is found. Where things must
appear is computed with :meth:`ViewCamera.project` -- the camera the viewer set
-- so the checks look at the right pixels rather than at pixel counts alone.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from handpin.viz.browser import INSTALL_HINT, BrowserError, Page, find_chromium, screenshot
from handpin.viz.drawing import HIDE_PANEL_JS, ready_js
from handpin.viz.server import server_pids
from handpin.viz.viewer import HandViewer

pytestmark = [
    pytest.mark.slow,  # every test starts a browser, and most a viewer
    pytest.mark.skipif(find_chromium() is None, reason=f"no Chromium: {INSTALL_HINT}"),
    pytest.mark.filterwarnings("ignore:zmq.eventloop.ioloop is deprecated:DeprecationWarning"),
]

SIZE = (900, 600)  # (width, height) [px]


@pytest.fixture(scope="module")
def viewer(hand):
    with HandViewer(hand, rate_hz=60) as viewer:
        yield viewer
    assert server_pids(parent=os.getpid()) == []


@pytest.fixture(autouse=True)
def nothing_left_running():
    """No meshcat server and no browser process may outlive a test (the viewer fixture's one excepted)."""
    before = set(server_pids(parent=os.getpid()))
    yield
    assert set(server_pids(parent=os.getpid())) <= before
    assert _chromium_children() == []


def _chromium_children() -> list[int]:
    """Processes started from this one whose command line is a Chromium's (unreaped zombies aside)."""
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                argv0 = f.read().split(b"\0")[0]
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == os.getpid() and fields[0] != "Z" and b"chrom" in argv0:
            found.append(int(entry.name))
    return found


def skin_mask(img: np.ndarray) -> np.ndarray:
    """Pixels in the skin's shaded colour (URDF rgba 0.88 0.70 0.58): warm, R > G > B, not saturated."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 110) & (r - g > 15) & (r - g < 70) & (g - b > 8) & (g - b < 60) & (r - b > 40)


def colour_mask(img: np.ndarray, name: str) -> np.ndarray:
    """Pixels of a marker's display colour (handpin.viz.drawing.MARKER_RGB), under shading."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return {
        "wrist": (r > 200) & (g > 200) & (b > 200) & (np.abs(r - b) < 25),
        "thumb": (b > 120) & (b - r > 70) & (b - g > 40),
        "index": (r > 120) & (r - g > 90) & (r - b > 90),
        "middle": (g > 110) & (g - r > 70) & (g - b > 70),
        "ring": (g > 110) & (b > 110) & (g - r > 70) & (b - r > 70),
        "little": (r > 120) & (g > 110) & (r - b > 90) & (g - b > 80),
    }[name]


def disk(shape, centre, radius) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius**2


def marker_radius_px(viewer, point) -> float:
    """The projected radius [px] of a marker sphere centred at ``point`` (model frame)."""
    cam = viewer.camera
    depth = np.linalg.norm(np.asarray(point) - (np.asarray(cam.target) + cam.eye_offset()))
    focal = 0.5 * SIZE[1] / np.tan(np.radians(cam.fov_deg) / 2)
    return focal * 0.0065 / depth


def capture(viewer, q, targets=None) -> np.ndarray:
    stamp = viewer.show(q, targets)
    return screenshot(viewer.url, SIZE, ready_js=ready_js(stamp), prepare_js=HIDE_PANEL_JS)


def test_hand_is_visible_in_skin_colour_where_the_model_is(hand, viewer):
    img = capture(viewer, hand.neutral())
    assert img.shape == (SIZE[1], SIZE[0], 3)
    skin = skin_mask(img)
    assert skin.mean() > 0.15  # the hand fills a good part of the view
    # Skin at the projected joints of the hand (the joint centres lie inside the skin primitives) ...
    points = hand.keypoint_positions(hand.neutral())
    uv = viewer.camera.project(points, SIZE)
    inside = np.all((uv > 5) & (uv < np.array(SIZE) - 5), axis=1)
    assert inside.sum() >= 18  # the whole hand is in view
    hits = [skin[max(int(v) - 3, 0) : int(v) + 4, max(int(u) - 3, 0) : int(u) + 4].any() for u, v in uv[inside]]
    assert np.mean(hits) > 0.9, np.asarray(hand.keypoint_names)[inside][~np.asarray(hits)]
    # ... and the background, not skin, in the top corners, which the camera leaves empty.
    assert not skin[:60, :60].any() and not skin[:60, -60:].any()


def test_markers_are_visible_in_their_colours_and_the_residuals_too(hand, viewer):
    q = hand.neutral()
    model = hand.marker_positions(q)
    offset = np.array([0.0, 0.0, 0.025])  # measured 25 mm above the model's markers: long residuals
    targets = model + offset
    targets[3] = np.nan  # the middle finger's marker is not seen
    img = capture(viewer, q, targets)
    uv = viewer.camera.project(targets, SIZE)
    # The model's marker frames are RGB triads at the model markers: their axes share colours with
    # the markers, so the "nowhere else" check below leaves their surroundings out.
    near_model = np.zeros(img.shape[:2], bool)
    for centre in viewer.camera.project(model, SIZE):
        near_model |= disk(near_model.shape, centre, 60)
    for i, name in enumerate(hand.marker_names):
        mask = colour_mask(img, name)
        if i == 3:
            centre = viewer.camera.project([model[3] + offset], SIZE)[0]
            assert mask[disk(mask.shape, centre, 12)].sum() < 15, "an unseen marker must not be drawn"
            continue
        radius = marker_radius_px(viewer, targets[i])
        inside = mask[disk(mask.shape, uv[i], radius)].sum()
        area = np.pi * radius**2
        assert inside > 0.5 * area, f"{name}: {inside} of ~{area:.0f} px in its colour at {uv[i].round()}"
        # That colour appears nowhere else (its residual aside): each marker has its own colour.
        elsewhere = mask & ~disk(mask.shape, uv[i], 2.5 * radius) & ~near_model
        assert elsewhere.sum() < 0.2 * area, f"{name}: its colour also at {np.argwhere(elsewhere)[:3]}"
        # The residual: marker-coloured pixels half-way between the model marker and the target.
        middle = viewer.camera.project([model[i] + 0.4 * offset], SIZE)[0]
        assert mask[disk(mask.shape, middle, 4)].any(), f"{name}: no residual line at {middle.round()}"


def test_another_q_moves_the_fingers_and_nothing_else(hand, viewer):
    open_q = hand.neutral()
    fist = hand.neutral()
    for finger in ("index", "middle", "ring", "little"):
        fist[hand.q_index[f"{finger}_mp_pitch"]] = -1.2
        fist[hand.q_index[f"{finger}_pip"]] = -1.4
        fist[hand.q_index[f"{finger}_dip"]] = -0.9
    with Page(viewer.url, SIZE) as page:  # one page, watching the pose change live
        page.wait_for(ready_js(viewer.show(open_q)))
        page.evaluate(HIDE_PANEL_JS)
        page.wait_for("true")
        before = page.capture()
        started = time.monotonic()
        page.wait_for(ready_js(viewer.show(fist)))
        after = page.capture()
        latency = time.monotonic() - started
    changed = np.abs(before.astype(int) - after.astype(int)).max(axis=2) > 40
    assert 0.02 < changed.mean() < 0.5
    tips = viewer.camera.project(
        [hand.keypoints(open_q)[f"{f}_tip"] for f in ("index", "middle", "ring", "little")], SIZE
    )
    for u, v in tips:  # where the open fingertips were, the image changed: skin there before, not after
        window = (slice(int(v) - 4, int(v) + 5), slice(int(u) - 4, int(u) + 5))
        assert skin_mask(before)[window].any() and changed[window].mean() > 0.5
    # The forearm and the thumb did not move: their pixels are the same.
    for point in (hand.keypoints(open_q)["wrist"] - (0.08, 0, 0), hand.keypoints(open_q)["thumb_ip"]):
        u, v = viewer.camera.project([point], SIZE)[0]
        assert not changed[int(v) - 5 : int(v) + 6, int(u) - 5 : int(u) + 6].any()
    assert latency < 30.0  # the view follows a new pose (a hang guard, not a speed measure: the machine may be busy)


def test_screenshot_command_writes_the_readme_picture(tmp_path):
    from handpin.cli.view_model import main

    out = tmp_path / "docs" / "hand_viewer.png"
    assert main(["--screenshot", str(out), "--size", "600x400"]) == 0
    from handpin.viz.browser import decode_png

    img = decode_png(out.read_bytes())
    assert img.shape == (400, 600, 3)
    assert skin_mask(img).mean() > 0.1
    for name in ("wrist", "thumb", "index", "little"):
        assert colour_mask(img, name).sum() > 30, name


def test_a_page_that_never_gets_ready_is_a_clear_error(viewer):
    # within the timeout either the page never reports ready ("timed out waiting for false") or, on a loaded
    # machine, Chromium has not even opened it yet; both are the same clear error, well before a hang
    started = time.monotonic()
    with pytest.raises(BrowserError, match=r"timed out.*page errors"):
        screenshot(viewer.url, (320, 240), ready_js="false", timeout=2.0)
    assert time.monotonic() - started < 30.0


def _fist(hand) -> np.ndarray:
    q = hand.neutral()
    for finger in ("index", "middle", "ring", "little"):
        q[hand.q_index[f"{finger}_mp_pitch"]] = -1.2
        q[hand.q_index[f"{finger}_pip"]] = -1.4
        q[hand.q_index[f"{finger}_dip"]] = -0.9
    return q


def test_the_replay_shows_the_hand_and_moves_it_with_the_time_slider(hand):
    from handpin.viz.camera import ViewCamera
    from handpin.viz.replay import ReplayView, build_clip

    open_q, fist = hand.neutral(), _fist(hand)
    q = np.array([open_q] * 10 + [fist] * 10)
    q[:2] = np.nan  # not registered yet: the rest pose
    markers = np.array([hand.marker_positions(row) for row in np.nan_to_num(q)])
    markers[:2] = np.nan
    camera = ViewCamera.for_hand(hand)
    clip = build_clip(hand, q, markers, fps=30.0)
    with ReplayView(hand, clip, play=False, camera=camera) as view, Page(view.url, SIZE) as page:
        opened, closed, back = view.pictures(page, [5, 15, 5], HIDE_PANEL_JS)
    assert skin_mask(opened).mean() > 0.15 and skin_mask(closed).mean() > 0.05  # the hand is in view
    # The open fingers were skin at frame 5 and are gone at frame 15: the slider moved the hand.
    fingers = ("index", "middle", "ring", "little")
    changed = np.abs(opened.astype(int) - closed.astype(int)).max(axis=2) > 40
    for finger in fingers:
        u, v = camera.project([hand.keypoints(open_q)[f"{finger}_dip"]], SIZE)[0]
        window = (slice(int(v) - 4, int(v) + 5), slice(int(u) - 4, int(u) + 5))
        assert skin_mask(opened)[window].any() and changed[window].mean() > 0.5, finger
    # The measured markers move with it: the index marker's colour where frame 5 measured it, then not.
    uv = camera.project([markers[5, 2]], SIZE)[0]
    assert colour_mask(opened, "index")[disk(SIZE[::-1], uv, 4)].all()
    assert not colour_mask(closed, "index")[disk(SIZE[::-1], uv, 4)].any()
    # Back to frame 5: the same picture again.
    assert np.abs(opened.astype(int) - back.astype(int)).max(axis=2).__gt__(40).mean() < 0.002


def test_view_command_writes_a_screenshot_of_a_poses_file(hand, tmp_path, capsys):
    from test_replay import write_poses

    from handpin.cli.view import main
    from handpin.viz.browser import decode_png

    q = np.array([_fist(hand)] * 3 + [hand.neutral()] * 3)
    path = write_poses(tmp_path / "p.jsonl", hand, q)
    out = tmp_path / "replay.png"
    assert main([str(path), "--frames", "3:", "--screenshot", str(out), "--size", "600x400"]) == 0
    assert "viewer: http://" in capsys.readouterr().out
    img = decode_png(out.read_bytes())
    assert img.shape == (400, 600, 3) and skin_mask(img).mean() > 0.1
    for name in ("wrist", "thumb", "index", "little"):
        assert colour_mask(img, name).sum() > 30, name
