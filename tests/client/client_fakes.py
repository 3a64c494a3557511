"""Test helpers: synthetic Morduc replies and a scripted raw-socket Morduc server."""

from __future__ import annotations

import contextlib
import socket
import socketserver
import threading
from collections.abc import Callable
from types import TracebackType

import cv2
import numpy as np

from protocol.headers import LaserData, Odometry
from protocol.reply import build_morduc_reply
from protocol.resources import parse_resource

EYE_W, EYE_H = 160, 120


def stereo_jpeg(seed: int = 0) -> bytes:
    """A synthetic stereo pair (two 160x120 eyes) with boxes on a dark floor."""
    rng = np.random.default_rng(seed)
    eyes = []
    for _ in range(2):
        eye = np.full((EYE_H, EYE_W, 3), 30, dtype=np.uint8)
        for _ in range(4):
            x, y = int(rng.integers(0, EYE_W - 30)), int(rng.integers(20, EYE_H - 30))
            cv2.rectangle(eye, (x, y), (x + 25, y + 20), (180, 180, 180), -1)
        eyes.append(eye)
    ok, data = cv2.imencode(".jpg", np.hstack(eyes))
    assert ok
    return data.tobytes()


def laser(seed: int = 0) -> LaserData:
    rng = np.random.default_rng(seed)
    samples = [int(v) for v in rng.integers(300, 3000, 181)]
    samples[5] = 8191
    return LaserData(tuple(samples))


def odometry(index: int) -> Odometry:
    return Odometry(1000 + 100 * index, 10.0 * index, 0.0, 0.0, 0, 300)


def morduc_reply(path: str, index: int = 0) -> bytes:
    """A well-formed reply to ``path`` as a Morduc server sends it."""
    resource = parse_resource(path)
    return build_morduc_reply(resource, stereo_jpeg(index), odometry(index), laser(index))


def legacy_reply(index: int = 0) -> bytes:
    """A reply the way the thesis prints it: 5-field Server, no spaces, Content-Lenght."""
    body = stereo_jpeg(index)
    samples = "/".join(map(str, laser(index).samples))
    head = (
        "HTTP/1.1 200 OK\r\n"
        f"Server:Morduc/{1000 + index}\\0\\0\\0\\300\r\n"
        f"Data:Laser/{samples}/\r\n"
        "Content-Type: image/jpeg\r\n"
        f"Content-Lenght: {len(body)}\r\n\r\n"
    )
    return head.encode("latin-1") + body


DROP = "drop"
"""Script action: close the connection without replying."""

Action = bytes | str | Callable[[str, int], bytes]


class ScriptedServer:
    """A raw-socket HTTP server: each request gets the next scripted action.

    An action is reply bytes, :data:`DROP`, or a callable ``(path, index) -> bytes``; when the
    script runs out, ``default`` answers. Requests are recorded raw, byte for byte.
    ``/camera.json`` is answered apart, neither scripted nor recorded: with ``camera_json``
    (a camera model's text) when given, else 404; ``camera_requests`` counts them.
    """

    def __init__(
        self, script: list[Action], default: Action | None = None, camera_json: str | None = None
    ) -> None:
        self.camera_json = camera_json
        self.camera_requests = 0
        self.script = list(script)
        self.default: Action = default if default is not None else morduc_reply
        self.requests: list[bytes] = []
        self.sent: list[bytes] = []
        self.connections = 0
        self._lock = threading.Lock()
        outer = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                # a socket error (a client that gave up and reset, the server closing at the
                # test's end) ends the connection, as it would a real server's, rather than
                # printing socketserver's traceback into the test's stderr
                with contextlib.suppress(OSError):
                    outer._handle(self.request)

        socketserver.ThreadingTCPServer.allow_reuse_address = True
        self._server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        self.url = f"http://127.0.0.1:{self.port}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def _next(self) -> Action:
        with self._lock:
            return self.script.pop(0) if self.script else self.default

    def _handle(self, sock: socket.socket) -> None:
        with self._lock:
            self.connections += 1
        buffer = b""
        while True:
            while b"\r\n\r\n" not in buffer:
                chunk = sock.recv(65536)
                if not chunk:
                    return
                buffer += chunk
            head, buffer = buffer.split(b"\r\n\r\n", 1)
            with self._lock:
                self.requests.append(head + b"\r\n\r\n")
                index = len(self.requests) - 1
            path = head.split(b" ", 2)[1].decode("latin-1")
            if path == "/camera.json":
                with self._lock:
                    self.requests.pop()
                    self.camera_requests += 1
                sock.sendall(self._camera_reply())
                continue
            action = self._next()
            if action == DROP:
                return
            data = action if isinstance(action, bytes) else action(path, index)  # type: ignore[operator]
            with self._lock:
                self.sent.append(data)
            sock.sendall(data)

    def _camera_reply(self) -> bytes:
        if self.camera_json is None:
            body, status = b"no camera model\n", b"404 Not Found"
        else:
            body, status = self.camera_json.encode(), b"200 OK"
        return (
            b"HTTP/1.1 " + status + b"\r\nContent-Type: text/plain\r\n"
            b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body
        )

    def __enter__(self) -> ScriptedServer:
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)
