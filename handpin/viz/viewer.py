"""Live view of the hand in the browser (meshcat) that never slows the tracker.

:class:`HandViewer` draws from a child process: :meth:`HandViewer.submit` only
copies the pose into a shared-memory slot and never waits, and the child draws
the newest pose at its own rate, skipping any that were overwritten::

    with HandViewer(hand) as viewer:          # starts a meshcat server ...
        print(viewer.url)                     # ... and this is its page
        for frame in frames:
            ...
            viewer.submit(res.q, targets)     # (27,) rad, (6, 3) m model frame, NaN rows = not seen

``close()`` (also ``with``, ``atexit`` and SIGTERM) stops the child and the
server this viewer started. See docs/viewer.md for the processes and their lifecycle.
"""

from __future__ import annotations

import atexit
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from handpin.exceptions import InputError, ViewerError
from handpin.model import MARKER_NAMES
from handpin.viz.camera import ViewCamera
from handpin.viz.drawing import check_camera, ready_js  # noqa: F401 - ready_js: the API for HandViewer.show
from handpin.viz.process import DRAW_S, DRAWN, DRAWS, FAILED, PoseSlot
from handpin.viz.server import REPLY_TIMEOUT_S, MeshcatServer, import_meshcat, probe

if TYPE_CHECKING:
    from types import FrameType

    import meshcat

    from handpin.model import HandModel
    from handpin.types import ArrayLike

DEFAULT_RATE_HZ = 30.0
MAX_RATE_HZ = 120.0
START_TIMEOUT_S = 60.0  # [s] for the child to import pinocchio and meshcat and build the scene


@dataclass(frozen=True)
class ViewerStats:
    """What the viewer did: poses submitted and drawn, and the mean cost of a draw."""

    submitted: int
    drawn: int
    dropped: int  # submitted poses that were overwritten before the child could draw them
    mean_draw_ms: float  # [ms] per draw, in the child


class HandViewer:
    """The hand in a meshcat viewer, drawn by a child process at ``rate_hz``.

    Args:
        hand: the model to show.
        url: ZMQ URL of a running meshcat server (``tcp://127.0.0.1:6000``) to draw into;
            None (and no ``viewer``) starts a server that :meth:`close` stops.
        viewer: a ``meshcat.Visualizer`` to draw into instead (its server and path are used;
            the drawing itself happens in the child, over its own connection).
        rate_hz: maximum draws per second.
        camera: the initial view (default :meth:`ViewCamera.for_hand`).
        handle_sigterm: if SIGTERM still has its default action, make it raise
            ``SystemExit(143)`` (main thread only) so ``finally`` blocks and this
            viewer's cleanup run.
        reply_timeout: [s] without an answer from the meshcat server after which
            the drawing process gives up (see :attr:`error`); tracking goes on.
    """

    def __init__(
        self,
        hand: HandModel,
        url: str | None = None,
        viewer: meshcat.Visualizer | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        camera: ViewCamera | None = None,
        handle_sigterm: bool = True,
        reply_timeout: float = REPLY_TIMEOUT_S,
    ):
        if url is not None and viewer is not None:
            raise InputError(
                "give either url (a meshcat server's tcp://... address) or viewer (a meshcat.Visualizer), not both"
            )
        if not (isinstance(rate_hz, (int, float)) and 0 < rate_hz <= MAX_RATE_HZ):
            raise InputError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}] draws per second, got {rate_hz!r}")
        self.hand = hand
        self.rate_hz = float(rate_hz)
        if not (isinstance(reply_timeout, (int, float)) and reply_timeout > 0):
            raise InputError(f"reply_timeout must be > 0 seconds, got {reply_timeout!r}")
        self.reply_timeout = float(reply_timeout)
        self.camera = camera or ViewCamera.for_hand(hand)
        self._url, self._viewer, self._handle_sigterm = url, viewer, handle_sigterm
        self.server: MeshcatServer | None = None  # set when this viewer started one
        self.zmq_url: str | None = None
        self.web_url: str | None = None
        self._process: subprocess.Popen[bytes] | None = None
        self._slot: PoseSlot | None = None
        self._conn: Connection | None = None
        self._final_stats: ViewerStats | None = None  # the counts when closed (the slot is gone then)
        self._submitted = 0
        self._error: str | None = None
        self._warned = False
        self._closed = False

    # -- lifecycle -----------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """The page to open in a browser (valid after :meth:`start`)."""
        return self.web_url

    def start(self, timeout: float = START_TIMEOUT_S) -> HandViewer:
        """Connect (starting a meshcat server if none was given), start the drawing process, show q = 0."""
        if self._closed:
            raise ViewerError("this viewer was closed; make a new HandViewer")
        if self._process is not None:
            return self
        import_meshcat()
        path = "/meshcat"
        if self._viewer is not None:
            self.zmq_url, self.web_url = self._viewer.window.zmq_url, self._viewer.window.web_url
            path = self._viewer.path.lower()
        elif self._url is not None:
            self.zmq_url, self.web_url = self._url, probe(self._url)
        else:
            self.server = MeshcatServer()
            self.zmq_url, self.web_url = self.server.zmq_url, self.server.web_url
        _LIVE.add(self)
        if self._handle_sigterm:
            _install_sigterm_exit()
        try:
            self._spawn(path, timeout)
        except BaseException:
            self.close()
            raise
        return self

    def _spawn(self, path: str, timeout: float) -> None:
        """Start the drawing process, send it the set-up and wait for its "ready" (or its error)."""
        hand = self.hand
        shm = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
        slot_path = os.path.join(tempfile.mkdtemp(prefix="handpin-viewer-", dir=shm), "pose")
        self._slot = PoseSlot(slot_path, hand.nq, len(MARKER_NAMES), create=True)
        ours, theirs = socket.socketpair()
        self._conn = conn = Connection(ours.detach())
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])  # so `-m handpin.viz.process` works from anywhere
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        fd = theirs.fileno()
        try:
            self._process = process = subprocess.Popen(
                [sys.executable, "-m", "handpin.viz.process", str(fd)],
                pass_fds=(fd,),
                stdin=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )  # Ctrl-C goes to us; we stop it
        finally:
            theirs.close()
        try:
            conn.send(
                {
                    "urdf_xml": hand.urdf_xml,
                    "hand_length": hand.hand_length,
                    "side": hand.side,
                    "marker_offset": hand.marker_offset,
                    "shape": hand.shape,
                    "nq": hand.nq,
                    "n_markers": len(MARKER_NAMES),
                    "zmq_url": self.zmq_url,
                    "path": path,
                    "camera": self.camera,
                    "rate_hz": self.rate_hz,
                    "reply_timeout": self.reply_timeout,
                    "slot_path": slot_path,
                }
            )
            deadline = time.monotonic() + timeout
            while not conn.poll(0.05):
                if process.poll() is not None:
                    raise ViewerError(f"the viewer process exited with code {process.returncode} while starting")
                if time.monotonic() > deadline:
                    raise ViewerError(f"the viewer process did not start within {timeout:.0f} s")
            kind, message = conn.recv()
        finally:
            os.unlink(slot_path)  # both sides have it mapped; nothing is left on disk whatever happens next
            os.rmdir(os.path.dirname(slot_path))
        if kind != "ready":
            self._error = message
            raise ViewerError(f"the viewer could not start: {message}")

    @property
    def running(self) -> bool:
        """True while the drawing process is alive and has not failed."""
        process, slot = self._process, self._slot
        return (
            process is not None
            and slot is not None
            and not self._closed
            and slot.header[FAILED] == 0
            and process.poll() is None
        )

    @property
    def error(self) -> str | None:
        """Why the drawing process stopped, if it failed; None while all is well."""
        self._collect_error()
        return self._error

    def _collect_error(self) -> None:
        """Read the child's failure message, if it sent one, or note that it died without one."""
        conn = self._conn
        if self._error is None and self._process is not None and conn is not None:
            while self._error is None and not conn.closed and conn.poll():
                try:
                    kind, message = conn.recv()
                except EOFError:  # the child closed its end: it has exited or is exiting
                    break
                if kind == "error":
                    self._error = message
            if self._error is None and not self._closed and self._process.poll() is not None:
                self._error = f"the viewer process exited with code {self._process.returncode}"

    def close(self, timeout: float = 5.0) -> None:
        """Stop the drawing process and the meshcat server this viewer started. Idempotent."""
        if self._closed:
            return
        self._closed = True
        _LIVE.discard(self)
        try:
            if self._process is not None and self._conn is not None:
                self._collect_error()  # before the connection goes
                try:
                    self._conn.send(("stop", None))
                except OSError:
                    pass  # the child is gone already; wait() below reaps it
                try:
                    self._process.wait(timeout)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()
            if self._conn is not None:
                self._conn.close()
            if self._slot is not None:
                self._final_stats = self.stats()
                self._slot.close()
        finally:
            if self.server is not None:
                self.server.stop()

    def __enter__(self) -> HandViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "running" if self.running else "not started"
        return f"HandViewer(url={self.web_url!r}, rate_hz={self.rate_hz:g}, {state})"

    # -- per frame -------------------------------------------------------------------

    def submit(self, q: ArrayLike, targets: ArrayLike | None = None) -> int:
        """Hand the newest pose to the viewer; returns its stamp, or 0 if the viewer is not running.

        Never blocks on drawing: the pose replaces any not yet drawn. ``q`` is
        (27,) [rad]; ``targets`` the measured markers, (6, 3) [m, model frame]
        in ``MARKER_NAMES`` order with NaN rows for unseen ones, or None.
        """
        q_arr = np.asarray(q, dtype=float)
        if q_arr.shape != (self.hand.nq,) or not np.isfinite(q_arr).all():
            raise InputError(f"q must be ({self.hand.nq},) finite joint angles [rad], got shape {q_arr.shape}")
        markers = None
        if targets is not None:
            markers = np.asarray(targets, dtype=float)
            if markers.shape != (len(MARKER_NAMES), 3):
                raise InputError(
                    f"targets must be ({len(MARKER_NAMES)}, 3) metres in the order {MARKER_NAMES}, "
                    f"got shape {markers.shape}"
                )
        slot = self._slot
        if self._process is None or slot is None or self._closed:
            return 0
        if slot.header[FAILED]:
            self._warn_failed()
            return 0
        self._submitted += 1
        for _ in range(3):  # the drawer holds the slot only for a short copy; never wait longer than that
            if slot.write(self._submitted, q_arr, markers):
                return self._submitted
        return 0  # dropped, like any pose the drawer does not get to

    def show(self, q: ArrayLike, targets: ArrayLike | None = None, timeout: float = 10.0) -> int:
        """Submit a pose and wait until it has been sent to the browser(s); returns its stamp."""
        stamp = self.submit(q, targets)
        if stamp == 0:
            raise ViewerError(f"the viewer is not running: {self.error or 'call start() first'}")
        self.wait_drawn(stamp, timeout)
        return stamp

    def wait_drawn(self, stamp: int, timeout: float = 10.0) -> None:
        """Block until draw ``stamp`` (or a later one) has gone to the meshcat server."""
        slot = self._slot
        if slot is None or self._closed:
            raise ViewerError(f"the viewer is not running: {'it was closed' if self._closed else 'call start() first'}")
        deadline = time.monotonic() + timeout
        while slot.header[DRAWN] < stamp:
            if not self.running:
                raise ViewerError(f"the viewer stopped before drawing pose {stamp}: {self.error}")
            if time.monotonic() > deadline:
                raise ViewerError(f"pose {stamp} was not drawn within {timeout:.0f} s")
            time.sleep(0.005)

    def show_camera(
        self, name: str, mMc: ArrayLike, K: ArrayLike, image_size: tuple[int, int], depth: float = 0.12
    ) -> None:
        """Draw a camera frustum; arguments as in :func:`handpin.viz.drawing.check_camera` (checked here)."""
        conn = self._conn
        if conn is None or not self.running:
            raise ViewerError(f"the viewer is not running: {self.error or 'call start() first'}")
        mMc, _ = check_camera(name, mMc, K, image_size, depth)
        conn.send(("camera", (name, mMc, np.asarray(K, dtype=float), tuple(image_size), float(depth))))

    def stats(self) -> ViewerStats:
        """Counts so far (cheap; reads shared memory); after :meth:`close`, the counts at closing."""
        if self._final_stats is not None:
            return self._final_stats
        slot = self._slot
        if self._process is None or slot is None:
            return ViewerStats(0, 0, 0, float("nan"))
        draws, draw_s = int(slot.header[DRAWS]), float(slot.header[DRAW_S])
        drawn = max(draws - 1, 0)  # the first draw is q = 0 at start, not a submitted pose
        return ViewerStats(
            self._submitted, drawn, max(self._submitted - drawn, 0), 1e3 * draw_s / draws if draws else float("nan")
        )

    def _warn_failed(self) -> None:
        """Warn once that drawing stopped (the tracker goes on)."""
        if not self._warned:
            self._warned = True
            warnings.warn(f"the viewer stopped drawing: {self.error}; tracking goes on", RuntimeWarning, stacklevel=3)


# -- process-wide cleanup ------------------------------------------------------------------

_LIVE: weakref.WeakSet[HandViewer] = weakref.WeakSet()


def _close_all() -> None:
    """Close every viewer still open (atexit, and the SIGTERM path through SystemExit)."""
    for viewer in list(_LIVE):
        viewer.close()


atexit.register(_close_all)


def _sigterm_exit(signum: int, frame: FrameType | None) -> NoReturn:
    """SIGTERM handler: exit with 128 + signal number, through ``finally`` blocks and ``atexit``."""
    raise SystemExit(128 + signum)


def _install_sigterm_exit() -> None:
    """Turn SIGTERM into SystemExit (so cleanup runs) unless someone already handles it."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm_exit)
