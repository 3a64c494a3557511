"""Shared by the server benchmarks: start servers as subprocesses, drive keep-alive load."""

from __future__ import annotations

import asyncio
import os
import socket
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import aiohttp

REPO = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def start(args: list[str], port: int, timeout: float = 20.0) -> subprocess.Popen[bytes]:
    """Start a server subprocess and wait until it answers on 127.0.0.1:port."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            raise RuntimeError(f"{args} exited {proc.returncode}: {err}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return proc
        except OSError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"{args} did not listen on {port} within {timeout} s")


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@dataclass
class LoadResult:
    requests: int
    errors: int
    seconds: float
    latencies_ms: list[float]
    by_url: dict[str, list[float]]

    @property
    def rps(self) -> float:
        return self.requests / self.seconds

    def pct(self, q: float) -> float:
        data = sorted(self.latencies_ms)
        return data[min(len(data) - 1, int(q * len(data)))] if data else float("nan")

    @property
    def p50(self) -> float:
        return statistics.median(self.latencies_ms) if self.latencies_ms else float("nan")


async def load(urls: list[str], clients: int, seconds: float) -> LoadResult:
    """``clients`` keep-alive clients each requesting ``urls`` in turn for ``seconds``."""
    latencies: list[float] = []
    by_url: dict[str, list[float]] = {url: [] for url in urls}
    errors = 0
    done = 0
    deadline = time.monotonic() + seconds
    connector = aiohttp.TCPConnector(limit=clients, force_close=False)
    headers = {"User-Agent": "MorducTeleGuide/0.1"}
    async with aiohttp.ClientSession(connector=connector, headers=headers) as session:

        async def one_client(offset: int) -> None:
            nonlocal errors, done
            i = offset
            while time.monotonic() < deadline:
                url = urls[i % len(urls)]
                i += 1
                t0 = time.perf_counter()
                try:
                    async with session.get(url) as response:
                        await response.read()
                        if response.status >= 500:
                            errors += 1
                except (aiohttp.ClientError, TimeoutError):
                    errors += 1
                latencies.append((time.perf_counter() - t0) * 1000.0)
                by_url[url].append(latencies[-1])
                done += 1

        t0 = time.monotonic()
        await asyncio.gather(*(one_client(k) for k in range(clients)))
        elapsed = time.monotonic() - t0
    return LoadResult(done, errors, elapsed, latencies, by_url)
