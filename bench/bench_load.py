"""Load run: 64 keep-alive clients on loopback, mixed services with moves, for 30 s.

Reads come from wrk (its connections rotate over the read services); moves from Python
clients at the same time, one client in ``--move-every``, each move's latency measured.
Reports requests per second, p50/p99/max latency of reads and of moves, the share of moves
the safety stop refused (the server's counters), errors (target 0) and the server's
resident memory at start and end (target growth under 20 MB), beside, in the same run: the
same wrk clients on the read services alone, and wrk's own ceiling (nginx serving a reply's
bytes as a static file). Moves are serialised (each one's safety check sees the latest scan
carried by odometry to where every earlier move left the robot), and each reply waits for
the first camera frame taken after its step.

    .venv/bin/python bench/bench_load.py [--clients 64] [--seconds 30]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import threading
import time
import urllib.request
from pathlib import Path

import aiohttp
from _load import free_port, start, stop
from _wrk import GENERATOR_BOUND, StaticCeiling, WrkResult, require_wrk, wrk

READS = [
    "/datilaserandimg.jpg",
    "/stereo.jpg",
    "/laser.txt",
    "/laser.jpg",
    "/laserimg.jpg",
]
MOVES = ["/datilaserandimg.lft.jpg", "/laser.rgh.txt", "/stereo.fow.jpg", "/stereo.bak.jpg"]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Moves:
    """What the move clients saw: latency per move, errors."""

    def __init__(self) -> None:
        self.latencies_ms: list[float] = []
        self.errors = 0
        self.seconds = 0.0


async def move_clients(base: str, clients: int, seconds: float) -> Moves:
    """``clients`` keep-alive clients sending the moves in turn for ``seconds``."""
    seen = Moves()
    deadline = time.monotonic() + seconds
    headers = {"User-Agent": "MorducTeleGuide/0.1"}
    connector = aiohttp.TCPConnector(limit=clients)
    async with aiohttp.ClientSession(connector=connector, headers=headers) as session:

        async def one(offset: int) -> None:
            i = offset
            while time.monotonic() < deadline:
                path = MOVES[i % len(MOVES)]
                i += 1
                t0 = time.perf_counter()
                try:
                    async with session.get(base + path) as response:
                        await response.read()
                        if response.status != 200:
                            seen.errors += 1
                except (aiohttp.ClientError, TimeoutError):
                    seen.errors += 1
                seen.latencies_ms.append((time.perf_counter() - t0) * 1000.0)

        t0 = time.monotonic()
        await asyncio.gather(*(one(k) for k in range(clients)))
        seen.seconds = time.monotonic() - t0
    return seen


def motions(base: str) -> tuple[int, int]:
    """Moves made and moves refused by the safety stop so far (``/status.json``)."""
    with urllib.request.urlopen(base + "/status.json", timeout=10) as reply:
        status = json.loads(reply.read())
    return status["robot"]["counters"].get("moves", 0), status["http"].get("moves_refused", 0)


def read_row(name: str, result: WrkResult) -> str:
    return (
        f"{name:<26} {result.rps:>7.0f} {result.p50_ms:>7.1f} {result.p99_ms:>7.1f} "
        f"{result.max_ms:>7.1f} {result.errors:>6}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--baseline-seconds", type=float, default=8.0)
    parser.add_argument("--move-every", type=int, default=10, help="one move client in N")
    args = parser.parse_args()
    require_wrk()
    movers = max(1, args.clients // args.move_every)
    readers = args.clients - movers
    port = free_port()
    # many clients on one address: lift the per-client rate limit and connection cap
    lifted = ["--move-rate", "100000", "--max-connections-per-client", "512"]
    server = start(["-m", "server.cli", "--port", str(port), *lifted], port)
    base = f"http://127.0.0.1:{port}"
    with urllib.request.urlopen(base + READS[0]) as response:
        ceiling = StaticCeiling(response.read(), READS[0].lstrip("/"))
    try:
        top = wrk(ceiling.url, READS[:1], args.clients, min(args.baseline_seconds, 3.0))
        warm = wrk(base, READS, args.clients, 2.0)
        start_mb = rss_mb(server.pid)
        baseline = wrk(base, READS, readers, args.baseline_seconds)
        box: list[WrkResult] = []
        reads = threading.Thread(target=lambda: box.append(wrk(base, READS, readers, args.seconds)))
        made_before, refused_before = motions(base)
        reads.start()
        moved = asyncio.run(move_clients(base, movers, args.seconds))
        reads.join()
        mixed = box[0]
        end_mb = rss_mb(server.pid)
        made, refused = (
            n - n0 for n, n0 in zip(motions(base), (made_before, refused_before), strict=True)
        )
    finally:
        ceiling.close()
        stop(server)
    print(
        f"warm-up: {warm.requests} requests; {readers} wrk read clients and {movers} move "
        f"clients, {args.seconds:g} s; wrk's ceiling ({ceiling.kind}, "
        f"{READS[0]}'s bytes, {args.clients} clients): {top.rps:.0f} req/s"
    )
    print(f"{'run':<26} {'req/s':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'errors':>6}")
    print(read_row("read-only (baseline)", baseline))
    print(read_row("mixed: reads", mixed))
    lat = sorted(moved.latencies_ms)
    if lat:
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        print(
            f"{'mixed: moves':<26} {len(lat) / moved.seconds:>7.0f} "
            f"{statistics.median(lat):>7.1f} {p99:>7.1f} {lat[-1]:>7.1f} {moved.errors:>6}"
        )
    print(
        f"moves: {made} made, {refused} refused by the safety stop "
        f"({refused / max(1, made + refused):.1%} refused)"
    )
    if baseline.rps >= GENERATOR_BOUND * top.rps:
        print(
            f"read-only load at {baseline.rps / top.rps:.2f} of wrk's ceiling: the figures "
            "measure the load tool, no ratio"
        )
    else:
        print(
            f"reads under the mixed load at {mixed.rps / baseline.rps:.2f} of the read-only "
            f"rate; read-only at {baseline.rps / top.rps:.2f} of wrk's ceiling"
        )
    print(
        f"errors: baseline {baseline.errors}, mixed reads {mixed.errors}, moves {moved.errors} "
        "(target 0)"
    )
    print(
        f"server RSS: start {start_mb:.1f} MB, end {end_mb:.1f} MB, "
        f"growth {end_mb - start_mb:+.1f} MB (target < 20 MB)"
    )


if __name__ == "__main__":
    main()
