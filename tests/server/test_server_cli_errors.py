"""``morduc-server`` start-up errors a user makes: one line on stderr, exit status 2."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from server.cli import main


def exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        return int(exit_.code or 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scene", "nosuch"], "unknown scene 'nosuch'"),
        (["--scene", "missing.toml"], "cannot read scene file missing.toml"),
        (["--laser", "stereo", "--scan-row", "99999"], "scan row 99999"),
        (["--laser", "stereo", "--calib", "missing.yaml"], "calibration file missing.yaml"),
        (["--width", "abc"], "argument --width: invalid int value: 'abc'"),
        (["--scan-method", "foo"], "argument --scan-method: invalid choice: 'foo'"),
        (["--trusted-proxy", "10.0.0.1,nginx"], "bad setting trusted_proxy='10.0.0.1,nginx'"),
        (["--seed", "-1"], "bad setting seed=-1: Input should be greater than or equal to 0"),
        (["--seed", str(2**64)], "bad setting seed=18446744073709551616"),
        (["--camera", "sim?seed=-1"], "camera 'sim?seed=-1': seed='-1'"),
        (["--camera", "v4l2:" + "9" * 30], "no device /dev/video999999...(30 digits)"),
        (["--camera", "v4l2:" + "9" * 5000], "device numbers are 0 to 255"),
        (["--camera", "v4l2:256"], "no device /dev/video256; device numbers are 0 to 255"),
        (["--camera", "v4l2:-1"], "expected v4l2:N or v4l2:N,M with device numbers N, M"),
        (["--camera", "v4l2:2,2"], "the two eyes are two different devices"),
        (["--scene", "/dev/zero"], "scene file /dev/zero is not a regular file"),
        (["--camera", "sim:/dev/zero"], "scene file /dev/zero is not a regular file"),
        (["--scene", "."], "scene file . is not a regular file"),
        (["--scene", "big.toml"], "scene file big.toml is over 1024 KiB: not a scene"),
        (["--scene", "binary.toml"], "scene file binary.toml is not UTF-8 text (byte 0)"),
        (["--scene", "fifo.toml"], "scene file fifo.toml is not a regular file"),
        (["--unix", "x" * 200], "bad setting unix="),
        (["--unix-mode", "rw"], "bad setting unix_mode='rw': expected octal permissions"),
        (["--unix", "dir/robot.sock"], "cannot listen on --unix dir/robot.sock: it exists and"),
        (["--unix", "nowhere/robot.sock"], "cannot listen on --unix nowhere/robot.sock: No such"),
    ],
)
def test_bad_start_up_input_is_one_line_and_exit_2(
    argv: list[str],
    message: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "big.toml").write_text("# a comment\n" * 100_000)
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe" * 100)
    os.mkfifo(tmp_path / "fifo.toml")  # no writer: opening it must not wait for one
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "robot.sock").write_text("a file, not a socket")
    assert exit_code(["--port", "0", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message in err and "Traceback" not in err
