"""``morduc-client teleguide``: serve the console page and link it to the robot until Ctrl-C."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from pathlib import Path

from client.config import UsageError
from client.output import RunStats
from client.session import frame_writer, open_bag, run_session
from client.teleguide.options import TeleguideConfig
from client.teleguide.server import make_app, serve
from client.teleguide.session import RobotSession

NAME = "morduc-client teleguide"


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The console's own flags (the fusion flags and --out/--config are added beside them)."""
    parser.add_argument(
        "--url", metavar="URL", help="the Morduc server, e.g. http://127.0.0.1:8080"
    )
    parser.add_argument("--host", metavar="ADDR", help="address of the console (default 127.0.0.1)")
    parser.add_argument("--port", type=int, metavar="P", help="port of the console (default 8090)")
    parser.add_argument("--token", metavar="T", help="X-Morduc-Token sent with every move")
    parser.add_argument(
        "--repeat-hz",
        type=float,
        metavar="HZ",
        help="moves a second while a key is held (default 5, never above the robot's move rate)",
    )
    parser.add_argument("--backoff", type=float, metavar="S", help="first reconnect delay")
    parser.add_argument("--timeout", type=float, metavar="S", help="seconds to wait for a reply")
    parser.add_argument(
        "--rosbag", type=Path, metavar="DIR", help="write a ROS 2 bag (MCAP) of the drive as well"
    )


def _say(text: str) -> None:
    print(f"{NAME}: {text}", file=sys.stderr, flush=True)


async def _console(config: TeleguideConfig, stats: RunStats) -> None:
    writer = frame_writer(config.out) if config.out is not None else None
    bag = open_bag(config.rosbag)
    session = RobotSession(config, writer, notice=_say, bag=bag)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    runner = None
    try:
        runner, port = await serve(make_app(session, config.host), config.host, config.port)
        await session.start()
        shown = f"[{config.host}]" if ":" in config.host else config.host
        _say(f"console on http://{shown}:{port}/ driving {config.url} (Ctrl-C stops)")
        await stop.wait()  # Ctrl-C is how a console ends: exit 0
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
        if runner is not None:
            await runner.cleanup()
        await session.stop()
        stats.frames = session.state.counters["fused"]
        if writer is not None:
            writer.close()
        if bag is not None:
            bag.close()


def run_teleguide(config: TeleguideConfig) -> int:
    """``morduc-client teleguide``: the console until Ctrl-C or SIGTERM; the exit code."""
    if config.url is None:
        raise UsageError("--url is required (or url = ... in the config)")
    stats = RunStats()
    code = run_session("teleguide", _console(config, stats), stats)
    if config.out is not None:
        print(stats.summary(config.out))
    return code
