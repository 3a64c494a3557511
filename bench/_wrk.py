"""Shared by the server benchmarks: wrk as the load tool, its own ceiling, CPU from /proc.

The ceiling is wrk against nginx serving the same bytes as a static file on loopback (or,
without nginx, Python's stdlib server, a much lower bound): where the server under test
comes near it, the figure measures wrk, not the server, and the benchmark says so.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from _load import free_port

WRK = shutil.which("wrk")
NGINX = shutil.which("nginx") or next(
    (p for p in ("/usr/sbin/nginx", "/sbin/nginx") if Path(p).is_file()), None
)
INSTALL_HINT = "wrk not found: install it with `apt-get install wrk` (Debian package wrk)"
GENERATOR_BOUND = 0.7
"""A server at this fraction of the load tool's ceiling or above is measuring the tool."""

# wrk's Lua hooks: rotate over the paths given after "--", report exact figures as JSON.
LUA = r"""
local paths, n = {}, 0
function init(args)
  for i = 1, #args do paths[i] = args[i] end
  if #paths == 0 then paths[1] = wrk.path end
end
function request()
  n = n + 1
  return wrk.format(nil, paths[(n - 1) % #paths + 1])
end
function done(summary, latency, requests)
  local e = summary.errors
  io.write(string.format(
    '\nWRKJSON {"requests": %d, "duration_us": %d, "connect": %d, "read": %d, "write": %d, ' ..
    '"timeout": %d, "status": %d, "p50_us": %d, "p99_us": %d, "max_us": %d}\n',
    summary.requests, summary.duration, e.connect, e.read, e.write, e.timeout, e.status,
    latency:percentile(50), latency:percentile(99), latency.max))
end
"""


@dataclass(frozen=True)
class WrkResult:
    """One wrk run: requests, seconds, errors (socket and HTTP >= 400) and latency."""

    requests: int
    seconds: float
    errors: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    @property
    def rps(self) -> float:
        return self.requests / self.seconds if self.seconds else 0.0


def require_wrk() -> str:
    """wrk's path, or exit with the one line saying how to install it."""
    if WRK is None:
        sys.exit(INSTALL_HINT)
    return WRK


def wrk(
    base_url: str, paths: list[str], clients: int, seconds: float, threads: int = 1
) -> WrkResult:
    """``clients`` keep-alive connections from ``threads`` wrk threads (one unless told),
    rotating over ``paths``."""
    tool = require_wrk()
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as script:
        script.write(LUA)
    try:
        out = subprocess.run(
            [
                tool,
                f"-t{threads}",
                f"-c{clients}",
                f"-d{seconds:g}s",
                "--timeout",
                "10s",
                "-s",
                script.name,
                base_url + paths[0],
                "--",
                *paths,
            ],
            capture_output=True,
            text=True,
            timeout=seconds + 60,
            check=False,
        )
    finally:
        os.unlink(script.name)
    line = next((x for x in out.stdout.splitlines() if x.startswith("WRKJSON ")), None)
    if line is None:
        raise RuntimeError(f"wrk gave no summary: {out.stdout} {out.stderr}")
    data = json.loads(line.removeprefix("WRKJSON "))
    errors = sum(data[k] for k in ("connect", "read", "write", "timeout", "status"))
    return WrkResult(
        requests=data["requests"],
        seconds=data["duration_us"] / 1e6,
        errors=errors,
        p50_ms=data["p50_us"] / 1000.0,
        p99_ms=data["p99_us"] / 1000.0,
        max_ms=data["max_us"] / 1000.0,
    )


def cpu_seconds(pid: int) -> float:
    """User plus system CPU seconds of process ``pid`` so far (all threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_ticks() -> tuple[int, int]:
    """(stolen, all) clock ticks of every CPU so far, from /proc/stat's ``cpu`` line.

    Stolen ticks are those the hypervisor gave to another guest while this one had work.
    """
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    steal = fields[7] if len(fields) > 7 else 0
    return steal, sum(fields[:8])


class CpuMeter:
    """CPU of some processes between ``start`` and ``stop``, as cores (1.0 = one core), and
    :attr:`stolen`: the share of the machine's CPU time the hypervisor took meanwhile."""

    def __init__(self, *pids: int) -> None:
        self.pids = pids
        self._t0 = 0.0
        self._cpu0: list[float] = []
        self._ticks0 = (0, 0)
        self.stolen = 0.0

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._cpu0 = [cpu_seconds(p) for p in self.pids]
        self._ticks0 = machine_ticks()

    def stop(self) -> list[float]:
        elapsed = time.monotonic() - self._t0
        steal, every = (now - then for now, then in zip(machine_ticks(), self._ticks0, strict=True))
        self.stolen = steal / every if every else 0.0
        return [
            (cpu_seconds(p) - c0) / elapsed for p, c0 in zip(self.pids, self._cpu0, strict=True)
        ]


NGINX_CONF = """
daemon off; master_process off; worker_processes 1; pid {dir}/nginx.pid;
error_log {dir}/error.log error;
events {{ worker_connections 4096; }}
http {{
  access_log off; keepalive_requests 10000000; keepalive_timeout 60s;
  client_body_temp_path {dir}; proxy_temp_path {dir}; fastcgi_temp_path {dir};
  uwsgi_temp_path {dir}; scgi_temp_path {dir};
  server {{ listen 127.0.0.1:{port}; root {dir}; default_type image/jpeg; }}
}}
"""


class StaticCeiling:
    """nginx (else Python's stdlib server) serving ``body`` as ``/<name>`` on loopback."""

    def __init__(self, body: bytes, name: str) -> None:
        self.port = free_port()
        self._dir = tempfile.TemporaryDirectory(prefix="morduc-ceiling-")
        root = Path(self._dir.name)
        (root / name).write_bytes(body)
        if NGINX is not None:
            (root / "nginx.conf").write_text(NGINX_CONF.format(dir=root, port=self.port))
            args = [NGINX, "-p", str(root), "-c", str(root / "nginx.conf")]
            self.kind = "nginx, 1 worker"
        else:
            args = [
                sys.executable,
                "-m",
                "http.server",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--directory",
                str(root),
            ]
            self.kind = "Python http.server (no nginx: a low bound)"
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 10.0
        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                raise RuntimeError(f"{args[0]} exited {self.proc.returncode}: {err}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._dir.cleanup()


def ratio_or_bound(ours: float, bare: float, ceiling: float) -> str:
    """``ours / bare``, or ``wrk-bound`` where the bare server came near the load tool's
    ceiling (that row measures wrk, not the servers)."""
    if bare >= GENERATOR_BOUND * ceiling:
        return "wrk-bound"
    return f"{ours / bare:.2f}"


BOUND_NOTE = (
    f"wrk-bound: the bare handler reached >= {GENERATOR_BOUND:g} of wrk's own "
    "ceiling, so that row measures the load tool and gives no ratio"
)
