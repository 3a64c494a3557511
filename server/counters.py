"""Named counts that any thread may add to (capture, encode and work threads, the event
loop), read as one copy for ``/status.json``.

Each thread counts into a dict of its own, so counting takes no lock: the event loop counts
twice per request, and a lock there cost it as much as the rest of the count. A reader adds
the threads' dicts up; one thread's counts are copied at one instant, so counts made on one
thread (a request and its reply) stay consistent with each other.
"""

from __future__ import annotations

import threading
import weakref


class Counters:
    """Thread-safe named counts; the ``names`` given start at 0 so a reader sees them all."""

    def __init__(self, *names: str) -> None:
        self._lock = threading.Lock()
        """Guards the list of shards and the retired counts (never held while counting)."""
        self._local = threading.local()
        self._shards: list[tuple[weakref.ref[threading.Thread], dict[str, int]]] = []
        self._retired: dict[str, int] = dict.fromkeys(names, 0)
        """The counts of threads that have ended, and the names given."""

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        try:
            counts: dict[str, int] = self._local.counts
        except AttributeError:
            counts = self._new_shard()
        counts[name] = counts.get(name, 0) + n

    def _new_shard(self) -> dict[str, int]:
        """The calling thread's own counts, registered for readers."""
        counts: dict[str, int] = {}
        self._local.counts = counts
        with self._lock:
            self._shards.append((weakref.ref(threading.current_thread()), counts))
        return counts

    def __getitem__(self, name: str) -> int:
        """Counter ``name`` now (0 when never counted)."""
        return self.values().get(name, 0)

    def __contains__(self, name: object) -> bool:
        """Whether counter ``name`` was ever counted (or named at the start)."""
        return name in self.values()

    def values(self) -> dict[str, int]:
        """A copy of every counter: the sum of the threads' counts.

        A thread that has ended counts no more: its counts move to the retired ones, so the
        shards stay as many as the threads alive.
        """
        with self._lock:
            total = dict(self._retired)
            alive = []
            for thread_ref, shard in self._shards:
                thread = thread_ref()
                ended = thread is None or not thread.is_alive()
                for name, n in shard.copy().items():  # one C call: the GIL makes it one instant
                    total[name] = total.get(name, 0) + n
                    if ended:
                        self._retired[name] = self._retired.get(name, 0) + n
                if not ended:
                    alive.append((thread_ref, shard))
            self._shards = alive
        return total
