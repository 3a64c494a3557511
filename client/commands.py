"""``morduc-client run | replay | record``: the teleguide client's working subcommands.

``run`` fetches frames live and writes augmented JPEGs; ``replay`` runs the same fusion over
recorded ``.http`` replies; ``record`` saves raw replies byte for byte. Options come from
flags, else ``--config FILE.toml`` (the same names with underscores; fusion options under
``[fusion]``), else the defaults. Bad input ends with one clear line, never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import enum
import json
import logging
import signal
import sys
import time
import tomllib
from collections.abc import Callable, Coroutine, Iterator, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from client.decode import resource_arg, resource_of
from client.fetch import (
    Fetched,
    FetchError,
    HttpFetcher,
    RawFetcher,
    RetryPolicy,
    drive_plan,
    parse_moves,
    parse_server_url,
    read_moves_file,
)
from client.fusion import FusionOptions
from client.output import FrameWriter, MjpegServer, Progress, RunStats
from client.pipeline import DEFAULT_JPEG_QUALITY, process_reply
from protocol.errors import ProtocolError
from protocol.reply import MorducReply, parse_reply
from protocol.resources import Extension, Move, Resource, Service, parse_resource

logger = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
RECORD_INDEX = "record.jsonl"
IMAGE_SERVICES = (Service.DATILASERANDIMG, Service.STEREO, Service.LASERIMG, Service.LASER)
"""The services ``run`` can turn into frames (``datilaserandimg`` is the fused one)."""


class UsageError(ValueError):
    """Bad input from the command line or the config file (exit code 2)."""


class GiveUpError(RuntimeError):
    """More malformed replies than ``--max-errors`` allows."""


class ClientConfig(BaseModel):
    """Everything a client command can be told, from ``--config`` and the flags."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    url: str | None = Field(None, description="the Morduc server, http://host:port")
    service: Service = Field(Service.DATILASERANDIMG, description="the service to request")
    moves: str | list[str] | None = Field(None, description="moves, e.g. fow,fow,lft")
    moves_file: Path | None = Field(None, description="a file of moves")
    resources: str | list[str] | None = Field(
        None, description="record: the exact resources to request, e.g. laser.fow.txt,stereo.jpg"
    )
    frames: int | None = Field(None, gt=0, description="frames to fetch")
    duration: float | None = Field(None, gt=0, description="seconds to run")
    rate: float | None = Field(None, gt=0, description="at most this many requests a second")
    out: Path | None = Field(None, description="output directory")
    jpeg_quality: int = Field(DEFAULT_JPEG_QUALITY, ge=1, le=100, description="JPEG quality")
    mjpeg_port: int | None = Field(None, ge=0, le=65535, description="MJPEG re-server port")
    mjpeg_host: str = Field("127.0.0.1", description="MJPEG re-server address")
    max_errors: int = Field(10, ge=0, description="malformed replies tolerated before giving up")
    retries: int = Field(5, ge=0, description="retries of a connection error")
    backoff: float = Field(0.2, ge=0, description="first retry delay in s, doubling")
    timeout: float = Field(10.0, gt=0, description="seconds to wait for one reply")
    fusion: FusionOptions = Field(default_factory=FusionOptions)

    @property
    def retry_policy(self) -> RetryPolicy:
        """The fetchers' retry policy."""
        return RetryPolicy(retries=self.retries, backoff_s=self.backoff, timeout_s=self.timeout)

    def move_list(self) -> list[Move | None]:
        """The moves of ``moves`` or ``moves_file``; :class:`UsageError` on a bad one."""
        if self.moves is not None and self.moves_file is not None:
            raise UsageError("give --moves or --moves-file, not both")
        try:
            if self.moves_file is not None:
                return read_moves_file(self.moves_file)
            if isinstance(self.moves, list):
                return parse_moves(",".join(self.moves))
            return parse_moves(self.moves or "")
        except OSError as err:
            raise UsageError(f"cannot read moves file {self.moves_file}: {err.strerror}") from err
        except ValueError as err:
            raise UsageError(str(err)) from err

    def resource_list(self) -> list[Resource] | None:
        """The resources of ``resources`` (any service, move and extension), else ``None``."""
        if self.resources is None:
            return None
        for option in ("moves", "moves_file", "frames", "service"):
            if option in self.model_fields_set:
                flag = "--" + option.replace("_", "-")
                raise UsageError(f"give --resources or {flag}, not both")
        words = self.resources if isinstance(self.resources, list) else [self.resources]
        names = [name for word in words for name in word.replace(",", " ").split()]
        if not names:
            raise UsageError("--resources names no resource")
        try:
            return [parse_resource(name) for name in names]
        except ProtocolError as err:
            raise UsageError(str(err)) from err


_RUN_KEYS = (
    "url",
    "service",
    "moves",
    "moves_file",
    "resources",
    "frames",
    "duration",
    "rate",
    "out",
    "jpeg_quality",
    "mjpeg_port",
    "mjpeg_host",
    "max_errors",
    "retries",
    "backoff",
    "timeout",
)


def _validation_message(err: ValidationError) -> str:
    problems = []
    for error in err.errors():
        where = ".".join(str(part) for part in error["loc"])
        message = error["msg"].removeprefix("Value error, ")
        problems.append(f"{where}: {message}" if where else message)
    return "; ".join(problems)


def load_config(args: argparse.Namespace) -> ClientConfig:
    """Merge the defaults, ``--config FILE.toml`` and the flags (flags win)."""
    data: dict[str, Any] = {}
    if args.config is not None:
        try:
            data = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
        except OSError as err:
            raise UsageError(f"cannot read config {args.config}: {err.strerror}") from err
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise UsageError(f"config {args.config} is not TOML: {err}") from err
    fusion = dict(data.pop("fusion", None) or {})
    for name in _RUN_KEYS:
        value = getattr(args, name, None)
        if value is not None:
            data[name] = value
    for name in FusionOptions.model_fields:
        value = getattr(args, f"fusion_{name}", None)
        if value is not None:
            fusion[name] = value
    try:
        return ClientConfig(**data, fusion=fusion)
    except ValidationError as err:
        where = f"config {args.config}: " if args.config is not None else ""
        raise UsageError(where + _validation_message(err)) from err
    except TypeError as err:
        raise UsageError(f"config {args.config}: {err}") from err


# The live run.


class _Run:
    """One live run: a fetching task feeding a processing loop, two frames in flight."""

    def __init__(self, config: ClientConfig, writer: FrameWriter, stats: RunStats) -> None:
        self.config = config
        self.writer = writer
        self.stats = stats
        self.stop = asyncio.Event()
        self.fetcher = HttpFetcher(parse_server_url(config.url or ""), config.retry_policy)
        self.mjpeg: MjpegServer | None = None

    def malformed(self, what: str, err: Exception) -> None:
        """Log, count and maybe give up on a malformed reply."""
        self.stats.malformed += 1
        logger.warning("skipped %s: %s", what, err)
        if self.stats.malformed > self.config.max_errors:
            raise GiveUpError(
                f"giving up after {self.stats.malformed} malformed replies "
                f"(--max-errors {self.config.max_errors}); last: {err}"
            )

    async def produce(self, queue: asyncio.Queue[Fetched | None], plan: Iterator[Resource]) -> None:
        """Fetch the plan's resources, paced by ``rate``, until done, stopped or out of time."""
        config = self.config
        started = time.monotonic()
        try:
            for count, resource in enumerate(plan):
                if self.stop.is_set():
                    break
                now = time.monotonic()
                if config.duration is not None and now - started >= config.duration:
                    break
                if config.rate is not None:
                    await asyncio.sleep(max(0.0, started + count / config.rate - now))
                try:
                    fetched = await self.fetcher.fetch(resource)
                except ProtocolError as err:
                    self.malformed(resource.name, err)
                    continue
                finally:
                    self.stats.retries = self.fetcher.retried
                await queue.put(fetched)
        finally:
            await queue.put(None)

    async def consume(self, queue: asyncio.Queue[Fetched | None], progress: Progress) -> None:
        """Fuse and write each fetched reply."""
        config = self.config
        while (fetched := await queue.get()) is not None:
            try:
                frame = await asyncio.to_thread(
                    process_reply,
                    fetched.reply,
                    fetched.resource,
                    config.fusion,
                    config.jpeg_quality,
                    fetched.elapsed_s,
                )
            except ProtocolError as err:
                self.malformed(fetched.resource.name, err)
                continue
            await asyncio.to_thread(self.writer.write, frame.jpeg, frame.record)
            self.stats.frames += 1
            progress.update(self.stats)
            if self.mjpeg is not None:
                await self.mjpeg.publish(frame.jpeg)

    async def main(self, plan: Iterator[Resource], total: int | None) -> None:
        """Run until the plan is done, Ctrl-C, the duration or an error."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):  # a service manager stops with SIGTERM
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._interrupt)
        progress = Progress(total, "morduc-client run")
        queue: asyncio.Queue[Fetched | None] = asyncio.Queue(maxsize=2)
        try:
            if self.config.mjpeg_port is not None:
                self.mjpeg = MjpegServer(self.config.mjpeg_host, self.config.mjpeg_port)
                await self.mjpeg.start()
                print(f"morduc-client: augmented stream on {self.mjpeg.url}", file=sys.stderr)
            async with self.fetcher:
                producer = asyncio.create_task(self.produce(queue, plan))
                try:
                    await self.consume(queue, progress)
                except BaseException:
                    producer.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await producer
                    raise
                await producer
        finally:
            progress.close()
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            if self.mjpeg is not None:
                await self.mjpeg.stop()

    def _interrupt(self) -> None:
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stats.interrupted = True
        self.stop.set()
        logger.warning("interrupted: finishing the frame in flight (Ctrl-C again to quit now)")


def _require_out(config: ClientConfig) -> Path:
    if config.out is None:
        raise UsageError("--out DIR is required (or out = ... in the config)")
    return config.out


def _frame_writer(out: Path) -> FrameWriter:
    try:
        return FrameWriter(out)
    except OSError as err:
        raise UsageError(f"cannot write to --out {out}: {err.strerror or err}") from err


def _plan(config: ClientConfig) -> tuple[Iterator[Resource], int | None]:
    if config.url is None:
        raise UsageError("--url is required (or url = ... in the config)")
    try:
        parse_server_url(config.url)
    except ValueError as err:
        raise UsageError(str(err)) from err
    resources = config.resource_list()
    if resources is not None:
        return iter(resources), len(resources)
    moves = config.move_list()
    if config.frames is not None and config.duration is not None:
        raise UsageError("give --frames or --duration, not both")
    total = config.frames
    if total is None and config.duration is None and moves:
        total = len(moves)
    return drive_plan(config.service, moves, total if config.duration is None else None), total


def _run_session(name: str, session: Coroutine[Any, Any, None], stats: RunStats) -> int:
    """Run one fetching session; its errors become one line and an exit code."""
    try:
        asyncio.run(session)
    except (FetchError, GiveUpError) as err:
        print(f"morduc-client {name}: {err}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as err:
        print(f"morduc-client {name}: {err.strerror or err}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        stats.interrupted = True
    return EXIT_OK


def run_live(config: ClientConfig) -> int:
    """``morduc-client run``: fetch, fuse and write until done; returns the exit code."""
    out = _require_out(config)
    plan, total = _plan(config)
    stats = RunStats()
    with _frame_writer(out) as writer:
        code = _run_session("run", _Run(config, writer, stats).main(plan, total), stats)
    print(stats.summary(out))
    if stats.interrupted:
        return EXIT_INTERRUPTED
    if code == EXIT_OK and stats.malformed and not stats.frames:
        return EXIT_FAILED  # e.g. a web server that is not a Morduc server
    return code


# Offline replay.


def replay_files(inputs: Sequence[str]) -> list[Path]:
    """The ``.http`` files named, directories expanded with their subdirectories (sorted).

    Raises :class:`UsageError` if there are none.
    """
    files: list[Path] = []
    for name in inputs:
        path = Path(name)
        if path.is_dir():
            files += sorted(path.rglob("*.http"))
        elif path.is_file():
            files.append(path)
        else:
            raise UsageError(f"no such file or directory: {name}")
    if not files:
        raise UsageError(f"no .http replies in {', '.join(inputs)}")
    return files


def _replayed_resource(reply: MorducReply, path: Path, override: Resource | None) -> Resource:
    if override is not None:
        return override
    resource = resource_of(reply, path)
    if resource is not None:
        return resource
    if reply.header("data") is not None:
        return Resource(Service.DATILASERANDIMG, None, Extension.JPG)
    return Resource(Service.STEREO, None, Extension.JPG)


def run_replay(config: ClientConfig, inputs: Sequence[str], override: Resource | None) -> int:
    """``morduc-client replay``: the same fusion over recorded replies."""
    out = _require_out(config)
    files = replay_files(inputs)
    stats = RunStats()
    progress = Progress(len(files), "morduc-client replay")
    code = EXIT_OK
    with _frame_writer(out) as writer:
        try:
            for path in files:
                try:
                    reply = parse_reply(path.read_bytes())
                    resource = _replayed_resource(reply, path, override)
                    if resource.extension is Extension.TXT:
                        # laser.txt has nothing to fuse: checked, counted, not written.
                        reply.check(resource)
                        stats.without_image += 1
                        logger.info("%s: %s has no image to fuse", path, resource.name)
                        continue
                    frame = process_reply(reply, resource, config.fusion, config.jpeg_quality)
                except (OSError, ProtocolError) as err:
                    reason = err.strerror if isinstance(err, OSError) and err.strerror else err
                    stats.malformed += 1
                    logger.warning("skipped %s: %s", path, reason)
                    if stats.malformed > config.max_errors:
                        print(
                            f"morduc-client replay: giving up after {stats.malformed} "
                            f"malformed replies (--max-errors {config.max_errors})",
                            file=sys.stderr,
                        )
                        code = EXIT_FAILED
                        break
                    continue
                writer.write(frame.jpeg, {"source": str(path), **frame.record})
                stats.frames += 1
                progress.update(stats)
        except KeyboardInterrupt:
            stats.interrupted = True
        finally:
            progress.close()
    print(stats.summary(out))
    if stats.interrupted:
        return EXIT_INTERRUPTED
    return code if stats.frames else EXIT_FAILED


# Recording raw replies.


async def _record(config: ClientConfig, out: Path, stats: RunStats) -> None:
    plan, total = _plan(config)
    progress = Progress(total, "morduc-client record")
    started = time.monotonic()
    try:
        async with RawFetcher(parse_server_url(config.url or ""), config.retry_policy) as fetcher:
            with (out / RECORD_INDEX).open("w", encoding="utf-8") as index:
                for count, resource in enumerate(plan, start=1):
                    now = time.monotonic()
                    if config.duration is not None and now - started >= config.duration:
                        break
                    if config.rate is not None:
                        await asyncio.sleep(max(0.0, started + (count - 1) / config.rate - now))
                    try:
                        fetched = await fetcher.fetch(resource)
                    except ProtocolError as err:
                        _count_malformed(stats, config, resource.name, err)
                        continue
                    finally:
                        stats.retries = fetcher.retried
                    raw = fetched.raw or b""
                    path = out / f"{count:06d}_{resource.name}.http"
                    path.write_bytes(raw)
                    problem = None
                    try:
                        fetched.reply.check(resource)
                    except ProtocolError as err:
                        problem = str(err)
                        _count_malformed(stats, config, path.name, err)
                    line = {
                        "index": count,
                        "file": path.name,
                        "resource": resource.name,
                        "status": fetched.reply.status,
                        "bytes": len(raw),
                        "fetch_ms": round(fetched.elapsed_s * 1000, 2),
                        "problem": problem,
                    }
                    index.write(json.dumps(line) + "\n")
                    index.flush()
                    stats.frames += 1
                    progress.update(stats)
    finally:
        progress.close()


def _count_malformed(stats: RunStats, config: ClientConfig, what: str, err: Exception) -> None:
    stats.malformed += 1
    logger.warning("malformed %s: %s", what, err)
    if stats.malformed > config.max_errors:
        raise GiveUpError(
            f"giving up after {stats.malformed} malformed replies "
            f"(--max-errors {config.max_errors}); last: {err}"
        )


def run_record(config: ClientConfig) -> int:
    """``morduc-client record``: save raw replies as ``.http`` files, byte for byte."""
    out = _require_out(config)
    _plan(config)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob("[0-9][0-9][0-9][0-9][0-9][0-9]_*.http"):
            stale.unlink()
    except OSError as err:
        raise UsageError(f"cannot write to --out {out}: {err.strerror or err}") from err
    stats = RunStats()
    code = _run_session("record", _record(config, out, stats), stats)
    print(stats.summary(out).replace("frames", "replies", 1))
    return EXIT_INTERRUPTED if stats.interrupted else code


# The command line.


Command = Callable[[ClientConfig, argparse.Namespace], int]


def _command(name: str, func: Command) -> Callable[[argparse.Namespace], int]:
    """Wrap a subcommand: merge its options, turn bad input into one line and exit code 2."""

    def handler(args: argparse.Namespace) -> int:
        try:
            config = load_config(args)
            return func(config, args)
        except UsageError as err:
            print(f"morduc-client {name}: {err}", file=sys.stderr)
            return EXIT_USAGE

    return handler


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, metavar="DIR", help="output directory")
    parser.add_argument(
        "--config", type=Path, metavar="FILE.toml", help="options file (flags win over it)"
    )
    parser.add_argument(
        "--max-errors",
        type=int,
        metavar="N",
        help="malformed replies tolerated before giving up (default 10)",
    )


def _add_fetching(parser: argparse.ArgumentParser, services: Sequence[Service]) -> None:
    parser.add_argument(
        "--url", metavar="URL", help="the Morduc server, e.g. http://127.0.0.1:8080"
    )
    parser.add_argument(
        "--service",
        choices=[s.value for s in services],
        help="the service to request (default datilaserandimg)",
    )
    moves = parser.add_mutually_exclusive_group()
    moves.add_argument("--moves", metavar="fow,fow,lft,...", help="one move per frame")
    moves.add_argument("--moves-file", type=Path, metavar="F", help="a file of moves")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--frames", type=int, metavar="N", help="frames to fetch")
    length.add_argument("--duration", type=float, metavar="S", help="seconds to run")
    parser.add_argument("--rate", type=float, metavar="HZ", help="at most HZ requests a second")
    parser.add_argument("--retries", type=int, metavar="N", help="retries of a connection error")
    parser.add_argument("--backoff", type=float, metavar="S", help="first retry delay, doubling")
    parser.add_argument("--timeout", type=float, metavar="S", help="seconds to wait for a reply")


def _metavar(name: str, annotation: Any) -> str:
    for unit in ("mm", "px", "deg"):
        if name.endswith("_" + unit):
            return unit.upper()
    return "N" if annotation is int else "X"


def _add_fusion(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("fusion options (thesis chapter 5)")
    group.add_argument("--jpeg-quality", type=int, metavar="Q", help="output JPEG quality")
    for name, info in FusionOptions.model_fields.items():
        annotation = info.annotation
        flag = "--" + name.replace("_", "-")
        if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
            choices = [member.value for member in annotation]
            group.add_argument(
                flag,
                dest=f"fusion_{name}",
                choices=choices,
                help=f"{info.description} (default {info.default.value})",
            )
            continue
        flag_type: Any = annotation if annotation in (int, float) else str
        group.add_argument(
            flag,
            dest=f"fusion_{name}",
            type=flag_type,
            metavar=_metavar(name, annotation),
            help=f"{info.description} (default {info.default})",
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
    run.add_argument("--mjpeg-host", metavar="ADDR", help="address of the MJPEG re-server")
    _add_fusion(run)
    run.set_defaults(func=_command("run", lambda config, args: run_live(config)))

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
        func=_command("replay", lambda config, args: run_replay(config, args.inputs, args.resource))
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
    record.set_defaults(func=_command("record", lambda config, args: run_record(config)))
