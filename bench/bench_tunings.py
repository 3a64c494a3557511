"""Whether each tuning still earns its place: our server, and client, beside themselves
without it.

The server (simulated robot, 640x480 per eye) runs as shipped, once more as shipped (the
same code: how far two processes of it differ), and once per server tuning with that tuning
taken out (``bench/_without.py``), beside a bare aiohttp handler serving the same bytes. wrk
drives 32 keep-alive clients at datilaserandimg.jpg (a 139 KB frame), one second per server
in each round, the servers' order turned round by round. A tuning's figures are the medians
over the rounds of its pairs: req/s as shipped over req/s without it (above 1: it serves
more), and CPU per request as shipped over without (below 1: it costs less), with p99
latency the same way. Then the client: ``morduc-client replay`` of 150 recorded frames as
shipped, again, and without each client tuning, CPU seconds and page faults, alternated.

A tuning shows where it clears :data:`SHOWS` and the same run's second shipped process by
more than that one differs from the first. docs/serving.md says why each tuning that stays
is kept, and what was taken out.

    .venv/bin/python bench/bench_tunings.py [--rounds 15] [--seconds 1] [--replays 5]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _load import REPO, free_port, start, stop
from _results import write
from _wrk import require_wrk
from bench_server import Runs, measure, until_idle

SAME = "none"
"""The variant with nothing taken out: the same code in another process."""
SERVER_TUNINGS = ("frame_response",)
CLIENT_TUNINGS = ("kept_buffers",)
RESOURCE = "/datilaserandimg.jpg"
CLIENTS = 32
SHOWS = 0.03
"""A tuning shows where it serves this share more, or costs this share less CPU per request
(or replay CPU), than the same server without it, and more than the same code differs from
itself in another process."""
REPLAYED = 150
DEMO = REPO / "tools" / "demo.toml"
"""The fusion options the replay runs with (the demo's, as bench_fusion's replay)."""


class Fleet:
    """Ours, ours without each tuning, and the bare handler, on loopback."""

    def __init__(self) -> None:
        self.ports: dict[str, int] = {}
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        try:
            self._start("shipped", ["-m", "server.cli"])
            for tuning in (SAME, *SERVER_TUNINGS):
                self._start(tuning, ["bench/_without.py", tuning, "server"])
            port = self.ports["shipped"]
            copies = [f"--copy-from=http://127.0.0.1:{port}{RESOURCE}"]
            self.ports["bare"] = free_port()
            self.procs["bare"] = start(
                ["bench/_bare_server.py", "--port", str(self.ports["bare"]), *copies],
                self.ports["bare"],
            )
        except BaseException:
            self.close()
            raise

    def _start(self, name: str, command: list[str]) -> None:
        port = free_port()
        self.procs[name] = start([*command, "--port", str(port)], port)
        self.ports[name] = port

    def runs(self) -> dict[str, Runs]:
        return {
            name: Runs(f"http://127.0.0.1:{port}", self.procs[name].pid)
            for name, port in self.ports.items()
        }

    def close(self) -> None:
        for proc in self.procs.values():
            stop(proc)


def serving(rounds: int, seconds: float) -> dict[str, dict[str, float]]:
    """Per variant: the medians of its paired ratios (shipped / variant)."""
    fleet = Fleet()
    try:
        for name, port in fleet.ports.items():
            if name != "bare":
                until_idle(port)
        runs = fleet.runs()
        names = list(runs)
        for turn in range(rounds):
            shift = turn % len(names)
            for name in names[shift:] + names[:shift]:
                measure(runs[name], RESOURCE, CLIENTS, seconds)
        return paired(runs)
    finally:
        fleet.close()


def paired(runs: dict[str, Runs]) -> dict[str, dict[str, float]]:
    shipped = runs["shipped"]
    every = range(len(shipped.results))
    figures = {}
    for name, other in runs.items():
        if name == "shipped":
            continue
        figures[name] = {
            "rps": statistics.median(shipped.results[i].rps / other.results[i].rps for i in every),
            "cpu_per_request": statistics.median(
                shipped.cpu_per_request(i) / other.cpu_per_request(i) for i in every
            ),
            "p99": statistics.median(
                shipped.results[i].p99_ms / other.results[i].p99_ms for i in every
            ),
            "errors": float(shipped.errors + other.errors),
        }
    figures["shipped"] = {
        "rps": shipped.median("rps"),
        "p99_ms": shipped.median("p99_ms"),
        "steal": 100 * statistics.median(shipped.stolen),
    }
    return figures


def replay_cpu(rounds: int) -> dict[str, dict[str, float]]:
    """Median CPU s and page faults of ``morduc-client replay`` of recorded frames, as
    shipped, again, and without each client tuning, alternated (after one unmeasured round
    that compiles the modules)."""
    sources = sorted((REPO / "fixtures" / "replies" / "lab").glob("*_datilaserandimg*.http"))
    spent: dict[str, list[tuple[float, float]]] = {
        name: [] for name in ("shipped", SAME, *CLIENT_TUNINGS)
    }
    with tempfile.TemporaryDirectory(prefix="morduc-bench-tunings-") as tmp:
        frames = Path(tmp) / "recorded"
        frames.mkdir()
        shutil.copy(REPO / "fixtures" / "replies" / "lab" / "camera.json", frames)
        for index in range(REPLAYED):
            target = frames / f"{index + 1:06d}_datilaserandimg.jpg.http"
            shutil.copy(sources[index % len(sources)], target)
        for turn in range(-1, rounds):
            for name, runs in spent.items():
                out = Path(tmp) / f"out-{name}-{turn}"
                prefix = ["-m", "client.cli"]
                if name != "shipped":
                    prefix = ["bench/_without.py", name, "client"]
                args = ["replay", str(frames), "--out", str(out), "--config", str(DEMO)]
                used = child_cost([sys.executable, *prefix, *args])
                if turn >= 0:
                    runs.append(used)
    return {
        name: {
            "cpu_s": statistics.median(cpu for cpu, _ in runs),
            "faults": statistics.median(faults for _, faults in runs),
        }
        for name, runs in spent.items()
    }


def child_cost(command: list[str]) -> tuple[float, float]:
    """User + system CPU seconds and minor page faults of one child run to its end."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(
        command, cwd=REPO, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, float(after.ru_minflt - before.ru_minflt)


def shows(ratio: float, same: float, better: str) -> bool:
    """Whether ``ratio`` (shipped over without) is better than 1 by :data:`SHOWS` and by more
    than ``same`` (shipped over the same code again) strays from 1; ``better`` is ``above``
    (req/s) or ``below`` (CPU)."""
    margin = max(SHOWS, abs(same - 1.0))
    return ratio >= 1 + margin if better == "above" else ratio <= 1 - margin


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15, help="paired rounds per server")
    parser.add_argument("--seconds", type=int, default=1, help="per wrk run")
    parser.add_argument("--replays", type=int, default=5, help="replays of each client")
    args = parser.parse_args()
    require_wrk()
    started = time.monotonic()
    served = serving(args.rounds, args.seconds)
    replays = replay_cpu(args.replays)
    print(
        f"{RESOURCE} at {CLIENTS} clients, {args.rounds} rounds of {args.seconds} s per "
        "server; shipped over each variant, the medians of the rounds' pairs (req/s above 1 "
        f"and CPU per request below 1: the shipped server does better; '{SAME}': the same "
        "code in another process)"
    )
    print(f"{'without':<16} {'req/s':>6} {'cpu/req':>7} {'p99':>6} {'err':>4}")
    figures: dict[str, object] = {}
    for name, row in served.items():
        if name == "shipped":
            continue
        print(
            f"{name:<16} {row['rps']:>6.2f} {row['cpu_per_request']:>7.2f} "
            f"{row['p99']:>6.2f} {row['errors']:>4.0f}"
        )
        for key in ("rps", "cpu_per_request", "p99"):
            figures[f"server without {name}: {key} ratio"] = round(row[key], 3)
    shipped = served["shipped"]
    print(
        f"shipped: {shipped['rps']:.0f} req/s, p99 {shipped['p99_ms']:.1f} ms, steal "
        f"{shipped['steal']:.1f}%"
    )
    figures["server shipped req/s"] = round(shipped["rps"])
    same = served[SAME]
    showing = [
        name
        for name in SERVER_TUNINGS
        if shows(served[name]["rps"], same["rps"], "above")
        or shows(served[name]["cpu_per_request"], same["cpu_per_request"], "below")
    ]
    base = replays["shipped"]
    for name in (SAME, *CLIENT_TUNINGS):
        ratio = base["cpu_s"] / replays[name]["cpu_s"]
        print(
            f"morduc-client replay of {REPLAYED} frames: {base['cpu_s']:.2f} s CPU and "
            f"{base['faults']:,.0f} page faults as shipped, {replays[name]['cpu_s']:.2f} s and "
            f"{replays[name]['faults']:,.0f} without {name}: {ratio:.2f}x the CPU"
        )
        figures[f"replay without {name}: cpu ratio"] = round(ratio, 3)
        figures[f"replay without {name}: page faults"] = round(replays[name]["faults"])
    figures["replay shipped: cpu_s"] = round(base["cpu_s"], 3)
    figures["replay shipped: page faults"] = round(base["faults"])
    same_cpu = base["cpu_s"] / replays[SAME]["cpu_s"]
    showing += [
        f"{name} (client)"
        for name in CLIENT_TUNINGS
        if shows(base["cpu_s"] / replays[name]["cpu_s"], same_cpu, "below")
    ]
    frame = served[SERVER_TUNINGS[0]]
    kept = replays[CLIENT_TUNINGS[0]]
    write(
        "bench_tunings",
        figure=f"{RESOURCE.lstrip('/')} at {CLIENTS} clients as shipped over without "
        f"{SERVER_TUNINGS[0]}: {frame['rps']:.2f}x req/s, {frame['cpu_per_request']:.2f}x CPU "
        f"per request (the same code again {same['rps']:.2f}x, {same['cpu_per_request']:.2f}x); "
        f"replay CPU with {CLIENT_TUNINGS[0]} {base['cpu_s'] / kept['cpu_s']:.2f}x, "
        f"{base['faults'] / kept['faults']:.2f}x the page faults (the same again "
        f"{same_cpu:.2f}x)",
        baseline="the same server (or client) with that one tuning taken out, alternated",
        target=f"(a tuning shows at >= {1 + SHOWS:g}x req/s or <= {1 - SHOWS:g}x CPU beyond the "
        "same code's own spread; docs/serving.md says why each kept one stays)",
        met=None,
        figures=figures,
        notes=f"showing in this run: {', '.join(showing) or 'none'}; "
        f"{time.monotonic() - started:.0f} s in all",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
