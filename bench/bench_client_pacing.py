"""Camera frames fused per request by ``morduc-client run``: paced to the server beside asking
as fast as it can (the baseline).

The simulated server (scene lab, 30 Hz camera) runs in a child process; the client runs for
a few seconds without ``--rate`` (it paces itself to the server's TickCount steps), then with
``--rate 1000`` (no pacing). Each reply whose frame was already fused is a repeat: counted,
not written. Figure: distinct frames written, and the requests each one cost (1.0 = none
wasted). Target: fewer requests per frame than the baseline, at least 90% as many frames.
Writes ``bench/results/bench_client_pacing.json``; exits 1 when the target is missed.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from _results import write  # noqa: E402

from server.process import SimulatedServer  # noqa: E402

_SUMMARY = re.compile(
    r"wrote (?P<frames>\d+) frames .*?(?P<malformed>\d+) malformed replies skipped, "
    r"(?P<refused>\d+) HTTP refusals, (?P<repeats>\d+) repeated frames skipped"
)


def one_run(url: str, seconds: float, rate: float | None) -> dict[str, int]:
    """Frames written, repeats skipped and distinct TickCounts of one client run."""
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "client.cli", "run", "--url", url]
        argv += ["--duration", str(seconds), "--out", out]
        if rate is not None:
            argv += ["--rate", str(rate)]
        done = subprocess.run(argv, capture_output=True, text=True, check=False, cwd=ROOT)
        match = _SUMMARY.search(done.stdout)
        if done.returncode != 0 or match is None:
            raise SystemExit(f"bench_client_pacing: the client failed: {done.stderr.strip()}")
        records = (Path(out) / "frames.jsonl").read_text(encoding="utf-8").splitlines()
        ticks = {json.loads(line)["odometry"]["tick_count_ms"] for line in records}
    figures = {name: int(value) for name, value in match.groupdict().items()}
    figures["distinct"] = len(ticks)
    figures["requests"] = figures["frames"] + figures["repeats"] + figures["malformed"]
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="per client run")
    args = parser.parse_args()
    with SimulatedServer("lab") as server:
        paced = one_run(server.url, args.seconds, None)
        baseline = one_run(server.url, args.seconds, 1000.0)
    for name, run in (("paced (no --rate)", paced), ("baseline (--rate 1000)", baseline)):
        cost = run["requests"] / max(1, run["frames"])
        print(
            f"{name:24s} {run['frames']:4d} frames written ({run['distinct']} distinct "
            f"TickCounts) from {run['requests']} requests, {run['repeats']} repeats: "
            f"{cost:.2f} requests per frame"
        )
    paced_cost = paced["requests"] / max(1, paced["frames"])
    baseline_cost = baseline["requests"] / max(1, baseline["frames"])
    met = paced_cost < baseline_cost and paced["frames"] >= 0.9 * baseline["frames"]
    print(
        f"requests per frame: paced {paced_cost:.2f}, baseline {baseline_cost:.2f} "
        f"(ratio {paced_cost / baseline_cost:.2f}); frames {paced['frames']} vs "
        f"{baseline['frames']}: target {'met' if met else 'NOT met'}"
    )
    write(
        "bench_client_pacing",
        figure=f"paced: {paced_cost:.2f} requests per frame, {paced['frames']} frames in "
        f"{args.seconds:g} s",
        baseline=f"--rate 1000: {baseline_cost:.2f} requests per frame, "
        f"{baseline['frames']} frames",
        target="fewer requests per frame than the baseline, >= 90% of its frames",
        met=met,
        figures={f"paced {name}": value for name, value in paced.items()}
        | {"requests per frame ratio": round(paced_cost / baseline_cost, 3)},
        baselines={f"--rate 1000 {name}": value for name, value in baseline.items()},
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
