"""``morduc-lms200`` with a user's bad input: nothing of theirs replaced, one line, exit 2."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from server.lms200.cli import _parser, main
from server.lms200.emulator import LMS200Emulator


def exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        return int(exit_.code or 0)


@pytest.mark.parametrize("kind", ["file", "directory"])
def test_emulate_never_replaces_a_file_or_directory_at_the_link(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    taken = tmp_path / "notes"
    if kind == "file":
        taken.write_text("keep me")
    else:
        taken.mkdir()
    assert exit_code(["emulate", "--link", str(taken), "--scene", "empty"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("morduc-lms200: error: "), err
    assert err.endswith(f"link {taken} exists and is not a symlink: not replacing it")
    if kind == "file":
        assert taken.read_text() == "keep me"
    else:
        assert taken.is_dir()


def test_an_old_link_is_still_replaced(tmp_path: Path) -> None:
    link = tmp_path / "ttyLMS"
    link.symlink_to(tmp_path / "gone")
    with LMS200Emulator(link=link) as emulator:
        assert link.is_symlink() and link.resolve() != tmp_path / "gone"
        assert emulator.path == str(link)
    assert not link.is_symlink()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["emulate", "--link", "L", "--baud", "abc"], "argument --baud: 'abc' is not one of"),
        (["emulate", "--link", "L", "--garbage-rate", "x"], "--garbage-rate: not a number"),
        (["emulate", "--link", "L", "--disconnect-every", "nan"], "--disconnect-every: must be"),
        (["emulate", "--link", "L", "--disconnect-for", "-1"], "--disconnect-for: must be"),
        (["emulate", "--link", "L", "--delay-ms", "-5"], "--delay-ms: must be a number"),
        (["emulate", "--link", "L", "--error-rate", "2"], "--error-rate: a rate is within"),
        (["emulate", "--link", "L", "--error-code", "812"], "not an LMS200 no-return code"),
        (["probe", "/dev/ttyUSB0", "--timeout", "0"], "argument --timeout: must be a positive"),
        (["bogus"], "invalid choice: 'bogus'"),
    ],
)
def test_bad_flags_are_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert exit_code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_help_describes_every_command_and_option(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--help"], ["emulate", "--help"], ["probe", "--help"]):
        assert exit_code(argv) == 0
        text = capsys.readouterr().out
        assert "``" not in text and "(default: None)" not in text, text
    parser = _parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in commands.choices.items():
        assert command.description, name
        for action in command._actions:
            assert action.help, (name, action.option_strings)


def test_emulate_takes_the_servers_scenes_only(capsys: pytest.CaptureFixture[str]) -> None:
    assert exit_code(["emulate", "--link", "L", "--scene", "room"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "unknown scene 'room': built-in scenes are" in err
    assert exit_code(["emulate", "--link", "L", "--scene", "lab", "--follow", "x:1"]) == 2
    assert "needs the server's http:// URL" in capsys.readouterr().err
