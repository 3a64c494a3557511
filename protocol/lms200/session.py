"""The host's side of an LMS200 line as a sans-IO session, like h11's ``Connection``.

The session owns the stream reader (the only holder of the line's buffered bytes), the one
command in flight and the scans decoded so far; it never touches a port or a clock. Its
owner hands it the bytes it read with the time they arrived (:meth:`HostSession.receive`),
writes what :meth:`HostSession.send` returns, and asks :meth:`HostSession.outcome` with the
time now what became of the command: a reply, a NAK (resend), a damaged reply (resend now),
or a timeout. Scans come back stamped with when they were measured: when their first byte
arrived, from the earliest chunk of the telegram less the line time of its bytes up to that
chunk's end.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass
from typing import Final

from protocol.errors import TelegramError
from protocol.headers import LaserData
from protocol.lms200.reader import Acknowledged, NotAcknowledged, StreamReader
from protocol.lms200.replies import MeasuredValues
from protocol.lms200.telegram import POWER_UP_BAUD, Reply, Telegram, Variant, wire_time_s

_ARRIVALS_KEPT: Final = 4096
"""Chunk arrival records kept for the stamps (a flood without telegrams cannot grow them)."""


class Outcome(enum.Enum):
    """What became of the command in flight."""

    REPLY = "reply"
    NAK = "nak"
    DAMAGED = "damaged"
    TIMEOUT = "timeout"


@dataclass(frozen=True, slots=True)
class Scan:
    """One decoded scan: the Morduc form, the scanner's values and when it was measured."""

    laser: LaserData
    values: MeasuredValues
    measured: float


@dataclass(slots=True)
class _Exchange:
    """The command in flight: what it waits for and what has come of it."""

    expect: int
    deadline: float
    reply_timeout_s: float
    acked: bool = False
    nak: bool = False
    damaged: bool = False
    reply: Telegram | None = None


class HostSession:
    """The command/reply logic and the scan stream of one LMS200 line, without IO.

    One exchange at a time: :meth:`send` starts it, :meth:`outcome` reports it once decided,
    :meth:`finish` ends it. A reply matches when its code is the expected one or ``0x92``
    (refused). A frame rejected after the ACK of a poll is most likely its scan, so the
    exchange is then ``DAMAGED`` at once rather than after the reply timeout.
    """

    def __init__(self, variant: Variant | None = None, baud: int = POWER_UP_BAUD) -> None:
        self.reader = StreamReader()
        self.variant = variant or Variant()
        self.baud = baud
        self.scans = 0
        self.bad_scans = 0
        self.last_telegram: float | None = None
        self._arrivals: deque[tuple[int, float]] = deque(maxlen=_ARRIVALS_KEPT)
        self._exchange: _Exchange | None = None

    # --- the line ------------------------------------------------------------------------

    def new_line(self, baud: int) -> None:
        """The port was (re)opened at ``baud``: bytes buffered from the old one are dropped."""
        self.reader.reset()
        self._arrivals.clear()
        self.baud = baud

    def receive(self, data: bytes, arrived: float) -> list[Scan]:
        """Bytes read from the line at time ``arrived``; returns the scans they complete."""
        reader = self.reader
        rejected = reader.rejected
        events = reader.feed_located(data)
        self._arrivals.append((reader.fed, arrived))
        exchange = self._exchange
        if (
            reader.rejected > rejected
            and exchange is not None
            and exchange.acked
            and exchange.expect == Reply.VALUES
        ):
            exchange.damaged = True
        scans: list[Scan] = []
        for event, start in events:
            if isinstance(event, Telegram):
                self.last_telegram = arrived
                if event.command == Reply.VALUES:
                    scan = self._decode_scan(event, self._began_at(start))
                    if scan is not None:
                        scans.append(scan)
                if (
                    exchange is not None
                    and exchange.reply is None
                    and event.command in (exchange.expect, Reply.REFUSED)
                ):
                    exchange.reply = event
            elif exchange is not None and isinstance(event, Acknowledged):
                if not exchange.acked:
                    exchange.acked = True
                    exchange.deadline = arrived + exchange.reply_timeout_s
            elif exchange is not None and isinstance(event, NotAcknowledged):
                exchange.nak = True
        return scans

    def streaming(self, now: float, within_s: float = 0.5) -> bool:
        """A telegram arrived within ``within_s`` of ``now`` (the scanner is sending)."""
        return self.last_telegram is not None and now - self.last_telegram < within_s

    def _began_at(self, start: int) -> float:
        arrivals = self._arrivals
        while arrivals and arrivals[0][0] <= start:
            arrivals.popleft()
        baud = self.baud
        return min(arrived - wire_time_s(end - start, baud) for end, arrived in arrivals)

    def _decode_scan(self, telegram: Telegram, measured: float) -> Scan | None:
        try:
            values = MeasuredValues.from_telegram(telegram)
            laser = values.to_laser_data(self.variant)
        except TelegramError:
            self.bad_scans += 1
            return None
        self.scans += 1
        return Scan(laser, values, measured)

    # --- the command in flight -----------------------------------------------------------

    def send(
        self,
        request: Telegram,
        expect: int,
        now: float,
        ack_timeout_s: float,
        reply_timeout_s: float,
    ) -> bytes:
        """Start an exchange: the bytes to write for ``request``, which ``expect`` answers.

        The scanner must ACK within ``ack_timeout_s`` of ``now`` and reply within
        ``reply_timeout_s`` of its ACK.
        """
        self._exchange = _Exchange(expect, now + ack_timeout_s, reply_timeout_s)
        return request.build()

    @property
    def acked(self) -> bool:
        """The exchange in flight was acknowledged."""
        return self._exchange is not None and self._exchange.acked

    def outcome(self, now: float) -> Outcome | None:
        """What became of the exchange by ``now``; ``None`` while it is still open."""
        exchange = self._exchange
        if exchange is None:
            raise TelegramError("no LMS200 command in flight")
        if exchange.reply is not None:
            return Outcome.REPLY
        if exchange.nak:
            return Outcome.NAK
        if exchange.damaged:
            return Outcome.DAMAGED
        if now >= exchange.deadline:
            return Outcome.TIMEOUT
        return None

    @property
    def reply(self) -> Telegram | None:
        """The reply to the exchange in flight, once it came."""
        return None if self._exchange is None else self._exchange.reply

    def deadline(self) -> float | None:
        """When the exchange in flight times out, as it stands (an ACK moves it)."""
        return None if self._exchange is None else self._exchange.deadline

    def finish(self) -> Telegram | None:
        """End the exchange; its reply, if one came."""
        exchange, self._exchange = self._exchange, None
        return None if exchange is None else exchange.reply

    def stats(self) -> dict[str, int]:
        """The stream reader's counters and the scans decoded or dropped."""
        return {**self.reader.stats(), "scans": self.scans, "bad_scans": self.bad_scans}
