"""What a new user reads first: ``--help`` of morduc-server and morduc-stereo, start-up checks,
and no OpenCV log lines before our one-line errors."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from server import cli as server_cli
from server.stereo import cli as stereo_cli

STEREO_COMMANDS = ("calibrate", "scan", "eval", "export-camera")


def help_text(main: object, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)  # type: ignore[operator]
    assert exit_.value.code == 0
    return capsys.readouterr().out


def option_helps(text: str) -> dict[str, str]:
    """Each option's help text, joined over its lines."""
    helps: dict[str, str] = {}
    current = None
    for line in text.splitlines():
        match = re.match(r"^  (-\w, )?(--[\w-]+)", line)
        if match:
            current = match[2]
            helps[current] = line[match.end() :]
        elif current is not None and line.startswith("    "):
            helps[current] += " " + line.strip()
        else:
            current = None
    return {k: " ".join(v.split()) for k, v in helps.items()}


def all_helps(capsys: pytest.CaptureFixture[str]) -> dict[str, str]:
    texts = {"morduc-server": help_text(server_cli.main, ["--help"], capsys)}
    texts["morduc-stereo"] = help_text(stereo_cli.main, ["--help"], capsys)
    for command in STEREO_COMMANDS:
        texts[f"morduc-stereo {command}"] = help_text(stereo_cli.main, [command, "--help"], capsys)
    return texts


def test_every_default_is_stated_at_most_once_and_none_is_never_one(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for name, text in all_helps(capsys).items():
        assert "(default: None)" not in text, name
        assert "``" not in text, name  # no raw reST
        assert "px or mm" not in text, name
        for option, words in option_helps(text).items():
            assert words.lower().count("default") <= 1, (name, option, words)


def test_defaults_and_choices_are_shown(capsys: pytest.CaptureFixture[str]) -> None:
    server = option_helps(help_text(server_cli.main, ["--help"], capsys))
    assert server["--host"].endswith("(default: 127.0.0.1)")
    assert server["--laser"].endswith("(default: sim)")
    assert server["--max-connections"].endswith("(default: 512)")
    assert server["--max-streams"].endswith("(default: 32)")
    assert "{max,min,mean,median}" in help_text(server_cli.main, ["--help"], capsys)
    scan = option_helps(help_text(stereo_cli.main, ["scan", "--help"], capsys))
    assert scan["--method"].endswith("(default: median)")
    assert scan["--doffs"].endswith("(default: 0.0)")
    assert "(default" not in scan["--left"]
    export = option_helps(help_text(stereo_cli.main, ["export-camera", "--help"], capsys))
    assert export["--baseline-mm"] == "BASELINE_MM baseline (mm)"


def test_every_stereo_command_has_a_description(capsys: pytest.CaptureFixture[str]) -> None:
    for command in STEREO_COMMANDS:
        text = help_text(stereo_cli.main, [command, "--help"], capsys)
        paragraphs = text.split("\n\n")
        assert len(paragraphs) > 2 and not paragraphs[1].startswith("options:"), command


def test_a_missing_calibration_file_stops_start_up_whatever_the_laser(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    for laser in ("sim", "stereo"):
        assert server_cli.main(["--port", "0", "--laser", laser, "--calib", "head.yaml"]) == 2
        err = capsys.readouterr().err.strip()
        assert err == (
            "morduc-server: bad setting calib='head.yaml': calibration file head.yaml does not "
            "exist"
        ), laser
    assert server_cli.main(["--port", "0", "--calib", str(tmp_path)]) == 2
    assert "is not a file" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(os.path.exists("/dev/video0"), reason="a camera is attached here")
def test_a_missing_v4l2_camera_is_our_line_alone() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "server.cli", "--camera", "v4l2:0,1", "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines == ["morduc-server: camera /dev/video0 cannot be opened"]
