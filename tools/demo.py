"""``make demo`` (``python tools/demo.py --out out/demo``): the simulated robot, teleguided in
every fusion mode.

Starts the simulated Morduc server on a free port of 127.0.0.1, waits until it answers,
drives a scripted route through the ``lab`` scene for about 60 frames in each fusion mode
(a fresh server per mode, so every mode shows the same drive) with ``morduc-client run``,
stops the server, prints where the augmented images are and what to try next.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from client import cli  # noqa: E402
from client.fusion import Mode  # noqa: E402
from server.process import ServerError, SimulatedServer  # noqa: E402

DEMO_CONFIG = Path(__file__).with_name("demo.toml")
"""The fusion options tuned for the simulated lab."""

DRIVE = (
    ["fow"] * 12
    + ["lft"] * 3
    + ["fow"] * 8
    + ["rgh"] * 6
    + ["fow"] * 10
    + ["lft"] * 4
    + ["fow"] * 6
    + [None] * 3
    + ["rgh"] * 3
    + ["bak"] * 5
)
"""About 60 moves through the lab: ahead towards the pillar, around it, back a little."""

TRY_NEXT_PORT = 8080
"""The port of the server the closing lines suggest (morduc-server's default)."""


def drive_moves(frames: int) -> str:
    """The scripted drive cut or padded (still frames) to ``frames`` moves."""
    moves = (DRIVE + [None] * frames)[:frames]
    return ",".join(move or "none" for move in moves)


def try_next(port: int = TRY_NEXT_PORT) -> list[str]:
    """The commands to drive the simulated robot oneself, printed at the demo's end."""
    return [
        f".venv/bin/morduc-server --scene lab --port {port} &",
        f".venv/bin/morduc-client teleguide --url http://127.0.0.1:{port}",
    ]


def _drive(mode: str, args: argparse.Namespace, moves: str) -> int:
    """One mode: a fresh server, the scripted drive; the client's exit code."""
    out = args.out / mode
    print(f"demo: {mode}: starting the simulated server (scene {args.scene})", flush=True)
    with SimulatedServer(args.scene, log_path=args.out / f"server-{mode}.log") as server:
        argv = ["run", "--url", server.url, "--moves", moves, "--out", str(out)]
        argv += ["--mode", mode, "--config", str(args.config)]
        if args.rate is not None:
            argv += ["--rate", str(args.rate)]
        return cli.main(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python tools/demo.py",
        description="Start the simulated Morduc server, teleguide it through the lab scene in "
        "each mode and write the augmented frames under OUT/<mode>/.",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="output directory (default out/demo)"
    )
    parser.add_argument(
        "--frames", type=int, default=len(DRIVE), help=f"frames per mode (default {len(DRIVE)})"
    )
    parser.add_argument("--scene", default="lab", help="the simulator scene (default lab)")
    parser.add_argument(
        "--rate",
        type=float,
        default=None,
        help="requests per second (default: the client paces itself to the server)",
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=DEMO_CONFIG,
        help="client options, TOML as for run (default tools/demo.toml)",
    )
    parser.add_argument(
        "--mode", action="append", choices=[m.value for m in Mode], help="modes (default all)"
    )
    args = parser.parse_args(argv)
    modes = args.mode or [m.value for m in Mode]
    moves = drive_moves(args.frames)
    written: list[tuple[str, Path, int]] = []
    for mode in modes:
        try:
            code = _drive(mode, args, moves)
        except ServerError as err:
            print(f"demo: {err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("demo: interrupted", file=sys.stderr)
            return 130
        if code != 0:
            print(f"demo: the client failed in mode {mode} (exit {code})", file=sys.stderr)
            return code
        out = args.out / mode
        written.append((mode, out, len(list(out.glob("frame_*.jpg")))))
    print("demo: the augmented images are in")
    for mode, out, count in written:
        print(f"  {mode:13s} {out}/frame_000001.jpg ... ({count} frames, {out}/frames.jsonl)")
    print("demo: next, drive the simulated robot yourself:")
    for line in try_next():
        print(f"  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
