"""``morduc-server`` in a child process on 127.0.0.1: for the demo, tools, tests and
benchmarks that need a whole simulated server (a free port, started, answering, stopped)."""

from __future__ import annotations

import contextlib
import http.client
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from protocol.closing import Closing


class ServerError(RuntimeError):
    """The simulated server did not start or did not answer."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class UnixHTTPConnection(http.client.HTTPConnection):
    """An ``http.client`` connection over a Unix socket (the server's ``--unix``)."""

    def __init__(self, path: Path, timeout: float = 10.0) -> None:
        super().__init__("localhost", timeout=timeout)
        self.socket_path = path

    def connect(self) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout)
        try:
            sock.connect(str(self.socket_path))
        except OSError:
            sock.close()
            raise
        self.sock = sock


class SimulatedServer(Closing):
    """``morduc-server`` (``python -m server.cli``) in a child process on 127.0.0.1."""

    def __init__(
        self,
        scene: str = "lab",
        port: int | None = None,
        log_path: Path | None = None,
        extra_args: Sequence[str] = (),
        start_timeout_s: float = 60.0,
        *,
        unix: Path | None = None,
    ) -> None:
        """``unix``: also listen on this Unix socket (``--unix``), as for a proxy."""
        self.host = "127.0.0.1"
        self.port = port if port is not None else free_port(self.host)
        self.unix = unix
        self.scene = scene
        self.log_path = log_path
        self.extra_args = list(extra_args)
        self.start_timeout_s = start_timeout_s
        self._process: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def url(self) -> str:
        """The server's base URL."""
        return f"http://{self.host}:{self.port}"

    def start(self) -> None:
        """Start the server and wait until it serves ``datilaserandimg.jpg``."""
        command = [
            sys.executable,
            "-m",
            "server.cli",
            "--host",
            self.host,
            "--port",
            str(self.port),
            "--scene",
            self.scene,
            *(["--unix", str(self.unix)] if self.unix is not None else []),
            *self.extra_args,
        ]
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = self.log_path.open("wb")
        self._process = subprocess.Popen(
            command,
            stdout=self._log if self._log is not None else subprocess.DEVNULL,
            stderr=subprocess.STDOUT if self._log is not None else subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            code = self._process.poll()
            if code is not None:
                raise ServerError(f"morduc-server exited with code {code}: {self._tail()}")
            if self._answers():
                return
            if time.monotonic() > deadline:
                self.stop()
                raise ServerError(
                    f"morduc-server did not answer on {self.url} within "
                    f"{self.start_timeout_s:g} s: {self._tail()}"
                )
            time.sleep(0.2)

    def _answers(self) -> bool:
        """Whether the server answers on TCP and, where it has one, on its Unix socket."""
        connections = [http.client.HTTPConnection(self.host, self.port, timeout=5)]
        if self.unix is not None:
            connections.append(UnixHTTPConnection(self.unix, timeout=5))
        try:
            for connection in connections:
                connection.request("GET", "/datilaserandimg.jpg")
                response = connection.getresponse()
                response.read()
                if response.status != 200:
                    return False
            return True
        except OSError:
            return False
        finally:
            for connection in connections:
                connection.close()

    def _tail(self) -> str:
        text = b""
        if self.log_path is not None and self.log_path.exists():
            text = self.log_path.read_bytes()
        elif self._process is not None and self._process.stderr is not None:
            with contextlib.suppress(OSError, ValueError):
                text = self._process.stderr.read() or b""
        lines = text.decode("utf-8", "replace").strip().splitlines()
        return lines[-1] if lines else "no output"

    def stop(self) -> None:
        """Stop the server (SIGINT, then kill after 10 s); idempotent."""
        self._end(signal.SIGINT)

    def kill(self) -> None:
        """Kill the server at once (SIGKILL), as a crash would; idempotent."""
        self._end(signal.SIGKILL)

    def _end(self, how: signal.Signals) -> None:
        process, self._process = self._process, None
        if process is not None and process.poll() is None:
            process.send_signal(how)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)
        if process is not None and process.stderr is not None:
            process.stderr.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def close(self) -> None:
        """The same as :meth:`stop` (so that ``with`` stops it)."""
        self.stop()

    def __enter__(self) -> SimulatedServer:
        self.start()
        return self
