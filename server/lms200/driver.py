"""The LMS200 driver: two threads over pyserial around the sans-IO :class:`HostSession`.

Ports are opened only through ``serial.serial_for_url``, so ``/dev/ttyUSB0``, a pty path,
``socket://host:port`` (ser2net), ``rfc2217://`` and ``loop://`` all work. The session is
the one owner of the line's buffered bytes, and it is only touched under one condition
lock: the reader thread hands it what it reads, the control thread starts commands on it
and waits for their outcome. The control thread opens the port, runs the start-up, polls in
``poll`` mode and reopens a lost port with back-off. Neither thread dies of an unexpected
error: it is logged (with its traceback the first time), counted and recovered from.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from types import TracebackType
from typing import Any, Self

import serial

from protocol.errors import TelegramError
from protocol.lms200 import (
    BAUD_MODES,
    HEADER_SIZE,
    MAX_LENGTH,
    POWER_UP_BAUD,
    ModeReply,
    OperatingMode,
    Reply,
    StatusReply,
    Telegram,
    Variant,
    VariantReply,
    baud_request,
    mode_request,
    status_request,
    values_request,
    variant_request,
    wire_time_s,
)
from protocol.lms200_session import HostSession, Outcome
from server.errors import DeviceError, DeviceTimeoutError
from server.lms200.complaints import Complaints
from server.lms200.config import LMS200Config
from server.sources.base import LaserReading

__all__ = ["DETECT_ORDER", "LMS200Config", "LMS200Driver", "LMS200PortError"]

logger = logging.getLogger(__name__)

DETECT_ORDER = (9600, 38400, 19200, 500000)
"""Rates tried, after the configured one, when the scanner does not answer."""
_MAX_FRAME = HEADER_SIZE + MAX_LENGTH + 2
_READ_TIMEOUT_S = 0.02
_NAK_PAUSE_S = 0.03
_SERIAL_ERRORS = (serial.SerialException, OSError, TypeError, AttributeError)
"""What pyserial raises from a port that went away (closed under a read, unplugged)."""


def _reason(err: BaseException) -> str:
    """The operating system's reason where pyserial wraps it (its message repeats the path)."""
    for cause in (err, err.__cause__, err.__context__):
        if (
            isinstance(cause, OSError)
            and cause.strerror
            and not isinstance(cause, serial.SerialException)
        ):
            return cause.strerror
    return str(err)


class LMS200PortError(DeviceError):
    """The serial port could not be opened, or was lost."""


class _StoppedError(DeviceError):
    """The driver is closing: the command in progress was abandoned."""


class LMS200Driver:
    """One LMS200 behind a serial URL, delivering the latest scan in the Morduc form.

    ``start()`` opens the port and runs the start-up: continuous output off (``0x20 0x25``,
    trying other rates when the scanner does not answer), the variant (``0x3B``), the line
    rate (``0x20 0x40/0x41/0x42/0x48`` then the port is reopened at it) where
    ``target_baud`` asks, then continuous output (``0x20 0x24``) or polling (``0x30 0x01``).
    ``close()`` turns continuous output off, sets 9600 baud back where it was changed, and
    closes the port; it is idempotent.
    """

    def __init__(
        self,
        config: LMS200Config | str,
        *,
        on_scan: Callable[[LaserReading], None] | None = None,
        **options: Any,
    ) -> None:
        if isinstance(config, str):
            config = LMS200Config.from_url(config, **options)
        elif options:
            config = replace(config, **options)
        self.config = config
        self.on_scan = on_scan
        self._session = HostSession(config.variant, config.baud)
        self._cond = threading.Condition()
        """Guards the session, the latest scan and the counters below."""
        self._port: Any = None
        self._port_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._latest: LaserReading | None = None
        self._counters = dict.fromkeys(
            ("naks", "timeouts", "refused", "reconnects", "startups", "thread_errors"), 0
        )
        self._last_error: str | None = None
        self._complaints = Complaints(logger, f"LMS200 on {config.url}")
        self._changed_baud = False
        self._connected = False
        self._stop = threading.Event()
        self._io_stop = threading.Event()
        self._lost = threading.Event()
        self._first_attempt = threading.Event()
        self._first_error: DeviceError | None = None
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._fail_fast = False

    # --- life cycle ----------------------------------------------------------------------

    def start(self, wait: bool = True, timeout_s: float | None = None) -> Self:
        """Start the threads; with ``wait``, block until the start-up succeeded or failed.

        A failed first start-up with ``wait`` closes the driver and raises the
        :class:`DeviceError` (``LMS200PortError`` when the port cannot be opened,
        ``DeviceTimeoutError`` naming the command the scanner did not answer, or that
        ``timeout_s`` passed first). Without ``wait``, failures are retried with back-off
        and reported by :meth:`stats` and :attr:`error`.
        """
        if self._closed:
            raise DeviceError(f"LMS200 driver for {self.config.url} is closed")
        if not self._threads:
            self._fail_fast = wait
            for name, target in (("reader", self._read_loop), ("control", self._control_loop)):
                thread = threading.Thread(target=target, name=f"lms200-{name}", daemon=True)
                self._threads.append(thread)
                thread.start()
        if wait:
            if not self._first_attempt.wait(timeout_s):
                last = self._last_error
                self.close()
                raise DeviceTimeoutError(
                    f"no LMS200 answered on {self.config.url} within {timeout_s:g} s"
                    + (f" ({last})" if last else "")
                )
            if self._first_error is not None:
                error = self._first_error
                self.close()
                raise error
        return self

    def close(self) -> None:
        """Continuous output off, 9600 baud back where changed, port closed; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        control = self._threads[1] if self._threads else None
        if control is not None:
            control.join(timeout=10)
        if self._connected and self._port is not None:
            self._shut_down_scanner()
        self._io_stop.set()
        with self._port_lock:
            self._close_port()
        for thread in self._threads:
            thread.join(timeout=5)
        self._connected = False
        logger.info("LMS200 on %s closed", self.config.url)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _shut_down_scanner(self) -> None:
        try:
            self._command(
                mode_request(OperatingMode.ON_REQUEST),
                Reply.MODE,
                "stop continuous output (0x20 0x25)",
                retries=2,
                abortable=False,
            )
            if self._changed_baud and self._session.baud != POWER_UP_BAUD:
                self._switch_baud(POWER_UP_BAUD, abortable=False)
                self._changed_baud = False
        except DeviceError as err:
            logger.warning("LMS200 on %s: could not restore the scanner: %s", self.config.url, err)

    # --- what the robot reads ------------------------------------------------------------

    def latest(self) -> LaserReading | None:
        """The latest scan, stamped with when it was measured; ``None`` before the first."""
        return self._latest

    def wait_for_scan(
        self, timeout_s: float, newer_than: float | None = None
    ) -> LaserReading | None:
        """Block until a scan stamped after ``newer_than`` (or any scan) arrives."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                latest = self._latest
                if latest is not None and (newer_than is None or latest.stamp > newer_than):
                    return latest
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(remaining)

    def age_ms(self) -> float | None:
        """Milliseconds since the latest scan was measured, ``None`` before the first."""
        latest = self._latest
        if latest is None:
            return None
        return (time.monotonic() - latest.stamp) * 1000.0

    @property
    def stale(self) -> bool:
        """No scan yet, or the latest is older than ``max_age_ms``."""
        age = self.age_ms()
        return age is None or age > self.config.max_age_ms

    @property
    def connected(self) -> bool:
        """The port is open and the start-up has completed."""
        return self._connected

    @property
    def error(self) -> str | None:
        """Why there are no scans now: the last error while not running, else ``None``."""
        return None if self._connected else self._last_error

    @property
    def variant(self) -> Variant:
        """The variant the scanner confirmed."""
        return self._session.variant

    def stats(self) -> dict[str, Any]:
        """Counters and state for ``/status.json``."""
        with self._cond:
            line = self._session.stats()
            counters = dict(self._counters)
            baud, variant = self._session.baud, self._session.variant
        age = self.age_ms()
        return {
            "url": self.config.url,
            "mode": self.config.mode,
            "baud": baud,
            "variant": f"{variant.angle},{variant.resolution}",
            "connected": self._connected,
            "scans": line["scans"],
            "age_ms": None if age is None else round(age, 1),
            "stale": self.stale,
            "dropped_frames": line["bad_crc"] + line["bad_length"] + line["bad_command"],
            "bad_crc": line["bad_crc"],
            "bad_length": line["bad_length"],
            "bad_command": line["bad_command"],
            "garbage_bytes": line["garbage_bytes"],
            "bad_scans": line["bad_scans"],
            **counters,
            "last_error": self._last_error,
        }

    def status(self) -> StatusReply:
        """Ask the scanner for its status (``0x31`` -> ``0xB1``)."""
        reply = self._command(status_request(), Reply.STATUS, "status request (0x31)")
        try:
            return StatusReply.from_telegram(reply)
        except TelegramError as err:
            raise DeviceError(f"LMS200 sent an unreadable status reply: {err}") from err

    def _count(self, name: str) -> None:
        with self._cond:
            self._counters[name] += 1

    # --- the port ------------------------------------------------------------------------

    def _open_port(self, baud: int) -> None:
        """Open (or reopen) the port at ``baud``; the session starts the new line afresh."""
        with self._port_lock:
            self._close_port()
            try:
                port = serial.serial_for_url(
                    self.config.url, baudrate=baud, timeout=_READ_TIMEOUT_S, write_timeout=2.0
                )
            except (serial.SerialException, OSError, ValueError) as err:
                raise LMS200PortError(
                    f"cannot open LMS200 port {self.config.url}: {_reason(err)}"
                ) from err
            with self._cond:
                self._session.new_line(baud)
            self._port = port
            self._lost.clear()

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
        self._last_error = f"port lost: {err}"
        self._close_port()
        self._connected = False
        self._lost.set()
        with self._cond:
            self._cond.notify_all()

    def _write(self, frame: bytes) -> None:
        with self._write_lock:
            port = self._port
            if port is None:
                raise LMS200PortError(f"LMS200 port {self.config.url} is not open")
            try:
                port.write(frame)
            except _SERIAL_ERRORS as err:
                with self._port_lock:
                    self._port_lost(port, err)
                raise LMS200PortError(f"writing to LMS200 port {self.config.url}: {err}") from err

    # --- the reader thread ---------------------------------------------------------------

    def _read_loop(self) -> None:
        while not self._io_stop.is_set():
            try:
                self._read_once()
            except Exception as err:  # the reader must outlive any bug: count, log, go on
                self._thread_failed("reader", err)
                with self._cond:
                    self._session.new_line(self._session.baud)
                self._io_stop.wait(0.05)

    def _read_once(self) -> None:
        port = self._port
        if port is None:
            self._io_stop.wait(0.005)
            return
        with self._port_lock:
            if port is not self._port:
                return
            try:
                data = port.read(port.in_waiting or 1)
            except _SERIAL_ERRORS as err:
                self._port_lost(port, err)
                return
        if not data:
            return
        arrived = time.monotonic()
        with self._cond:
            if port is not self._port:  # read just before a reopen: not this line's bytes
                return
            scans = self._session.receive(data, arrived)
            if scans:
                self._latest = LaserReading(scans[-1].laser, scans[-1].measured)
            self._cond.notify_all()
        if self.on_scan is not None:
            for scan in scans:
                self.on_scan(LaserReading(scan.laser, scan.measured))

    def _thread_failed(self, which: str, err: Exception) -> None:
        self._count("thread_errors")
        self._last_error = f"{which} thread error: {type(err).__name__}: {err}"
        if self._counters["thread_errors"] == 1:
            logger.exception("LMS200 on %s: %s thread error (recovering)", self.config.url, which)
        else:
            logger.debug("LMS200 %s thread error again: %r", which, err)

    # --- commands ------------------------------------------------------------------------

    def _command(
        self,
        request: Telegram,
        expect: int,
        name: str,
        *,
        retries: int | None = None,
        abortable: bool = True,
        reply_bytes: int | None = None,
    ) -> Telegram:
        """Send ``request``, wait for ACK and the ``expect`` reply; resend after NAK."""
        attempts = retries or self.config.retries
        acked = False
        with self._command_lock:
            for attempt in range(attempts):
                outcome, reply, acked_now = self._exchange(
                    request, expect, name, abortable, reply_bytes
                )
                acked = acked or acked_now
                if outcome is Outcome.REPLY and reply is not None:
                    if reply.command == Reply.REFUSED:
                        self._count("refused")
                        raise DeviceError(f"LMS200 refused {name} (reply 0x92)")
                    return reply
                if outcome is Outcome.NAK:
                    self._count("naks")
                    logger.debug("LMS200 NAK for %s (attempt %d)", name, attempt + 1)
                    time.sleep(_NAK_PAUSE_S)
                elif outcome is Outcome.DAMAGED:
                    logger.debug("LMS200 reply to %s damaged (attempt %d)", name, attempt + 1)
                else:
                    self._count("timeouts")
            what = "answer" if acked else "acknowledge"
            raise DeviceTimeoutError(
                f"LMS200 did not {what} {name} at {self._session.baud} baud on "
                f"{self.config.url} ({attempts} attempt{'s' if attempts > 1 else ''})"
            )

    def _exchange(
        self, request: Telegram, expect: int, name: str, abortable: bool, reply_bytes: int | None
    ) -> tuple[Outcome, Telegram | None, bool]:
        """One sending of ``request`` and the wait for what comes of it."""
        session = self._session
        with self._cond:
            now = time.monotonic()
            baud = session.baud
            # While the scanner streams, a telegram already on its way delays ACK and reply.
            in_the_way = wire_time_s(_MAX_FRAME, baud) if session.streaming(now) else 0.0
            reply_timeout = self.config.reply_timeout_s + in_the_way
            if reply_bytes is not None:
                # The reply's size is known: a lost byte shows as a late reply.
                reply_timeout = 0.05 + 2 * wire_time_s(reply_bytes, baud)
            frame = session.send(
                request, expect, now, self.config.ack_timeout_s + in_the_way, reply_timeout
            )
        try:
            self._write(frame)
            with self._cond:
                while (outcome := session.outcome(time.monotonic())) is None:
                    if self._lost.is_set():
                        raise LMS200PortError(f"LMS200 port {self.config.url} lost during {name}")
                    if abortable and self._stop.is_set():
                        raise _StoppedError(f"LMS200 driver closing: {name} abandoned")
                    deadline = session.deadline()
                    self._cond.wait(max(0.0, (deadline or 0.0) - time.monotonic()))
                return outcome, session.reply, session.acked
        finally:
            with self._cond:
                session.finish()

    def _switch_baud(self, baud: int, abortable: bool = True) -> None:
        reply = ModeReply.from_telegram(
            self._command(
                baud_request(baud),
                Reply.MODE,
                f"line rate switch to {baud} baud (0x20 0x{BAUD_MODES[baud]:02X})",
                abortable=abortable,
            )
        )
        if not reply.done:
            raise DeviceError(f"LMS200 would not switch to {baud} baud: {reply.result.name}")
        self._open_port(baud)

    # --- the control thread --------------------------------------------------------------

    def _control_loop(self) -> None:
        backoff = self.config.reconnect_min_s
        failed_startups = 0
        ever_connected = False
        while not self._stop.is_set():
            try:
                if self._port is None:
                    self._open_port(self._session.baud)
                    if ever_connected:
                        self._count("reconnects")
                self._start_up()
            except _StoppedError:
                return
            except Exception as err:  # nothing may end the control thread
                if isinstance(err, DeviceError | TelegramError):
                    self._last_error = str(err)
                    self._complaints.failed(str(err))
                else:
                    self._thread_failed("control", err)
                failed_startups += 1
                if (
                    self._fail_fast
                    and not self._first_attempt.is_set()
                    and (
                        isinstance(err, LMS200PortError)
                        or failed_startups >= self.config.startup_attempts
                    )
                ):
                    self._first_error = (
                        err if isinstance(err, DeviceError) else DeviceError(self._last_error)
                    )
                    self._first_attempt.set()
                    return
                self._stop.wait(backoff)
                backoff = min(backoff * 2, self.config.reconnect_max_s)
                continue
            backoff = self.config.reconnect_min_s
            self._connected = ever_connected = True
            self._first_attempt.set()
            variant = self._session.variant
            self._complaints.recovered(
                f"running: {self.config.mode} at {self._session.baud} baud, "
                f"variant {variant.angle},{variant.resolution}"
            )
            self._run()
            self._connected = self._connected and not self._lost.is_set()

    def _run(self) -> None:
        try:
            if self.config.mode == "poll":
                self._poll()
            else:
                self._watch()
        except _StoppedError:
            return
        except Exception as err:  # the control loop starts up again
            self._thread_failed("control", err)

    def _start_up(self) -> None:
        self._count("startups")
        self._connected = False
        self._find_scanner()
        variant = self.config.variant
        reply = VariantReply.from_telegram(
            self._command(
                variant_request(variant),
                Reply.VARIANT,
                f"variant switch (0x3B, {variant.angle} deg at {variant.resolution / 100:g} deg)",
            )
        )
        if not reply.accepted:
            raise DeviceError(
                f"LMS200 refused the variant {variant.angle},{variant.resolution} "
                f"(it stays at {reply.variant.angle},{reply.variant.resolution})"
            )
        with self._cond:
            self._session.variant = reply.variant
        target = self.config.target_baud
        if target is not None and target != self._session.baud:
            self._switch_baud(target)
            self._changed_baud = target != POWER_UP_BAUD
        if self.config.mode == "continuous":
            reply_mode = ModeReply.from_telegram(
                self._command(
                    mode_request(OperatingMode.CONTINUOUS),
                    Reply.MODE,
                    "continuous output (0x20 0x24)",
                )
            )
            if not reply_mode.done:
                raise DeviceError(
                    f"LMS200 would not start continuous output: {reply_mode.result.name}"
                )

    def _find_scanner(self) -> None:
        """Stop continuous output, looking for the scanner's rate when it does not answer."""
        name = "stop continuous output (0x20 0x25)"
        rates = [self._session.baud, self.config.baud]
        if self.config.detect_baud:
            rates += DETECT_ORDER
        tried: list[int] = []
        for rate in dict.fromkeys(rates):
            if rate != self._session.baud:
                self._open_port(rate)
            tried.append(rate)
            try:
                self._command(
                    mode_request(OperatingMode.ON_REQUEST),
                    Reply.MODE,
                    name,
                    retries=None if len(tried) == 1 else 1,
                )
            except DeviceTimeoutError as err:
                logger.debug("LMS200 not at %s baud: %s", rate, err)
                continue
            if rate != self.config.baud:
                logger.info("LMS200 on %s answered at %s baud", self.config.url, rate)
            return
        raise DeviceTimeoutError(
            f"LMS200 did not answer {name} on {self.config.url} at any of "
            + ", ".join(map(str, tried))
            + " baud"
        )

    def _poll(self) -> None:
        failures = 0
        while not self._stop.is_set() and not self._lost.is_set():
            try:
                self._command(
                    values_request(),
                    Reply.VALUES,
                    "request measured values (0x30 0x01)",
                    retries=2,
                    reply_bytes=HEADER_SIZE + 4 + 2 * self._session.variant.count + 2,
                )
                failures = 0
            except DeviceTimeoutError as err:
                failures += 1
                self._last_error = str(err)
                if failures >= self.config.retries:
                    logger.warning("LMS200 stopped answering polls; restarting: %s", err)
                    return
            except _StoppedError:
                return
            except DeviceError as err:
                self._last_error = str(err)
                return

    def _watch(self) -> None:
        since = time.monotonic()
        while not self._stop.wait(0.05):
            if self._lost.is_set():
                return
            latest = self._latest
            last = max(since, latest.stamp) if latest is not None else since
            if time.monotonic() - last > self.config.silence_s:
                self._last_error = f"no scan for {self.config.silence_s:g} s in continuous mode"
                logger.warning("LMS200 on %s went silent; restarting", self.config.url)
                return
