"""``morduc-stereo`` with a user's bad input: a message naming it, on one line of the real
stderr (OpenCV's own log lines included), exit status 2."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from server.stereo.cli import main

CAMERA = ["--focal-px", "500", "--baseline-mm", "120"]
EXPORT = [
    "export-camera",
    "--width",
    "640",
    "--height",
    "480",
    "--fx",
    "500",
    "--fy",
    "500",
    "--baseline-mm",
    "120",
]


def status_of(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        return int(exit_.code or 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["scan", "--left", "L", "--right", "R", *CAMERA, "--cx", "nan", "--cy", "1"],
            "argument --cx: must be a finite number, got 'nan'",
        ),
        (
            [
                "scan",
                "--left",
                "L",
                "--right",
                "R",
                *CAMERA,
                "--cx",
                "1",
                "--cy",
                "1",
                "--doffs",
                "inf",
            ],
            "argument --doffs: must be a finite number, got 'inf'",
        ),
        ([*EXPORT, "--cx", "1", "--cy", "nan", "--out", "c.yaml"], "argument --cy: must be"),
        (
            [*EXPORT, "--cx", "1", "--cy", "1", "--out", "{tmp}/taken/c.yaml"],
            "cannot write calibration file {tmp}/taken/c.yaml",
        ),
        ([*EXPORT, "--cx", "1", "--cy", "1", "--out", "{tmp}"], "cannot write calibration file"),
        (
            ["scan", "--left", "{tmp}", "--right", "{tmp}", *CAMERA, "--cx", "1", "--cy", "1"],
            "image {tmp} is not a file",
        ),
        (
            ["scan", "--left", "L", "--right", "R", "--calib", "{tmp}"],
            "calibration file {tmp} is not a file",
        ),
    ],
)
def test_bad_input_is_one_line_on_the_real_stderr(
    argv: list[str], message: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "taken").write_text("a file where a folder is expected")
    if "--calib" in argv:  # the images must exist for the calibration to be read
        for name in ("L", "R"):
            cv2.imwrite(str(tmp_path / f"{name}.png"), np.zeros((48, 64), np.uint8))
        argv = [str(tmp_path / f"{a}.png") if a in ("L", "R") else a for a in argv]
    expanded = [arg.replace("{tmp}", str(tmp_path)) for arg in argv]
    assert status_of(expanded) == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message.replace("{tmp}", str(tmp_path)) in err, err
