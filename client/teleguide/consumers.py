"""Who wants the robot's frames: the pages open now, ``--out``/``--rosbag``, feed subscribers.

Nobody: the console fetches no frame at all (the robot's capture sleeps). Only subscribers:
frames are fetched for them but not fused.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator


class Consumers:
    """The console's demand for frames."""

    def __init__(self, recording: bool, subscribed: Callable[[], bool]) -> None:
        self.recording = recording
        """Whether ``--out`` or ``--rosbag`` writes every frame."""
        self.subscribed = subscribed
        """Whether a feed subscriber wants every frame."""
        self.pages = 0
        """Pages open now."""

    @contextlib.contextmanager
    def page(self, opened: Callable[[], None]) -> Iterator[None]:
        """A page is open for as long as this lasts (``opened`` is called as it opens)."""
        self.pages += 1
        opened()
        try:
            yield
        finally:
            self.pages -= 1

    def want_frames(self) -> bool:
        """Whether every camera frame is to be fetched."""
        return self.fuse() or self.subscribed()

    def fuse(self) -> bool:
        """Whether each frame is to be fused (a page shows it, or it is recorded)."""
        return self.pages > 0 or self.recording
