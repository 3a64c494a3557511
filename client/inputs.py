"""The files the client is given, read within bounds: recorded replies, camera models,
recording indexes, moves and config files.

Only regular files are read (a symlink to ``/dev/zero``, a FIFO, a device or a directory is
refused, named, before a byte is read), and never more than a limit: a file longer than it
is refused without reading past it. Every reply file goes through :func:`read_reply_file`,
with the same header and body caps as a reply off the wire.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterator
from pathlib import Path

from protocol.reply import MAX_BODY_BYTES, MAX_HEADER_BYTES, MorducReply, parse_reply

MAX_TEXT_FILE_BYTES = 1 << 20
"""A moves file or a ``--config`` file is at most 1 MiB."""
MAX_REPLY_FILE_BYTES = MAX_HEADER_BYTES + MAX_BODY_BYTES
"""A recorded reply is at most what the fetchers accept off the wire."""
_KINDS = {
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a directory",
}


class InputFileError(OSError):
    """A file that is not a regular file, or longer than its limit (``strerror`` says which)."""


def _open_regular(path: Path, max_bytes: int | None = None) -> int:
    """A descriptor of ``path`` opened for reading, if it is a regular file (no longer than
    ``max_bytes``, when given).

    Opened without blocking (a FIFO without a writer would wait forever) and checked on the
    descriptor itself, so what is read is what was checked.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    try:
        status = os.fstat(fd)
        if not stat.S_ISREG(status.st_mode):
            kind = _KINDS.get(stat.S_IFMT(status.st_mode), "not a file")
            raise InputFileError(errno.EINVAL, f"not a regular file: {kind}", str(path))
        if max_bytes is not None and status.st_size > max_bytes:
            raise _too_long(path, max_bytes)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _too_long(path: Path, max_bytes: int) -> InputFileError:
    return InputFileError(errno.EFBIG, f"longer than the limit of {max_bytes} bytes", str(path))


def read_regular_file(path: Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes``.

    Raises :class:`InputFileError` for anything but a regular file, or for one longer
    than ``max_bytes`` (by its size, before reading; should it grow, read no further than
    one byte past the limit), and ``OSError`` as ``open`` does.
    """
    fd = _open_regular(path, max_bytes)
    with os.fdopen(fd, "rb") as file:
        data = file.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise _too_long(path, max_bytes)
    return data


def read_text_file(path: Path, max_bytes: int = MAX_TEXT_FILE_BYTES) -> str:
    """A UTF-8 text file read as :func:`read_regular_file` reads it.

    Raises ``UnicodeDecodeError`` for bytes that are not UTF-8.
    """
    return read_regular_file(path, max_bytes).decode("utf-8")


def read_reply_file(path: Path) -> MorducReply:
    """One recorded reply (``curl -si`` output, a ``record`` file), bounded as a reply off
    the wire is; :class:`InputFileError` or :class:`~protocol.errors.ReplyError` else."""
    return parse_reply(read_regular_file(path, MAX_REPLY_FILE_BYTES))


def read_lines(path: Path, max_line_bytes: int) -> Iterator[tuple[int, bytes | None]]:
    """The lines of the regular file ``path`` with their 1-based numbers, without ends.

    A line longer than ``max_line_bytes`` is given as ``None`` (its bytes are skipped,
    never held), so one endless line cannot take the memory.
    """
    fd = _open_regular(path)
    with os.fdopen(fd, "rb") as file:
        number = 0
        while line := file.readline(max_line_bytes + 1):
            number += 1
            if len(line) <= max_line_bytes or line.endswith(b"\n"):
                yield number, line.rstrip(b"\r\n")
                continue
            while (rest := file.readline(max_line_bytes + 1)) and not rest.endswith(b"\n"):
                pass  # the rest of the long line, a piece at a time
            yield number, None
