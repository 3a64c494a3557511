"""What the fetching and replaying commands share: the output folder, the plan of
resources and its paced fetching, the bad-reply budget, the exit code, and one session runner
that turns errors into one line.
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from collections.abc import AsyncGenerator, Coroutine, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from client.config import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    ClientConfig,
    GiveUpError,
    UsageError,
)
from client.output import FrameWriter, RunStats
from client.pacing import Pacer
from client.plan import FetchError, drive_plan, parse_server_url
from protocol.camera import StereoHeadModel
from protocol.errors import ProtocolError, StatusError
from protocol.resources import Resource

if TYPE_CHECKING:  # the HTTP client and the bag writer load only where a command uses them
    from client.camera import KnownCamera
    from client.fetch import Fetched, Fetcher
    from client.rosbag import DriveBag

logger = logging.getLogger(__name__)


def require_out(config: ClientConfig) -> Path:
    if config.out is None:
        raise UsageError("--out DIR is required (or out = ... in the config)")
    return config.out


def frame_writer(out: Path) -> FrameWriter:
    try:
        return FrameWriter(out)
    except OSError as err:
        raise UsageError(f"cannot write to --out {out}: {err.strerror or err}") from err


def plan_of(config: ClientConfig) -> tuple[Iterator[Resource], int | None]:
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


async def fetch_plan(
    fetcher: Fetcher,
    plan: Iterable[Resource],
    config: ClientConfig,
    stats: RunStats,
    pacer: Pacer,
    *,
    stop: asyncio.Event | None = None,
) -> AsyncGenerator[tuple[int, Fetched]]:
    """The plan's replies with their 1-based place in it, paced, until the plan is done,
    ``stop`` is set or ``--duration`` is up.

    A reply that cannot be framed is counted against the error budget and skipped; the
    retry counts are kept in ``stats``; each reply's TickCount teaches ``pacer``.
    """
    started = time.monotonic()
    for index, resource in enumerate(plan, start=1):
        if stop is not None and stop.is_set():
            return
        if config.duration is not None and time.monotonic() - started >= config.duration:
            return
        await pacer.wait(resource)
        try:
            fetched = await fetcher.fetch(resource)
        except ProtocolError as err:
            count_malformed(stats, config, resource.name, err)
            continue
        finally:
            stats.retries = fetcher.retried
            stats.busy_retries = fetcher.busy_retried
        pacer.observe(fetched.reply)
        yield index, fetched


def run_session(name: str, session: Coroutine[Any, Any, None], stats: RunStats) -> int:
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


def count_malformed(stats: RunStats, config: ClientConfig, what: str, err: object) -> None:
    """Log and count one bad reply or document: an HTTP refusal (:class:`StatusError`) or a
    malformed one, on one line naming ``what`` (once: not again when ``err`` names it).

    Both count against ``--max-errors``; past it, :class:`GiveUpError`.
    """
    text = str(err)
    line = text if text.startswith(f"{what}: ") else f"{what}: {text}"
    if isinstance(err, StatusError):
        stats.refused += 1
        logger.warning("refused %s", line)
    else:
        stats.malformed += 1
        logger.warning("malformed %s", line)
    if stats.bad > config.max_errors:
        raise GiveUpError(
            f"giving up after {stats.bad} bad replies ({stats.malformed} malformed, "
            f"{stats.refused} HTTP refusals; --max-errors {config.max_errors}); last: {err}"
        )


def count_camera_problem(stats: RunStats, config: ClientConfig, known: KnownCamera) -> None:
    """Count a camera model document that was there but could not be used, like a bad reply
    (:func:`count_malformed`); nothing when there was no such problem."""
    if known.problem is not None:
        count_malformed(stats, config, "camera model", known.problem)


def default_bag_name(now: float | None = None) -> Path:
    """``morduc_YYYY_MM_DD-HH_MM_SS`` (local time), as ``ros2 bag record`` names its own; no
    ``.bag`` suffix, which rosbags' ``AnyReader`` takes for a ROS 1 bag.

    >>> name = default_bag_name()
    >>> name.name.startswith("morduc_"), name.suffix
    (True, '')
    """
    when = time.localtime(time.time() if now is None else now)
    return Path(f"morduc_{time.strftime('%Y_%m_%d-%H_%M_%S', when)}")


def open_bag(
    path: Path | None, camera: StereoHeadModel | None = None, config: ClientConfig | None = None
) -> DriveBag | None:
    """The ROS 2 bag of ``--rosbag`` (``None`` without it), with ``config``'s ``--topics``,
    ``--max-rate`` and ``--max-pixels``; a bad folder is a usage error."""
    if path is None:
        return None
    from client.rosbag import BagError, DriveBag

    if config is None:
        config = ClientConfig()
    try:
        return DriveBag(
            path,
            camera,
            picks=config.topic_picks(),
            max_rate_hz=config.max_rate,
            max_pixels=config.max_pixels,
        )
    except BagError as err:
        raise UsageError(str(err)) from err


def exit_code(stats: RunStats, code: int) -> int:
    """The exit code of a fetching or replaying session that returned ``code``.

    130 when interrupted; 1 when replies came but none was usable (e.g. a web server that is
    not a Morduc server), as when the session itself failed.
    """
    if stats.interrupted:
        return EXIT_INTERRUPTED
    if code == EXIT_OK and stats.bad and not stats.frames:
        return EXIT_FAILED
    return code


def gives_up_on(
    stats: RunStats,
    config: ClientConfig,
    command: str,
    what: Path | str,
    err: OSError | ProtocolError,
) -> bool:
    """Count one unreadable recorded reply or document (``what``: its file, or what it is);
    ``True``, said on stderr, past ``--max-errors``."""
    reason = err.strerror if isinstance(err, OSError) and err.strerror else err
    try:
        count_malformed(stats, config, str(what), reason)
    except GiveUpError as gave_up:
        print(f"morduc-client {command}: {gave_up}", file=sys.stderr)
        return True
    return False
