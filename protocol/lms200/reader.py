"""The LMS200 stream reader: a noisy byte stream in, telegrams and ACK/NAK events out.

Sans-IO and incremental, like h11's readers: the caller feeds whatever bytes the line gave
and gets back the events they complete; nothing is invented, and a frame hidden in garbage is
still found.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from protocol.lms200.crc import crc16
from protocol.lms200.telegram import (
    ACK,
    CRC_SIZE,
    HEADER_SIZE,
    LMS_ADDRESS,
    MAX_LENGTH,
    NAK,
    STX,
    Telegram,
    check_byte,
)


@dataclass(frozen=True, slots=True)
class Acknowledged:
    """The single ACK byte (0x06) the scanner sends for a good request."""


@dataclass(frozen=True, slots=True)
class NotAcknowledged:
    """The single NAK byte (0x15) the scanner sends for a request with a bad CRC."""


ACKNOWLEDGED: Final = Acknowledged()
NOT_ACKNOWLEDGED: Final = NotAcknowledged()
Event = Telegram | Acknowledged | NotAcknowledged


class StreamReader:
    """Turns a noisy byte stream into telegrams and ACK/NAK events, incrementally.

    ``feed(data)`` returns the events completed so far, in order. Between frames it slides to
    ``STX`` + the expected ``address``, rejects a LEN outside ``1..max_length``, a command
    code on the wrong side of 0x80 for the sender (both before waiting for the body) and a
    bad CRC, and restarts the search one byte after a rejected start, so a frame hidden in
    garbage is still found. It never invents a frame; an ACK or NAK byte outside a frame is
    reported as such. Counters: ``garbage_bytes`` (bytes discarded), ``bad_length``,
    ``bad_command``, ``bad_crc`` (rejected frame starts, see :attr:`rejected`) and
    ``telegrams``. ``checksum`` is the CRC function: :func:`~protocol.lms200.crc.crc16`
    unless a benchmark compares another.
    """

    def __init__(
        self,
        address: int = LMS_ADDRESS,
        max_length: int = MAX_LENGTH,
        checksum: Callable[[bytearray], int] = crc16,
    ) -> None:
        self.address = check_byte("address", address)
        self.max_length = max_length
        self.checksum = checksum
        self._min_length = 2 if address & 0x80 else 1
        self._command_bit = address & 0x80
        self._buffer = bytearray()
        self._buffer_offset = 0
        self.garbage_bytes = 0
        self.bad_length = 0
        self.bad_crc = 0
        self.bad_command = 0
        self.telegrams = 0
        self.acks = 0
        self.naks = 0

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buffer)

    @property
    def rejected(self) -> int:
        """Frame starts rejected so far (bad length, command or CRC)."""
        return self.bad_length + self.bad_command + self.bad_crc

    @property
    def fed(self) -> int:
        """Bytes fed so far, over the reader's whole life (the stream offset of the next)."""
        return self._buffer_offset + len(self._buffer)

    def reset(self) -> None:
        """Forget buffered bytes (after a port is reopened); counters are kept."""
        self.garbage_bytes += len(self._buffer)
        self._buffer_offset += len(self._buffer)
        self._buffer.clear()

    def stats(self) -> dict[str, int]:
        """The counters as a dictionary."""
        return {
            "telegrams": self.telegrams,
            "garbage_bytes": self.garbage_bytes,
            "bad_length": self.bad_length,
            "bad_crc": self.bad_crc,
            "bad_command": self.bad_command,
            "acks": self.acks,
            "naks": self.naks,
        }

    def _skip(self, buf: bytearray, start: int, end: int, events: list[tuple[Event, int]]) -> None:
        if buf.find(ACK, start, end) < 0 and buf.find(NAK, start, end) < 0:
            self.garbage_bytes += end - start
            return
        base = self._buffer_offset
        for index in range(start, end):
            byte = buf[index]
            if byte == ACK:
                self.acks += 1
                events.append((ACKNOWLEDGED, base + index))
            elif byte == NAK:
                self.naks += 1
                events.append((NOT_ACKNOWLEDGED, base + index))
            else:
                self.garbage_bytes += 1

    def feed(self, data: bytes | bytearray | memoryview) -> list[Event]:
        """Add bytes from the line; return the events they complete."""
        return [event for event, _ in self.feed_located(data)]

    def feed_located(self, data: bytes | bytearray | memoryview) -> list[tuple[Event, int]]:
        """Like :meth:`feed`, each event with the stream offset of its first byte.

        Offsets count every byte fed since the reader was made (see :attr:`fed`), so a
        caller that notes when each chunk arrived knows when each telegram began.
        """
        buf = self._buffer
        buf += data
        base = self._buffer_offset
        events: list[tuple[Event, int]] = []
        size = len(buf)
        pos = 0
        address = self.address
        checksum = self.checksum
        command_bit = self._command_bit
        while pos < size:
            stx = buf.find(STX, pos)
            stop = size if stx < 0 else stx
            if stop > pos:
                self._skip(buf, pos, stop, events)
                pos = stop
                if stx < 0:
                    break
            if size - pos < 2:
                break
            if buf[pos + 1] != address:
                self.garbage_bytes += 1
                pos += 1
                continue
            if size - pos < HEADER_SIZE:
                break
            length = buf[pos + 2] | buf[pos + 3] << 8
            if not self._min_length <= length <= self.max_length:
                self.bad_length += 1
                self.garbage_bytes += 1
                pos += 1
                continue
            if size - pos > HEADER_SIZE and buf[pos + HEADER_SIZE] & 0x80 != command_bit:
                # Replies carry codes 0x80 and up, requests codes below: not a frame start.
                self.bad_command += 1
                self.garbage_bytes += 1
                pos += 1
                continue
            body_end = pos + HEADER_SIZE + length
            if size < body_end + CRC_SIZE:
                break
            body = buf[pos:body_end]
            if checksum(body) != buf[body_end] | buf[body_end + 1] << 8:
                self.bad_crc += 1
                self.garbage_bytes += 1
                pos += 1
                continue
            events.append((Telegram.from_checked(body, address, length), base + pos))
            self.telegrams += 1
            pos = body_end + CRC_SIZE
        if pos:
            del buf[:pos]
            self._buffer_offset += pos
        return events
