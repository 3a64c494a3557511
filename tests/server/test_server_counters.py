"""The server's named counts: counted from many threads at once, read as one copy."""

from __future__ import annotations

import threading

from server.counters import Counters


def test_named_counters_start_at_zero_and_others_appear_when_counted() -> None:
    counters = Counters("requests", "replies")
    assert counters.values() == {"requests": 0, "replies": 0}
    assert "requests" in counters
    assert "404" not in counters
    assert counters["404"] == 0
    counters.count("404")
    counters.count("requests", 3)
    assert counters.values() == {"requests": 3, "replies": 0, "404": 1}
    assert "404" in counters


def test_counts_from_many_threads_at_once_add_up_exactly() -> None:
    counters = Counters("frames")
    start = threading.Barrier(8)

    def worker() -> None:
        start.wait()
        for _ in range(20_000):
            counters.count("frames")
            counters.count("bytes", 2)

    threads = [threading.Thread(target=worker) for _ in range(8)]
    for thread in threads:
        thread.start()
    seen = []
    while any(thread.is_alive() for thread in threads):
        seen.append(counters["frames"])  # a reader meanwhile sees counts only grow
    for thread in threads:
        thread.join()
    assert seen == sorted(seen)
    assert counters.values() == {"frames": 160_000, "bytes": 320_000}
