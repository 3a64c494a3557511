"""Named counts that any thread may add to (capture, encode and work threads, the event
loop), read as one copy for ``/status.json``."""

from __future__ import annotations

import threading


class Counters:
    """Thread-safe named counts; the ``names`` given start at 0 so a reader sees them all."""

    def __init__(self, *names: str) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = dict.fromkeys(names, 0)

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        with self._lock:
            self._counts[name] = self._counts.get(name, 0) + n

    def __getitem__(self, name: str) -> int:
        """Counter ``name`` now (0 when never counted)."""
        with self._lock:
            return self._counts.get(name, 0)

    def __contains__(self, name: object) -> bool:
        """Whether counter ``name`` was ever counted (or named at the start)."""
        with self._lock:
            return name in self._counts

    def values(self) -> dict[str, int]:
        """A copy of every counter, all of one instant."""
        with self._lock:
            return dict(self._counts)
