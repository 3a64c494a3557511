"""``morduc-client record``: save raw replies as ``.http`` files, byte for byte as received."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path

from client.camera import fetch_camera_model, save_camera_model
from client.config import EXIT_INTERRUPTED, ClientConfig, UsageError
from client.fetch import RawFetcher, parse_server_url
from client.output import Progress, RunStats
from client.session import count_malformed, plan_of, require_out, run_session
from protocol.errors import ProtocolError

RECORD_INDEX = "record.jsonl"


async def _record(config: ClientConfig, out: Path, stats: RunStats) -> None:
    plan, total = plan_of(config)
    progress = Progress(total, "morduc-client record")
    started = time.monotonic()
    try:
        async with RawFetcher(parse_server_url(config.url or ""), config.retry_policy) as fetcher:
            known = await fetch_camera_model(fetcher.base_url, config.retry_policy)
            saved = save_camera_model(known, out)
            kept = f"saved as {saved}" if saved is not None else f"none: {known.source}"
            print(f"morduc-client record: camera model {kept}", file=sys.stderr)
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
                        count_malformed(stats, config, resource.name, err)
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
                        count_malformed(stats, config, path.name, err)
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
    code = run_session("record", _record(config, out, stats), stats)
    print(stats.summary(out).replace("frames", "replies", 1))
    return EXIT_INTERRUPTED if stats.interrupted else code
