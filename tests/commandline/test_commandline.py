"""What every command line shares: one-line usage errors, OpenCV quiet, one BLAS thread, and
freed frame buffers kept (a decode that does not fault its pages in again)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from commandline.parser import EXIT_USAGE, OneLineParser
from commandline.runtime import one_blas_thread, quiet_opencv


def test_a_usage_error_is_one_line_naming_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    parser = OneLineParser(prog="morduc-x")
    parser.add_argument("--frames", type=int)
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--frames", "abc"])
    assert exit_.value.code == EXIT_USAGE == 2
    assert capsys.readouterr().err == (
        "morduc-x: error: argument --frames: invalid int value: 'abc' (see --help)\n"
    )


def test_quiet_opencv_silences_its_log() -> None:
    before = cv2.utils.logging.getLogLevel()
    try:
        quiet_opencv(verbose=True)
        assert cv2.utils.logging.getLogLevel() == before
        quiet_opencv()
        assert cv2.utils.logging.getLogLevel() == cv2.utils.logging.LOG_LEVEL_SILENT
    finally:
        cv2.utils.logging.setLogLevel(before)


def test_one_blas_thread_keeps_a_setting_and_says_when_it_comes_too_late(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert one_blas_thread() is False  # this process loaded numpy long ago
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    one_blas_thread()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"


FAULTS_PER_DECODE = """
import ctypes, resource, sys, cv2, numpy as np
from commandline.runtime import keep_frame_buffers
# glibc's starting thresholds (128 KiB), fixed: where they drift to depends on what the
# process freed before, so a plain process may or may not fault.
mallopt = ctypes.CDLL(None).mallopt
mallopt(-3, 128 * 1024)
mallopt(-1, 128 * 1024)
if sys.argv[1] == "keep" and not keep_frame_buffers():
    sys.exit("mallopt refused")
rng = np.random.default_rng(1)
ok, jpeg = cv2.imencode(".jpg", rng.integers(0, 255, (480, 1280, 3), np.uint8))
for _ in range(5):
    cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20)
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_kept_frame_buffers_decode_without_faulting_pages_in_again() -> None:
    def faults(mode: str) -> float:
        done = subprocess.run(
            [sys.executable, "-c", FAULTS_PER_DECODE, mode],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
        )
        return float(done.stdout)

    # A 1280x480 BGR frame is 450 pages: at the starting thresholds each decode maps them
    # afresh; kept, they are reused.
    assert faults("start") > 200
    assert faults("keep") < 20
