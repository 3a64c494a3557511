"""The client's subcommands on the command line: ``run``, ``replay``, ``record``, ``teleguide``.

Each command lives in its own module (:mod:`client.run`, :mod:`client.replay`,
:mod:`client.record`, :mod:`client.teleguide.command`); this one only declares their flags
and turns a :class:`~client.config.UsageError` into one line and exit code 2.
"""

from __future__ import annotations

import argparse
import enum
import importlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from client.config import (
    IMAGE_SERVICES,
    ClientConfig,
    ConfigT,
    UsageError,
    load_config,
)
from client.decode import resource_arg
from client.fusion import FusionOptions
from client.pipeline import MAX_FRAME_PIXELS
from client.teleguide.options import TELEGUIDE_TABLE, TeleguideConfig, add_flags
from commandline.parser import EXIT_USAGE
from protocol.resources import Service


def _command(
    name: str,
    target: str,
    model: type[ConfigT] = ClientConfig,  # type: ignore[assignment]
    table: str | None = None,
    operands: Callable[[argparse.Namespace], tuple[Any, ...]] = lambda args: (),
) -> Callable[[argparse.Namespace], int]:
    """A subcommand's handler: merge its options, call ``target`` (``module:function``, taking
    the config and ``operands(args)``), turn bad input into one line and exit code 2.

    The module is imported only when its command runs: each command loads what it uses
    (``replay`` never loads the HTTP client).
    """
    module, _, function = target.partition(":")

    def handler(args: argparse.Namespace) -> int:
        try:
            config = load_config(args, model, table)
            run = getattr(importlib.import_module(module), function)
            return int(run(config, *operands(args)))
        except UsageError as err:
            print(f"morduc-client {name}: {err}", file=sys.stderr)
            return EXIT_USAGE

    return handler


def with_default(text: str, value: object) -> str:
    """``text (default X)``, or ``text (...; default X)`` when it ends in parentheses."""
    if text.endswith(")"):
        return f"{text[:-1]}; default {value})"
    return f"{text} (default {value})"


def _default(name: str) -> str:
    """`` (default X)`` for a help text, from the one place the default is set."""
    value = ClientConfig.model_fields[name].default
    return with_default("", getattr(value, "value", value))


def _add_common(parser: argparse.ArgumentParser, out: bool = True) -> None:
    if out:
        parser.add_argument("--out", type=Path, metavar="DIR", help="output directory")
    parser.add_argument(
        "--config", type=Path, metavar="FILE.toml", help="options file (flags win over it)"
    )
    parser.add_argument(
        "--max-errors",
        type=int,
        metavar="N",
        help="bad replies and documents (malformed, or refused with a 4xx/5xx) tolerated "
        "before giving up" + _default("max_errors"),
    )
    parser.add_argument(
        "--max-json-bytes",
        type=int,
        metavar="N",
        help="refuse a JSON document (/camera.json, a recording's camera.json, a record.jsonl "
        "line) longer than N bytes, reading no further" + _default("max_json_bytes"),
    )


def _add_max_pixels(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    parser.add_argument(
        "--max-pixels",
        type=int,
        metavar="N",
        help="refuse a camera frame that declares more pixels, before decoding it "
        f"(default {MAX_FRAME_PIXELS}: four 1280x960 stereo frames)",
    )


def _add_fetching(parser: argparse.ArgumentParser, services: Sequence[Service]) -> None:
    parser.add_argument(
        "--url", metavar="URL", help="the Morduc server, e.g. http://127.0.0.1:8080"
    )
    parser.add_argument(
        "--service",
        choices=[s.value for s in services],
        help="the service to request" + _default("service"),
    )
    moves = parser.add_mutually_exclusive_group()
    moves.add_argument(
        "--moves",
        metavar="fow,fow,lft,...",
        help="one move per frame: fow, bak, lft, rgh, or none for a still frame",
    )
    moves.add_argument(
        "--moves-file", type=Path, metavar="F", help="a file of moves (# starts a comment)"
    )
    length = parser.add_mutually_exclusive_group()
    length.add_argument(
        "--frames",
        type=int,
        metavar="N",
        help="frames to fetch (default: one per move, else until Ctrl-C)",
    )
    length.add_argument(
        "--duration", type=float, metavar="S", help="seconds to run (default: until done)"
    )
    parser.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="at most HZ requests a second (default: the server's frame rate, seen from its "
        "TickCount steps, and moves at most 8 a second)",
    )
    parser.add_argument(
        "--retries",
        type=int,
        metavar="N",
        help="retries of a connection error or a 429/503" + _default("retries"),
    )
    parser.add_argument(
        "--backoff",
        type=float,
        metavar="S",
        help="first retry delay in seconds, doubling; a Retry-After wins" + _default("backoff"),
    )
    parser.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="seconds to wait for a reply" + _default("timeout"),
    )
    parser.add_argument(
        "--token",
        metavar="TOKEN",
        help="the server's --move-token, sent as X-Morduc-Token with each move",
    )


def _metavar(name: str, annotation: Any) -> str:
    for unit in ("mm", "px", "deg"):
        if name.endswith("_" + unit):
            return unit.upper()
    return "N" if annotation is int else "X"


def _add_fusion(parser: argparse.ArgumentParser) -> None:
    frames = parser.add_argument_group("frames")
    frames.add_argument(
        "--jpeg-quality",
        type=int,
        metavar="Q",
        help="quality of the augmented JPEGs, 1-100" + _default("jpeg_quality"),
    )
    _add_max_pixels(frames)
    group = parser.add_argument_group("fusion options (thesis chapter 5)")
    group.add_argument(
        "--camera-model",
        type=Path,
        metavar="FILE",
        help="the head's camera.json for --registration camera (default: the server's "
        "/camera.json for run, the recording's camera.json for replay)",
    )
    for name, info in FusionOptions.model_fields.items():
        annotation = info.annotation
        flag = "--" + name.replace("_", "-")
        if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
            choices = [member.value for member in annotation]
            group.add_argument(
                flag,
                dest=f"fusion_{name}",
                choices=choices,
                help=with_default(info.description or "", info.default.value),
            )
            continue
        flag_type: Any = annotation if annotation in (int, float) else str
        group.add_argument(
            flag,
            dest=f"fusion_{name}",
            type=flag_type,
            metavar=_metavar(name, annotation),
            help=with_default(info.description or "", info.default),
        )


def add_parsers(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``run``, ``replay`` and ``record`` on the client's command line."""
    run = subparsers.add_parser(
        "run",
        help="fetch frames live, fuse the laser onto them, write augmented JPEGs",
        description="Fetch frames from a Morduc server, fuse the laser onto the camera image "
        "(thesis 4.3-4.5) and write DIR/frame_000001.jpg, ... and DIR/frames.jsonl. "
        "Without --frames or --duration: one frame per move, or until Ctrl-C.",
    )
    _add_fetching(run, IMAGE_SERVICES)
    _add_common(run)
    run.add_argument(
        "--mjpeg-port",
        type=int,
        metavar="P",
        help="re-serve the augmented stream for a browser on this port",
    )
    run.add_argument(
        "--mjpeg-host",
        metavar="ADDR",
        help="address of the MJPEG re-server" + _default("mjpeg_host"),
    )
    _add_rosbag(run)
    _add_fusion(run)
    run.set_defaults(func=_command("run", "client.run:run_live"))

    replay = subparsers.add_parser(
        "replay",
        help="the same fusion over recorded .http replies",
        description="Fuse recorded raw replies (files, or directories of *.http) and write "
        "DIR/frame_000001.jpg, ... and DIR/frames.jsonl; malformed ones are reported and "
        "skipped.",
    )
    replay.add_argument("inputs", nargs="+", metavar="FILES_OR_DIR", help=".http replies")
    replay.add_argument(
        "--resource",
        type=resource_arg,
        default=None,
        help="the resource every reply answers (default: from the file name)",
    )
    _add_common(replay)
    _add_fusion(replay)
    replay.set_defaults(
        func=_command(
            "replay", "client.replay:run_replay", operands=lambda a: (a.inputs, a.resource)
        )
    )

    record = subparsers.add_parser(
        "record",
        help="save raw replies as .http files, byte for byte as received",
        description="Send the thesis's request for each move and save each reply exactly as "
        "received (status line, headers, blank line, body) as DIR/000001_<resource>.http, "
        "with DIR/record.jsonl listing them.",
    )
    _add_fetching(record, list(Service))
    record.add_argument(
        "--resources",
        metavar="R,R,...",
        help="the exact resources to request in order, any service, move and extension "
        "(e.g. laser.txt,laser.fow.txt,stereo.lft.jpg); instead of --service/--moves/--frames",
    )
    _add_common(record)
    _add_rosbag(record)
    _add_max_pixels(record)
    record.set_defaults(func=_command("record", "client.record:run_record"))

    teleguide = subparsers.add_parser(
        "teleguide",
        help="drive the robot from a browser while watching the augmented view",
        description="Serve the teleguide console on http://127.0.0.1:8090/: the live augmented "
        "view, keys and buttons that move the robot (arrows/WASD, 1/2/3 modes, E eye, Space "
        "stops), telemetry, a laser map and the options form. Ctrl-C stops.",
    )
    add_flags(teleguide)
    _add_common(teleguide)
    _add_fusion(teleguide)
    teleguide.set_defaults(
        func=_command(
            "teleguide", "client.teleguide.command:run_teleguide", TeleguideConfig, TELEGUIDE_TABLE
        )
    )

    convert = subparsers.add_parser(
        "convert",
        help="an .http recording as a ROS 2 bag (MCAP) for ros2 bag play, RViz and Foxglove",
        description="Write the recorded replies of RECORDING_DIR (or .http files) as a ROS 2 "
        "bag in MCAP storage: /scan, /stereo_scan, /odom, /bumpers, /motion, the camera "
        "images and /tf_static (from camera.json beside the recording).",
    )
    convert.add_argument("inputs", nargs="+", metavar="RECORDING_DIR", help=".http replies")
    convert.add_argument(
        "--camera-model",
        type=Path,
        metavar="FILE",
        help="camera.json to place the eyes (default: camera.json in the recording)",
    )
    _add_rosbag(convert, required=True)
    _add_common(convert, out=False)
    _add_max_pixels(convert)
    convert.set_defaults(
        func=_command(
            "convert", "client.convert:run_convert", operands=lambda a: (a.inputs, a.rosbag)
        )
    )
    _add_foxglove(subparsers)


def _add_foxglove(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``foxglove``: the robot live in Foxglove (this block and the bag's are stream bags')."""
    from client.foxglove.options import DEFAULT_FOXGLOVE_PORT, FoxgloveConfig
    from client.ros.topics import PICKS

    foxglove = subparsers.add_parser(
        "foxglove",
        help="the robot live in Foxglove: its topics over the Foxglove WebSocket protocol, "
        "teleop on /cmd_vel",
        description="Serve the robot's topics as a ROS 2 bag holds them (same names, ros2msg "
        "schemas, CDR, stamps) plus /diagnostics over the Foxglove WebSocket protocol, and "
        "turn each geometry_msgs/msg/Twist a client publishes on /cmd_vel (json or cdr) into "
        "one step of the robot, its verdict on /motion. Ctrl-C stops.",
    )
    foxglove.add_argument(
        "--url", metavar="URL", help="the Morduc server, e.g. http://127.0.0.1:8080"
    )
    foxglove.add_argument(
        "--port",
        type=int,
        metavar="P",
        help=f"port of the Foxglove WebSocket server (default {DEFAULT_FOXGLOVE_PORT}; 0: any)",
    )
    foxglove.add_argument(
        "--host", metavar="ADDR", help="address it listens on (default 127.0.0.1)"
    )
    foxglove.add_argument(
        "--token", metavar="T", help="the server's --move-token, sent with each step"
    )
    foxglove.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="at most HZ frames a second (default: the robot's frame rate)",
    )
    foxglove.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="seconds to wait for a reply" + _default("timeout"),
    )
    foxglove.add_argument(
        "--config", type=Path, metavar="FILE.toml", help="options file (flags win over it)"
    )
    _add_max_pixels(foxglove)
    foxglove.add_argument(
        "--max-json-bytes",
        type=int,
        metavar="N",
        help="refuse a JSON document (/camera.json, /drive.json, /status.json, /scan.json) "
        "longer than N bytes, reading no further" + _default("max_json_bytes"),
    )
    group = foxglove.add_argument_group("topics")
    _add_topic_flags(group, ", ".join(PICKS))
    foxglove.set_defaults(
        func=_command("foxglove", "client.foxglove.command:run_foxglove", FoxgloveConfig)
    )


def _add_rosbag(parser: argparse.ArgumentParser, required: bool = False) -> None:
    """The bag's flags, together: ``--rosbag [DIR]``, ``--topics``, ``--max-rate``."""
    from client.ros.topics import PICKS

    bag = parser.add_argument_group("ROS 2 bag (docs/bags.md)")
    bag.add_argument(
        "--rosbag",
        type=Path,
        metavar="DIR",
        nargs="?",
        const=_bag_name(),
        required=required,
        help="write a ROS 2 bag (MCAP) into this new folder"
        + ("" if required else " as well")
        + " (without DIR: morduc_<date>-<time>; a name ending in .bag is read as ROS 1 by "
        "rosbags)",
    )
    _add_topic_flags(bag, ", ".join(PICKS))


def _add_topic_flags(group: argparse._ArgumentGroup, picks: str) -> None:
    group.add_argument(
        "--topics",
        metavar="T,T,...",
        help=f"the topics to write: {picks}, or all (default: every one but stereo; "
        "each image's camera_info goes with it, /tf_static always)",
    )
    group.add_argument(
        "--max-rate",
        type=float,
        metavar="HZ",
        help="at most HZ messages a second on each sensor topic (default: every one)",
    )


def _bag_name() -> Path:
    from client.session import default_bag_name

    return default_bag_name()
