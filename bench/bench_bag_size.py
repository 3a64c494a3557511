"""A bag's size per minute of driving at 640x480 per eye and 30 Hz, and the eye cut's time.

Drives the simulated robot (lab, 30 Hz, 640x480 per eye) through turns and steps so every
frame is a new one, fetches ``datilaserandimg.jpg`` after each move, and writes the same
replies twice: with the default topics (each eye cut from the served JPEG without
re-encoding, their ``camera_info``, scans, ``/odom``, ``/tf``), and in the former layout as
the baseline (the served frame, each eye re-encoded at quality 95, the scans and
``/odom``). The size of a minute at 30 Hz is the mean bytes per frame times 1,800. Also the
time to cut both eyes of a frame beside the time to decode it, in the same run.

    .venv/bin/python bench/bench_bag_size.py [--frames 60]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._results import write
from client.fetch import HttpFetcher
from client.ros.eyes import EyeCutter
from client.rosbag import DriveBag
from protocol.image import decode_jpeg
from protocol.reply import MorducReply
from protocol.resources import Extension, Move, Resource, Service
from server.process import SimulatedServer

FRAMES_PER_MINUTE = 30 * 60
OLD_LAYOUT = ("scan", "odom", "bumpers", "motion", "stereo", "left", "right")


async def fetch(url: str, frames: int) -> list[MorducReply]:
    moves = [Move.LEFT, Move.FORWARD, Move.RIGHT, Move.LEFT]
    out = []
    async with HttpFetcher(url) as fetcher:
        for index in range(frames):
            resource = Resource(Service.DATILASERANDIMG, moves[index % len(moves)], Extension.JPG)
            out.append((await fetcher.fetch(resource)).reply)
            await asyncio.sleep(0.13)  # under the server's move rate
    return out


def bag_bytes(
    replies: list[MorducReply],
    folder: Path,
    picks: tuple[str, ...] | None = None,
    lossless: bool = True,
) -> tuple[int, DriveBag]:
    bag = DriveBag(folder) if picks is None else DriveBag(folder, picks=picks)
    bag.drive_messages.eyes = EyeCutter(lossless=lossless)
    with bag:
        for index, reply in enumerate(replies):
            bag.add_reply(reply, received_wall_s=1000.0 + index / 30.0)
    return sum(p.stat().st_size for p in folder.glob("*.mcap")), bag


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    args = parser.parse_args()
    server = SimulatedServer("lab", extra_args=["--fps", "30"])
    server.start()
    try:
        replies = asyncio.run(fetch(server.url, args.frames))
    finally:
        server.stop()
    with tempfile.TemporaryDirectory() as tmp:
        default, bag = bag_bytes(replies, Path(tmp) / "default")
        lossless = bag.drive_messages.eyes.lossless
        old, _ = bag_bytes(replies, Path(tmp) / "old", picks=OLD_LAYOUT, lossless=False)
    served = statistics.mean(len(r.image or b"") for r in replies)
    per_minute = default / len(replies) * FRAMES_PER_MINUTE / 1e6
    old_per_minute = old / len(replies) * FRAMES_PER_MINUTE / 1e6
    jpeg = replies[-1].image or b""
    cutter = bag.drive_messages.eyes
    cuts, decodes = [], []
    for _ in range(30):
        started = time.perf_counter()
        cutter.split(jpeg)
        cuts.append(time.perf_counter() - started)
        started = time.perf_counter()
        decode_jpeg(jpeg)
        decodes.append(time.perf_counter() - started)
    cut_ms, decode_ms = statistics.median(cuts) * 1e3, statistics.median(decodes) * 1e3
    print(
        f"{len(replies)} frames, served JPEG {served / 1e3:.0f} kB, {lossless} eyes cut losslessly"
    )
    print(f"default topics: {per_minute:.0f} MB/min at 30 Hz; before {old_per_minute:.0f} MB/min")
    ratio = per_minute / old_per_minute
    print(f"ratio {ratio:.2f}; eyes cut {cut_ms:.1f} ms, decode {decode_ms:.1f} ms")
    write(
        "bench_bag_size",
        figure=f"{per_minute:.0f} MB/min (default topics, 640x480 per eye, 30 Hz)",
        baseline=f"{old_per_minute:.0f} MB/min (served frame + eyes re-encoded at q95)",
        target="none (the README states the figure)",
        met=None,
        figures={
            "mb_per_minute": round(per_minute, 1),
            "bytes_per_frame": round(default / len(replies)),
            "served_jpeg_bytes": round(served),
            "eyes_cut_ms": round(cut_ms, 2),
            "frames": len(replies),
            "lossless_cuts": lossless,
        },
        baselines={
            "mb_per_minute": round(old_per_minute, 1),
            "bytes_per_frame": round(old / len(replies)),
            "decode_ms": round(decode_ms, 2),
        },
        notes="bytes of the .mcap per frame times 1,800 frames; every frame a new one",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
