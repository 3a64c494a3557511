"""Benchmark: one request through the server's own code, without sockets or a load tool.

A ``GET /laser.txt`` (a 1 KB body: the handler's own cost shows) is handed to the connection
guard and aiohttp's protocol of our app, and its reply taken from a transport that keeps
the bytes, over and over on one keep-alive connection. Beside it, alternated in the same
run, a bare aiohttp handler returning the same bytes (every header of our reply that aiohttp
does not write itself). Printed: the event loop thread's CPU per request (median of the
rounds, noisy on a shared machine) and, where valgrind is installed, the instructions of
the event loop's thread per request counted by callgrind (within 0.5% from run to run).

    .venv/bin/python bench/bench_request_path.py [--requests 3000] [--rounds 7]
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _bare_server import WRITTEN_BY_AIOHTTP
from _results import write
from aiohttp import web

from server.app import make_app
from server.config import ServerSettings
from server.listen import ConnectionGuard, GuardedConnection

ROOT = Path(__file__).resolve().parent.parent
PATH = "/laser.txt"
REQUEST = f"GET {PATH} HTTP/1.1\r\nHost: robot\r\n\r\n".encode()
WARM_UP = 300


@functools.cache
def no_address_randomisation() -> tuple[str, ...]:
    """The prefix that runs a child with the same addresses every run (``setarch -R``), or
    none where setarch is missing or may not change the personality here.

    With the addresses and the string hashes the same (``PYTHONHASHSEED`` too), the count for
    the same code moved by at most 0.5% over four runs (the snapshots taken meanwhile still
    vary), not by 1.5% as with both random.
    """
    prefix = ("setarch", "-R")
    if shutil.which("setarch") is None:
        return ()
    probe = subprocess.run([*prefix, "true"], capture_output=True, check=False)
    return prefix if probe.returncode == 0 else ()


class KeptTransport(asyncio.Transport):
    """A connection's far end that keeps the last reply and says when one came."""

    def __init__(self) -> None:
        super().__init__()
        self.replied = asyncio.Event()
        self.last = b""

    def write(self, data: Any) -> None:
        self.last = bytes(data)
        self.replied.set()

    def writelines(self, list_of_data: Any) -> None:
        self.write(b"".join(list_of_data))

    def is_closing(self) -> bool:
        return False

    def close(self) -> None:
        pass

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        extra = {"peername": ("127.0.0.1", 40000), "sockname": ("127.0.0.1", 8080)}
        return extra.get(name, default)

    def get_write_buffer_size(self) -> int:
        return 0

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


class Connection:
    """One keep-alive connection to an app, requests handed in one at a time."""

    def __init__(self, runner: web.AppRunner, guarded: bool) -> None:
        server = runner.server
        assert server is not None
        self.transport = KeptTransport()
        self.protocol: asyncio.Protocol = (
            GuardedConnection(ConnectionGuard(100, 10.0), server) if guarded else server()
        )
        self.protocol.connection_made(self.transport)

    async def requests(self, count: int) -> None:
        replied = self.transport.replied
        for _ in range(count):
            replied.clear()
            self.protocol.data_received(REQUEST)
            await replied.wait()


def bare_app(reply: bytes) -> web.Application:
    """A bare handler returning ``reply``'s body and headers."""
    head, _, body = reply.partition(b"\r\n\r\n")
    headers = {}
    for line in head.decode("latin-1").split("\r\n")[1:]:
        name, _, value = line.partition(": ")
        if name.lower() not in WRITTEN_BY_AIOHTTP:
            headers[name] = value

    async def handler(request: web.Request) -> web.Response:
        return web.Response(body=body, headers=headers)

    app = web.Application()
    app.router.add_get("/{name}", handler)
    return app


async def ours_reply() -> bytes:
    runner = await start(make_app(ServerSettings(fps=1)))
    connection = Connection(runner, guarded=True)
    await connection.requests(WARM_UP)
    await runner.cleanup()
    return connection.transport.last


async def start(app: web.Application) -> web.AppRunner:
    runner = web.AppRunner(app, access_log=None, handle_signals=False)
    await runner.setup()
    return runner


async def timed(kind: str, reply: bytes, count: int) -> float:
    """Thread CPU µs per request of ``kind`` (ours or bare) over ``count`` requests."""
    ours = kind == "ours"
    runner = await start(make_app(ServerSettings(fps=1)) if ours else bare_app(reply))
    connection = Connection(runner, guarded=ours)
    await connection.requests(WARM_UP)
    started = time.thread_time()
    await connection.requests(count)
    spent = time.thread_time() - started
    await runner.cleanup()
    return spent / count * 1e6


async def child(kind: str, count: int) -> None:
    """The process callgrind counts: set up, warm up, then ``count`` requests."""
    reply = await ours_reply()
    ours = kind == "ours"
    runner = await start(make_app(ServerSettings(fps=1)) if ours else bare_app(reply))
    connection = Connection(runner, guarded=ours)
    await connection.requests(WARM_UP + count)
    await runner.cleanup()


def instructions(kind: str, count: int) -> int:
    """Instructions of the event loop's thread in a child of ``count`` requests (callgrind)."""
    with tempfile.TemporaryDirectory(prefix="morduc-callgrind-") as tmp:
        out = Path(tmp) / "out"
        subprocess.run(
            [
                *no_address_randomisation(),
                "valgrind",
                "--tool=callgrind",
                "--separate-threads=yes",
                f"--callgrind-out-file={out}",
                sys.executable,
                __file__,
                "--child",
                kind,
                "--requests",
                str(count),
            ],
            check=True,
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "0"},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for line in (Path(tmp) / "out-01").read_text().splitlines():
            if line.startswith(("summary:", "totals:")):
                return int(line.split()[1])
    raise SystemExit("bench_request_path: callgrind wrote no totals")


def per_request(kind: str, count: int) -> float:
    """Instructions per request: a run of ``count`` requests less a run of none."""
    return (instructions(kind, count) - instructions(kind, 0)) / count


async def main_async(args: argparse.Namespace) -> tuple[float, float]:
    reply = await ours_reply()
    times: dict[str, list[float]] = {"ours": [], "bare": []}
    for _ in range(args.rounds):
        for kind, spent in times.items():
            spent.append(await timed(kind, reply, args.requests))
    ours, bare = (statistics.median(times[kind]) for kind in ("ours", "bare"))
    print(f"GET {PATH}, {len(reply)} bytes a reply, one keep-alive connection, no sockets")
    print(
        f"event loop thread CPU per request (median of {args.rounds} alternated rounds of "
        f"{args.requests:,}): ours {ours:.1f} us, bare aiohttp with the same bytes {bare:.1f} us "
        f"= {ours / bare:.2f}x"
    )
    return ours, bare


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--requests", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--child", choices=("ours", "bare"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        asyncio.run(child(args.child, args.requests))
        return 0
    cpu_us, bare_cpu_us = asyncio.run(main_async(args))
    figures: dict[str, float] = {"CPU us per request": round(cpu_us, 1)}
    baselines: dict[str, float] = {"bare CPU us per request": round(bare_cpu_us, 1)}
    figure = (
        f"{cpu_us:.1f} us of the event loop's CPU per {PATH} request, {cpu_us / bare_cpu_us:.2f}x"
    )
    if shutil.which("valgrind") is None:
        print("instructions per request: valgrind is not installed (apt-get install valgrind)")
    else:
        counted = 2000
        ours, bare = per_request("ours", counted), per_request("bare", counted)
        print(
            f"instructions of the event loop's thread per request (callgrind, {counted:,} "
            f"requests less none): ours {ours / 1000:.1f}k, bare {bare / 1000:.1f}k = "
            f"{ours / bare:.3f}x"
        )
        figures["instructions per request"] = round(ours)
        baselines["bare instructions per request"] = round(bare)
        figure += f"; {ours / 1000:.1f}k instructions, {ours / bare:.3f}x (callgrind)"
    write(
        "bench_request_path",
        figure=figure,
        baseline="a bare aiohttp handler returning the same bytes, alternated in one process",
        target="(a diagnostic for bench_server's serving figure)",
        met=None,
        figures=figures,
        baselines=baselines,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
