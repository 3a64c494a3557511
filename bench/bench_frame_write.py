"""Benchmark: a camera frame's reply written as one joined copy against head and body apart.

aiohttp (on Python before 3.12.9) writes a ``web.Response`` as one ``bytes`` made by joining
its head and body. First, that copy on this machine at every offset of its destination past
its source modulo 4 KiB (the offsets where it is slow make a server slow for as long as its
frames land there). Then wrk at 32 keep-alive clients against one aiohttp server with a body
of each size written both ways, alternated round by round: req/s and CPU per request of
``FrameResponse`` (head, then body from its own bytes) against ``web.Response``, beside
wrk's own ceiling (nginx serving a body of the same size). This is what ``FRAME_RESPONSE_FROM``
in server/app.py is chosen from.

    .venv/bin/python bench/bench_frame_write.py [--rounds 7] [--seconds 1] [--sizes 8192,...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from _load import free_port, start, stop
from _results import write
from _wrk import BOUND_NOTE, CpuMeter, StaticCeiling, ratio_or_bound, require_wrk, wrk

FRAME_BYTES = 138_953
"""The simulated robot's 640x480-per-eye stereo JPEG (datilaserandimg.jpg)."""
SIZES = (16 * 1024, 64 * 1024, 96 * 1024, 128 * 1024, FRAME_BYTES)
SLOW = 3.0
"""An offset whose copy takes this many times the median is reported slow."""


def copy_us(head: bytes, body: bytes, repeats: int) -> tuple[float, int]:
    """The fastest of ``repeats`` joins of ``head`` and ``body`` (us) and the offset of the
    body's destination past its source, modulo 4 KiB (CPython keeps a ``bytes``' data 32
    bytes past its ``id``, in both objects alike)."""
    best, offset = float("inf"), 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        joined = b"".join((head, body))
        best = min(best, time.perf_counter() - t0)
        offset = (id(joined) + len(head) - id(body)) % 4096
        del joined
    return best * 1e6, offset


def copy_by_offset(repeats: int = 5) -> dict[int, float]:
    """The joined copy's cost (us) at each offset: the head's length sweeps them all."""
    body = os.urandom(FRAME_BYTES)
    costs: dict[int, float] = {}
    for extra in range(4096 + 64):
        cost, offset = copy_us(b"h" * extra, body, repeats)
        costs[offset] = min(costs.get(offset, float("inf")), cost)
    return costs


def print_copy_lottery() -> dict[str, float]:
    """The joined copy's cost at every offset, printed; its median, worst and slow count."""
    costs = copy_by_offset()
    median = statistics.median(costs.values())
    slow = sorted(o for o, c in costs.items() if c > SLOW * median)
    worst = max(costs, key=costs.__getitem__)
    print(
        f"joining a {FRAME_BYTES:,}-byte frame to its head: median {median:.1f} us over "
        f"{len(costs)} offsets of destination past source (mod 4096)"
    )
    if slow:
        print(
            f"  slow (over {SLOW:g}x) at {len(slow)} offsets: {', '.join(map(str, slow))}; "
            f"worst {costs[worst]:.1f} us at {worst} ({costs[worst] / median:.0f}x)"
        )
    else:
        print(f"  no offset over {SLOW:g}x the median on this CPU")
    return {
        "joined copy median us": round(median, 2),
        "joined copy worst us": round(costs[worst], 2),
        "offsets over 3x the median": len(slow),
    }


def ceiling_rps(size: int, seconds: int) -> float:
    """wrk's own ceiling for a body of ``size`` bytes: the median of three runs against
    nginx (else the stdlib server) serving it as a static file."""
    ceiling = StaticCeiling(os.urandom(size), "frame.jpg")
    try:
        return statistics.median(
            wrk(ceiling.url, ["/frame.jpg"], 32, seconds).rps for _ in range(3)
        )
    finally:
        ceiling.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--seconds", type=int, default=1)
    parser.add_argument(
        "--sizes", default=",".join(map(str, SIZES)), help="body sizes in bytes, comma-separated"
    )
    args = parser.parse_args()
    require_wrk()
    figures: dict[str, float] = print_copy_lottery()
    baselines: dict[str, float] = {}
    port = free_port()
    sizes = [int(size) for size in args.sizes.split(",")]
    server = start(["bench/_frame_server.py", "--port", str(port), "--sizes", args.sizes], port)
    try:
        print(
            f"{'body bytes':>10} {'wrk ceil':>8} {'joined rps':>10} {'apart rps':>9} "
            f"{'apart/joined':>12} {'cpu/req':>7} {'rounds':>6}"
        )
        bound = False
        for size in sizes:
            top = ceiling_rps(size, args.seconds)
            rps: dict[str, list[float]] = {"joined": [], "apart": []}
            cpu: dict[str, list[float]] = {"joined": [], "apart": []}
            for turn in range(args.rounds):
                for way in ("joined", "apart") if turn % 2 == 0 else ("apart", "joined"):
                    meter = CpuMeter(server.pid)
                    meter.start()
                    result = wrk(f"http://127.0.0.1:{port}", [f"/{way}/{size}"], 32, args.seconds)
                    (cores,) = meter.stop()
                    rps[way].append(result.rps)
                    cpu[way].append(cores * result.seconds / max(1, result.requests))
            joined, apart = statistics.median(rps["joined"]), statistics.median(rps["apart"])
            ratio = ratio_or_bound(apart, joined, top)
            bound |= ratio == "wrk-bound"
            pairs = zip(cpu["apart"], cpu["joined"], strict=True)
            cpu_x = statistics.median(a / j for a, j in pairs)
            print(
                f"{size:>10,} {top:>8,.0f} {joined:>10,.0f} {apart:>9,.0f} {ratio:>12} "
                f"{cpu_x:>6.2f}x {args.rounds:>6}"
            )
            figures[f"{size} B apart req/s"] = round(apart)
            figures[f"{size} B apart CPU per request of joined"] = round(cpu_x, 3)
            if ratio != "wrk-bound":
                figures[f"{size} B apart of joined req/s"] = float(ratio)
            baselines[f"{size} B joined req/s"] = round(joined)
            baselines[f"{size} B wrk ceiling req/s"] = round(top)
        if bound:
            print(BOUND_NOTE)
    finally:
        stop(server)
    frame = max(sizes)
    shown = figures.get(f"{frame} B apart of joined req/s")
    write(
        "bench_frame_write",
        figure=f"a {frame:,}-byte frame written head first, then from its own bytes: "
        + (f"{shown:.2f}x the joined reply's req/s, " if shown is not None else "wrk-bound, ")
        + f"{figures[f'{frame} B apart CPU per request of joined']:.2f}x its CPU per request "
        f"at 32 clients; the copy joining it to its head {figures['joined copy median us']:.1f} "
        f"us, {figures['joined copy worst us']:.1f} us at worst",
        baseline="aiohttp's joined web.Response of the same body in the same server, alternated",
        target="(why FRAME_RESPONSE_FROM is where it is)",
        met=None,
        figures=figures,
        baselines=baselines,
        notes=BOUND_NOTE if bound else "",
    )


if __name__ == "__main__":
    main()
