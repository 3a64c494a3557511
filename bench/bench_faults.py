"""Fault run: the LMS200 emulator's faults on, the driver reading through pyserial.

Garbage bursts, corrupted CRCs and dropped bytes for the whole run, and the device
vanishing a few times. Reports scans delivered beside a fault-free run of the same length
(the baseline), frames dropped and garbage skipped, and the time from the device's return
to the next scan (target: under 2 s after every outage). Writes
``bench/results/bench_faults.json``; exits 1 when the target is missed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _results import write

from server.errors import DeviceError
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import Faults, room_scan
from server.lms200.source import LMS200Laser
from server.sources.base import LaserReading


def _reading(laser: LMS200Laser) -> LaserReading | None:
    """The latest scan; ``None`` while the laser says it is unavailable (an outage)."""
    try:
        return laser.read()
    except DeviceError:
        return None


def run(
    link: Path, seconds: float, faults: Faults, outages: int, outage_s: float
) -> dict[str, float]:
    spec = f"lms200:{link}?baud=9600&target_baud=38400&mode=continuous"
    with LMS200Emulator(room_scan, link, faults=faults) as emulator:
        laser = LMS200Laser.from_spec(spec)
        try:
            deadline = time.monotonic() + 5.0
            while _reading(laser) is None and time.monotonic() < deadline:
                time.sleep(0.01)
            first = laser.driver.stats()["scans"]
            t0 = time.monotonic()
            recover: list[float] = []
            gap = seconds / (outages + 1)
            for k in range(outages):
                time.sleep(max(0.0, t0 + gap * (k + 1) - time.monotonic()))
                emulator.disconnect(outage_s)
                back = time.monotonic() + outage_s
                time.sleep(outage_s)
                while True:
                    reading = _reading(laser)
                    if reading is not None and reading.stamp > back:
                        recover.append(reading.stamp - back)
                        break
                    if time.monotonic() > back + 10.0:
                        recover.append(float("inf"))
                        break
                    time.sleep(0.005)
            time.sleep(max(0.0, t0 + seconds - time.monotonic()))
            stats = laser.driver.stats()
            elapsed = time.monotonic() - t0
        finally:
            laser.close()
    return {
        "scans_per_s": (stats["scans"] - first) / elapsed,
        "dropped_frames": float(stats["dropped_frames"]),
        "garbage_bytes": float(stats["garbage_bytes"]),
        "reconnects": float(stats["reconnects"]),
        "recover_median_s": statistics.median(recover) if recover else float("nan"),
        "recover_max_s": max(recover) if recover else float("nan"),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--outages", type=int, default=3)
    parser.add_argument("--outage-s", type=float, default=1.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        link = Path(folder) / "ttyLMS"
        clean = run(link, args.seconds / 2, Faults(), 0, 0.0)
        noisy = run(
            link,
            args.seconds,
            Faults(garbage_rate=0.2, corrupt_rate=0.1, drop_rate=0.1, seed=1),
            args.outages,
            args.outage_s,
        )
    print(f"{'run':<28} {'scans/s':>8} {'dropped':>8} {'garbage B':>9} {'reconnects':>10}")
    for name, r in (("fault-free (baseline)", clean), ("garbage+crc+drops+outages", noisy)):
        print(
            f"{name:<28} {r['scans_per_s']:>8.2f} {r['dropped_frames']:>8.0f} "
            f"{r['garbage_bytes']:>9.0f} {r['reconnects']:>10.0f}"
        )
    ratio = noisy["scans_per_s"] / clean["scans_per_s"]
    print(f"scans delivered under faults: {ratio:.2f} of the fault-free rate")
    print(
        f"time from the device's return to the next scan: median "
        f"{noisy['recover_median_s']:.2f} s, max {noisy['recover_max_s']:.2f} s "
        f"over {args.outages} outages (target < 2 s)"
    )
    recovered = noisy["recover_max_s"]
    met = math.isfinite(recovered) and recovered < 2.0
    write(
        "bench_faults",
        figure=f"{noisy['scans_per_s']:.2f} scans/s under faults ({ratio:.2f} of fault-free); "
        f"the next scan {noisy['recover_median_s']:.2f} s (median), {recovered:.2f} s (max) "
        f"after the device's return",
        baseline=f"fault-free run: {clean['scans_per_s']:.2f} scans/s",
        target="the next scan < 2 s after every outage",
        met=met,
        figures={
            "scans/s under faults": round(noisy["scans_per_s"], 2),
            "share of the fault-free rate": round(ratio, 3),
            "frames dropped": noisy["dropped_frames"],
            "garbage bytes skipped": noisy["garbage_bytes"],
            "reconnects": noisy["reconnects"],
            "outages": args.outages,
            "recovery median, s": round(noisy["recover_median_s"], 3),
            "recovery max, s": round(recovered, 3) if math.isfinite(recovered) else "never",
        },
        baselines={"fault-free scans/s": round(clean["scans_per_s"], 2)},
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
