"""Many viewers through nginx's micro-cache (deploy/nginx.conf) beside straight to the server.

The robot server (simulated, 640x480 per eye at 30 Hz) and nginx run as subprocesses on
loopback; wrk drives 32 and then 1,000 keep-alive clients over the four read-only
resources, first straight at the robot (the baseline; beyond its --max-connections, 512,
it answers 503), then through nginx. For each run:
requests/s, p50/p99 latency, errors, and how many requests the robot itself answered per
second and per resource per frame. wrk is checked not to be the bottleneck: its own CPU
use, and its rate against nginx serving a static copy of the same replies.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from server.process import SimulatedServer

REPO = Path(__file__).resolve().parent.parent
READ_ONLY = ["/datilaserandImg.jpg", "/stereo.jpg", "/laser.txt", "/scan.json"]
STATIC = """worker_processes auto;
pid nginx.pid;
error_log error.log warn;
events {{ worker_connections 8192; }}
http {{
    access_log off;
    client_body_temp_path client_body_temp;
    proxy_temp_path proxy_temp;
    fastcgi_temp_path fastcgi_temp;
    uwsgi_temp_path uwsgi_temp;
    scgi_temp_path scgi_temp;
    keepalive_requests 100000;
    server {{ listen 127.0.0.1:{port} backlog=4096; root {root}; }}
}}
"""


def _load_module(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


nginx: Any = _load_module(REPO / "tests" / "nginx_proxy.py")


def status(port: int) -> dict[str, Any]:
    """The robot's /status.json, asked again while it is still over --max-connections."""
    for _ in range(50):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/status.json") as response:
                data: dict[str, Any] = json.loads(response.read())
                return data
        except urllib.error.HTTPError as err:
            if err.code != 503:
                raise
            time.sleep(0.1)
    raise SystemExit("bench_proxy: the robot answered /status.json with 503 for 5 s")


def measured(base_url: str, robot_port: int, clients: int, seconds: float) -> dict[str, Any]:
    before = status(robot_port)
    result = nginx.run_wrk(base_url, READ_ONLY, clients, seconds)
    after = status(robot_port)
    answered = after["http"]["requests"] - before["http"]["requests"] - 1
    frames = after["robot"]["counters"]["frames"] - before["robot"]["counters"]["frames"]
    return {
        "result": result,
        "robot_rps": answered / result.seconds,
        "per_frame": answered / (len(READ_ONLY) * max(1, frames)),
        "camera_hz": frames / result.seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    args = parser.parse_args()
    if nginx.nginx_binary() is None or nginx.wrk_binary() is None:
        sys.exit("bench_proxy: needs nginx and wrk (Debian nginx-light, wrk)")
    with SimulatedServer(extra_args=["--trusted-proxy", "127.0.0.1/32"]) as server:
        port = server.port
        with nginx.in_front_of(port) as proxy:
            static_root = proxy.prefix / "static"
            static_root.mkdir()
            for path in READ_ONLY:  # the same bytes, served from files
                with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}") as response:
                    (static_root / path.lstrip("/")).write_bytes(response.read())
            with nginx.NginxProxy(lambda p: STATIC.format(port=p, root=static_root)) as ceiling:
                report(args.seconds, port, proxy, ceiling)

def report(seconds: float, port: int, proxy: Any, ceiling: Any) -> None:
    print(f"{'clients':>7} {'path':>8} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'errors':>6} "
          f"{'robot req/s':>11} {'per res/frame':>13} {'camera Hz':>9} {'wrk cores':>9}")
    for clients in (32, 1000):
        runs = {
            "direct": measured(f"http://127.0.0.1:{port}", port, clients, seconds),
            "nginx": measured(proxy.url, port, clients, seconds),
        }
        for name, run in runs.items():
            result = run["result"]
            print(f"{clients:>7} {name:>8} {result.rps:>8.0f} {result.latency_ms['p50']:>8.2f} "
                  f"{result.latency_ms['p99']:>8.2f} {result.errors:>6} {run['robot_rps']:>11.0f} "
                  f"{run['per_frame']:>13.2f} {run['camera_hz']:>9.1f} "
                  f"{result.cpu_s / result.seconds:>9.2f}")
        ratio = runs["nginx"]["result"].rps / runs["direct"]["result"].rps
        static = nginx.run_wrk(ceiling.url, [p.split("?")[0] for p in READ_ONLY], clients, seconds)
        share = runs["nginx"]["result"].rps / static.rps
        wrk_cores = runs["nginx"]["result"].cpu_s / runs["nginx"]["result"].seconds
        free = share < 0.9 or wrk_cores < 1.6
        verdict = "not the bottleneck" if free else "MAY BE the bottleneck"
        print(f"{clients:>7} clients: nginx {ratio:.1f}x the direct rate; wrk drove "
              f"{static.rps:.0f} req/s at static files of the same replies (the cached rate "
              f"is {share:.2f} of it) using {wrk_cores:.2f} of its 2 threads' cores: wrk is "
              f"{verdict}")


if __name__ == "__main__":
    main()
