"""The server under wrk: idle CPU, then req/s and CPU of datilaserandimg.jpg by client count.

Beside every figure, in the same run and alternated with it (nine clean rounds of one
second, 21 at the target's 32 clients): a bare aiohttp handler returning the same bytes (the
framework's ceiling), and wrk against nginx serving them as a static file (the load tool's
own ceiling; where the bare handler comes near it, the row says the figure is wrk's and
prints no ratio). Each round's ours / bare is one pair; a row shows the pairs' median and
range (the machine's own spread) and the median of ours / bare CPU per request. A round is
clean where the hypervisor took no more than 2% of the machine during either run (steal in
/proc/stat); a row runs more rounds, up to three times those wanted, until it has its clean
ones, and says how many were. Idle: CPU of the simulated robot's server with nobody
connected, from /proc/PID/stat, beside the bare handler's over the same seconds (target <=
2% of one core). Then 1, 32, 256 and 1,024 keep-alive clients (target >= 0.9 of bare at 32),
and laser.txt (a small body: the handler's own cost) at 32, with the server's CPU (1.0 = one
core), its JPEG encodes per second beside the frames asked for (snapshots whose stereo view
was served: encodes + reuses) and the simulator's renders: encodes follow the frames that
change and are asked for, never the requests.

    .venv/bin/python bench/bench_server.py [--seconds 1] [--idle-seconds 10]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import urllib.request
from dataclasses import dataclass, field
from typing import Any

from _load import free_port, start, stop
from _results import write
from _wrk import (
    BOUND_NOTE,
    CpuMeter,
    StaticCeiling,
    WrkResult,
    ratio_or_bound,
    require_wrk,
    wrk,
)

RESOURCE = "/datilaserandimg.jpg"
SMALL_RESOURCE = "/laser.txt"
"""A body of about 1 KB, where the handler's own cost shows rather than the copying."""
RESOURCES = (RESOURCE, SMALL_RESOURCE)
CLIENTS = (1, 32, 256, 1024)
TARGET_CLIENTS = 32
ROUNDS = 9
"""Clean rounds each row wants (see :data:`STEAL_LIMIT`). A round runs wrk against ours and
the bare handler (and, in the first rounds, the static ceiling): the machine's speed drifts
less between neighbouring short runs than between long ones, so each round's ours / bare is
a pair, and the row shows their median and range. Ours runs after the bare handler in one
round and before it in the next, so neither always follows the other."""
TARGET_ROUNDS = 21
"""Rounds of the target's row (32 clients): on a shared machine one pair of one-second runs
spreads by a third or more, so the target's median is of more pairs than the other rows'."""
IDLE_TARGET = 0.02
SERVING_TARGET = 0.9
STEAL_LIMIT = 0.02
"""A round whose ours or bare run lost more than this share of the machine's CPU time to the
hypervisor (steal, /proc/stat) measured the neighbours on the host as well as the servers.
The row runs more rounds, up to :data:`EXTRA_ROUNDS` times as many, until it has its clean
rounds, and its figures are theirs; the target's line gives every round's median too.
Leaving the stolen rounds out makes the figure mean what it says, not steadier."""
EXTRA_ROUNDS = 3
MIN_CLEAN = 5
"""Fewer clean rounds than this and a row's figures are every round's, and it says so."""


def status(port: int) -> dict[str, Any]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/status.json") as response:
        robot: dict[str, Any] = json.loads(response.read())["robot"]
        return robot


def until_idle(port: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while status(port)["capturing"]:  # /status.json itself asks for no frames
        if time.monotonic() > deadline:
            raise RuntimeError(f"the server still captures after {timeout:g} s with no client")
        time.sleep(0.2)


class Servers:
    """Ours, the bare handler and the static ceiling, all serving the same bytes."""

    def __init__(self) -> None:
        self.port = free_port()
        # 1,024 clients from one address are measured, not turned away by the connection
        # guard (512 in all, 64 from one client)
        wanted = str(2 * max(CLIENTS))
        self.server = start(
            [
                "-m",
                "server.cli",
                "--port",
                str(self.port),
                "--max-connections",
                wanted,
                "--max-connections-per-client",
                wanted,
            ],
            self.port,
        )
        self.bare_port = free_port()
        copies = [f"--copy-from=http://127.0.0.1:{self.port}{r}" for r in RESOURCES]
        self.bare = start(
            ["bench/_bare_server.py", "--port", str(self.bare_port), *copies], self.bare_port
        )
        self.ceilings: dict[str, StaticCeiling] = {}
        for resource in RESOURCES:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}{resource}") as response:
                self.ceilings[resource] = StaticCeiling(response.read(), resource.lstrip("/"))

    def close(self) -> None:
        for ceiling in self.ceilings.values():
            ceiling.close()
        stop(self.server)
        stop(self.bare)


@dataclass
class Runs:
    """One server's share of a row: its wrk runs, CPU seconds and counter increments."""

    url: str
    pid: int
    port: int | None = None
    """The robot's port, for its counters (ours only)."""
    results: list[WrkResult] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    """CPU seconds of each run."""
    stolen: list[float] = field(default_factory=list)
    """The share of the machine's CPU time the hypervisor took during each run."""
    counted: dict[str, float] = field(default_factory=dict)

    def median(self, attribute: str, rounds: list[int] | None = None) -> float:
        """The median of a :class:`WrkResult` attribute over ``rounds`` (by default all)."""
        chosen = self.results if rounds is None else [self.results[i] for i in rounds]
        return statistics.median(float(getattr(r, attribute)) for r in chosen)

    @property
    def seconds(self) -> float:
        return sum(r.seconds for r in self.results)

    @property
    def cores(self) -> float:
        """CPU over all runs, in cores (1.0 = one core)."""
        return sum(self.cpu) / self.seconds if self.seconds else 0.0

    @property
    def errors(self) -> int:
        return sum(r.errors for r in self.results)

    def cpu_per_request(self, index: int) -> float:
        result = self.results[index]
        return self.cpu[index] / result.requests if result.requests else float("inf")


@dataclass(frozen=True)
class Paired:
    """Ours against bare, round by round: req/s ratios and CPU-per-request ratios of the
    clean rounds (neither run stolen from), and of every round."""

    rounds: list[int]
    """The rounds the figures are of: the clean ones, or every one where too few were."""
    clean: int
    """How many rounds were clean."""
    rps: list[float]
    cpu: list[float]
    all_rps: list[float]
    """Every round's req/s ratio, stolen from or not."""

    @classmethod
    def of(cls, ours: Runs, bare: Runs) -> Paired:
        every = range(len(ours.results))
        rps = [ours.results[i].rps / bare.results[i].rps for i in every]
        cpu = [ours.cpu_per_request(i) / bare.cpu_per_request(i) for i in every]
        clean = [i for i in every if clean_round(ours, bare, i)]
        used = clean if len(clean) >= MIN_CLEAN else list(every)
        return cls(used, len(clean), [rps[i] for i in used], [cpu[i] for i in used], rps)

    @property
    def of_every_round(self) -> bool:
        """Too few rounds were clean: the figures are every round's."""
        return self.clean < MIN_CLEAN

    def rounds_label(self) -> str:
        """Clean rounds over rounds run, e.g. ``21/30``; ``*`` where the figures are every
        round's."""
        return f"{self.clean}/{len(self.all_rps)}{'*' if self.of_every_round else ''}"

    def shown(self) -> str:
        """The median ratio and the rounds' range, e.g. ``0.91 0.84-0.97``."""
        low, high = min(self.rps), max(self.rps)
        return f"{statistics.median(self.rps):.2f} {low:.2f}-{high:.2f}"


def clean_round(ours: Runs, bare: Runs, index: int) -> bool:
    """Whether neither run of round ``index`` lost more than :data:`STEAL_LIMIT` of the
    machine to the hypervisor."""
    return max(ours.stolen[index], bare.stolen[index]) <= STEAL_LIMIT


def counted(robot: dict[str, Any]) -> dict[str, float]:
    return {
        "encodes": robot["counters"].get("jpeg_encodes", 0),
        "reuses": robot["counters"].get("jpeg_reuses", 0),
        "renders": robot["camera"]["device"].get("renders", 0),
    }


def measure(runs: Runs, resource: str, clients: int, seconds: float) -> None:
    """One wrk run added to ``runs``: its server's CPU, and the robot's counters.

    One request first, to every server alike: the others' runs left ours idle, and the
    first request after idle waits for a fresh frame (up to a frame period). That wake-up
    is tested on its own; a row measures clients kept busy.
    """
    with urllib.request.urlopen(runs.url + resource) as response:
        response.read()
    port = runs.port
    before = counted(status(port)) if port is not None else {}
    meter = CpuMeter(runs.pid)
    meter.start()
    result = wrk(runs.url, [resource], clients, seconds)
    (cores,) = meter.stop()
    runs.stolen.append(meter.stolen)
    runs.results.append(result)
    runs.cpu.append(cores * result.seconds)
    if port is not None:
        for name, value in counted(status(port)).items():
            runs.counted[name] = runs.counted.get(name, 0.0) + value - before[name]


@dataclass(frozen=True)
class Row:
    """One table row: its printed line, whether it measured wrk, the pairs and its figures."""

    line: str
    bound: bool
    paired: Paired
    figures: dict[str, float]
    baselines: dict[str, float]


def row(servers: Servers, resource: str, clients: int, seconds: float, rounds: int = ROUNDS) -> Row:
    """One table row: the three servers under wrk in alternated rounds (medians; ours
    against bare paired round by round), CPU and the robot's encode counters."""
    ceiling = servers.ceilings[resource]
    top = Runs(ceiling.url, ceiling.proc.pid)
    bare = Runs(f"http://127.0.0.1:{servers.bare_port}", servers.bare.pid)
    ours = Runs(f"http://127.0.0.1:{servers.port}", servers.server.pid, servers.port)
    clean = 0
    for turn in range(EXTRA_ROUNDS * rounds):
        if turn < rounds:  # the ceiling only decides whether the row measures wrk
            measure(top, resource, clients, seconds)
        for runs in (bare, ours) if turn % 2 == 0 else (ours, bare):
            measure(runs, resource, clients, seconds)
        clean += clean_round(ours, bare, turn)
        if clean >= rounds:
            break
    paired = Paired.of(ours, bare)
    used = paired.rounds
    rps, bare_rps, top_rps = ours.median("rps", used), bare.median("rps", used), top.median("rps")
    stolen = 100 * statistics.median(ours.stolen + bare.stolen)
    rate = {name: value / ours.seconds for name, value in ours.counted.items()}
    bound = ratio_or_bound(rps, bare_rps, top_rps) == "wrk-bound"
    shown = "wrk-bound" if bound else paired.shown()
    cpu_x = "" if bound else f"{statistics.median(paired.cpu):.2f}"
    line = (
        f"{resource:<20} {clients:>7} {top_rps:>8.0f} {bare_rps:>8.0f} {rps:>7.0f} "
        f"{shown:>14} {paired.rounds_label():>6} {stolen:>5.1f} {cpu_x:>7} "
        f"{ours.median('p50_ms', used):>7.2f} {ours.median('p99_ms', used):>7.2f} "
        f"{bare.median('p99_ms', used):>8.2f} {ours.errors:>4} {ours.cores:>5.2f} "
        f"{bare.cores:>8.2f} {rate['encodes']:>5.1f} "
        f"{rate['encodes'] + rate['reuses']:>7.1f} {rate['renders']:>6.1f} "
        f"{status(servers.port)['frame_rate_hz']:>6.1f}"
    )
    name = f"{resource.lstrip('/')} at {clients}"
    figures = {f"{name} req/s": round(rps), f"{name} p99 ms": round(ours.median("p99_ms", used), 2)}
    if not bound:
        figures[f"{name} of bare"] = round(statistics.median(paired.rps), 3)
        figures[f"{name} CPU per request of bare"] = round(statistics.median(paired.cpu), 3)
    figures[f"{name} errors"] = ours.errors
    baselines = {f"{name} bare req/s": round(bare_rps), f"{name} wrk ceiling req/s": round(top_rps)}
    return Row(line, bound, paired, figures, baselines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=int, default=1, help="per wrk run (whole seconds)")
    parser.add_argument("--idle-seconds", type=float, default=10.0)
    parser.add_argument("--clients", default=",".join(map(str, CLIENTS)))
    args = parser.parse_args()
    require_wrk()
    servers = Servers()
    try:
        until_idle(servers.port)
        meter = CpuMeter(servers.server.pid, servers.bare.pid)
        meter.start()
        time.sleep(args.idle_seconds)
        idle, bare_idle = meter.stop()
        print(
            f"idle {args.idle_seconds:g} s, nobody connected: morduc-server "
            f"{100 * idle:.2f}% of one core, bare aiohttp {100 * bare_idle:.2f}% "
            f"(target <= {100 * IDLE_TARGET:g}%)"
        )
        kind = next(iter(servers.ceilings.values())).kind
        print(f"ceiling: wrk -t1 against {kind} serving the same body; cpu in cores")
        print(
            f"rounds: clean / run; a round is clean where neither ours nor bare lost more "
            f"than {100 * STEAL_LIMIT:g}% of the machine to the hypervisor; steal: the median "
            f"share of the row's runs it took, in %; the figures are the clean rounds', or "
            f"every round's (*) where fewer than {MIN_CLEAN} were clean"
        )
        print(
            f"{'resource':<20} {'clients':>7} {'wrk ceil':>8} {'bare rps':>8} {'morduc':>7} "
            f"{'ratio, range':>14} {'rounds':>6} {'steal':>5} {'cpu/req':>7} {'p50 ms':>7} "
            f"{'p99 ms':>7} {'bare p99':>8} {'err':>4} "
            f"{'cpu':>5} {'bare cpu':>8} {'enc/s':>5} {'asked/s':>7} {'rend/s':>6} "
            f"{'cam Hz':>6}"
        )
        plan = [(RESOURCE, int(c)) for c in args.clients.split(",")]
        plan.append((SMALL_RESOURCE, TARGET_CLIENTS))
        bound = False
        target: Paired | None = None
        figures: dict[str, float] = {"idle % of one core": round(100 * idle, 2)}
        baselines: dict[str, float] = {"idle bare % of one core": round(100 * bare_idle, 2)}
        for resource, clients in plan:
            is_target = (resource, clients) == (RESOURCE, TARGET_CLIENTS)
            rounds = TARGET_ROUNDS if is_target else ROUNDS
            measured = row(servers, resource, clients, args.seconds, rounds)
            bound |= measured.bound
            if is_target and not measured.bound:
                target = measured.paired
            figures.update(measured.figures)
            baselines.update(measured.baselines)
            print(measured.line)
        if bound:
            print(BOUND_NOTE)
        report(target, idle, figures, baselines, bound)
    finally:
        servers.close()


def report(
    target: Paired | None,
    idle: float,
    figures: dict[str, float],
    baselines: dict[str, float],
    bound: bool,
) -> None:
    """The target's line, and every figure to bench/results/bench_server.json."""
    idle_met = idle <= IDLE_TARGET
    summary = f"idle {100 * idle:.2f}% of one core"
    met: bool | None = None
    if target is not None:
        median = statistics.median(target.rps)
        used, run = len(target.rounds), len(target.all_rps)
        which = (
            f"all {run} pairs: {target.clean} were clean"
            if target.of_every_round
            else f"{used} clean pairs of {run} run"
        )
        cpu = statistics.median(target.cpu)
        print(
            f"{RESOURCE} at {TARGET_CLIENTS} clients: {median:.2f} of the bare handler's "
            f"req/s (median of {which}, {min(target.rps):.2f}-{max(target.rps):.2f}), "
            f"target >= {SERVING_TARGET:g} "
            f"{'met' if median >= SERVING_TARGET else 'NOT met'}; CPU per request "
            f"{cpu:.2f}x the bare handler's; every pair's "
            f"median {statistics.median(target.all_rps):.2f}"
        )
        summary = (
            f"{RESOURCE.lstrip('/')} at {TARGET_CLIENTS} clients {median:.2f} of the bare "
            f"handler's req/s ({which}), {cpu:.2f}x its CPU per request; {summary}"
        )
        met = median >= SERVING_TARGET and idle_met
    write(
        "bench_server",
        figure=summary,
        baseline="a bare aiohttp handler serving the same bytes, paired round by round; "
        "wrk against nginx serving them as a static file (the load tool's ceiling)",
        target=f"idle <= {100 * IDLE_TARGET:g}% of one core; >= {SERVING_TARGET:g} of the "
        f"bare handler's req/s at {TARGET_CLIENTS} clients",
        met=met,
        figures=figures,
        baselines=baselines,
        notes=BOUND_NOTE if bound else "",
    )


if __name__ == "__main__":
    main()
