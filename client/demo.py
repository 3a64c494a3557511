"""``python -m client.demo --out out/demo``: the simulated robot, teleguided in every mode.

Starts the simulated Morduc server on a free port of 127.0.0.1, waits until it answers,
drives a scripted route through the ``lab`` scene for about 60 frames in each teleguiding
mode (a fresh server per mode, so every mode shows the same drive), stops the server and
prints where the augmented images are.
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO

from client import cli
from client.fusion import Mode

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


class ServerError(RuntimeError):
    """The simulated server did not start or did not answer."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class SimulatedServer:
    """``morduc-server`` (``python -m server.cli``) in a child process on 127.0.0.1."""

    def __init__(
        self,
        scene: str = "lab",
        port: int | None = None,
        log_path: Path | None = None,
        extra_args: Sequence[str] = (),
        start_timeout_s: float = 60.0,
    ) -> None:
        self.host = "127.0.0.1"
        self.port = port if port is not None else free_port(self.host)
        self.scene = scene
        self.log_path = log_path
        self.extra_args = list(extra_args)
        self.start_timeout_s = start_timeout_s
        self._process: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def url(self) -> str:
        """The server's base URL."""
        return f"http://{self.host}:{self.port}"

    def start(self) -> None:
        """Start the server and wait until it serves ``datilaserandimg.jpg``."""
        command = [
            sys.executable,
            "-m",
            "server.cli",
            "--host",
            self.host,
            "--port",
            str(self.port),
            "--scene",
            self.scene,
            *self.extra_args,
        ]
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = self.log_path.open("wb")
        self._process = subprocess.Popen(
            command,
            stdout=self._log if self._log is not None else subprocess.DEVNULL,
            stderr=subprocess.STDOUT if self._log is not None else subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            code = self._process.poll()
            if code is not None:
                raise ServerError(f"morduc-server exited with code {code}: {self._tail()}")
            if self._answers():
                return
            if time.monotonic() > deadline:
                self.stop()
                raise ServerError(
                    f"morduc-server did not answer on {self.url} within "
                    f"{self.start_timeout_s:g} s: {self._tail()}"
                )
            time.sleep(0.2)

    def _answers(self) -> bool:
        connection = http.client.HTTPConnection(self.host, self.port, timeout=5)
        try:
            connection.request("GET", "/datilaserandimg.jpg")
            response = connection.getresponse()
            response.read()
            return response.status == 200
        except OSError:
            return False
        finally:
            connection.close()

    def _tail(self) -> str:
        text = b""
        if self.log_path is not None and self.log_path.exists():
            text = self.log_path.read_bytes()
        elif self._process is not None and self._process.stderr is not None:
            with contextlib.suppress(OSError, ValueError):
                text = self._process.stderr.read() or b""
        lines = text.decode("utf-8", "replace").strip().splitlines()
        return lines[-1] if lines else "no output"

    def stop(self) -> None:
        """Stop the server (SIGINT, then kill after 10 s); idempotent."""
        process, self._process = self._process, None
        if process is not None and process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)
        if process is not None and process.stderr is not None:
            process.stderr.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> SimulatedServer:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def drive_moves(frames: int) -> str:
    """The scripted drive cut or padded (still frames) to ``frames`` moves."""
    moves = (DRIVE + [None] * frames)[:frames]
    return ",".join(move or "none" for move in moves)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m client.demo",
        description="Start the simulated Morduc server, teleguide it through the lab scene in "
        "each mode and write the augmented frames under OUT/<mode>/.",
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory")
    parser.add_argument("--frames", type=int, default=len(DRIVE), help="frames per mode")
    parser.add_argument("--scene", default="lab", help="the simulator scene")
    parser.add_argument("--rate", type=float, default=8.0, help="requests per second")
    parser.add_argument(
        "--config", type=Path, default=DEMO_CONFIG, help="client options (TOML, as for run)"
    )
    parser.add_argument(
        "--mode", action="append", choices=[m.value for m in Mode], help="modes (default all)"
    )
    args = parser.parse_args(argv)
    modes = args.mode or [m.value for m in Mode]
    moves = drive_moves(args.frames)
    written: list[tuple[str, Path, int]] = []
    for mode in modes:
        out = args.out / mode
        print(f"demo: {mode}: starting the simulated server (scene {args.scene})", flush=True)
        try:
            with SimulatedServer(args.scene, log_path=args.out / f"server-{mode}.log") as server:
                code = cli.main(
                    [
                        "run",
                        "--url",
                        server.url,
                        "--moves",
                        moves,
                        "--rate",
                        str(args.rate),
                        "--out",
                        str(out),
                        "--mode",
                        mode,
                        "--config",
                        str(args.config),
                    ]
                )
        except ServerError as err:
            print(f"demo: {err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("demo: interrupted", file=sys.stderr)
            return 130
        if code != 0:
            print(f"demo: the client failed in mode {mode} (exit {code})", file=sys.stderr)
            return code
        written.append((mode, out, len(list(out.glob("frame_*.jpg")))))
    print("demo: the augmented images are in")
    for mode, out, count in written:
        print(f"  {mode:13s} {out}/frame_000001.jpg ... ({count} frames, {out}/frames.jsonl)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
