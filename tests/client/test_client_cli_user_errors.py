"""What a user gets from ``morduc-client`` for an unwritable --out, a bad URL, a web server that
is not a Morduc server and a closed pipe: one clear line, no traceback, a telling exit code."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from client.cli import build_parser, main
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]


fakes = load_module(Path(__file__).with_name("client_fakes.py"))

PAGE = b"<html><body>router login</body></html>"
HTML = b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: %d\r\n\r\n%s" % (
    len(PAGE),
    PAGE,
)


@pytest.mark.parametrize("command", ["run", "record", "replay"])
def test_an_out_that_is_a_file_is_one_line_and_exit_2(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    not_a_dir = tmp_path / "taken"
    not_a_dir.write_text("keep me")
    recorded = tmp_path / "one.http"
    recorded.write_bytes(fakes.morduc_reply("/datilaserandimg.jpg"))
    source = [str(recorded)] if command == "replay" else ["--url", "http://127.0.0.1:9"]
    for out in (not_a_dir, not_a_dir / "sub"):
        assert (
            main(
                [
                    command,
                    *source,
                    "--frames" if command != "replay" else "--max-errors",
                    "1",
                    "--out",
                    str(out),
                ]
            )
            == 2
        )
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert err.startswith(f"morduc-client {command}: cannot write to --out {out}: "), err
    assert not_a_dir.read_text() == "keep me"


def test_a_port_out_of_range_in_the_url_names_the_url(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--url", "http://127.0.0.1:99999", "--out", "X"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "morduc-client run: not an http://host[:port] server URL: 'http://127.0.0.1:99999' "
        "(Port out of range 0-65535)"
    )


@pytest.mark.parametrize(("command", "what"), [("run", "frames"), ("record", "replies")])
def test_a_web_server_that_answers_html_fails_the_run(
    command: str, what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with fakes.ScriptedServer([], default=HTML) as server:
        code = main(
            [
                command,
                "--url",
                server.url,
                "--frames",
                "2",
                "--out",
                str(tmp_path),
                "--retries",
                "0",
                "--timeout",
                "5",
            ]
        )
    captured = capsys.readouterr()
    assert code == 1
    assert f"wrote 0 {what}" in captured.out and "2 malformed replies skipped" in captured.out
    assert "Traceback" not in captured.err


def test_a_usage_error_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--frames", "abc"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "morduc-client run: error: argument --frames: invalid int value: 'abc' (see --help)"
    )


@pytest.mark.slow
def test_decode_into_a_closed_pipe_has_no_traceback() -> None:
    replies = sorted(str(p) for p in (REPO / "fixtures" / "replies" / "lab").glob("*.http"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "client.cli", "decode", "--json", *replies],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # like `| head -0`: the reader is gone before the first line
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=30) == 1
    assert "Traceback" not in err, err


@pytest.mark.parametrize("command", ["run", "replay", "record", "decode"])
def test_help_names_every_option_once_with_its_default(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: None)" not in text and "default None" not in text
    sub = next(
        action.choices[command]
        for action in parser._actions
        if isinstance(action, argparse._SubParsersAction)
    )
    for action in sub._actions:
        assert action.help, f"{command} {action.option_strings or action.dest} has no help"
        assert action.help.count("default") <= 1, action.help
        assert ") (" not in action.help, action.help  # no doubled parentheses
    assert sub.description, f"{command} has no description"


@pytest.mark.parametrize("option", ["--config", "--moves-file"])
def test_a_config_or_moves_file_that_is_not_a_regular_file_is_one_line(
    option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "endless"
    link.symlink_to("/dev/zero")
    args = ["run", "--url", "http://127.0.0.1:9", "--out", str(tmp_path / "out"), option, str(link)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    what = "config" if option == "--config" else "moves file"
    assert err == (
        f"morduc-client run: cannot read {what} {link}: not a regular file: a character device"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a = " + "[" * 200_000, "is not TOML"),
        ("a = " + "9" * 5000, "is not TOML"),
        ("timeout = inf", "timeout: Input should be a finite number"),
        ("backoff = nan", "backoff: Input should be a finite number"),
        ("max_json_bytes = 0", "max_json_bytes: Input should be greater than 0"),
        ("max_pixels = 4294967296", "max_pixels: Input should be less than or equal to"),
    ],
)
def test_a_hostile_config_is_one_line(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "client.toml"
    config.write_text(text + "\n")
    recorded = tmp_path / "one.http"
    recorded.write_bytes(fakes.morduc_reply("/datilaserandimg.jpg"))
    assert main(["replay", str(recorded), "--out", str(tmp_path), "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert err.startswith(f"morduc-client replay: config {config}"), err


def test_a_non_finite_flag_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--url", "http://127.0.0.1:9", "--out", "X", "--timeout", "inf"]) == 2
    assert capsys.readouterr().err.strip() == (
        "morduc-client run: timeout: Input should be a finite number"
    )
