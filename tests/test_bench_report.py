"""The benchmark figures' round trip: bench/_results.py writes a document, the report renders it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, load_module

results: Any = load_module(REPO / "bench" / "_results.py")
report: Any = load_module(REPO / "tools" / "bench_report.py")


def test_written_documents_render_one_row_each_and_their_details(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(results, "RESULTS", tmp_path)
    results.write(
        "bench_b",
        figure="9.5 scans/s | under faults",
        baseline="10.2 scans/s",
        target="< 2 s",
        met=False,
        figures={"scans/s": 9.5},
        baselines={"fault-free scans/s": 10.2},
        notes="a loaded machine",
    )
    results.write("bench_a", figure="1 ms", baseline="2 ms", target="", met=None, figures={})
    assert "figures written to" in capsys.readouterr().out
    document = json.loads((tmp_path / "bench_b.json").read_text())
    assert document["machine"]["cores"] and document["date"]
    text = report.render(tmp_path)
    rows = [line for line in text.splitlines() if line.startswith("| `bench_")]
    assert [row.split("`")[1] for row in rows] == ["bench_a", "bench_b"]
    assert "9.5 scans/s \\| under faults" in rows[1] and "| **no** |" in rows[1]
    assert "| not judged |" in rows[0]
    assert "| baseline: fault-free scans/s | 10.2 |" in text
    assert "a loaded machine" in text


def test_a_non_finite_figure_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(results, "RESULTS", tmp_path)
    with pytest.raises(ValueError, match="JSON compliant"):
        results.write(
            "bench_x", figure="", baseline="", target="", met=None, figures={"x": float("nan")}
        )
