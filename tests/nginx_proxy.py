"""nginx in front of a test robot server: ``deploy/nginx.conf`` on free loopback ports.

The template is rendered with the robot's port and a free port of its own, and nginx runs it
in the foreground under a temporary prefix (cache, temp files, pid, error log). Used by the
proxy tests and ``bench/bench_proxy.py``; load with ``importlib`` (the tests are not a package).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from server.process import free_port

REPO = Path(__file__).resolve().parent.parent
TEMPLATE = REPO / "deploy" / "nginx.conf"
LISTEN = "listen 127.0.0.1:8000"
UPSTREAM = "server 127.0.0.1:8080;"


def nginx_binary() -> str | None:
    """The nginx executable, or ``None`` where it is not installed."""
    found = shutil.which("nginx")
    if found is None and os.access("/usr/sbin/nginx", os.X_OK):
        found = "/usr/sbin/nginx"
    return found


def render(robot_port: int, port: int, template: Path = TEMPLATE) -> str:
    """The template with nginx on ``port`` in front of a robot on ``robot_port``."""
    text = template.read_text()
    for line in (LISTEN, UPSTREAM):
        if text.count(line) != 1:
            raise ValueError(f"{template}: expected one {line!r}")
    return text.replace(LISTEN, f"listen 127.0.0.1:{port}").replace(
        UPSTREAM, f"server 127.0.0.1:{robot_port};"
    )


def in_front_of(robot_port: int) -> NginxProxy:
    """nginx running the template in front of the robot on ``robot_port``."""
    return NginxProxy(lambda port: render(robot_port, port))


class NginxProxy:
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
            [self.binary, "-p", f"{self.prefix}/", "-c", str(conf), "-e", "stderr",
             "-g", "daemon off;"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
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

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass
class WrkResult:
    """What one wrk run measured; ``cpu_s`` is wrk's own CPU time (user + system)."""

    requests: int
    seconds: float
    errors: int
    latency_ms: dict[str, float]
    cpu_s: float
    output: str

    @property
    def rps(self) -> float:
        return self.requests / self.seconds if self.seconds else 0.0


_UNITS_MS = {"us": 0.001, "ms": 1.0, "s": 1000.0, "m": 60_000.0}
_LATENCY = re.compile(r"^\s+(50|75|90|99)%\s+([\d.]+)(us|ms|s|m)\s*$", re.MULTILINE)
_DONE = re.compile(r"(\d+) requests in ([\d.]+)(us|ms|s|m)")
_SOCKET = re.compile(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)")
_NON_2XX = re.compile(r"Non-2xx or 3xx responses: (\d+)")


def wrk_binary() -> str | None:
    """The wrk executable, or ``None`` where it is not installed."""
    return shutil.which("wrk")


def run_wrk(
    base_url: str, paths: list[str], connections: int, seconds: float, *, threads: int = 2,
    timeout_s: float = 10.0,
) -> WrkResult:
    """``connections`` keep-alive clients of wrk requesting ``paths`` in turn for ``seconds``.

    Any socket error, timeout (``timeout_s``) or reply that is not 2xx/3xx is an error.
    """
    binary = wrk_binary()
    if binary is None:
        raise FileNotFoundError("wrk is not installed")
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as script:
        listed = ", ".join(f'"{p}"' for p in paths)
        script.write(
            f"local paths = {{{listed}}}\nlocal i = 0\n"
            "request = function()\n  i = i + 1\n"
            '  return wrk.format("GET", paths[(i % #paths) + 1])\nend\n'
        )
    try:
        process = subprocess.Popen(
            [binary, f"-t{threads}", f"-c{connections}", f"-d{seconds:g}s",
             f"--timeout={timeout_s:g}s", "--latency", "-s", script.name, base_url],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )
        assert process.stdout is not None
        with process.stdout:
            output = process.stdout.read().decode(errors="replace")
        _, status, usage = os.wait4(process.pid, 0)
        process.returncode = os.waitstatus_to_exitcode(status)
    finally:
        os.unlink(script.name)
    done = _DONE.search(output)
    if process.returncode != 0 or done is None:
        raise RuntimeError(f"wrk failed ({process.returncode}): {output.strip()[-500:]}")
    socket_errors = _SOCKET.search(output)
    non_2xx = _NON_2XX.search(output)
    errors = sum(int(n) for n in socket_errors.groups()) if socket_errors else 0
    errors += int(non_2xx.group(1)) if non_2xx else 0
    latency = {f"p{q}": float(v) * _UNITS_MS[u] for q, v, u in _LATENCY.findall(output)}
    return WrkResult(
        requests=int(done.group(1)),
        seconds=float(done.group(2)) * _UNITS_MS[done.group(3)] / 1000.0,
        errors=errors,
        latency_ms=latency,
        cpu_s=usage.ru_utime + usage.ru_stime,
        output=output,
    )
