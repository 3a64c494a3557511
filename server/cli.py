"""``morduc-server``: serve the Morduc protocol (simulated robot by default)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from commandline.parser import OneLineParser
from commandline.runtime import quiet_opencv
from server.cliargs import default_note
from server.config import ServerSettings, SettingsError, load_settings
from server.errors import RobotError
from server.sources.registry import options_help

SPEC_KINDS = ("camera", "laser", "drive")
"""The settings that are source specs: their help lists what each scheme takes after '?'."""

log = logging.getLogger(__name__)


def _flag_type(annotation: Any) -> Any:
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and args:
        annotation = args[0]
    if typing.get_origin(annotation) is typing.Literal:
        return str
    return annotation if annotation in (int, float, str, Path) else str


def build_parser() -> argparse.ArgumentParser:
    """Flags for every setting; each also reads from ``--config`` and ``MORDUC_<NAME>``."""
    parser = OneLineParser(
        prog="morduc-server",
        description="The Morduc robot server: every Morduc service over HTTP. With no "
        "arguments it serves the simulated robot in scene 'lab' on 127.0.0.1:8080. Each "
        "option can also come from --config FILE.toml (key = option name with underscores) "
        "or the environment (MORDUC_<NAME>); flags win over the environment, which wins "
        "over the file.",
    )
    parser.add_argument("--config", type=Path, default=None, help="TOML settings file")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    for name, info in ServerSettings.model_fields.items():
        text = info.description or ""
        if name in SPEC_KINDS:
            text += (
                "; options after '?' (key=value&...) override their flags for this source, "
                f"one value for every sim source: {options_help(name)}"
            )
        choices = None
        if typing.get_origin(info.annotation) is typing.Literal:
            choices = list(typing.get_args(info.annotation))
        parser.add_argument(
            "--" + name.replace("_", "-"),
            dest=name,
            type=_flag_type(info.annotation),
            choices=choices,
            default=None,
            metavar=None if choices else name.upper(),
            help=default_note(text, info.default),
        )
    return parser


async def serve(settings: ServerSettings, ready: asyncio.Event | None = None) -> None:
    """Run the server until SIGINT/SIGTERM; sources are opened before the port is."""
    from server.app import STATE, make_app
    from server.sites import start_site

    app = make_app(settings)
    runner, site = await start_site(app, settings)
    settings = app[STATE].settings  # with the specs' options in force
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        where = []
        for address in runner.addresses:
            if isinstance(address, str):  # the --unix socket's path
                where.append(f"unix:{address}")
            elif not where or where[0].startswith("unix:"):  # the first TCP address
                host, port = address[0], address[1]
                shown = f"[{host}]" if ":" in host else host
                also = " (IPv4 too)" if site.dual_stack else ""
                where.insert(0, f"http://{shown}:{port}/{also}")
        print(
            f"morduc-server: serving {' and '.join(where)} (camera {settings.camera}, "
            f"laser {settings.laser}, scene {settings.scene})",
            flush=True,
        )
        if ready is not None:
            ready.set()
        await stop.wait()
    finally:
        await runner.cleanup()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for a bad setting or source)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    quiet_opencv(args.verbose > 0)
    flags = {k: v for k, v in vars(args).items() if k in ServerSettings.model_fields}
    try:
        settings = load_settings(args.config, **flags)
        asyncio.run(serve(settings))
    except (SettingsError, RobotError) as err:  # a bad setting, source, scene or device
        print(f"morduc-server: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(
            f"morduc-server: cannot serve on {args.host or '127.0.0.1'}:"
            f"{args.port if args.port is not None else 8080}: {err.strerror or err}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
