"""The meshcat server process and client connections, with a lifecycle that leaves nothing running.

:class:`MeshcatServer` runs ``python -m handpin.viz.server`` (meshcat's own
server, which also exits when the process that started it is gone);
:func:`connect` checks that a server answers before making a client. meshcat
is imported lazily (:func:`import_meshcat`). See docs/viewer.md, "Processes".
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from handpin.exceptions import InputError, ViewerError  # ViewerError: also importable from here, as before

if TYPE_CHECKING:
    import meshcat

START_TIMEOUT_S = 20.0  # [s] for the server to report its URLs (it imports tornado and zmq)
PROBE_TIMEOUT_S = 3.0  # [s] for an existing server to answer on its ZMQ URL
SERVER_NICE = 10  # scheduling niceness added to a server we start
REPLY_TIMEOUT_S = 10.0  # [s] for any later reply; past it the server is considered dead
_ZMQ_URL = re.compile(r"^zmq_url=(\S+)$", re.M)
_WEB_URL = re.compile(r"^web_url=(\S+)$", re.M)


def import_meshcat() -> ModuleType:
    """The ``meshcat`` module, or a ViewerError that says how to install it."""
    try:
        import meshcat
        import meshcat.geometry  # noqa: F401 - used by the scene
    except ImportError as exc:
        raise ViewerError(
            f"the viewer needs the meshcat package ({exc}); install it with "
            "`pip install 'meshcat>=0.3.2'`, or run without the viewer (--no-viz)"
        ) from None
    return meshcat


class MeshcatServer:
    """A meshcat server started by this process; :meth:`stop` ends it (idempotent).

    Attributes:
        zmq_url: where clients send commands (``tcp://127.0.0.1:6000`` or the next free port).
        web_url: the page to open in a browser (``http://127.0.0.1:7000/static/`` or the next free port).
        pid: the server's process id.
    """

    def __init__(self, timeout: float = START_TIMEOUT_S):
        import_meshcat()  # fail here, with the install hint, rather than in the child
        self._log = tempfile.NamedTemporaryFile(prefix="handpin-meshcat-", suffix=".log", delete=False)
        self.log_path = Path(self._log.name)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # The package root on the child's path, so `-m handpin.viz.server` works from any directory.
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "handpin.viz.server"],
            stdin=subprocess.PIPE,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )  # Ctrl-C in a terminal goes to us, and we stop it cleanly
        self.pid = self._proc.pid
        try:
            self.zmq_url, self.web_url = self._wait_for_urls(timeout)
        except BaseException:
            self.stop()
            raise

    def _wait_for_urls(self, timeout: float) -> tuple[str, str]:
        deadline = time.monotonic() + timeout
        while True:
            text = self.log_path.read_text(errors="replace")
            zmq_url, web_url = _ZMQ_URL.search(text), _WEB_URL.search(text)
            if zmq_url and web_url:
                return zmq_url.group(1), web_url.group(1)
            if self._proc.poll() is not None:
                tail = " | ".join(text.strip().splitlines()[-3:]) or "no output"
                raise ViewerError(
                    f"the meshcat server exited with code {self._proc.returncode} before reporting its URL: {tail}"
                )
            if time.monotonic() > deadline:
                raise ViewerError(
                    f"the meshcat server did not report its URL within {timeout:.0f} s (log: {self.log_path})"
                )
            time.sleep(0.02)

    @property
    def running(self) -> bool:
        """True while the server process is alive."""
        return self._proc.poll() is None

    def stop(self, timeout: float = 3.0) -> None:
        """Terminate the server (SIGTERM, then SIGKILL after ``timeout`` s) and remove its log."""
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._proc.stdin is not None and not self._proc.stdin.closed:
            self._proc.stdin.close()
        if not self._log.closed:
            self._log.close()
            self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def __repr__(self) -> str:
        return f"MeshcatServer(pid={self.pid}, web_url={self.web_url!r}, running={self.running})"


def probe(zmq_url: str, timeout: float = PROBE_TIMEOUT_S) -> str:
    """The web URL that the meshcat server at ``zmq_url`` reports.

    Raises:
        InputError: ``zmq_url`` is not a ZMQ URL.
        ViewerError: no server answers there within ``timeout`` [s].
    """
    import zmq

    if not isinstance(zmq_url, str) or not re.match(r"^(tcp|ipc)://\S+$", zmq_url):
        raise InputError(f"a meshcat server URL looks like tcp://127.0.0.1:6000, got {zmq_url!r}")
    socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.REQ)
    socket.setsockopt(zmq.LINGER, 0)
    try:
        socket.connect(zmq_url)
        socket.send(b"url")
        if not socket.poll(int(timeout * 1000)):
            raise ViewerError(
                f"no meshcat server answers at {zmq_url} within {timeout:.0f} s; start one with "
                "`meshcat-server` and pass the zmq_url it prints, or leave the URL out to start one"
            )
        return socket.recv().decode()
    finally:
        socket.close()


def connect(zmq_url: str, timeout: float = REPLY_TIMEOUT_S) -> meshcat.Visualizer:
    """A ``meshcat.Visualizer`` talking to the server at ``zmq_url`` (checked with :func:`probe` first).

    Replies slower than ``timeout`` s raise ``zmq.Again`` instead of blocking
    forever, so a server that dies mid-run stops the viewer with an error.
    """
    meshcat = import_meshcat()
    import zmq

    probe(zmq_url)
    with contextlib.redirect_stdout(io.StringIO()):  # it prints the URL; the caller decides what to print
        vis = meshcat.Visualizer(zmq_url=zmq_url)
    vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
    vis.window.zmq_socket.setsockopt(zmq.LINGER, 0)
    return vis


_SERVER_COMMANDS = ("meshcat.servers.zmqserver", "handpin.viz.server", "meshcat-server")


def server_pids(parent: int | None = None) -> list[int]:
    """Process ids of the meshcat servers running on this machine (ours or ``meshcat-server``).

    ``parent``: only the servers that this process id started. Reads ``/proc``
    (Linux), else uses psutil if it is installed.
    """
    found: list[int] = []
    if os.path.isdir("/proc"):
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                    argv = f.read().decode(errors="replace").split("\0")
                with open(f"/proc/{entry.name}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (FileNotFoundError, ProcessLookupError, PermissionError):
                continue  # the process ended while we looked, or is not ours to read
            if any(cmd in arg for arg in argv[:4] for cmd in _SERVER_COMMANDS) and parent in (None, ppid):
                found.append(int(entry.name))
        return sorted(found)
    try:
        psutil = importlib.import_module("psutil")  # optional, and without type stubs
    except ImportError:
        raise ViewerError("listing meshcat servers needs /proc (Linux) or the psutil package") from None
    for proc in psutil.process_iter(["pid", "ppid", "cmdline"]):
        argv = proc.info["cmdline"] or []
        if any(cmd in arg for arg in argv[:4] for cmd in _SERVER_COMMANDS) and parent in (None, proc.info["ppid"]):
            found.append(proc.info["pid"])
    return sorted(found)


def _exit_when_stdin_closes() -> None:
    """Block until stdin is at end-of-file (our parent is gone), then end this process at once."""
    while sys.stdin.buffer.read(4096):
        pass
    os._exit(0)


def _serve(argv: list[str]) -> None:
    """``python -m handpin.viz.server [meshcat-server args]``: meshcat's server, tied to its parent."""
    threading.Thread(target=_exit_when_stdin_closes, name="parent-watch", daemon=True).start()
    os.nice(SERVER_NICE)  # the tracker first: under load the view slows down, not the tracking
    from meshcat.servers import zmqserver

    sys.argv = ["meshcat-server", *argv]
    zmqserver.main()


if __name__ == "__main__":
    _serve(sys.argv[1:])
