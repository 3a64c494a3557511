"""The server under wrk: idle CPU, then req/s and CPU of datilaserandimg.jpg by client count.

Beside every figure, in the same run: a bare aiohttp handler returning the same bytes (the
framework's ceiling) and wrk against nginx serving them as a static file (the load tool's
own ceiling; where the bare handler comes near it, the row says the figure is wrk's and
prints no ratio). Idle: CPU of the simulated robot's server with nobody connected, from
/proc/PID/stat, beside the bare handler's over the same seconds (target <= 2% of one core).
Then 1, 32, 256 and 1,024 keep-alive clients (target >= 0.9 of bare at 32), and
laser.txt (a small body: the handler's own cost) at 32, with the
server's CPU (1.0 = one core), its JPEG encodes per second beside the frames asked for
(snapshots whose stereo view was served: encodes + reuses) and the simulator's renders:
encodes follow the frames that change and are asked for, never the requests.

    .venv/bin/python bench/bench_server.py [--seconds 3] [--idle-seconds 10]
"""

from __future__ import annotations

import argparse
import json
import time
import urllib.request
from typing import Any

from _load import free_port, start, stop
from _wrk import BOUND_NOTE, CpuMeter, StaticCeiling, ratio_or_bound, require_wrk, wrk

RESOURCE = "/datilaserandimg.jpg"
SMALL_RESOURCE = "/laser.txt"
"""A body of about 1 KB, where the handler's own cost shows rather than the copying."""
RESOURCES = (RESOURCE, SMALL_RESOURCE)
CLIENTS = (1, 32, 256, 1024)
TARGET_CLIENTS = 32
IDLE_TARGET = 0.02


def status(port: int) -> dict[str, Any]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/status.json") as response:
        robot: dict[str, Any] = json.loads(response.read())["robot"]
        return robot


def until_idle(port: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while status(port)["capturing"]:  # /status.json itself asks for no frames
        if time.monotonic() > deadline:
            raise RuntimeError(f"the server still captures after {timeout:g} s with no client")
        time.sleep(0.2)


class Servers:
    """Ours, the bare handler and the static ceiling, all serving the same bytes."""

    def __init__(self) -> None:
        self.port = free_port()
        self.server = start(["-m", "server.cli", "--port", str(self.port)], self.port)
        self.bare_port = free_port()
        copies = [f"--copy-from=http://127.0.0.1:{self.port}{r}" for r in RESOURCES]
        self.bare = start(["bench/_bare_server.py", "--port", str(self.bare_port), *copies],
                          self.bare_port)
        self.ceilings: dict[str, StaticCeiling] = {}
        for resource in RESOURCES:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}{resource}") as response:
                self.ceilings[resource] = StaticCeiling(response.read(), resource.lstrip("/"))

    def close(self) -> None:
        for ceiling in self.ceilings.values():
            ceiling.close()
        stop(self.server)
        stop(self.bare)


def row(servers: Servers, resource: str, clients: int, seconds: float) -> tuple[str, bool]:
    """One table row: the three servers under wrk, CPU and the robot's encode counters."""
    top = wrk(servers.ceilings[resource].url, [resource], clients, seconds)
    meter = CpuMeter(servers.bare.pid)
    meter.start()
    framework = wrk(f"http://127.0.0.1:{servers.bare_port}", [resource], clients, seconds)
    (bare_cpu,) = meter.stop()
    before = status(servers.port)
    meter = CpuMeter(servers.server.pid)
    meter.start()
    ours = wrk(f"http://127.0.0.1:{servers.port}", [resource], clients, seconds)
    (cpu,) = meter.stop()
    after = status(servers.port)

    def per_s(*keys: str) -> float:
        where_a, where_b = after, before
        for key in keys[:-1]:
            where_a, where_b = where_a[key], where_b[key]
        return float(where_a.get(keys[-1], 0) - where_b.get(keys[-1], 0)) / ours.seconds

    encodes = per_s("counters", "jpeg_encodes")
    asked = encodes + per_s("counters", "jpeg_reuses")
    shown = ratio_or_bound(ours.rps, framework.rps, top.rps)
    line = (f"{resource:<20} {clients:>7} {top.rps:>8.0f} {framework.rps:>8.0f} "
            f"{ours.rps:>7.0f} {shown:>9} {ours.p50_ms:>7.2f} {ours.p99_ms:>7.2f} "
            f"{framework.p99_ms:>8.2f} {ours.errors:>4} {cpu:>5.2f} {bare_cpu:>8.2f} "
            f"{encodes:>5.1f} {asked:>7.1f} {per_s('camera', 'device', 'renders'):>6.1f} "
            f"{after['frame_rate_hz']:>6.1f}")
    return line, shown == "wrk-bound"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0, help="per wrk run")
    parser.add_argument("--idle-seconds", type=float, default=10.0)
    parser.add_argument("--clients", default=",".join(map(str, CLIENTS)))
    args = parser.parse_args()
    require_wrk()
    servers = Servers()
    try:
        until_idle(servers.port)
        meter = CpuMeter(servers.server.pid, servers.bare.pid)
        meter.start()
        time.sleep(args.idle_seconds)
        idle, bare_idle = meter.stop()
        print(f"idle {args.idle_seconds:g} s, nobody connected: morduc-server "
              f"{100 * idle:.2f}% of one core, bare aiohttp {100 * bare_idle:.2f}% "
              f"(target <= {100 * IDLE_TARGET:g}%)")
        kind = next(iter(servers.ceilings.values())).kind
        print(f"ceiling: wrk -t1 against {kind} serving the same body; cpu in cores")
        print(f"{'resource':<20} {'clients':>7} {'wrk ceil':>8} {'bare rps':>8} {'morduc':>7} "
              f"{'ratio':>9} {'p50 ms':>7} {'p99 ms':>7} {'bare p99':>8} {'err':>4} "
              f"{'cpu':>5} {'bare cpu':>8} {'enc/s':>5} {'asked/s':>7} {'rend/s':>6} "
              f"{'cam Hz':>6}")
        plan = [(RESOURCE, int(c)) for c in args.clients.split(",")]
        plan.append((SMALL_RESOURCE, TARGET_CLIENTS))
        bound = False
        for resource, clients in plan:
            line, limited = row(servers, resource, clients, args.seconds)
            bound |= limited
            print(line)
        if bound:
            print(BOUND_NOTE)
    finally:
        servers.close()


if __name__ == "__main__":
    main()
