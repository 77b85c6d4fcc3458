"""Screenshots of a web page in headless Chromium, for the viewer's tests and the README pictures.

:func:`screenshot` (and :class:`Page`, to keep a page open) starts a private
Chromium, drives it over the DevTools protocol on a pipe, waits until a
JavaScript condition holds on the page and returns the rendered pixels; the
browser's whole process group is killed afterwards. Only the standard library
and OpenCV are needed. See docs/viewer.md, "Screenshots".
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import re
import select
import shutil
import signal
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from handpin.exceptions import BrowserError, InputError  # BrowserError: also importable from here, as before
from handpin.types import Image, PathLike

T = TypeVar("T")

CHROMIUM_ENV = "HANDPIN_CHROMIUM"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
INSTALL_HINT = (
    "install it with `sudo apt-get install -y chromium` (Debian/Ubuntu), "
    f"or set {CHROMIUM_ENV} to the path of a Chromium or Chrome binary"
)

# After the condition holds, wait for this many animation frames so the page has painted.
_FRAMES_AFTER_READY = 3
_POLL_S = 0.05  # [s] between evaluations of the ready condition
# Chromium's stderr lines that say nothing about a failure here (no D-Bus in a container, software GL).
_LOG_NOISE = re.compile(r"dbus|GL Driver Message|GPU stall|Fontconfig|ALSA")


def find_chromium(explicit: str | None = None) -> str | None:
    """The path of a Chromium binary: ``explicit``, else ``$HANDPIN_CHROMIUM``, else one on PATH; None if none."""
    for candidate in (explicit, os.environ.get(CHROMIUM_ENV)):
        if candidate:
            return shutil.which(candidate)
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def chromium_args(user_data_dir: PathLike, size: tuple[int, int]) -> list[str]:
    """Command-line flags for a quiet, offline, headless Chromium with software WebGL.

    ``--no-sandbox`` is always given: the browser only loads pages served from
    this machine, and the sandbox cannot start as root or in containers without
    user namespaces (typical CI machines).
    """
    width, height = size
    return [
        "--headless",
        "--no-sandbox",
        "--enable-unsafe-swiftshader",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-sync",
        "--disable-quic",
        "--disable-extensions",
        "--mute-audio",
        "--hide-scrollbars",
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
        f"--user-data-dir={os.fspath(user_data_dir)}",
        f"--window-size={width},{height}",
        "--remote-debugging-pipe",
        "about:blank",
    ]


class _DevToolsPipe:
    """A minimal synchronous DevTools-protocol client over the two pipe fds."""

    def __init__(self, read_fd: int, write_fd: int):
        self._read_fd, self._write_fd = read_fd, write_fd
        self._buffer = b""
        self._next_id = 0
        self.exceptions: list[str] = []  # uncaught JavaScript exceptions seen on the page

    def call(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        session: str | None = None,
        deadline: float | None = None,
    ) -> dict[str, Any]:
        """Send one command and return its ``result``; a protocol error raises BrowserError."""
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        data = json.dumps(message).encode() + b"\0"
        while data:
            data = data[os.write(self._write_fd, data) :]
        while True:
            reply = self._receive(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"Chromium refused {method}: {reply['error'].get('message', reply['error'])}")
                return reply.get("result", {})
            if reply.get("method") == "Runtime.exceptionThrown":
                details = reply["params"]["exceptionDetails"]
                self.exceptions.append(details.get("exception", {}).get("description", details.get("text", "?")))

    def _receive(self, deadline: float | None) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self._read_fd], [], [], remaining)
            if not ready:
                raise TimeoutError
            chunk = os.read(self._read_fd, 1 << 20)
            if not chunk:
                raise BrowserError("Chromium closed its DevTools pipe (it exited)")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        reply: dict[str, Any] = json.loads(message)
        return reply


def _above_4(fd: int) -> int:
    """The same pipe end at an fd number >= 5 (close-on-exec), so moving others onto 3 and 4 cannot clobber it."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 5)
    os.close(fd)
    return high


class _Chromium:
    """A headless Chromium process in its own session, with the DevTools pipe attached."""

    def __init__(self, binary: str, size: tuple[int, int]):
        self._tmp = tempfile.TemporaryDirectory(prefix="handpin-chromium-")
        self.log_path = Path(self._tmp.name) / "chromium.log"
        to_browser_r, to_browser_w = (_above_4(fd) for fd in os.pipe())
        from_browser_r, from_browser_w = (_above_4(fd) for fd in os.pipe())
        log_fd = os.open(self.log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        devnull = os.open(os.devnull, os.O_RDONLY)
        argv = [binary, *chromium_args(Path(self._tmp.name) / "profile", size)]
        try:
            # posix_spawn puts the pipe ends at fds 3 and 4 of the child without a preexec_fn
            # (which is unsafe in a process with threads, like one running a viewer).
            self.pid = os.posix_spawn(
                binary,
                argv,
                os.environ,
                setsid=True,
                file_actions=[
                    (os.POSIX_SPAWN_DUP2, devnull, 0),
                    (os.POSIX_SPAWN_DUP2, log_fd, 1),
                    (os.POSIX_SPAWN_DUP2, log_fd, 2),
                    (os.POSIX_SPAWN_DUP2, to_browser_r, 3),
                    (os.POSIX_SPAWN_DUP2, from_browser_w, 4),
                ],
            )
        except OSError as exc:
            for fd in (to_browser_r, to_browser_w, from_browser_r, from_browser_w):
                os.close(fd)
            self._tmp.cleanup()
            raise BrowserError(f"cannot start {binary}: {exc}") from None
        finally:
            os.close(log_fd)
            os.close(devnull)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._fds = (from_browser_r, to_browser_w)
        self.devtools = _DevToolsPipe(from_browser_r, to_browser_w)

    def log_tail(self, lines: int = 3) -> str:
        """The last lines Chromium wrote to stderr, without its usual noise (for error messages)."""
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except FileNotFoundError:
            return ""
        return " | ".join([line for line in text if not _LOG_NOISE.search(line)][-lines:])

    def close(self, grace_s: float = 3.0) -> None:
        """Ask the browser to quit, then kill whatever is left of its process group."""
        try:
            self.devtools.call("Browser.close", deadline=time.monotonic() + grace_s)
        except (BrowserError, TimeoutError, OSError):
            pass  # it may already be gone or stuck: the kill below handles both
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and os.waitpid(self.pid, os.WNOHANG) == (0, 0):
            time.sleep(0.02)
        try:
            os.killpg(self.pid, signal.SIGKILL)  # the zygote, GPU and renderer children too
        except ProcessLookupError:
            pass  # the whole group has exited already
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass  # reaped by the WNOHANG loop above
        for fd in self._fds:
            os.close(fd)
        self._tmp.cleanup()


class Page:
    """One page in a private headless Chromium, kept open (e.g. to watch a live viewer).

    Use as a context manager, or call :meth:`close`; the browser's whole
    process group is killed on close.

    Args:
        url: the page to load.
        size: viewport (width, height) [px].
        timeout: [s] for the browser to start and the page to begin loading.
        chromium: the browser binary (default: :func:`find_chromium`).
    """

    def __init__(
        self, url: str, size: tuple[int, int] = (1024, 768), timeout: float = 30.0, chromium: str | None = None
    ):
        width, height = (int(v) for v in size)
        if width <= 0 or height <= 0:
            raise InputError(f"size must be positive (width, height) in pixels, got {size!r}")
        binary = find_chromium(chromium)
        if binary is None:
            raise BrowserError(f"no Chromium found ({chromium or ', '.join(CHROMIUM_NAMES)}); {INSTALL_HINT}")
        self.url, self.size = url, (width, height)
        self._browser = _Chromium(binary, self.size)
        self._closed = False
        self._cdp = self._browser.devtools
        self._session: str | None = None
        try:
            deadline = time.monotonic() + timeout
            self._guard(self._open, deadline)
        except BaseException:
            self.close()
            raise

    def _open(self, deadline: float) -> None:
        target = self._cdp.call("Target.createTarget", {"url": "about:blank"}, deadline=deadline)["targetId"]
        self._session = self._cdp.call(
            "Target.attachToTarget", {"targetId": target, "flatten": True}, deadline=deadline
        )["sessionId"]
        self._call("Runtime.enable", deadline=deadline)
        self._call(
            "Emulation.setDeviceMetricsOverride",
            {"width": self.size[0], "height": self.size[1], "deviceScaleFactor": 1, "mobile": False},
            deadline=deadline,
        )
        nav = self._call("Page.navigate", {"url": self.url}, deadline=deadline)
        if nav.get("errorText"):
            raise BrowserError(f"cannot load {self.url}: {nav['errorText']}")

    def _call(self, method: str, params: dict[str, Any] | None = None, deadline: float | None = None) -> dict[str, Any]:
        return self._cdp.call(method, params, session=self._session, deadline=deadline)

    def _guard(self, action: Callable[..., T], deadline: float, what: str = "", *args: Any) -> T:
        """Run ``action(deadline, *args)``, turning a timeout or failure into a BrowserError with context."""
        try:
            return action(deadline, *args)
        except TimeoutError:
            errors = "; ".join(self._cdp.exceptions[-3:]) or "none"
            raise BrowserError(
                f"{self.url} timed out{what}; page errors: {errors}; "
                f"chromium: {self._browser.log_tail() or 'no output'}"
            ) from None
        except BrowserError as exc:
            raise BrowserError(f"{exc}; chromium: {self._browser.log_tail() or 'no output'}") from None

    def evaluate(self, expression: str, timeout: float = 10.0, await_promise: bool = False) -> Any:
        """The value of a JavaScript expression on the page (JSON-like values only)."""
        return self._guard(
            self._evaluate, time.monotonic() + timeout, f" evaluating {expression!r}", expression, await_promise
        )

    def _evaluate(self, deadline: float, expression: str, await_promise: bool = False) -> Any:
        result = self._call(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": await_promise},
            deadline=deadline,
        )
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            raise BrowserError(
                f"JavaScript error in {expression!r}: "
                f"{details.get('exception', {}).get('description', details.get('text'))}"
            )
        return result["result"].get("value")

    def wait_for(self, condition_js: str, timeout: float = 30.0) -> None:
        """Poll a JavaScript condition every 50 ms until it is true, then let the page paint."""
        self._guard(self._wait_for, time.monotonic() + timeout, f" waiting for {condition_js}", condition_js)

    def _wait_for(self, deadline: float, condition_js: str) -> None:
        while not self._evaluate(deadline, f"Boolean({condition_js})"):
            if time.monotonic() > deadline:
                raise TimeoutError
            time.sleep(_POLL_S)
        frames = " ".join(["await new Promise(r => requestAnimationFrame(r));"] * _FRAMES_AFTER_READY)
        self._evaluate(deadline, f"(async () => {{ {frames} return true; }})()", await_promise=True)

    def capture(self, timeout: float = 10.0) -> Image:
        """The viewport as an (height, width, 3) uint8 RGB image."""
        png = self._guard(
            lambda deadline: self._call("Page.captureScreenshot", {"format": "png"}, deadline=deadline)["data"],
            time.monotonic() + timeout,
        )
        return decode_png(base64.b64decode(png))

    def close(self) -> None:
        """Quit the browser and kill its process group (idempotent)."""
        if not self._closed:
            self._closed = True
            self._browser.close()

    def __enter__(self) -> Page:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def screenshot(
    url: str,
    size: tuple[int, int] = (1024, 768),
    ready_js: str = "document.readyState === 'complete'",
    prepare_js: str | None = None,
    timeout: float = 30.0,
    chromium: str | None = None,
) -> Image:
    """Load ``url`` in a fresh headless Chromium, wait for ``ready_js``, and return the rendered page.

    Args:
        url: the page (http://127.0.0.1:... for the viewer).
        size: viewport (width, height) [px].
        ready_js: a JavaScript expression polled every 50 ms until it is true.
        prepare_js: a JavaScript statement run once the page is ready (e.g. hide a panel).
        timeout: [s] for each of: starting, becoming ready.
        chromium: the browser binary (default: :func:`find_chromium`).

    Returns:
        (height, width, 3) uint8 RGB image.

    Raises:
        InputError: ``size`` is not positive.
        BrowserError: no Chromium (with how to install it), it did not start,
            or ``ready_js`` was still false after ``timeout`` (with the page's errors).
    """
    with Page(url, size, timeout, chromium) as page:
        page.wait_for(ready_js, timeout)
        if prepare_js:
            page.evaluate(prepare_js)
            page.wait_for("true")
        return page.capture()


def decode_png(data: bytes) -> Image:
    """PNG bytes -> (H, W, 3) uint8 RGB."""
    import cv2

    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise BrowserError("Chromium returned a screenshot that is not a PNG image")
    return np.ascontiguousarray(image[:, :, ::-1])


def save_png(path: PathLike, rgb: Image) -> Path:
    """Write an (H, W, 3) uint8 RGB image as PNG; creates the parent directory.

    Raises:
        InputError: the file cannot be written there.
    """
    import cv2

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[:, :, ::-1])):
        raise InputError(f"cannot write {path}")
    return path
