"""How the LMS200 driver starts a scanner, waits for it and tries again: decisions, no port.

The requests the driver sends and the replies that answer them (docs/protocol.md section 4),
the start-up and shut-down sequences over any :class:`Line` (the driver's is a serial port,
a test's can be the scanner model), the rates it looks for the scanner at, how long it waits
for an ACK and a reply, when a streaming scanner counts as silent, and the back-off between
start-ups with the moment a waiting ``start()`` gives up.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Final, Protocol

from protocol.lms200.replies import ModeReply, VariantReply
from protocol.lms200.telegram import (
    BAUD_MODES,
    HEADER_SIZE,
    MAX_LENGTH,
    POWER_UP_BAUD,
    OperatingMode,
    Reply,
    Telegram,
    Variant,
    baud_request,
    mode_request,
    status_request,
    values_request,
    variant_request,
    wire_time_s,
)
from server.errors import DeviceError, DeviceTimeoutError
from server.lms200.config import LMS200Config

logger = logging.getLogger(__name__)

DETECT_ORDER: Final = (9600, 38400, 19200, 500000)
"""Rates tried, after the configured one, when the scanner does not answer."""
MAX_FRAME: Final = HEADER_SIZE + MAX_LENGTH + 2
"""The longest telegram on the line, CRC included."""


@dataclass(frozen=True, slots=True)
class Request:
    """A request the driver sends, the reply code that answers it, its name in messages."""

    telegram: Telegram
    expect: Reply
    name: str


STOP_CONTINUOUS: Final = Request(
    mode_request(OperatingMode.ON_REQUEST), Reply.MODE, "stop continuous output (0x20 0x25)"
)
START_CONTINUOUS: Final = Request(
    mode_request(OperatingMode.CONTINUOUS), Reply.MODE, "continuous output (0x20 0x24)"
)
POLL: Final = Request(values_request(), Reply.VALUES, "request measured values (0x30 0x01)")
STATUS: Final = Request(status_request(), Reply.STATUS, "status request (0x31)")


def baud_switch(baud: int) -> Request:
    """The line rate switch to ``baud``."""
    return Request(
        baud_request(baud),
        Reply.MODE,
        f"line rate switch to {baud} baud (0x20 0x{BAUD_MODES[baud]:02X})",
    )


def variant_switch(variant: Variant) -> Request:
    """The switch to ``variant``'s angle and resolution."""
    return Request(
        variant_request(variant),
        Reply.VARIANT,
        f"variant switch (0x3B, {variant.angle} deg at {variant.resolution / 100:g} deg)",
    )


def check_mode(reply: Telegram, would_not: str) -> None:
    """Raise :class:`DeviceError` unless the ``0xA0`` ``reply`` says the switch was done.

    ``would_not`` completes "LMS200 would not ...", e.g. ``start continuous output``.
    """
    mode = ModeReply.from_telegram(reply)
    if not mode.done:
        raise DeviceError(f"LMS200 would not {would_not}: {mode.result.name}")


def check_variant(reply: Telegram, asked: Variant) -> Variant:
    """The variant the ``0xBB`` ``reply`` confirms; :class:`DeviceError` when it declined."""
    answer = VariantReply.from_telegram(reply)
    if not answer.accepted:
        raise DeviceError(
            f"LMS200 refused the variant {asked.angle},{asked.resolution} "
            f"(it stays at {answer.variant.angle},{answer.variant.resolution})"
        )
    return answer.variant


class Line(Protocol):
    """What the start-up needs of the host's end of a line (the driver's ``HostLine``)."""

    @property
    def baud(self) -> int:
        """The rate the line is open at."""
        ...

    def open(self, baud: int) -> None:
        """(Re)open the line at ``baud``."""
        ...

    def command(
        self, request: Request, *, retries: int | None = None, abortable: bool = True
    ) -> Telegram:
        """Send ``request`` and return its reply (``DeviceTimeoutError`` when none came)."""
        ...

    def use_variant(self, variant: Variant) -> None:
        """Decode the scans from now on as ``variant``'s."""
        ...


def start_up(line: Line, config: LMS200Config) -> int | None:
    """Continuous output off, the variant, the target rate, continuous output where asked.

    Returns the rate the line was switched to, ``None`` where it stayed; raises
    :class:`DeviceError` (or a :class:`TelegramError` for an unreadable reply).
    """
    find_scanner(line, config)
    line.use_variant(check_variant(line.command(variant_switch(config.variant)), config.variant))
    switched = None
    target = config.target_baud
    if target is not None and target != line.baud:
        switch_baud(line, target)
        switched = target
    if config.mode == "continuous":
        check_mode(line.command(START_CONTINUOUS), "start continuous output")
    return switched


def find_scanner(line: Line, config: LMS200Config) -> None:
    """Stop continuous output, looking for the scanner's rate when it does not answer."""
    tried: list[int] = []
    for rate, retries in rate_search(line.baud, config):
        if rate != line.baud:
            line.open(rate)
        tried.append(rate)
        try:
            line.command(STOP_CONTINUOUS, retries=retries)
        except DeviceTimeoutError as err:
            logger.debug("LMS200 not at %s baud: %s", rate, err)
            continue
        if rate != config.baud:
            logger.info("LMS200 on %s answered at %s baud", config.url, rate)
        return
    raise DeviceTimeoutError(
        f"LMS200 did not answer {STOP_CONTINUOUS.name} on {config.url} at any of "
        + ", ".join(map(str, tried))
        + " baud"
    )


def switch_baud(line: Line, baud: int, abortable: bool = True) -> None:
    """Switch the scanner to ``baud``, then reopen the line at it."""
    check_mode(line.command(baud_switch(baud), abortable=abortable), f"switch to {baud} baud")
    line.open(baud)


def shut_down(line: Line, restore_baud: bool) -> None:
    """Continuous output off and, with ``restore_baud``, the line back at 9600 baud."""
    line.command(STOP_CONTINUOUS, retries=2, abortable=False)
    if restore_baud and line.baud != POWER_UP_BAUD:
        switch_baud(line, POWER_UP_BAUD, abortable=False)


def rate_search(current: int, config: LMS200Config) -> list[tuple[int, int | None]]:
    """The rates to look for the scanner at, in order, each with its attempts.

    The line's current rate first with the configured retries (``None``), then the
    configured rate and, with ``detect_baud``, :data:`DETECT_ORDER`, one attempt each.

    >>> rate_search(38400, LMS200Config("loop://"))
    [(38400, None), (9600, 1), (19200, 1), (500000, 1)]
    """
    rates = [current, config.baud, *(DETECT_ORDER if config.detect_baud else ())]
    return [(rate, None if index == 0 else 1) for index, rate in enumerate(dict.fromkeys(rates))]


def exchange_timeouts(
    config: LMS200Config, baud: int, streaming: bool, reply_bytes: int | None = None
) -> tuple[float, float]:
    """Seconds to wait for the ACK of a request, then for its reply after the ACK.

    While the scanner streams, a telegram already on its way delays both by its line time.
    A reply of known size (``reply_bytes``) is waited for twice its line time and 50 ms, so
    a lost byte shows as a late reply.
    """
    in_the_way = wire_time_s(MAX_FRAME, baud) if streaming else 0.0
    reply_s = config.reply_timeout_s + in_the_way
    if reply_bytes is not None:
        reply_s = 0.05 + 2 * wire_time_s(reply_bytes, baud)
    return config.ack_timeout_s + in_the_way, reply_s


def scan_reply_bytes(variant: Variant) -> int:
    """The size of a ``0xB0`` scan of ``variant`` on the wire."""
    return HEADER_SIZE + 4 + 2 * variant.count + 2


def went_silent(now: float, since: float, last_scan: float | None, silence_s: float) -> bool:
    """No scan for ``silence_s`` in continuous mode, counted from ``since`` at the earliest."""
    last = since if last_scan is None else max(since, last_scan)
    return now - last > silence_s


class StartupRetry:
    """When the control thread runs the start-up again, and when ``start(wait=True)`` is told.

    The pause between failed start-ups doubles from ``reconnect_min_s`` to
    ``reconnect_max_s`` and is reset by a success. With ``fail_fast`` (a waiting start),
    until the first success, a port that cannot be opened or ``startup_attempts`` failures
    end the retries.
    """

    def __init__(self, config: LMS200Config, fail_fast: bool) -> None:
        self.config = config
        self.fail_fast = fail_fast
        self.pause_s = config.reconnect_min_s
        self.failures = 0
        self.connected_once = False

    def failed(self, no_port: bool) -> float | None:
        """One more failed start-up: the pause before the next, or ``None``: give up."""
        self.failures += 1
        if (
            self.fail_fast
            and not self.connected_once
            and (no_port or self.failures >= self.config.startup_attempts)
        ):
            return None
        pause, self.pause_s = self.pause_s, min(self.pause_s * 2, self.config.reconnect_max_s)
        return pause

    def succeeded(self) -> None:
        """The start-up completed: the next failure pauses the shortest time again."""
        self.pause_s = self.config.reconnect_min_s
        self.connected_once = True
