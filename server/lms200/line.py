"""The host's end of an LMS200 line: a pyserial port around the sans-IO session, no threads.

Ports are opened only through ``serial.serial_for_url``, so ``/dev/ttyUSB0``, a pty path,
``socket://host:port`` (ser2net), ``rfc2217://`` and ``loop://`` all work. The
:class:`~protocol.lms200.session.HostSession` is the one owner of the line's buffered bytes
and is only touched under :attr:`HostLine.cond`: the driver's reader thread calls
:meth:`HostLine.read_once`, its control thread :meth:`HostLine.command`, which writes a request
and waits for its ACK and reply, resending after a NAK (docs/protocol.md section 4). Its
errors say what became of the port: :class:`LMS200PortError` (not opened, or lost) and
:class:`StoppedError` (the driver is closing).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Final

import serial

from protocol.lms200.session import HostSession, Outcome, Scan
from protocol.lms200.telegram import Reply, Telegram, Variant
from server.counters import Counters
from server.errors import DeviceError, DeviceTimeoutError
from server.lms200.config import LMS200Config
from server.lms200.startup import Request, exchange_timeouts
from server.sources.base import LaserReading

logger = logging.getLogger(__name__)

SERIAL_ERRORS: Final = (serial.SerialException, OSError, TypeError, AttributeError)
"""What pyserial raises from a port that went away (closed under a read, unplugged)."""
_READ_TIMEOUT_S: Final = 0.02
_NAK_PAUSE_S: Final = 0.03


class LMS200PortError(DeviceError):
    """The serial port could not be opened, or was lost."""


class StoppedError(DeviceError):
    """The driver is closing: the command in progress was abandoned."""


def reason(err: BaseException) -> str:
    """The operating system's reason where pyserial wraps it (its message repeats the path).

    >>> import serial
    >>> try:
    ...     raise serial.SerialException("could not open port /dev/x") from FileNotFoundError(
    ...         2, "No such file or directory"
    ...     )
    ... except serial.SerialException as err:
    ...     reason(err)
    'No such file or directory'
    """
    for cause in (err, err.__cause__, err.__context__):
        if (
            isinstance(cause, OSError)
            and cause.strerror
            and not isinstance(cause, serial.SerialException)
        ):
            return cause.strerror
    return str(err)


class HostLine:
    """One port and its session: open at a rate, read, send a command and wait for its reply.

    ``counters`` receives ``naks``, ``timeouts`` and ``refused``; ``stop`` set abandons an
    abortable command; ``on_lost`` is told why when the port goes away.
    """

    def __init__(
        self,
        config: LMS200Config,
        counters: Counters,
        stop: threading.Event,
        on_lost: Callable[[str], None],
    ) -> None:
        self.config = config
        self.session = HostSession(config.variant, config.baud)
        self.cond = threading.Condition()
        """Guards the session and :attr:`latest`; notified on every read and loss."""
        self.lost = threading.Event()
        self.latest: LaserReading | None = None
        self._counters = counters
        self._stop = stop
        self._on_lost = on_lost
        self._port: Any = None
        self._port_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()

    @property
    def baud(self) -> int:
        """The rate the port is open at (or will reopen at)."""
        return self.session.baud

    @property
    def variant(self) -> Variant:
        """The variant the scans are decoded as."""
        return self.session.variant

    @property
    def is_open(self) -> bool:
        """A port is open."""
        return self._port is not None

    def use_variant(self, variant: Variant) -> None:
        """Decode the scans from now on as ``variant``'s (the one the scanner confirmed)."""
        with self.cond:
            self.session.variant = variant

    def stats(self) -> tuple[dict[str, int], int, Variant]:
        """The session's counters, the rate and the variant, read together."""
        with self.cond:
            return self.session.stats(), self.session.baud, self.session.variant

    # --- the port ------------------------------------------------------------------------

    def open(self, baud: int) -> None:
        """Open (or reopen) the port at ``baud``; the session starts the new line afresh."""
        with self._port_lock:
            self._close_port()
            try:
                port = serial.serial_for_url(
                    self.config.url, baudrate=baud, timeout=_READ_TIMEOUT_S, write_timeout=2.0
                )
            except (serial.SerialException, OSError, ValueError) as err:
                raise LMS200PortError(
                    f"cannot open LMS200 port {self.config.url}: {reason(err)}"
                ) from err
            with self.cond:
                self.session.new_line(baud)
            self._port = port
            self.lost.clear()

    def close(self) -> None:
        """Close the port, if open."""
        with self._port_lock:
            self._close_port()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def _port_lost(self, port: Any, err: BaseException) -> None:
        """Called with ``_port_lock`` held: forget ``port`` if current, wake whoever waits."""
        if port is not self._port or port is None:
            return
        logger.warning("LMS200 port %s lost: %s", self.config.url, err)
        self._close_port()
        self._on_lost(f"port lost: {err}")
        self.lost.set()
        with self.cond:
            self.cond.notify_all()

    def _write(self, frame: bytes) -> None:
        with self._write_lock:
            port = self._port
            if port is None:
                raise LMS200PortError(f"LMS200 port {self.config.url} is not open")
            try:
                port.write(frame)
            except SERIAL_ERRORS as err:
                with self._port_lock:
                    self._port_lost(port, err)
                raise LMS200PortError(f"writing to LMS200 port {self.config.url}: {err}") from err

    # --- reading -------------------------------------------------------------------------

    def read_once(self) -> list[Scan]:
        """Read what the port has (waiting up to its read timeout); the scans it completes."""
        port = self._port
        if port is None:
            return []
        with self._port_lock:
            if port is not self._port:
                return []
            try:
                data = port.read(port.in_waiting or 1)
            except SERIAL_ERRORS as err:
                self._port_lost(port, err)
                return []
        if not data:
            return []
        arrived = time.monotonic()
        with self.cond:
            if port is not self._port:  # read just before a reopen: not this line's bytes
                return []
            scans = self.session.receive(data, arrived)
            if scans:
                self.latest = LaserReading(scans[-1].laser, scans[-1].measured)
            self.cond.notify_all()
        return scans

    def forget_buffered(self) -> None:
        """Drop the bytes the session holds (after an error while reading them)."""
        with self.cond:
            self.session.new_line(self.session.baud)

    # --- commands ------------------------------------------------------------------------

    def command(
        self,
        request: Request,
        *,
        retries: int | None = None,
        abortable: bool = True,
        reply_bytes: int | None = None,
    ) -> Telegram:
        """Send ``request``, wait for ACK and its reply; resend after NAK.

        Raises :class:`DeviceError` for a refusal (``0x92``), :class:`DeviceTimeoutError`
        naming whether the scanner did not acknowledge or did not answer, and
        :class:`LMS200PortError` or :class:`StoppedError` when the wait was cut short.
        """
        attempts = retries or self.config.retries
        acked = False
        with self._command_lock:
            for attempt in range(attempts):
                outcome, reply, acked_now = self._exchange(request, abortable, reply_bytes)
                acked = acked or acked_now
                if outcome is Outcome.REPLY and reply is not None:
                    if reply.command == Reply.REFUSED:
                        self._counters.count("refused")
                        raise DeviceError(f"LMS200 refused {request.name} (reply 0x92)")
                    return reply
                if outcome is Outcome.NAK:
                    self._counters.count("naks")
                    logger.debug("LMS200 NAK for %s (attempt %d)", request.name, attempt + 1)
                    time.sleep(_NAK_PAUSE_S)
                elif outcome is Outcome.DAMAGED:
                    logger.debug(
                        "LMS200 reply to %s damaged (attempt %d)", request.name, attempt + 1
                    )
                else:
                    self._counters.count("timeouts")
            what = "answer" if acked else "acknowledge"
            raise DeviceTimeoutError(
                f"LMS200 did not {what} {request.name} at {self.session.baud} baud on "
                f"{self.config.url} ({attempts} attempt{'s' if attempts > 1 else ''})"
            )

    def _exchange(
        self, request: Request, abortable: bool, reply_bytes: int | None
    ) -> tuple[Outcome, Telegram | None, bool]:
        """One sending of ``request`` and the wait for what comes of it."""
        session = self.session
        with self.cond:
            now = time.monotonic()
            ack_s, reply_s = exchange_timeouts(
                self.config, session.baud, session.streaming(now), reply_bytes
            )
            frame = session.send(request.telegram, request.expect, now, ack_s, reply_s)
        try:
            self._write(frame)
            with self.cond:
                while (outcome := session.outcome(time.monotonic())) is None:
                    if self.lost.is_set():
                        raise LMS200PortError(
                            f"LMS200 port {self.config.url} lost during {request.name}"
                        )
                    if abortable and self._stop.is_set():
                        raise StoppedError(f"LMS200 driver closing: {request.name} abandoned")
                    deadline = session.deadline()
                    self.cond.wait(max(0.0, (deadline or 0.0) - time.monotonic()))
                return outcome, session.reply, session.acked
        finally:
            with self.cond:
                session.finish()
