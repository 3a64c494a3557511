"""The client's bounded file reading: regular files only, never past a limit, long lines
skipped a piece at a time."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from client.inputs import InputFileError, read_lines, read_regular_file, read_reply_file
from protocol.errors import ReplyError


def test_a_regular_file_is_read_whole_up_to_the_limit(tmp_path: Path) -> None:
    path = tmp_path / "f"
    path.write_bytes(b"x" * 100)
    assert read_regular_file(path, 100) == b"x" * 100
    with pytest.raises(InputFileError, match="longer than the limit of 99 bytes") as info:
        read_regular_file(path, 99)
    assert info.value.filename == str(path)


@pytest.mark.parametrize(
    ("make", "kind"),
    [
        (lambda p: p.symlink_to("/dev/zero"), "a character device"),
        (os.mkfifo, "a FIFO"),  # no writer: opening must not wait for one
        (Path.mkdir, "a directory"),
    ],
)
def test_anything_but_a_regular_file_is_refused_before_it_is_read(
    make: Callable[[Path], object], kind: str, tmp_path: Path
) -> None:
    path = tmp_path / "x.http"
    make(path)
    with pytest.raises(InputFileError, match=f"^.*not a regular file: {kind}") as info:
        read_regular_file(path, 1000)
    assert info.value.strerror == f"not a regular file: {kind}"
    with pytest.raises(InputFileError, match=kind):
        list(read_lines(path, 1000))


def test_a_missing_file_is_the_usual_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_regular_file(tmp_path / "missing", 10)


def test_a_recorded_reply_is_read_with_the_reply_caps(tmp_path: Path) -> None:
    path = tmp_path / "r.http"
    path.write_bytes(b"HTTP/1.1 200 OK\r\nContent-Length: 99999999999\r\n\r\n")
    with pytest.raises(ReplyError, match="Content-Length 99999999999 exceeds"):
        read_reply_file(path)


def test_a_line_past_the_limit_is_none_and_the_next_ones_go_on(tmp_path: Path) -> None:
    path = tmp_path / "record.jsonl"
    path.write_bytes(b"one\r\n" + b"x" * 10_000 + b"\ntwo\n\nlast")
    assert list(read_lines(path, 100)) == [
        (1, b"one"),
        (2, None),
        (3, b"two"),
        (4, b""),
        (5, b"last"),
    ]


@given(
    st.lists(st.binary(max_size=30).map(lambda b: b.replace(b"\n", b"")), max_size=8),
    st.integers(min_value=1, max_value=25),
)
def test_lines_are_the_file_split_at_new_lines_the_long_ones_none(
    lines: list[bytes], limit: int
) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "lines"
        path.write_bytes(b"".join(line + b"\n" for line in lines))
        expected = [
            (number, line.rstrip(b"\r") if len(line) + 1 <= limit + 1 else None)
            for number, line in enumerate(lines, start=1)
        ]
        assert list(read_lines(path, limit)) == expected
