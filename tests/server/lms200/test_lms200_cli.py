"""``morduc-lms200``: probe against the emulator, clear one-line errors, emulate as a process."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from server.lms200.cli import main
from server.lms200.emulator import LMS200Emulator

pytestmark = pytest.mark.timeout(60)


def test_probe_prints_status_and_one_scan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "lms200"
    with LMS200Emulator(link=link, baud=38400):
        assert main(["probe", str(link), "--baud", "38400"]) == 0
    out = capsys.readouterr().out
    assert "at 38400 baud" in out
    assert "operating_mode: on_request" in out
    assert "scan: 181 samples" in out
    assert out.strip().splitlines()[-1].startswith("Data: Laser/")


def test_probe_missing_port_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["probe", str(tmp_path / "ttyUSB9")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("morduc-lms200: error: cannot open LMS200 port")


def test_probe_silent_line_is_exit_3(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["probe", "loop://", "--timeout", "5"]) == 3
    err = capsys.readouterr().err
    assert "did not answer stop continuous output (0x20 0x25)" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_emulate_process_then_probe(tmp_path: Path) -> None:
    link = tmp_path / "lms200"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "server.lms200.cli",
            "emulate",
            "--link",
            str(link),
            "--baud",
            "19200",
            "--garbage-rate",
            "0.2",
            "--seed",
            "7",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 10
        while not link.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link.exists()
        probe = subprocess.run(
            [sys.executable, "-m", "server.lms200.cli", "probe", str(link), "--json"],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        assert probe.returncode == 0, probe.stderr
        assert '"baud": 19200' in probe.stdout
    finally:
        process.terminate()
        out, err = process.communicate(timeout=10)
    assert process.returncode == 0, err
    assert "LMS200 emulator on" in out
    assert not link.exists()


def test_scene_scans_come_from_the_simulator(tmp_path: Path) -> None:
    from server.lms200.cli import scan_provider
    from server.lms200.driver import LMS200Driver
    from server.sim.robot import SimRobot

    truth = SimRobot.from_scene("lab").true_ranges_mm()
    link = tmp_path / "lms200"
    with LMS200Emulator(scan_provider("lab"), link, baud=500000):
        with LMS200Driver(f"{link}?baud=500000&mode=poll") as driver:
            reading = driver.wait_for_scan(3.0)
    assert reading is not None
    ranges = reading.laser.ranges_mm()
    hit = (truth < 8000) & np.isfinite(ranges)
    assert hit.sum() > 90
    assert abs(ranges[hit] - truth[hit]).max() < 200
