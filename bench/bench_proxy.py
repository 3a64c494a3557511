"""Many viewers through nginx's micro-cache (deploy/nginx.conf) beside straight to the server.

The robot server (simulated, 640x480 per eye at 30 Hz) and nginx run as subprocesses on
loopback, nginx reaching the robot over its Unix socket; wrk drives 32 and then 1,000
keep-alive clients over the four read-only resources, first straight at the robot (the
baseline; beyond its --max-connections, 512, it answers 503), then through nginx. For each
run: requests/s, p50/p99 latency, errors, and how many requests the robot itself answered
per second and per resource per frame. wrk is checked not to be the bottleneck: the CPU it
used (below SATURATED of its threads' cores), and its rate against nginx serving the same
bytes as a static file (``_wrk.StaticCeiling``).
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from _load import load_file
from _results import write
from _wrk import GENERATOR_BOUND, StaticCeiling, require_wrk, wrk

from server.process import SimulatedServer

REPO = Path(__file__).resolve().parent.parent
READ_ONLY = ["/datilaserandImg.jpg", "/stereo.jpg", "/laser.txt", "/scan.json"]
WRK_THREADS = 2
CLIENTS = (32, 1000)
PER_FRAME_TARGET = 2.0
"""What a thousand viewers may cost the robot: requests per resource per frame."""
SATURATED = 0.8
"""wrk is taken as saturated when it used this share of its threads' cores or more."""


nginx: Any = load_file(REPO / "tests" / "nginx_proxy.py")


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


def timed_wrk(base_url: str, paths: list[str], clients: int, seconds: float) -> tuple[Any, float]:
    """A wrk run of ``WRK_THREADS`` threads and the cores wrk itself used meanwhile."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    result = wrk(base_url, paths, clients, seconds, threads=WRK_THREADS)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    used = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return result, used / max(result.seconds, 1e-9)


def measured(base_url: str, robot_port: int, clients: int, seconds: float) -> dict[str, Any]:
    before = status(robot_port)
    result, wrk_cores = timed_wrk(base_url, READ_ONLY, clients, seconds)
    after = status(robot_port)
    answered = after["http"]["requests"] - before["http"]["requests"] - 1
    frames = after["robot"]["counters"]["frames"] - before["robot"]["counters"]["frames"]
    return {
        "result": result,
        "robot_rps": answered / result.seconds,
        "per_frame": answered / (len(READ_ONLY) * max(1, frames)),
        "camera_hz": frames / result.seconds,
        "wrk_cores": wrk_cores,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    args = parser.parse_args()
    require_wrk()
    if nginx.nginx_binary() is None:
        sys.exit("bench_proxy: needs nginx (Debian nginx-light)")
    folder = nginx.socket_folder()
    # wrk's clients straight to the robot all come from one address: the baseline is the
    # robot taking what it can in all (--max-connections), not one client's share of it
    robot_args = [*nginx.ROBOT_ARGS, "--max-connections-per-client", "512"]
    robot = SimulatedServer(extra_args=robot_args, unix=folder / "robot.sock")
    try:
        with robot as server:
            port = server.port
            with urllib.request.urlopen(f"http://127.0.0.1:{port}{READ_ONLY[0]}") as response:
                body = response.read()
            ceiling = StaticCeiling(body, READ_ONLY[0].lstrip("/"))
            try:
                with nginx.in_front_of(folder / "robot.sock") as proxy:
                    report(args.seconds, port, proxy, ceiling)
            finally:
                ceiling.close()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def report(seconds: float, port: int, proxy: Any, ceiling: StaticCeiling) -> None:
    print(
        f"{'clients':>7} {'path':>8} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'errors':>6} "
        f"{'robot req/s':>11} {'per res/frame':>13} {'camera Hz':>9}"
    )
    figures: dict[str, float] = {}
    baselines: dict[str, float] = {}
    for clients in CLIENTS:
        runs = {
            "direct": measured(f"http://127.0.0.1:{port}", port, clients, seconds),
            "nginx": measured(proxy.url, port, clients, seconds),
        }
        for name, run in runs.items():
            result = run["result"]
            print(
                f"{clients:>7} {name:>8} {result.rps:>8.0f} {result.p50_ms:>8.2f} "
                f"{result.p99_ms:>8.2f} {result.errors:>6} {run['robot_rps']:>11.0f} "
                f"{run['per_frame']:>13.2f} {run['camera_hz']:>9.1f}"
            )
        cached = runs["nginx"]["result"].rps
        top = timed_wrk(ceiling.url, READ_ONLY[:1], clients, seconds)[0].rps
        cores = runs["nginx"]["wrk_cores"]
        free = cores < SATURATED * WRK_THREADS or cached < GENERATOR_BOUND * top
        verdict = "wrk is not the bottleneck" if free else "wrk may be the bottleneck"
        print(
            f"{clients:>7} clients: nginx {cached / runs['direct']['result'].rps:.1f}x the "
            f"direct rate; wrk used {cores:.2f} of its {WRK_THREADS} threads' cores and "
            f"drove {top:.0f} req/s at {ceiling.kind} serving {READ_ONLY[0]} as a static "
            f"file ({cached / top:.2f} of it cached): {verdict}"
        )
        via, direct = runs["nginx"], runs["direct"]
        figures[f"{clients} clients req/s"] = round(cached)
        figures[f"{clients} clients p99 ms"] = round(via["result"].p99_ms, 1)
        figures[f"{clients} clients errors"] = via["result"].errors
        figures[f"{clients} clients robot requests per resource per frame"] = round(
            via["per_frame"], 2
        )
        figures[f"{clients} clients wrk not the bottleneck"] = free
        baselines[f"{clients} clients straight to the robot req/s"] = round(direct["result"].rps)
        baselines[f"{clients} clients straight to the robot errors"] = direct["result"].errors
        baselines[f"{clients} clients wrk ceiling req/s"] = round(top)
    most = max(CLIENTS)
    per_frame = max(figures[f"{c} clients robot requests per resource per frame"] for c in CLIENTS)
    errors = sum(figures[f"{c} clients errors"] for c in CLIENTS)
    write(
        "bench_proxy",
        figure=f"through nginx's micro-cache: {figures[f'{most} clients req/s']:,} req/s at "
        f"{most:,} clients, {errors} errors; the robot answers at most {per_frame:.2f} "
        "requests per resource per frame",
        baseline=f"the same wrk clients straight to the robot: "
        f"{baselines[f'{most} clients straight to the robot req/s']:,} req/s at {most:,}",
        target=f"<= {PER_FRAME_TARGET:g} robot requests per resource per frame, 0 errors",
        met=per_frame <= PER_FRAME_TARGET and errors == 0,
        figures=figures,
        baselines=baselines,
    )


if __name__ == "__main__":
    main()
