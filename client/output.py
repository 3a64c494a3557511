"""Where augmented frames go: JPEG files with frames.jsonl, the run's counters, a progress bar.

Every frame is written (and the JSON line flushed) as soon as it is ready, so an interrupted
run keeps everything written so far. The live MJPEG re-server is :mod:`client.restream`.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from tqdm import tqdm

from protocol.closing import Closing

logger = logging.getLogger(__name__)

FRAME_NAME = "frame_{index:06d}.jpg"
INDEX_NAME = "frames.jsonl"


class FrameWriter(Closing):
    """Writes ``DIR/frame_000001.jpg``, ... and one line per frame in ``DIR/frames.jsonl``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        for stale in out_dir.glob("frame_*.jpg"):
            stale.unlink()
        self._index: IO[str] | None = (out_dir / INDEX_NAME).open("w", encoding="utf-8")
        self.count = 0

    def write(self, jpeg: bytes, record: dict[str, Any]) -> Path:
        """Write the next frame and its record; returns the JPEG's path."""
        if self._index is None:
            raise ValueError(f"frame writer for {self.out_dir} is closed")
        self.count += 1
        path = self.out_dir / FRAME_NAME.format(index=self.count)
        path.write_bytes(jpeg)
        line = {"index": self.count, "file": path.name, **record}
        self._index.write(json.dumps(line, allow_nan=False) + "\n")
        self._index.flush()
        return path

    def close(self) -> None:
        """Close frames.jsonl; idempotent."""
        if self._index is not None:
            self._index.close()
            self._index = None


@dataclass
class RunStats:
    """What a run did, for the summary line."""

    frames: int = 0
    malformed: int = 0
    """Replies that could not be framed or lack a part their resource needs."""
    refused: int = 0
    """Well-framed replies whose status is not 200 (403, 404, a 503 retried to the end)."""
    repeats: int = 0
    """Replies carrying the camera frame already used (same TickCount and image)."""
    retries: int = 0
    """Connection errors retried."""
    busy_retries: int = 0
    """429/503 replies asked again."""
    kept_bad: int = 0
    """Bad replies saved all the same (``record`` keeps every reply's bytes)."""
    without_image: int = 0
    """Well-formed text replies (``laser.txt``) that have no image to fuse."""
    started: float = field(default_factory=time.perf_counter)
    interrupted: bool = False

    @property
    def bad(self) -> int:
        """Replies that count against ``--max-errors``: malformed ones and HTTP refusals."""
        return self.malformed + self.refused

    @property
    def elapsed_s(self) -> float:
        """Seconds since the run started."""
        return time.perf_counter() - self.started

    @property
    def fps(self) -> float:
        """Frames written per second."""
        elapsed = self.elapsed_s
        return self.frames / elapsed if elapsed > 0 else 0.0

    def summary(self, out_dir: Path, what: str = "frames") -> str:
        """One line: frames (or ``what``), where, how fast, what was skipped and retried."""
        state = " (interrupted)" if self.interrupted else ""
        text = f", {self.without_image} replies without an image" if self.without_image else ""
        if self.kept_bad:
            text += f" ({self.kept_bad} bad replies saved all the same)"
        return (
            f"wrote {self.frames} {what} to {out_dir} in {self.elapsed_s:.1f} s "
            f"({self.fps:.1f} fps); {self.malformed} malformed replies skipped, "
            f"{self.refused} HTTP refusals, {self.repeats} repeated frames skipped, "
            f"{self.retries} connection retries, {self.busy_retries} 429/503 retries"
            f"{text}{state}"
        )


class Progress:
    """A tqdm bar with frames per second, shown only when stderr is a terminal."""

    def __init__(self, total: int | None, description: str, stream: IO[str] | None = None):
        out = stream if stream is not None else sys.stderr
        self._bar = tqdm(
            total=total,
            desc=description,
            unit="frame",
            file=out,
            disable=not out.isatty(),
            dynamic_ncols=True,
            leave=False,
        )

    def update(self, stats: RunStats) -> None:
        """One more frame done."""
        self._bar.set_postfix(fps=f"{stats.fps:.1f}", skipped=stats.malformed, refresh=False)
        self._bar.update(1)

    def close(self) -> None:
        """Remove the bar."""
        self._bar.close()
