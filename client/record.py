"""``morduc-client record``: save raw replies as ``.http`` files, byte for byte as received."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

from client.camera import save_camera_model
from client.config import ClientConfig, UsageError
from client.fetch import Fetched, RawFetcher, fetch_camera_model
from client.output import Progress, RunStats
from client.pacing import Pacer, RepeatFilter
from client.plan import parse_server_url
from client.ros.feeds import DriveExtras
from client.rosbag import DriveBag
from client.session import (
    count_camera_problem,
    count_malformed,
    exit_code,
    fetch_plan,
    open_bag,
    plan_of,
    require_out,
    run_session,
)
from protocol.errors import ProtocolError

RECORD_INDEX = "record.jsonl"


class _Recorder:
    """One recording: each reply's bytes to a file and a line in ``record.jsonl``."""

    def __init__(
        self, config: ClientConfig, out: Path, stats: RunStats, bag: DriveBag | None = None
    ) -> None:
        self.config = config
        self.out = out
        self.stats = stats
        self.bag = bag
        self.bag_folder = out if bag is not None else None
        """With a bag, ``drive.json`` and ``stereo_scan.jsonl`` are kept here too (``convert``
        then writes the same bag); without one, only the replies are asked for."""
        self.pacer = Pacer(config.rate)
        self.repeats = RepeatFilter()

    async def main(self) -> None:
        config, stats = self.config, self.stats
        plan, total = plan_of(config)
        progress = Progress(total, "morduc-client record")
        url = parse_server_url(config.url or "")
        try:
            async with (
                RawFetcher(url, config.retry_policy, config.token) as fetcher,
                contextlib.aclosing(
                    fetch_plan(fetcher, plan, config, stats, self.pacer)
                ) as replies,
                DriveExtras(
                    fetcher.base_url,
                    config.timeout,
                    self.bag,
                    self.bag_folder,
                    config.max_json_bytes,
                ) as extras,
            ):
                known = await fetch_camera_model(
                    fetcher.base_url, config.retry_policy, config.max_json_bytes
                )
                count_camera_problem(stats, config, known)
                saved = save_camera_model(known, self.out)
                if self.bag is not None:
                    self.bag.camera = known.model
                kept = f"saved as {saved}" if saved is not None else f"none: {known.source}"
                print(f"morduc-client record: camera model {kept}", file=sys.stderr)
                with (self.out / RECORD_INDEX).open("w", encoding="utf-8") as index:
                    async for count, fetched in replies:
                        line = self.save(count, fetched)
                        if line is not None:
                            index.write(json.dumps(line) + "\n")
                            index.flush()
                            if line["problem"] is None:
                                await extras.after_reply()
                        progress.update(stats)
        finally:
            progress.close()

    def save(self, count: int, fetched: Fetched) -> dict[str, object] | None:
        """Write one reply's bytes, unless it repeats the frame saved last; its
        ``record.jsonl`` line (with its problem, if any)."""
        wall_time = time.time()
        raw = fetched.raw or b""
        resource, reply = fetched.resource, fetched.reply
        problem = None
        try:
            reply.check(resource)
        except ProtocolError as err:
            problem = err
        if problem is None and self.repeats.is_repeat(resource, reply):
            self.stats.repeats += 1
            return None
        path = self.out / f"{count:06d}_{resource.name}.http"
        path.write_bytes(raw)
        if problem is None and self.bag is not None:
            try:
                self.bag.add_reply(reply, resource, received_wall_s=wall_time)
            except ProtocolError as err:
                problem = err
        if problem is None:
            self.repeats.use(resource, reply)
            self.stats.frames += 1
        else:
            self.stats.kept_bad += 1
            count_malformed(self.stats, self.config, path.name, problem)
        return {
            "index": count,
            "file": path.name,
            "resource": resource.name,
            "status": reply.status,
            "bytes": len(raw),
            "fetch_ms": round(fetched.elapsed_s * 1000, 2),
            "wall_time": round(wall_time, 6),
            "problem": None if problem is None else str(problem),
        }


def run_record(config: ClientConfig) -> int:
    """``morduc-client record``: save raw replies as ``.http`` files, byte for byte."""
    out = require_out(config)
    plan_of(config)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob("[0-9][0-9][0-9][0-9][0-9][0-9]_*.http"):
            stale.unlink()
    except OSError as err:
        raise UsageError(f"cannot write to --out {out}: {err.strerror or err}") from err
    stats = RunStats()
    bag = open_bag(config.rosbag, None, config)
    try:
        code = run_session("record", _Recorder(config, out, stats, bag).main(), stats)
    finally:
        if bag is not None:
            bag.close()
    print(stats.summary(out, "replies"))
    return exit_code(stats, code)
