"""What a fetching command asks for and how persistently: the server's URL, the moves, the
plan of resources, the retry policy, and the error when the server could not be reached.

Pure (no network): the offline commands and the command line use it without loading the HTTP
client.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from yarl import URL

from client.inputs import read_text_file
from protocol.errors import ProtocolError
from protocol.resources import Extension, Move, Resource, Service

NO_MOVE_WORDS = frozenset({"none", "-", "stop", "still"})


class FetchError(ConnectionError):
    """The server could not be reached, even after every retry."""


def parse_server_url(text: str) -> URL:
    """The base URL of a Morduc server (``http://host:port``); ``ValueError`` if it is not."""
    try:
        url = URL(text.strip())
        url.port  # noqa: B018 - yarl checks the port only when it is read
    except ValueError as err:
        raise ValueError(f"not an http://host[:port] server URL: {text!r} ({err})") from err
    if url.scheme != "http" or not url.host:
        raise ValueError(f"not an http://host[:port] server URL: {text!r}")
    return url


def parse_moves(text: str) -> list[Move | None]:
    """Moves from ``fow,fow,lft`` (commas, spaces or new lines; ``#`` starts a comment).

    ``none`` (or ``-``) is a frame without movement.
    """
    moves: list[Move | None] = []
    for line in text.splitlines():
        for word in line.split("#", 1)[0].replace(",", " ").split():
            lowered = word.lower()
            if lowered in NO_MOVE_WORDS:
                moves.append(None)
                continue
            try:
                moves.append(Move(lowered))
            except ValueError:
                valid = ", ".join(m.value for m in Move)
                raise ValueError(f"unknown move {word!r}: expected {valid} or none") from None
    return moves


def read_moves_file(path: Path) -> list[Move | None]:
    """The moves of a moves file (a regular file of at most 1 MiB); ``ValueError`` or
    ``OSError`` on a bad one."""
    return parse_moves(read_text_file(path))


def drive_plan(
    service: Service, moves: Sequence[Move | None], frames: int | None
) -> Iterator[Resource]:
    """The resources to request: one per move, then still frames up to ``frames``.

    The image (``.jpg``) form of ``service`` where it has one, else its ``.txt`` form.
    Without ``frames`` the plan is the moves, or endless still frames when there are none.
    """
    try:
        extension = Resource(service, None, Extension.JPG).extension
    except ProtocolError:
        extension = Extension.TXT
    count = 0
    while frames is None or count < frames:
        if count < len(moves):
            move = moves[count]
        elif frames is None and moves:
            return
        else:
            move = None
        yield Resource(service, move, extension)
        count += 1


@dataclass(frozen=True, slots=True)
class RetryPolicy:
    """How connection errors are retried: ``retries`` more tries, delays doubling."""

    retries: int = 5
    backoff_s: float = 0.2
    backoff_max_s: float = 5.0
    timeout_s: float = 10.0

    def delay(self, attempt: int) -> float:
        """The pause before retry number ``attempt`` (1-based)."""
        return float(min(self.backoff_max_s, self.backoff_s * 2 ** (attempt - 1)))
