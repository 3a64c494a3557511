"""``morduc-stereo``: each command's output, and one clear error line (exit 2) on bad input."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from protocol.headers import parse_data_header
from protocol.laserscan import from_json
from server.stereo.calibration import load_calibration
from server.stereo.cli import main
from tests.conftest import real_data

PairMaker = Callable[..., tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]]
PINHOLE = ["--focal-px", "500", "--baseline-mm", "120", "--cx", "319.5", "--cy", "239.5"]


@pytest.fixture
def pair_files(tmp_path: Path, make_pair: PairMaker) -> list[str]:
    left, right = make_pair(20.0)
    cv2.imwrite(str(tmp_path / "L.png"), left)
    cv2.imwrite(str(tmp_path / "R.png"), right)
    truth = np.full(left.shape, 20.0, np.float32)
    cv2.imwrite(str(tmp_path / "gt.tif"), truth)
    return ["--left", str(tmp_path / "L.png"), "--right", str(tmp_path / "R.png")]


def test_scan_json(pair_files: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scan", *pair_files, *PINHOLE, "--json"]) == 0
    scan = from_json(capsys.readouterr().out)
    ranges = scan.array()
    assert np.median(ranges[np.isfinite(ranges)] * np.cos(scan.angles()[np.isfinite(ranges)])) == (
        pytest.approx(3.0, rel=0.01)
    )


def test_scan_data_line_and_summary(
    pair_files: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["scan", *pair_files, *PINHOLE, "--data", "--method", "min", "--row", "100"]) == 0
    laser = parse_data_header(capsys.readouterr().out)
    assert abs(laser.samples[90] - 3000) < 20
    assert main(["scan", *pair_files, *PINHOLE, "--paper"]) == 0
    assert "rays" in capsys.readouterr().out


def test_eval(pair_files: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["eval", *pair_files, *PINHOLE, "--truth", str(tmp_path / "gt.tif")]
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["within"] >= 0.99 and summary["coverage"] > 0.9
    assert main(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["angle_deg", "column", "truth_px", "scan_px", "error_px"]
    assert "within 1 px" in out[-1]


def test_export_and_scan_with_calib(
    pair_files: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sim.yaml"
    export = ["export-camera", "--width", "640", "--height", "480", "--fx", "500", "--fy", "500"]
    assert (
        main([*export, "--cx", "319.5", "--cy", "239.5", "--baseline-mm", "120", "--out", str(out)])
        == 0
    )
    assert load_calibration(out).baseline_mm == 120.0
    capsys.readouterr()
    assert main(["scan", *pair_files, "--calib", str(out), "--data"]) == 0
    assert abs(parse_data_header(capsys.readouterr().out).samples[90] - 3000) < 20


@pytest.mark.realdata
def test_calibrate_real_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = real_data("stereo", "opencv_chessboard_stereo_calib")
    out = tmp_path / "calib.yaml"
    args = ["calibrate", "--left", str(folder / "left*.jpg"), "--right", str(folder / "right*.jpg")]
    assert main([*args, "--board", "9x6", "--square-mm", "25", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error: 0.4" in text and "baseline: 83." in text
    assert load_calibration(out).rms_px is not None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["scan", "--left", "nope.png", "--right", "nope.png", *PINHOLE], "does not exist"),
        (["scan", "{pair}", "--focal-px", "500"], "camera is unknown"),
        (["scan", "{pair}", *PINHOLE, "--calib", "x.yaml"], "either --calib"),
        (["scan", "{pair}", "--calib", "{tmp}/missing.yaml"], "does not exist"),
        (["scan", "{pair}", *PINHOLE, "--row", "3"], "scan row 3"),
        (["scan", "{pair}", *PINHOLE, "--num-disparities", "50"], "multiple of 16"),
        (["scan", "{pair}", *PINHOLE, "--method", "mode"], "invalid choice"),
        (["scan", "{pair}", "--focal-px", "-1"], "positive"),
        (["eval", "{pair}", *PINHOLE, "--truth", "{tmp}/L.png", "--truth-scale", "0"], "positive"),
        (["eval", "{pair}", *PINHOLE, "--truth", "{tmp}/missing.tif"], "cannot read"),
        (
            [
                "calibrate",
                "--left",
                "{tmp}/none*.jpg",
                "--right",
                "x",
                "--square-mm",
                "1",
                "--out",
                "o",
            ],
            "no image",
        ),
        (
            [
                "calibrate",
                "--left",
                "a",
                "--right",
                "b",
                "--board",
                "9by6",
                "--square-mm",
                "1",
                "--out",
                "o",
            ],
            "board",
        ),
        (["frobnicate"], "invalid choice"),
        ([], "required"),
    ],
)
def test_errors_are_one_line(
    argv: list[str],
    message: str,
    pair_files: list[str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    expanded: list[str] = []
    for arg in argv:
        if arg == "{pair}":
            expanded += pair_files
        else:
            expanded.append(arg.replace("{tmp}", str(tmp_path)))
    try:
        status = main(expanded)
    except SystemExit as exit_:
        status = exit_.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    assert status == 2
    assert len(err.strip().splitlines()) == 1, err
    assert message in err and "Traceback" not in err
    assert err.startswith("morduc-stereo")
