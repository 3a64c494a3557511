"""Where every benchmark leaves its figures: ``bench/results/<name>.json``.

One document per benchmark, rewritten by each run: the machine, the date, the figures, the
baseline measured in the same run, the target and whether it was met. ``make bench`` renders
them all into ``bench/RESULTS.md`` (:mod:`tools.bench_report`); the history is git's.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
from collections.abc import Mapping
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, object]:
    """What the figures were measured on: CPU model, cores, Python, OS."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.partition(":")[2].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()}",
    }


def write(
    name: str,
    *,
    figure: str,
    baseline: str,
    target: str,
    met: bool | None,
    figures: Mapping[str, object],
    baselines: Mapping[str, object] | None = None,
    notes: str = "",
) -> Path:
    """Write ``bench/results/<name>.json`` and return its path.

    ``figure`` and ``baseline`` are the one-line summaries the tables show (units included);
    ``figures`` and ``baselines`` the numbers behind them, by name; ``met`` is ``None`` where
    the benchmark has no target or the run could not judge it (say why in ``notes``).
    """
    RESULTS.mkdir(exist_ok=True)
    document = {
        "benchmark": name,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "figure": figure,
        "baseline": baseline,
        "target": target,
        "met": met,
        "figures": dict(figures),
        "baselines": dict(baselines or {}),
        "notes": notes,
    }
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
    print(f"figures written to {path.relative_to(RESULTS.parent.parent)}")
    return path
