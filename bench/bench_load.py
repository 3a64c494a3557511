"""Load run: 64 concurrent clients on loopback, mixed services with moves, for 60 s.

Reports requests per second, p50/p99/max latency, errors (target 0) and the server's
resident memory at start and end (target growth under 20 MB), beside a baseline in the
same run: the same load on read-only services for a short while (what moves cost).
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from _load import free_port, load, start, stop

MIXED = [
    "/datilaserandimg.jpg",
    "/stereo.jpg",
    "/laser.txt",
    "/laser.jpg",
    "/laserimg.jpg",
    "/datilaserandimg.lft.jpg",
    "/datilaserandimg.jpg",
    "/laser.rgh.txt",
    "/stereo.fow.jpg",
    "/stereo.bak.jpg",
]
READ_ONLY = [p for p in MIXED if p.count(".") == 1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--baseline-seconds", type=float, default=10.0)
    args = parser.parse_args()
    port = free_port()
    # moves from 64 clients on one address: lift the per-client rate limit for the run
    server = start(["-m", "server.cli", "--port", str(port), "--move-rate", "100000"], port)
    try:
        base = f"http://127.0.0.1:{port}"
        warm = asyncio.run(load([base + p for p in READ_ONLY], args.clients, 2.0))
        start_mb = rss_mb(server.pid)
        baseline = asyncio.run(
            load([base + p for p in READ_ONLY], args.clients, args.baseline_seconds)
        )
        mixed = asyncio.run(load([base + p for p in MIXED], args.clients, args.seconds))
        end_mb = rss_mb(server.pid)
        print(f"warm-up: {warm.requests} requests")
        print(f"{'run':<22} {'rps':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'errors':>6}")
        for name, result in (("read-only (baseline)", baseline), ("mixed with moves", mixed)):
            print(
                f"{name:<22} {result.rps:>7.0f} {result.p50:>7.1f} {result.pct(0.99):>7.1f} "
                f"{max(result.latencies_ms):>7.1f} {result.errors:>6}"
            )
        print(f"ratio mixed/read-only rps: {mixed.rps / baseline.rps:.2f}")
        print(
            f"server RSS: start {start_mb:.1f} MB, end {end_mb:.1f} MB, "
            f"growth {end_mb - start_mb:+.1f} MB (target < 20 MB)"
        )
    finally:
        stop(server)


if __name__ == "__main__":
    main()
