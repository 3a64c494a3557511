"""Load run: 64 concurrent clients on loopback, mixed services with moves, for 60 s.

Reports requests per second, p50/p99/max latency of reads and of moves, errors (target 0)
and the server's resident memory at start and end (target growth under 20 MB), beside a
baseline in the same run: the same clients on read-only services. Moves are serialised
(each one's safety check sees the latest scan carried by odometry to where every earlier
move left the robot), and each reply waits for the first camera frame taken after its step.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import urllib.request
from pathlib import Path

from _load import LoadResult, free_port, load, start, stop

READS = [
    "/datilaserandimg.jpg",
    "/stereo.jpg",
    "/laser.txt",
    "/laser.jpg",
    "/laserimg.jpg",
]
MOVES = ["/datilaserandimg.lft.jpg", "/laser.rgh.txt", "/stereo.fow.jpg", "/stereo.bak.jpg"]


def mixed(move_every: int) -> list[str]:
    """Read URLs with one move in every ``move_every`` requests."""
    out: list[str] = []
    for i, move in enumerate(MOVES):
        out += [READS[(i + k) % len(READS)] for k in range(move_every - 1)] + [move]
    return out


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def row(name: str, result: LoadResult, urls: list[str]) -> str:
    lat = sorted(x for url in set(urls) for x in result.by_url.get(url, []))
    if not lat:
        return f"{name:<26} {'-':>7}"
    p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
    return (f"{name:<26} {len(lat) / result.seconds:>7.0f} {statistics.median(lat):>7.1f} "
            f"{p99:>7.1f} {lat[-1]:>7.1f}")


def motions(base: str) -> tuple[int, int]:
    """Moves made and moves refused by the safety stop so far (``/status.json``)."""
    with urllib.request.urlopen(base + "/status.json", timeout=10) as reply:
        status = json.loads(reply.read())
    return status["robot"]["counters"].get("moves", 0), status["http"].get("moves_refused", 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--baseline-seconds", type=float, default=10.0)
    parser.add_argument("--move-every", type=int, default=10, help="one move in N requests")
    args = parser.parse_args()
    port = free_port()
    # moves from 64 clients on one address: lift the per-client rate limit for the run
    server = start(["-m", "server.cli", "--port", str(port), "--move-rate", "100000"], port)
    try:
        base = f"http://127.0.0.1:{port}"
        plan = [base + p for p in mixed(args.move_every)]
        warm = asyncio.run(load([base + p for p in READS], args.clients, 2.0))
        start_mb = rss_mb(server.pid)
        baseline = asyncio.run(load([base + p for p in READS], args.clients,
                                    args.baseline_seconds))
        made_before, refused_before = motions(base)
        run = asyncio.run(load(plan, args.clients, args.seconds))
        end_mb = rss_mb(server.pid)
        made, refused = (n - n0 for n, n0 in zip(motions(base), (made_before, refused_before),
                                                 strict=True))
    finally:
        stop(server)
    reads = [u for u in plan if not any(u.endswith(m) for m in MOVES)]
    moves = [u for u in plan if u not in reads]
    print(f"warm-up: {warm.requests} requests; {args.clients} clients, "
          f"one move in {args.move_every} requests, {args.seconds:g} s")
    print(f"{'run':<26} {'req/s':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7}")
    print(row("read-only (baseline)", baseline, [base + p for p in READS]))
    print(row("mixed: all", run, plan))
    print(row("mixed: reads", run, reads))
    print(row("mixed: moves", run, moves))
    print(f"moves: {made} made, {refused} refused by the safety stop "
          f"({refused / max(1, made + refused):.1%} refused)")
    read_rps = sum(len(run.by_url[u]) for u in set(reads)) / run.seconds
    print(f"errors: baseline {baseline.errors}, mixed {run.errors} (target 0); reads under "
          f"the mixed load at {read_rps / baseline.rps:.2f} of the read-only rate")
    print(f"server RSS: start {start_mb:.1f} MB, end {end_mb:.1f} MB, "
          f"growth {end_mb - start_mb:+.1f} MB (target < 20 MB)")


if __name__ == "__main__":
    main()
