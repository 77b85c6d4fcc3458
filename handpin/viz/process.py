"""The viewer's drawing process and the shared slot through which it gets the newest pose.

:class:`PoseSlot` is a latest-value slot in a small memory-mapped file, guarded
by ``flock`` (released by the kernel if either side dies). The drawing process
is ``python -m handpin.viz.process FD``, FD one end of a socket pair to the
parent; it exits when the parent's end closes. See docs/viewer.md, "Processes".
"""

from __future__ import annotations

import fcntl
import mmap
import os
import signal
import sys
import time
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.types import FloatArray
    from handpin.viz.drawing import HandScene

# Header fields (float64): newest stamp written, last stamp drawn, number of draws,
# total drawing time [s], failed flag. Then q (nq) and targets (n_markers x 3).
SEQ, DRAWN, DRAWS, DRAW_S, FAILED = range(5)
HEADER = 5
NICE = 10  # scheduling niceness added to the drawing process (the tracker goes first)


class PoseSlot:
    """A shared (header, q, targets) record in the file ``path``.

    Args:
        path: the backing file (created and sized by the writer side).
        nq: number of joints.
        n_markers: rows of targets.
        create: True on the tracker's side.
    """

    def __init__(self, path: str, nq: int, n_markers: int, create: bool):
        self.path, self.nq, self.n_markers = path, nq, n_markers
        size = 8 * (HEADER + nq + 3 * n_markers)
        flags = os.O_RDWR | (os.O_CREAT | os.O_EXCL if create else 0)
        self._fd = os.open(path, flags, 0o600)
        if create:
            os.ftruncate(self._fd, size)
        self._map = mmap.mmap(self._fd, size)
        self.data = np.frombuffer(self._map, dtype=float)
        if create:
            self.data[:] = 0.0
            self.data[HEADER + nq :] = np.nan
        self.header = self.data[:HEADER]
        self._q = self.data[HEADER : HEADER + nq]
        self._targets = self.data[HEADER + nq :]

    def write(self, stamp: int, q: FloatArray, targets: FloatArray | None) -> bool:
        """Store a pose under ``stamp``; False (nothing stored) if the reader holds the lock right now."""
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        try:
            self._q[:] = q
            self._targets[:] = np.nan if targets is None else targets.ravel()
            self.header[SEQ] = stamp
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        return True

    def read(self) -> tuple[int, FloatArray, FloatArray]:
        """(stamp, q copy, (n_markers, 3) targets copy) of the newest pose."""
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        try:
            stamp, q, targets = int(self.header[SEQ]), self._q.copy(), self._targets.copy()
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        return stamp, q, targets.reshape(self.n_markers, 3)

    def close(self) -> None:
        """Unmap and close (the numpy views must not be used afterwards)."""
        del self.data, self.header, self._q, self._targets
        self._map.close()
        os.close(self._fd)


def main(argv: list[str]) -> int:
    """``python -m handpin.viz.process FD``: build the scene, then draw the newest pose until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it stops us
    os.nice(NICE)  # when the CPU is short, the tracker goes first and the view slows down
    conn = Connection(int(argv[0]))
    try:
        spec = conn.recv()
    except EOFError:
        return 1  # the parent went away before sending the set-up: nothing to report to
    slot = None
    try:
        from handpin.model import HandModel
        from handpin.viz.drawing import HandScene
        from handpin.viz.server import connect

        slot = PoseSlot(spec["slot_path"], spec["nq"], spec["n_markers"], create=False)
        hand = HandModel(
            spec["urdf_xml"],
            spec["hand_length"],
            spec["side"],
            marker_offset=spec["marker_offset"],
            shape=spec["shape"],
        )
        vis = connect(spec["zmq_url"], timeout=spec["reply_timeout"])[spec["path"]]
        scene = HandScene(hand, vis, spec["camera"], reply_timeout=spec["reply_timeout"])
        started = time.perf_counter()
        scene.draw(hand.neutral(), stamp=0)
        slot.header[DRAWS], slot.header[DRAW_S] = 1, time.perf_counter() - started
        conn.send(("ready", None))
        try:
            _draw_loop(conn, slot, scene, 1.0 / spec["rate_hz"])
        finally:
            scene.close()
        return 0
    except Exception as exc:  # reported to the parent (HandViewer.error); this process then exits 1
        if slot is not None:
            slot.header[FAILED] = 1
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass  # the parent is gone: nobody left to tell
        return 1


def _draw_loop(conn: Connection, slot: PoseSlot, scene: HandScene, period: float) -> None:
    """Draw whenever a newer pose is in the slot, at most once per ``period`` [s]."""
    drawn = 0
    header = slot.header
    while True:
        started = time.perf_counter()
        while conn.poll():  # also true at end-of-file, when recv raises EOFError: the parent is gone
            try:
                kind, args = conn.recv()
            except EOFError:
                return
            if kind == "stop":
                return
            if kind == "camera":
                scene.show_camera(*args)
        stamp, q, targets = slot.read()
        if stamp != drawn:
            scene.draw(q, None if np.isnan(targets).all() else targets, stamp=stamp)
            drawn = stamp
            header[DRAW_S] += time.perf_counter() - started
            header[DRAWS] += 1
            header[DRAWN] = stamp
        conn.poll(max(0.0, period - (time.perf_counter() - started)))  # sleep, but wake up for a command


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
