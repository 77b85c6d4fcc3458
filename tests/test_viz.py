"""The viewer without a browser: scene maths, the wire format, server and process lifecycle.

What a browser would show is checked through the meshcat server itself: it
keeps the last command for every node and hands the whole scene to each new
browser, so reading that scene back (``get_scene``) tells what any browser
opened now would display. tests/test_browser_view.py looks at real pixels.
Tests that start a meshcat server, the drawing process or a subprocess are
marked ``slow`` (``pytest -m "not slow"`` skips them).
"""

from __future__ import annotations

import base64
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.exceptions import BrowserError, HandpinRuntimeError, InputError, ViewerError
from handpin.viz.camera import ViewCamera
from handpin.viz.drawing import MARKER_RGB, STAMP_PATH, HandScene, frustum_segments, ready_js, rgb_int, segment_matrix
from handpin.viz.server import MeshcatServer, connect, probe, server_pids
from handpin.viz.viewer import HandViewer
from handpin.viz.wire import TransformWire

pytestmark = pytest.mark.filterwarnings("ignore:zmq.eventloop.ioloop is deprecated:DeprecationWarning")

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "view_model.py"


@pytest.fixture(autouse=True)
def no_server_left_behind():
    """Every test must stop the meshcat servers it started."""
    yield
    deadline = time.monotonic() + 5.0
    while server_pids(parent=os.getpid()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server_pids(parent=os.getpid()) == []


def server_scene(zmq_url: str) -> dict[str, dict]:
    """The server's scene: node path -> the last set_transform/set_object command stored for it."""
    import umsgpack
    import zmq

    socket = zmq.Context.instance().socket(zmq.REQ)
    socket.setsockopt(zmq.LINGER, 0)
    socket.connect(zmq_url)
    try:
        socket.send(b"get_scene")
        assert socket.poll(10_000), "the meshcat server did not answer get_scene"
        html = socket.recv().decode()
    finally:
        socket.close()
    scene = {}
    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html):
        command = umsgpack.unpackb(base64.b64decode(blob))
        scene.setdefault(command.get("path", ""), {})[command["type"]] = command
    return scene


def node_matrix(scene, path) -> np.ndarray:
    """The 4x4 transform the server holds for ``path`` (meshcat sends it column-major)."""
    return np.array(scene[path]["set_transform"]["matrix"], dtype=float).reshape(4, 4).T


# -- geometry helpers ------------------------------------------------------------------


def test_camera_projects_its_target_to_the_image_centre_and_up_to_up():
    cam = ViewCamera(
        target=(0.3, 0.1, 0.05), azimuth=math.radians(-150), elevation=math.radians(40), distance=0.5, fov_deg=40.0
    )
    size = (800, 600)
    uv = cam.project([cam.target, np.add(cam.target, (0, 0, 0.05)), np.add(cam.target, cam.eye_offset() * 2)], size)
    np.testing.assert_allclose(uv[0], (400, 300), atol=1e-9)
    assert uv[1][1] < 300 and abs(uv[1][0] - 400) < 1e-6  # +z goes up the image
    assert np.all(np.isnan(uv[2]))  # behind the eye
    # A point at the edge of the vertical field of view lands on the top row.
    eye = np.asarray(cam.target) + cam.eye_offset()
    forward = -cam.eye_offset() / cam.distance
    right = np.cross(forward, (0, 0, 1.0))
    up = np.cross(right / np.linalg.norm(right), forward)
    edge = eye + cam.distance * (forward + math.tan(math.radians(20)) * up)
    assert cam.project([edge], size)[0][1] == pytest.approx(0.0, abs=1e-6)


def test_camera_rejects_nonsense():
    with pytest.raises(InputError, match="distance"):
        ViewCamera(distance=0.0)
    with pytest.raises(InputError, match="target"):
        ViewCamera(target=(0.0, np.nan, 0.0))
    with pytest.raises(InputError, match="elevation"):
        ViewCamera(elevation=math.pi / 2)


def test_camera_for_a_left_hand_is_the_mirror_image(hand):
    right = ViewCamera.for_hand(hand)
    left = ViewCamera.for_hand(handpin.load_hand(side="left"))
    assert left.azimuth == pytest.approx(-right.azimuth)
    assert left.target == pytest.approx((right.target[0], -right.target[1], right.target[2]))
    assert right.distance == pytest.approx(1.85 * 0.20)


def test_segment_matrix_maps_the_unit_cylinder_onto_the_segment():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        T = segment_matrix(a, b)
        ends = T @ np.array([[0, -0.5, 0, 1], [0, 0.5, 0, 1]]).T
        np.testing.assert_allclose(ends[:3, 0], a, atol=1e-12)
        np.testing.assert_allclose(ends[:3, 1], b, atol=1e-12)
        # The radius directions keep unit length: the cylinder is not squashed.
        np.testing.assert_allclose(np.linalg.norm(T[:3, [0, 2]], axis=0), 1.0)
    assert np.max(np.abs(segment_matrix(a, a)[:3, :3])) < 1e-6  # zero length: hidden


def test_frustum_corners_reproject_to_the_image_corners():
    K = np.array([[600.0, 0, 320], [0, 610.0, 235], [0, 0, 1]])
    seg = frustum_segments(K, (640, 480), depth=0.2)
    assert seg.shape == (16, 3)
    corners = seg[1:8:2]
    uv = (K @ corners.T).T
    np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], [[0, 0], [640, 0], [640, 480], [0, 480]], atol=1e-9)
    np.testing.assert_allclose(corners[:, 2], 0.2)
    with pytest.raises(InputError, match="K must be"):
        frustum_segments(np.eye(2), (640, 480), 0.2)


def test_colours():
    assert rgb_int((1, 0.5, 0)) == 0xFF8000
    assert set(MARKER_RGB) == set(handpin.MARKER_NAMES)


def test_wire_bytes_are_exactly_meshcats():
    """The fast path sends the same msgpack body as meshcat's own set_transform."""
    import umsgpack
    from meshcat.commands import SetTransform
    from meshcat.path import Path as MeshcatPath

    wire = TransformWire("tcp://127.0.0.1:1")  # never sends here; encoding only
    try:
        rng = np.random.default_rng(1)
        for path in ("/meshcat/handpin/hand/visuals/index_pip", "/handpin_stamp", "/a/" + "long" * 20):
            M = rng.normal(size=(4, 4))
            expected = umsgpack.packb(SetTransform(M, MeshcatPath(tuple(path.strip("/").split("/")))).lower())
            assert wire.encode(path, M) == expected
    finally:
        wire.close()


def test_ready_js_needs_a_real_stamp():
    assert "handpin_stamp" in ready_js(3) and ">= 3" in ready_js(3)
    with pytest.raises(InputError, match="start at 1"):
        ready_js(0)


# -- the scene, drawn synchronously into a server ------------------------------------


@pytest.mark.slow
def test_scene_puts_every_joint_node_where_pinocchio_says(hand):
    rng = np.random.default_rng(2)
    q = hand.random_q(rng, 0.7)
    targets = hand.marker_positions(q) + rng.normal(0, 0.01, (6, 3))
    targets[2] = np.nan  # index not seen
    with MeshcatServer() as server:
        vis = connect(server.zmq_url)
        scene = HandScene(hand, vis)
        stamp = scene.draw(q, targets)
        scene.close()
        stored = server_scene(server.zmq_url)
    assert node_matrix(stored, STAMP_PATH)[0, 3] == stamp == 1
    data = hand.model.createData()
    pin.forwardKinematics(hand.model, data, q)
    for name in ("index_dip", "thumb_ip", "wrist_yaw", "elbow_yaw"):
        joint = hand.model.getJointId(name)
        np.testing.assert_allclose(
            node_matrix(stored, f"/meshcat/handpin/hand/visuals/{name}"), data.oMi[joint].homogeneous, atol=1e-12
        )
    # Seen markers: a sphere at the target and a cylinder from the model marker to it; unseen: hidden.
    model_markers = hand.marker_positions(q)
    for i, name in enumerate(hand.marker_names):
        sphere = node_matrix(stored, f"/meshcat/handpin/targets/{name}")
        cylinder = node_matrix(stored, f"/meshcat/handpin/residuals/{name}")
        if i == 2:
            assert np.max(np.abs(sphere[:3, :3])) < 1e-6 and np.max(np.abs(cylinder[:3, :3])) < 1e-6
            continue
        np.testing.assert_allclose(sphere[:3, 3], targets[i], atol=1e-12)
        np.testing.assert_allclose(cylinder[:3, 3], 0.5 * (model_markers[i] + targets[i]), atol=1e-9)
        assert np.linalg.norm(cylinder[:3, 1]) == pytest.approx(np.linalg.norm(targets[i] - model_markers[i]))
    # The scene root puts the camera target at meshcat's origin, where its orbit camera looks.
    np.testing.assert_allclose(node_matrix(stored, "/meshcat/handpin")[:3, 3], -np.asarray(scene.camera.target))
    # The skin's colour comes from the URDF.
    assert "/meshcat/handpin/hand/visuals/index_pip/index_middle_0" in stored


@pytest.mark.slow
def test_scene_skips_nodes_that_did_not_move(hand, monkeypatch):
    with MeshcatServer() as server:
        scene = HandScene(hand, connect(server.zmq_url))
        sent = []
        original = scene._wire.send
        monkeypatch.setattr(scene._wire, "send", lambda path, m: (sent.append(path), original(path, m)))
        q = hand.neutral()
        scene.draw(q)
        first = len(sent)
        sent.clear()
        scene.draw(q)
        assert sent == [STAMP_PATH]  # nothing moved: only the stamp
        q2 = q.copy()
        q2[hand.q_index["index_dip"]] = -0.5
        sent.clear()
        scene.draw(q2)
        assert sent == ["/meshcat/handpin/hand/visuals/index_dip", STAMP_PATH]
        assert first >= len(hand.model.names) - 1  # the first draw placed every joint node
        scene.close()


@pytest.mark.slow
def test_scene_checks_shapes(hand):
    with MeshcatServer() as server:
        scene = HandScene(hand, connect(server.zmq_url))
        with pytest.raises(InputError, match=r"\(6, 3\)"):
            scene.draw(hand.neutral(), np.zeros((5, 3)))
        with pytest.raises(InputError, match="shape"):
            scene.draw(np.zeros(26))
        scene.close()


# -- server lifecycle ---------------------------------------------------------------------


@pytest.mark.slow
def test_server_starts_reports_urls_and_stops(hand):
    server = MeshcatServer()
    try:
        assert server.running and server.pid in server_pids(parent=os.getpid())
        assert re.match(r"^tcp://127\.0\.0\.1:\d+$", server.zmq_url)
        assert probe(server.zmq_url) == server.web_url
        assert re.match(r"^http://127\.0\.0\.1:\d+/static/$", server.web_url)
    finally:
        server.stop()
    server.stop()  # idempotent
    assert not server.running and server.pid not in server_pids()
    assert not server.log_path.exists()


def test_no_server_at_url_is_a_one_line_error():
    import socket

    with socket.socket() as s:  # a port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    started = time.monotonic()
    with pytest.raises(ViewerError, match=f"no meshcat server answers at tcp://127.0.0.1:{port}"):
        probe(f"tcp://127.0.0.1:{port}", timeout=0.5)
    assert time.monotonic() - started < 3.0
    with pytest.raises(InputError, match="looks like tcp://"):
        probe("localhost:6000")


@pytest.mark.slow
def test_server_exits_when_its_parent_is_killed():
    """SIGKILL leaves no chance to clean up; the server notices its parent is gone and exits."""
    code = (
        "import sys, time; sys.path.insert(0, sys.argv[1]);"
        "from handpin.viz.server import MeshcatServer; s = MeshcatServer(); print(s.pid, flush=True);"
        "time.sleep(60)"
    )
    parent = subprocess.Popen([sys.executable, "-c", code, str(REPO)], stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(parent.stdout.readline())
        assert server_pid in server_pids()
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10.0
        while server_pid in server_pids() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server_pid not in server_pids()
    finally:
        parent.kill()
        parent.wait()
        parent.stdout.close()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_viewer_processes_exit_when_the_tracker_is_killed():
    code = (
        "import sys, time; sys.path.insert(0, sys.argv[1]); import handpin;"
        "from handpin.viz.viewer import HandViewer; v = HandViewer(handpin.load_hand()).start();"
        "print(v.server.pid, v._process.pid, flush=True); time.sleep(60)"
    )
    tracker = subprocess.Popen([sys.executable, "-c", code, str(REPO)], stdout=subprocess.PIPE, text=True)
    try:
        server, drawer = (int(v) for v in tracker.stdout.readline().split())
        assert _alive(server) and _alive(drawer)
        tracker.kill()
        tracker.wait()
        deadline = time.monotonic() + 10.0
        while (_alive(server) or _alive(drawer)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(server) and not _alive(drawer)
    finally:
        tracker.kill()
        tracker.wait()
        tracker.stdout.close()


# -- the viewer: a drawing process fed through a latest-value slot -----------------------


@pytest.mark.slow
def test_viewer_draws_the_newest_pose_and_drops_stale_ones(hand):
    rng = np.random.default_rng(3)
    poses = [hand.random_q(rng, 0.5) for _ in range(300)]
    targets = [hand.marker_positions(q) for q in poses]
    with HandViewer(hand, rate_hz=30) as viewer:
        assert viewer.running and viewer.server is not None
        costs = []
        for q, t in zip(poses, targets, strict=True):
            started = time.perf_counter()
            stamp = viewer.submit(q, t)
            costs.append(time.perf_counter() - started)
        assert stamp == len(poses)
        assert np.median(costs) < 100e-6  # microseconds: it only copies into shared memory
        viewer.wait_drawn(stamp)
        stats = viewer.stats()
        stored = server_scene(viewer.zmq_url)
    assert stats.submitted == 300 and stats.dropped > 250  # submitted far faster than 30 Hz
    assert node_matrix(stored, STAMP_PATH)[0, 3] == 300
    data = hand.model.createData()
    pin.forwardKinematics(hand.model, data, poses[-1])
    joint = hand.model.getJointId("middle_pip")
    np.testing.assert_allclose(
        node_matrix(stored, "/meshcat/handpin/hand/visuals/middle_pip"), data.oMi[joint].homogeneous, atol=1e-12
    )
    np.testing.assert_allclose(node_matrix(stored, "/meshcat/handpin/targets/little")[:3, 3], targets[-1][5])


@pytest.mark.slow
def test_viewer_draws_camera_frustums(hand):
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    mMc = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0, 0), np.array([0.35, 0.0, 0.5])).homogeneous  # looking down
    with HandViewer(hand) as viewer:
        viewer.show_camera("left", mMc, K, (640, 480), depth=0.1)
        viewer.show(hand.neutral())  # the camera command is handled before the next draw
        with pytest.raises(InputError, match="K must be"):
            viewer.show_camera("right", mMc, np.eye(4), (640, 480))
        stored = server_scene(viewer.zmq_url)
    node = "/meshcat/handpin/cameras/left"
    np.testing.assert_allclose(node_matrix(stored, node), mMc)
    assert stored[node]["set_object"]["object"]["object"]["type"] == "LineSegments"


@pytest.mark.slow
def test_viewer_rate_limits_its_draws(hand):
    rng = np.random.default_rng(4)
    with HandViewer(hand, rate_hz=10) as viewer:
        started = time.monotonic()
        while time.monotonic() - started < 1.0:
            viewer.submit(hand.random_q(rng, 0.3))
            time.sleep(0.002)
        drawn = viewer.stats().drawn
    assert 3 <= drawn <= 12  # ~10 draws in 1 s (fewer if the machine is busy), whatever the submit rate


@pytest.mark.slow
def test_viewer_close_stops_its_process_and_server_and_is_idempotent(hand):
    viewer = HandViewer(hand).start()
    child, server = viewer._process, viewer.server
    viewer.close()
    viewer.close()
    assert child.poll() is not None and not server.running
    assert viewer.submit(hand.neutral()) == 0  # after close: ignored, not an error
    with pytest.raises(ViewerError, match="closed"):
        viewer.start()


@pytest.mark.slow
def test_viewer_attaches_to_a_running_server_and_leaves_it_running(hand):
    with MeshcatServer() as server:
        with HandViewer(hand, url=server.zmq_url) as viewer:
            assert viewer.server is None and viewer.url == server.web_url
            viewer.show(hand.neutral())
        assert server.running
        vis = connect(server.zmq_url)
        with HandViewer(hand, viewer=vis["/meshcat/elsewhere"]) as viewer:  # a Visualizer passed in
            stamp = viewer.show(hand.neutral())
        assert server.running
        stored = server_scene(server.zmq_url)
        assert node_matrix(stored, STAMP_PATH)[0, 3] == stamp
        assert "/meshcat/elsewhere/handpin/hand/visuals/index_pip" in stored


@pytest.mark.slow
def test_viewer_reports_a_dead_server_without_stopping_the_caller(hand):
    with HandViewer(hand, rate_hz=60, reply_timeout=1.0) as viewer:
        viewer.show(hand.neutral())
        viewer.server._proc.kill()  # the server dies under the viewer
        viewer.server._proc.wait()
        q = hand.neutral().copy()
        deadline = time.monotonic() + 10.0
        with pytest.warns(RuntimeWarning, match="viewer stopped drawing"):
            while viewer.running and time.monotonic() < deadline:
                q[0] = -q[0] - 0.01
                viewer.submit(q)
                time.sleep(0.01)
            assert viewer.submit(q) == 0
        assert "stopped answering" in viewer.error


def test_viewer_checks_its_arguments(hand):
    with pytest.raises(InputError, match="not both"):
        HandViewer(hand, url="tcp://127.0.0.1:6000", viewer=object())
    with pytest.raises(InputError, match="rate_hz"):
        HandViewer(hand, rate_hz=0)
    viewer = HandViewer(hand)
    with pytest.raises(InputError, match=r"\(27,\)"):
        viewer.submit(np.zeros(3))
    with pytest.raises(InputError, match=r"\(6, 3\)"):
        viewer.submit(hand.neutral(), np.zeros((6, 2)))
    with pytest.raises(InputError, match="finite"):
        viewer.submit(np.full(27, np.nan))
    assert viewer.submit(hand.neutral()) == 0  # not started: nothing to do


@pytest.mark.slow  # waits for the probe's timeout
def test_viewer_at_a_url_without_a_server_does_not_start(hand):
    with pytest.raises(ViewerError, match="no meshcat server"):
        HandViewer(hand, url="tcp://127.0.0.1:1").start()


# -- the command line --------------------------------------------------------------------


def _start_cli(*args):
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    line = proc.stdout.readline()
    assert line.startswith("viewer: http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
    deadline = time.monotonic() + 10.0
    while not (servers := server_pids(parent=proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(servers) == 1
    return proc, servers[0]


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, 130)])
def test_cli_stops_its_server_on_sigterm_and_ctrl_c(sig, code):
    proc, server = _start_cli("--animate")
    try:
        time.sleep(0.5)
        proc.send_signal(sig)
        assert proc.wait(20) == code
        assert server not in server_pids()
        assert "Traceback" not in proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()


@pytest.mark.slow
def test_cli_runs_for_the_given_seconds_then_cleans_up():
    proc, server = _start_cli("--seconds", "1")
    try:
        assert proc.wait(30) == 0
        assert server not in server_pids()
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_cli_user_mistakes_are_one_line_errors(capsys):
    from handpin.cli.view_model import main

    assert main(["--viz-url", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "looks like tcp://" in err
    assert main(["--capture", "http://127.0.0.1:7000/static/"]) == 2
    assert "need --screenshot PNG" in capsys.readouterr().err
    assert main(["--screenshot", "out.jpg"]) == 2
    assert "PNG" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--size", "big"])
    assert exc.value.code == 2


@pytest.mark.slow
def test_cli_benchmark_reports_fps_with_and_without_viewer(capsys):
    from handpin.cli.view_model import main

    assert main(["--benchmark", "0.4", "--rounds", "2"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"\d+ fps without viewer, \d+ fps with viewer: slowdown [+-]\d+\.\d %", out), out


def test_viewer_and_browser_errors_are_runtime_failures_importable_where_they_were():
    import handpin.viz.browser
    import handpin.viz.server

    assert handpin.viz.server.ViewerError is ViewerError and handpin.viz.browser.BrowserError is BrowserError
    assert issubclass(ViewerError, HandpinRuntimeError) and issubclass(BrowserError, HandpinRuntimeError)
    assert not issubclass(ViewerError, InputError) and not issubclass(BrowserError, InputError)


def test_missing_chromium_says_how_to_install_it():
    from handpin.viz.browser import screenshot

    with pytest.raises(BrowserError, match="apt-get install -y chromium"):
        screenshot("about:blank", chromium="/nonexistent/chromium")


def test_overhead_measure_finds_a_known_cost():
    """A submit that costs a quarter of a frame must show as a 20 % slowdown (1 / 1.25), on a clock the work moves."""
    from handpin.viz.bench import measure_viewer_overhead

    class Clock:  # [s] advanced only by the work below, so the rates do not depend on the machine's load
        now = 0.0

        def __call__(self):
            return self.now

    clock = Clock()
    q, targets = np.zeros(27), np.zeros((6, 3))

    def step(i):
        clock.now += 0.002
        return q, targets

    def submit(q, t):
        clock.now += 0.0005

    result = measure_viewer_overhead(step, submit, seconds=2.1, rounds=7, settle=0.01, clock=clock)
    assert len(result.fps_with) == len(result.fps_without) == 7
    assert result.slowdown == pytest.approx(0.2, abs=1e-3)
    assert result.median_fps_without == pytest.approx(500, rel=1e-3)  # 2 ms frames
    assert result.median_fps_with == pytest.approx(400, rel=1e-3)
    assert "slowdown +20.0 %" in str(result)
