"""``morduc-server`` start-up errors a user makes: one line on stderr, exit status 2."""

from __future__ import annotations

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
    assert exit_code(["--port", "0", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message in err and "Traceback" not in err
