"""``morduc-client teleguide``: serve the console page and link it to the robot until Ctrl-C."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys

from client.camera import read_camera_model
from client.config import UsageError
from client.output import RunStats
from client.session import frame_writer, open_bag, run_session
from client.teleguide.options import TeleguideConfig
from client.teleguide.server import make_app, serve
from client.teleguide.session import RobotSession

NAME = "morduc-client teleguide"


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
    if config.camera_model is not None:  # a bad file is one line now, not a silent thesis later
        read_camera_model(config.camera_model, config.max_json_bytes)
    stats = RunStats()
    code = run_session("teleguide", _console(config, stats), stats)
    if config.out is not None:
        print(stats.summary(config.out))
    return code
