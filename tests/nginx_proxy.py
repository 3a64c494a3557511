"""nginx in front of a test robot server: ``deploy/nginx.conf`` on a free loopback port.

The template is rendered with the robot's Unix socket (its ``--unix``) and a free port of
its own, and nginx runs it in the foreground under a temporary prefix (cache, temp files,
pid, error log). Used by the proxy tests and ``bench/bench_proxy.py``; load with
``importlib`` (the tests are not a package). The load itself comes from ``bench/_wrk.py``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Self

from protocol.closing import Closing
from server.process import free_port

REPO = Path(__file__).resolve().parent.parent
TEMPLATE = REPO / "deploy" / "nginx.conf"
LISTEN = "listen 127.0.0.1:8000"
UPSTREAM = "server unix:/tmp/morduc-nginx/robot.sock;"
ROBOT_ARGS = ("--trusted-proxy", "unix", "--unix-mode", "666")
"""What the robot behind the template is started with (beside ``--unix PATH``): nginx's
workers run as ``nobody`` when the tests run as root, so the test's socket lets everyone
in; the tests' own robot, in a folder of their own, is the only one on it."""


def nginx_binary() -> str | None:
    """The nginx executable, or ``None`` where it is not installed."""
    found = shutil.which("nginx")
    if found is None and os.access("/usr/sbin/nginx", os.X_OK):
        found = "/usr/sbin/nginx"
    return found


def render(robot_socket: Path, port: int, template: Path = TEMPLATE) -> str:
    """The template with nginx on ``port`` in front of a robot on the Unix socket
    ``robot_socket``."""
    text = template.read_text()
    for line in (LISTEN, UPSTREAM):
        if text.count(line) != 1:
            raise ValueError(f"{template}: expected one {line!r}")
    return text.replace(LISTEN, f"listen 127.0.0.1:{port}").replace(
        UPSTREAM, f"server unix:{robot_socket};"
    )


def in_front_of(robot_socket: Path) -> NginxProxy:
    """nginx running the template in front of the robot on the Unix socket ``robot_socket``."""
    return NginxProxy(lambda port: render(robot_socket, port))


def socket_folder() -> Path:
    """A fresh folder for a robot's Unix socket that nginx's workers can reach (0755)."""
    folder = Path(tempfile.mkdtemp(prefix="morduc-robot-"))
    folder.chmod(0o755)
    return folder


class NginxProxy(Closing):
    """nginx on ``127.0.0.1:port`` with a config of its own; context-managed."""

    def __init__(self, config_for: Callable[[int], str]) -> None:
        """``config_for(port)`` is the nginx.conf to run on ``port`` (see :func:`render`)."""
        binary = nginx_binary()
        if binary is None:
            raise FileNotFoundError("nginx is not installed")
        self.binary = binary
        self.port = free_port()
        self.config = config_for(self.port)
        self.prefix = Path(tempfile.mkdtemp(prefix="morduc-nginx-"))
        # workers may run as another user (nobody) when the tests run as root
        self.prefix.chmod(0o755)
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def error_log(self) -> str:
        log = self.prefix / "error.log"
        return log.read_text(errors="replace") if log.exists() else ""

    def __enter__(self) -> Self:
        conf = self.prefix / "nginx.conf"
        conf.write_text(self.config)
        self.process = subprocess.Popen(
            [
                self.binary,
                "-p",
                f"{self.prefix}/",
                "-c",
                str(conf),
                "-e",
                "stderr",
                "-g",
                "daemon off;",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            code = self.process.poll()
            if code is not None:
                err = self.process.stderr.read().decode() if self.process.stderr else ""
                self.close()
                raise RuntimeError(f"nginx exited {code}: {err.strip()}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return self
            except OSError:
                time.sleep(0.05)
        self.close()
        raise RuntimeError(f"nginx did not listen on {self.port} within 20 s")

    def close(self) -> None:
        """Stop nginx (fast shutdown) and remove its prefix; idempotent."""
        process, self.process = self.process, None
        if process is not None:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=5)
            if process.stderr is not None:
                process.stderr.close()
        shutil.rmtree(self.prefix, ignore_errors=True)
