"""The LMS200 driver over pyserial: start-up, continuous or polled scans, reconnects.

Ports are opened only through ``serial.serial_for_url``, so ``/dev/ttyUSB0``, a pty path,
``socket://host:port`` (ser2net), ``rfc2217://`` and ``loop://`` all work. Two threads: the
reader owns every read from the port, feeds :class:`protocol.lms200.StreamReader`, keeps the
latest scan and hands ACK/NAK/replies to the command waiting for them; the control thread
opens the port, runs the start-up, polls in ``poll`` mode, and reopens a lost port with
back-off.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import TracebackType
from typing import Any, Literal, Self
from urllib.parse import parse_qsl, urlencode

import serial

from protocol.errors import TelegramError
from protocol.lms200 import (
    BAUD_MODES,
    HEADER_SIZE,
    MAX_LENGTH,
    POWER_UP_BAUD,
    Acknowledged,
    MeasuredValues,
    ModeReply,
    NotAcknowledged,
    OperatingMode,
    Reply,
    StatusReply,
    StreamReader,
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
from server.errors import DeviceError, DeviceTimeoutError, SourceSpecError
from server.sources.base import LaserReading

logger = logging.getLogger(__name__)

Mode = Literal["continuous", "poll"]
OPTION_KEYS = frozenset({"baud", "target_baud", "mode", "variant", "max_age_ms"})
"""Query keys the driver takes from a port URL; any others stay for pyserial."""
DETECT_ORDER = (9600, 38400, 19200, 500000)
"""Rates tried, after the configured one, when the scanner does not answer."""
_MAX_FRAME = HEADER_SIZE + MAX_LENGTH + 2
_READ_TIMEOUT_S = 0.02
_NAK_PAUSE_S = 0.03


class LMS200PortError(DeviceError):
    """The serial port could not be opened, or was lost."""


@dataclass(frozen=True, slots=True)
class LMS200Config:
    """Where the scanner is and how to run it.

    ``url`` is what ``serial.serial_for_url`` opens. ``baud`` is the rate tried first (the
    scanner powers up at 9600); ``target_baud`` the rate to switch to after start-up
    (``None``: stay). ``mode`` ``continuous`` lets the scanner stream; ``poll`` asks for
    each scan. A scan older than ``max_age_ms`` is stale.
    """

    url: str
    baud: int = POWER_UP_BAUD
    target_baud: int | None = None
    mode: Mode = "continuous"
    variant: Variant = field(default_factory=Variant)
    max_age_ms: float = 1000.0
    ack_timeout_s: float = 0.1
    reply_timeout_s: float = 0.3
    retries: int = 3
    startup_attempts: int = 2
    """``start(wait=True)`` gives up after this many failed start-ups (at once if no port)."""
    detect_baud: bool = True
    reconnect_min_s: float = 0.1
    reconnect_max_s: float = 2.0
    silence_s: float = 2.0
    """Continuous mode: with no scan for this long, run the start-up again."""

    def __post_init__(self) -> None:
        if not self.url:
            raise SourceSpecError("an LMS200 needs a port URL, e.g. lms200:/dev/ttyUSB0")
        for name in ("baud", "target_baud"):
            value = getattr(self, name)
            if value is not None and value not in BAUD_MODES:
                raise SourceSpecError(
                    f"LMS200 {name}={value} is not a rate the scanner has; "
                    f"choose one of {sorted(BAUD_MODES)}"
                )
        if self.mode not in ("continuous", "poll"):
            raise SourceSpecError(f"LMS200 mode={self.mode!r}: expected continuous or poll")
        if self.max_age_ms <= 0:
            raise SourceSpecError(f"LMS200 max_age_ms={self.max_age_ms} must be positive")
        if self.retries < 1:
            raise SourceSpecError(f"LMS200 retries={self.retries} must be at least 1")

    @classmethod
    def from_url(cls, url: str, **overrides: Any) -> LMS200Config:
        """Split the driver's options out of ``url``'s query; ``overrides`` win over them.

        ``/dev/ttyUSB0?baud=38400&target_baud=500000&mode=poll&variant=180,100`` opens
        ``/dev/ttyUSB0``; query keys other than :data:`OPTION_KEYS` stay in the URL.
        """
        base, _, query = url.partition("?")
        options: dict[str, str] = {}
        rest: list[tuple[str, str]] = []
        for key, value in parse_qsl(query, keep_blank_values=True):
            if key in OPTION_KEYS:
                options[key] = value
            else:
                rest.append((key, value))
        port_url = base + ("?" + urlencode(rest) if rest else "")
        values: dict[str, Any] = {}
        try:
            if "baud" in options:
                values["baud"] = int(options["baud"])
            if "target_baud" in options:
                target = options["target_baud"]
                values["target_baud"] = int(target) if target not in ("", "none") else None
            if "mode" in options:
                values["mode"] = options["mode"]
            if "variant" in options:
                values["variant"] = Variant.parse(options["variant"])
            if "max_age_ms" in options:
                values["max_age_ms"] = float(options["max_age_ms"])
        except (ValueError, TelegramError) as err:
            raise SourceSpecError(f"illegal LMS200 option in {url!r}: {err}") from err
        if isinstance(overrides.get("variant"), str):
            overrides["variant"] = Variant.parse(overrides["variant"])
        values.update(overrides)
        return cls(url=port_url, **values)


@dataclass(slots=True)
class _Pending:
    """A command waiting for its ACK and reply."""

    expect: int
    acked: bool = False
    nak: bool = False
    damaged: bool = False
    reply: Telegram | None = None


@dataclass(slots=True)
class _Counters:
    scans: int = 0
    bad_scans: int = 0
    naks: int = 0
    timeouts: int = 0
    refused: int = 0
    reconnects: int = 0
    startups: int = 0
    last_error: str | None = None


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
        self._reader = StreamReader()
        self._port: Any = None
        self._port_baud = config.baud
        self._port_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._hold = False
        self._cond = threading.Condition()
        self._pending: _Pending | None = None
        self._latest: LaserReading | None = None
        self._latest_values: MeasuredValues | None = None
        self._variant = config.variant
        self._counters = _Counters()
        self._changed_baud = False
        self._connected = False
        self._ever_connected = False
        self._stop = threading.Event()
        self._io_stop = threading.Event()
        self._lost = threading.Event()
        self._first_attempt = threading.Event()
        self._first_error: DeviceError | None = None
        self._io_thread: threading.Thread | None = None
        self._control_thread: threading.Thread | None = None
        self._closed = False
        self._fail_fast = False
        self._last_telegram = -1e9
        self._reading_port: Any = None
        self._arrivals: deque[tuple[int, float]] = deque(maxlen=4096)
        """(stream offset after a chunk, when it was read), for the scans' stamps."""

    # --- life cycle ----------------------------------------------------------------------

    def start(self, wait: bool = True, timeout_s: float | None = None) -> Self:
        """Start the threads; with ``wait``, block until the start-up succeeded or failed.

        A failed first start-up with ``wait`` closes the driver and raises the
        :class:`DeviceError` (``LMS200PortError`` when the port cannot be opened,
        ``DeviceTimeoutError`` naming the command the scanner did not answer). Without
        ``wait``, failures are retried with back-off and reported by :meth:`stats`.
        """
        if self._closed:
            raise DeviceError(f"LMS200 driver for {self.config.url} is closed")
        if self._io_thread is None:
            self._fail_fast = wait
            self._io_thread = threading.Thread(
                target=self._read_loop, name="lms200-reader", daemon=True
            )
            self._control_thread = threading.Thread(
                target=self._control_loop, name="lms200-control", daemon=True
            )
            self._io_thread.start()
            self._control_thread.start()
        if wait:
            if not self._first_attempt.wait(timeout_s):
                self.close()
                last = self._counters.last_error
                raise DeviceTimeoutError(
                    f"LMS200 start-up on {self.config.url} took longer than {timeout_s:g} s"
                    + (f" (last error: {last})" if last else "")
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
        if self._control_thread is not None:
            self._control_thread.join(timeout=10)
        if self._connected and self._port is not None:
            self._shut_down_scanner()
        self._io_stop.set()
        if self._io_thread is not None:
            self._io_thread.join(timeout=5)
        self._hold = True
        with self._port_lock:
            self._close_port()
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
            if self._changed_baud and self._port_baud != POWER_UP_BAUD:
                self._switch_baud(POWER_UP_BAUD, abortable=False)
                self._changed_baud = False
        except DeviceError as err:
            logger.warning("LMS200 on %s: could not restore the scanner: %s", self.config.url, err)

    # --- what the robot reads ------------------------------------------------------------

    def latest(self) -> LaserReading | None:
        """The latest scan and its ``time.monotonic()`` stamp, ``None`` before the first."""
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
        """Milliseconds since the latest scan, ``None`` before the first."""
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
    def variant(self) -> Variant:
        """The variant the scanner confirmed."""
        return self._variant

    def stats(self) -> dict[str, Any]:
        """Counters and state for ``/status.json`` (keys documented in the module README)."""
        reader = self._reader.stats()
        counters = self._counters
        age = self.age_ms()
        return {
            "url": self.config.url,
            "mode": self.config.mode,
            "baud": self._port_baud,
            "variant": f"{self._variant.angle},{self._variant.resolution}",
            "connected": self._connected,
            "scans": counters.scans,
            "age_ms": None if age is None else round(age, 1),
            "stale": self.stale,
            "dropped_frames": reader["bad_crc"] + reader["bad_length"],
            "bad_crc": reader["bad_crc"],
            "bad_length": reader["bad_length"],
            "garbage_bytes": reader["garbage_bytes"],
            "bad_scans": counters.bad_scans,
            "naks": counters.naks,
            "timeouts": counters.timeouts,
            "refused": counters.refused,
            "reconnects": counters.reconnects,
            "startups": counters.startups,
            "last_error": counters.last_error,
        }

    def status(self) -> StatusReply:
        """Ask the scanner for its status (``0x31`` -> ``0xB1``)."""
        reply = self._command(status_request(), Reply.STATUS, "status request (0x31)")
        try:
            return StatusReply.from_telegram(reply)
        except TelegramError as err:
            raise DeviceError(f"LMS200 sent an unreadable status reply: {err}") from err

    # --- the port ------------------------------------------------------------------------

    def _open_port(self, baud: int) -> None:
        """Open (or reopen) the port at ``baud``; the reader pauses meanwhile."""
        self._hold = True
        try:
            with self._port_lock:
                self._close_port()
                try:
                    port = serial.serial_for_url(
                        self.config.url,
                        baudrate=baud,
                        timeout=_READ_TIMEOUT_S,
                        write_timeout=2.0,
                    )
                except (serial.SerialException, OSError, ValueError) as err:
                    raise LMS200PortError(
                        f"cannot open LMS200 port {self.config.url}: {err}"
                    ) from err
                self._port = port
                self._port_baud = baud
                self._lost.clear()
        finally:
            self._hold = False

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def _port_lost(self, err: BaseException) -> None:
        """Called with ``_port_lock`` held: forget the port and wake whoever waits."""
        if self._port is None:
            return
        logger.warning("LMS200 port %s lost: %s", self.config.url, err)
        self._counters.last_error = f"port lost: {err}"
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
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                self._hold = True
                with self._port_lock:
                    self._port_lost(err)
                self._hold = False
                raise LMS200PortError(f"writing to LMS200 port {self.config.url}: {err}") from err

    # --- the reader thread ---------------------------------------------------------------

    def _read_loop(self) -> None:
        while not self._io_stop.is_set():
            if self._hold or self._port is None:
                time.sleep(0.002)
                continue
            data = b""
            with self._port_lock:
                port = self._port
                if self._hold or port is None:
                    continue
                if port is not self._reading_port:
                    # Only this thread touches the stream reader: a new port starts afresh.
                    self._reading_port = port
                    self._reader.reset()
                    self._arrivals.clear()
                try:
                    data = port.read(port.in_waiting or 1)
                except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                    self._port_lost(err)
                    continue
            if data:
                self._dispatch(data, time.monotonic())

    def _dispatch(self, data: bytes, arrived: float) -> None:
        reader = self._reader
        rejected = reader.bad_crc + reader.bad_length
        events = reader.feed_located(data)
        self._arrivals.append((reader.fed, arrived))
        if reader.bad_crc + reader.bad_length > rejected:
            with self._cond:
                pending = self._pending
                # A damaged frame after the ACK of a poll is most likely its scan: ask again
                # now rather than after the reply timeout.
                if pending is not None and pending.acked and pending.expect == Reply.VALUES:
                    pending.damaged = True
                    self._cond.notify_all()
        for event, start in events:
            if isinstance(event, Telegram):
                self._last_telegram = arrived
                if event.command == Reply.VALUES:
                    self._on_values(event, self._began_at(start))
                with self._cond:
                    pending = self._pending
                    if (
                        pending is not None
                        and pending.reply is None
                        and event.command in (pending.expect, Reply.REFUSED)
                    ):
                        pending.reply = event
                        self._cond.notify_all()
            elif isinstance(event, Acknowledged):
                with self._cond:
                    if self._pending is not None:
                        self._pending.acked = True
                        self._cond.notify_all()
            elif isinstance(event, NotAcknowledged):
                with self._cond:
                    if self._pending is not None:
                        self._pending.nak = True
                        self._cond.notify_all()

    def _began_at(self, start: int) -> float:
        """When the telegram whose first byte is at stream offset ``start`` began to arrive.

        Each chunk read at time ``t`` and ending at offset ``end`` says the telegram began
        no later than ``t`` less the line time of its bytes up to ``end``; the earliest of
        these bounds is the estimate. Chunks before the telegram are forgotten.
        """
        arrivals = self._arrivals
        while arrivals and arrivals[0][0] <= start:
            arrivals.popleft()
        baud = self._port_baud
        began = min(
            (arrived - wire_time_s(end - start, baud) for end, arrived in arrivals),
            default=time.monotonic(),
        )
        return began

    def _on_values(self, telegram: Telegram, measured: float) -> None:
        try:
            values = MeasuredValues.from_telegram(telegram)
            laser = values.to_laser_data(self._variant)
        except TelegramError as err:
            self._counters.bad_scans += 1
            self._counters.last_error = f"unreadable scan: {err}"
            logger.debug("LMS200 scan dropped: %s", err)
            return
        reading = LaserReading(laser, measured)
        with self._cond:
            self._latest = reading
            self._latest_values = values
            self._counters.scans += 1
            self._cond.notify_all()
        if self.on_scan is not None:
            self.on_scan(reading)

    # --- commands ------------------------------------------------------------------------

    def _timeouts(self) -> tuple[float, float]:
        # While the scanner streams, a telegram already on its way delays the ACK and reply.
        streaming = time.monotonic() - self._last_telegram < 0.5
        in_the_way = wire_time_s(_MAX_FRAME, self._port_baud) if streaming else 0.0
        return self.config.ack_timeout_s + in_the_way, self.config.reply_timeout_s + in_the_way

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
        frame = request.build()
        attempts = retries or self.config.retries
        acked = False
        with self._command_lock:
            for attempt in range(attempts):
                ack_timeout, reply_timeout = self._timeouts()
                if reply_bytes is not None:
                    # The reply's size is known: a lost byte shows as a late reply.
                    reply_timeout = 0.05 + 2 * wire_time_s(reply_bytes, self._port_baud)
                pending = _Pending(expect)
                with self._cond:
                    self._pending = pending
                try:
                    self._write(frame)
                    outcome = self._await(pending, ack_timeout, reply_timeout, abortable)
                finally:
                    with self._cond:
                        self._pending = None
                acked = acked or pending.acked
                if outcome == "reply" and pending.reply is not None:
                    if pending.reply.command == Reply.REFUSED:
                        self._counters.refused += 1
                        raise DeviceError(f"LMS200 refused {name} (reply 0x92)")
                    return pending.reply
                if outcome == "nak":
                    self._counters.naks += 1
                    logger.debug("LMS200 NAK for %s (attempt %d)", name, attempt + 1)
                    time.sleep(_NAK_PAUSE_S)
                    continue
                if outcome == "damaged":
                    logger.debug("LMS200 reply to %s damaged (attempt %d)", name, attempt + 1)
                    continue
                if outcome == "lost":
                    raise LMS200PortError(f"LMS200 port {self.config.url} lost during {name}")
                if outcome == "stopped":
                    raise DeviceError(f"LMS200 driver closing: {name} abandoned")
                self._counters.timeouts += 1
            what = "answer" if acked else "acknowledge"
            raise DeviceTimeoutError(
                f"LMS200 did not {what} {name} at {self._port_baud} baud on "
                f"{self.config.url} ({attempts} attempt{'s' if attempts > 1 else ''})"
            )

    def _await(
        self, pending: _Pending, ack_timeout: float, reply_timeout: float, abortable: bool
    ) -> str:
        deadline = time.monotonic() + ack_timeout
        acked = False
        with self._cond:
            while True:
                if pending.reply is not None:
                    return "reply"
                if pending.nak:
                    return "nak"
                if pending.damaged:
                    return "damaged"
                if self._lost.is_set():
                    return "lost"
                if abortable and self._stop.is_set():
                    return "stopped"
                if pending.acked and not acked:
                    acked = True
                    deadline = time.monotonic() + reply_timeout
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return "timeout"
                self._cond.wait(remaining)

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
        while not self._stop.is_set():
            try:
                if self._port is None:
                    self._open_port(self._port_baud)
                    if self._ever_connected:
                        self._counters.reconnects += 1
                self._start_up()
            except DeviceError as err:
                self._counters.last_error = str(err)
                logger.warning("LMS200 start-up on %s failed: %s", self.config.url, err)
                failed_startups += 1
                if (
                    self._fail_fast
                    and not self._first_attempt.is_set()
                    and (
                        isinstance(err, LMS200PortError)
                        or failed_startups >= self.config.startup_attempts
                    )
                ):
                    self._first_error = err
                    self._first_attempt.set()
                    return
                self._stop.wait(backoff)
                backoff = min(backoff * 2, self.config.reconnect_max_s)
                continue
            backoff = self.config.reconnect_min_s
            self._connected = True
            self._ever_connected = True
            self._first_attempt.set()
            logger.info(
                "LMS200 on %s running: %s at %s baud, variant %s,%s",
                self.config.url,
                self.config.mode,
                self._port_baud,
                self._variant.angle,
                self._variant.resolution,
            )
            if self.config.mode == "poll":
                self._poll()
            else:
                self._watch()
            self._connected = self._connected and not self._lost.is_set()

    def _start_up(self) -> None:
        self._counters.startups += 1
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
        self._variant = reply.variant
        target = self.config.target_baud
        if target is not None and target != self._port_baud:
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
        rates = [self._port_baud, self.config.baud]
        if self.config.detect_baud:
            rates += DETECT_ORDER
        tried: list[int] = []
        for rate in dict.fromkeys(rates):
            if rate != self._port_baud:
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
                    reply_bytes=HEADER_SIZE + 4 + 2 * self._variant.count + 2,
                )
                failures = 0
            except DeviceTimeoutError as err:
                failures += 1
                self._counters.last_error = str(err)
                if failures >= self.config.retries:
                    logger.warning("LMS200 stopped answering polls; restarting: %s", err)
                    return
            except DeviceError as err:
                self._counters.last_error = str(err)
                return

    def _watch(self) -> None:
        since = time.monotonic()
        while not self._stop.wait(0.05):
            if self._lost.is_set():
                return
            latest = self._latest
            last = max(since, latest.stamp) if latest is not None else since
            if time.monotonic() - last > self.config.silence_s:
                self._counters.last_error = (
                    f"no scan for {self.config.silence_s:g} s in continuous mode"
                )
                logger.warning("LMS200 on %s went silent; restarting", self.config.url)
                return
