"""meshcat ``set_transform`` commands for a whole draw, pipelined on one ZMQ socket."""

from __future__ import annotations

import numpy as np

from handpin.exceptions import ViewerError
from handpin.types import FloatArray
from handpin.viz.server import REPLY_TIMEOUT_S


class TransformWire:
    """Batches of meshcat ``set_transform`` commands, pipelined on a ZMQ DEALER socket.

    meshcat's client sends one command per REQ/REP round trip and packs it in
    pure Python. This sends the same bytes (checked in the tests) for a whole
    draw before reading the server's replies, and encodes the per-path part of
    each message once (docs/viewer.md, "The wire").
    """

    def __init__(self, zmq_url: str, timeout: float = REPLY_TIMEOUT_S):
        import umsgpack  # a dependency of meshcat
        import zmq

        self._umsgpack, self._zmq = umsgpack, zmq
        self._timeout_ms = int(1000 * timeout)
        self._socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(zmq_url)
        self._url = zmq_url
        self._prefix: dict[str, tuple[bytes, bytes]] = {}
        self._floats = np.zeros(16, dtype=[("tag", "u1"), ("value", ">f8")])  # msgpack float64: 0xcb + 8 bytes
        self._floats["tag"] = 0xCB
        self._pending = 0

    def encode(self, path: str, matrix: FloatArray) -> bytes:
        """The msgpack body of a set_transform of ``matrix`` (4x4) at the absolute ``path``."""
        if path not in self._prefix:
            pack = self._umsgpack.packb
            self._prefix[path] = (
                path.encode(),
                b"\x83"
                + pack("type")
                + pack("set_transform")
                + pack("path")
                + pack(path)
                + pack("matrix")
                + b"\xdc\x00\x10",
            )
        self._floats["value"] = np.asarray(matrix, dtype=float).T.ravel()  # column-major, as meshcat sends it
        return self._prefix[path][1] + self._floats.tobytes()

    def send(self, path: str, matrix: FloatArray) -> None:
        """Queue one set_transform; :meth:`flush` waits for the server to acknowledge all of them."""
        body = self.encode(path, matrix)
        self._socket.send_multipart([b"", b"set_transform", self._prefix[path][0], body])
        self._pending += 1

    def flush(self) -> None:
        """Wait for the replies to every queued command; a ViewerError if the server stops answering."""
        while self._pending:
            if not self._socket.poll(self._timeout_ms):
                raise ViewerError(
                    f"the meshcat server at {self._url} stopped answering "
                    f"({self._pending} commands unacknowledged after {self._timeout_ms / 1000:.0f} s)"
                )
            reply = self._socket.recv_multipart()
            self._pending -= 1
            if reply[-1] != b"ok":
                raise ViewerError(f"the meshcat server at {self._url} refused a command: {reply[-1][:200]!r}")

    def close(self) -> None:
        """Close the socket (pending commands are dropped)."""
        self._socket.close()
