"""A command of ours with one tuning taken out, for ``bench_tunings.py``:
``python bench/_without.py TUNING server|client ARGS...``.

Each tuning is undone from outside, before the command runs, so the code measured is the
code shipped with one decision changed: ``frame_response`` writes every reply as one joined
copy (as aiohttp does), ``kept_buffers`` leaves glibc's malloc thresholds as they are.
``none`` changes nothing: the same command again, to show how far two runs of the same code
differ.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


def _joined_frames() -> None:
    import server.app

    server.app.FRAME_RESPONSE_FROM = sys.maxsize


def _default_malloc() -> None:
    import commandline.runtime

    commandline.runtime.keep_frame_buffers = lambda: False


TUNINGS: dict[str, Callable[[], None]] = {
    "none": lambda: None,
    "frame_response": _joined_frames,
    "kept_buffers": _default_malloc,
}
"""Each tuning and how to take it out (before the command's modules are imported)."""


def main() -> int:
    tuning, command, *args = sys.argv[1:]
    TUNINGS[tuning]()
    if command == "server":
        from server.cli import main as server_main

        return server_main(args)
    from client.cli import main as client_main

    return client_main(args)


if __name__ == "__main__":
    sys.exit(main())
