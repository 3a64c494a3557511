"""Render ``bench/RESULTS.md`` from the figures the benchmarks wrote to ``bench/results/``.

python tools/bench_report.py            # writes bench/RESULTS.md
python tools/bench_report.py --check    # exits 1 where RESULTS.md is not what it renders
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results"
REPORT = REPO / "bench" / "RESULTS.md"

HEAD = """# Benchmark results

Rendered by `make bench` (`tools/bench_report.py`) from `bench/results/*.json`, which each
`bench/bench_*.py` rewrites when it runs; earlier figures are in git's history. Every figure
stands beside a baseline measured in the same run.

| benchmark | figure | baseline | target | met | measured |
|---|---|---|---|---|---|
"""
MET = {True: "yes", False: "**no**", None: "not judged"}


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render(results: Path = RESULTS) -> str:
    """The whole of RESULTS.md for the documents in ``results``."""
    documents = [json.loads(path.read_text()) for path in sorted(results.glob("*.json"))]
    rows = [
        "| `{}` | {} | {} | {} | {} | {} |".format(
            doc["benchmark"],
            _cell(doc["figure"]),
            _cell(doc["baseline"]),
            _cell(doc["target"]),
            MET[doc["met"]],
            doc["date"][:10],
        )
        for doc in documents
    ]
    details = []
    for doc in documents:
        machine = doc["machine"]
        lines = [
            f"## `{doc['benchmark']}`",
            "",
            f"{machine['cpu']}, {machine['cores']} cores, Python {machine['python']}, "
            f"{doc['date']}.",
            "",
        ]
        if doc.get("notes"):
            lines += [doc["notes"], ""]
        lines += ["| figure | value |", "|---|---|"]
        lines += [f"| {_cell(k)} | {_cell(v)} |" for k, v in doc["figures"].items()]
        lines += [f"| baseline: {_cell(k)} | {_cell(v)} |" for k, v in doc["baselines"].items()]
        details.append("\n".join(lines))
    return HEAD + "\n".join(rows) + "\n\n" + "\n\n".join(details) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare, write nothing")
    args = parser.parse_args()
    text = render()
    if args.check:
        if not REPORT.exists() or REPORT.read_text() != text:
            print(f"{REPORT.relative_to(REPO)} is not what bench/results renders", file=sys.stderr)
            return 1
        return 0
    REPORT.write_text(text)
    print(f"wrote {REPORT.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
