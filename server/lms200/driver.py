"""The LMS200 driver: two threads over the host's end of the line (pyserial + HostSession).

The :class:`~server.lms200.line.HostLine` holds the port and the sans-IO session; the
reader thread hands it what the port reads, the control thread opens the port, runs the
start-up of :mod:`server.lms200.startup`, polls in ``poll`` mode or watches the stream in
``continuous`` mode, and reopens a lost port with back-off. Neither thread dies of an
unexpected error: it is logged (with its traceback the first time), counted and recovered
from. Its stats are its section of ``/status.json``: the line's counters from the session's
stream reader (docs/protocol.md section 4: frames dropped for a bad length, command code or
CRC), the driver's own counters and its state.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any, Final, Self

from protocol.closing import Closing
from protocol.errors import TelegramError
from protocol.lms200.replies import StatusReply
from protocol.lms200.telegram import POWER_UP_BAUD, Variant
from server.counters import Counters
from server.errors import DeviceError, DeviceTimeoutError
from server.lms200.complaints import Complaints
from server.lms200.config import LMS200Config
from server.lms200.line import HostLine, LMS200PortError, StoppedError
from server.lms200.startup import (
    POLL,
    STATUS,
    StartupRetry,
    scan_reply_bytes,
    shut_down,
    start_up,
    went_silent,
)
from server.sources.base import LaserReading

logger = logging.getLogger(__name__)

COUNTERS: Final = ("naks", "timeouts", "refused", "reconnects", "startups", "thread_errors")
"""The driver's own counters (the line's come from its session)."""


class LMS200Driver(Closing):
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
        self._counters = Counters(*COUNTERS)
        self._stop = threading.Event()
        self._line = HostLine(config, self._counters, self._stop, self._port_lost)
        self._last_error: str | None = None
        self._complaints = Complaints(logger, f"LMS200 on {config.url}")
        self._changed_baud = False
        self._connected = False
        self._io_stop = threading.Event()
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
        with self._line.cond:
            self._line.cond.notify_all()
        control = self._threads[1] if self._threads else None
        if control is not None:
            control.join(timeout=10)
        if self._connected and self._line.is_open:
            self._shut_down_scanner()
        self._io_stop.set()
        self._line.close()
        for thread in self._threads:
            thread.join(timeout=5)
        self._connected = False
        logger.info("LMS200 on %s closed", self.config.url)

    def __enter__(self) -> Self:
        return self.start()

    def _shut_down_scanner(self) -> None:
        try:
            shut_down(self._line, restore_baud=self._changed_baud)
        except DeviceError as err:
            logger.warning("LMS200 on %s: could not restore the scanner: %s", self.config.url, err)

    # --- what the robot reads ------------------------------------------------------------

    def latest(self) -> LaserReading | None:
        """The latest scan, stamped with when it was measured; ``None`` before the first."""
        return self._line.latest

    def wait_for_scan(
        self, timeout_s: float, newer_than: float | None = None
    ) -> LaserReading | None:
        """Block until a scan stamped after ``newer_than`` (or any scan) arrives."""
        deadline = time.monotonic() + timeout_s
        with self._line.cond:
            while True:
                latest = self._line.latest
                if latest is not None and (newer_than is None or latest.stamp > newer_than):
                    return latest
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return None
                self._line.cond.wait(remaining)

    def age_ms(self) -> float | None:
        """Milliseconds since the latest scan was measured, ``None`` before the first."""
        latest = self._line.latest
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
        return self._line.variant

    def stats(self) -> dict[str, Any]:
        """Counters and state for ``/status.json``."""
        line, baud, variant = self._line.stats()
        return driver_stats(
            self.config,
            line,
            self._counters.values(),
            baud=baud,
            variant=variant,
            connected=self._connected,
            age_ms=self.age_ms(),
            stale=self.stale,
            last_error=self._last_error,
        )

    def status(self) -> StatusReply:
        """Ask the scanner for its status (``0x31`` -> ``0xB1``)."""
        reply = self._line.command(STATUS)
        try:
            return StatusReply.from_telegram(reply)
        except TelegramError as err:
            raise DeviceError(f"LMS200 sent an unreadable status reply: {err}") from err

    def _port_lost(self, why: str) -> None:
        """The line's word that its port went away (called with the port lock held)."""
        self._last_error = why
        self._connected = False

    # --- the reader thread ---------------------------------------------------------------

    def _read_loop(self) -> None:
        while not self._io_stop.is_set():
            try:
                self._read_once()
            except Exception as err:  # the reader must outlive any bug: count, log, go on
                self._thread_failed("reader", err)
                self._line.forget_buffered()
                self._io_stop.wait(0.05)

    def _read_once(self) -> None:
        if not self._line.is_open:
            self._io_stop.wait(0.005)
            return
        scans = self._line.read_once()
        if self.on_scan is not None:
            for scan in scans:
                self.on_scan(LaserReading(scan.laser, scan.measured))

    def _thread_failed(self, which: str, err: Exception) -> None:
        self._counters.count("thread_errors")
        self._last_error = f"{which} thread error: {type(err).__name__}: {err}"
        if self._counters["thread_errors"] == 1:
            logger.exception("LMS200 on %s: %s thread error (recovering)", self.config.url, which)
        else:
            logger.debug("LMS200 %s thread error again: %r", which, err)

    # --- the control thread --------------------------------------------------------------

    def _control_loop(self) -> None:
        retry = StartupRetry(self.config, self._fail_fast)
        while not self._stop.is_set():
            try:
                if not self._line.is_open:
                    self._line.open(self._line.baud)
                    if retry.connected_once:
                        self._counters.count("reconnects")
                self._start_up()
            except StoppedError:
                return
            except Exception as err:  # nothing may end the control thread
                if isinstance(err, DeviceError | TelegramError):
                    self._last_error = str(err)
                    self._complaints.failed(str(err))
                else:
                    self._thread_failed("control", err)
                pause = retry.failed(no_port=isinstance(err, LMS200PortError))
                if pause is None:
                    self._first_error = (
                        err if isinstance(err, DeviceError) else DeviceError(self._last_error)
                    )
                    self._first_attempt.set()
                    return
                self._stop.wait(pause)
                continue
            retry.succeeded()
            self._connected = True
            self._first_attempt.set()
            variant = self._line.variant
            self._complaints.recovered(
                f"running: {self.config.mode} at {self._line.baud} baud, "
                f"variant {variant.angle},{variant.resolution}"
            )
            self._run()
            self._connected = self._connected and not self._line.lost.is_set()

    def _run(self) -> None:
        try:
            if self.config.mode == "poll":
                self._poll()
            else:
                self._watch()
        except StoppedError:
            return
        except Exception as err:  # the control loop starts up again
            self._thread_failed("control", err)

    def _start_up(self) -> None:
        self._counters.count("startups")
        self._connected = False
        switched = start_up(self._line, self.config)
        if switched is not None:
            self._changed_baud = switched != POWER_UP_BAUD

    def _poll(self) -> None:
        failures = 0
        line = self._line
        while not self._stop.is_set() and not line.lost.is_set():
            try:
                line.command(POLL, retries=2, reply_bytes=scan_reply_bytes(line.variant))
                failures = 0
            except DeviceTimeoutError as err:
                failures += 1
                self._last_error = str(err)
                if failures >= self.config.retries:
                    logger.warning("LMS200 stopped answering polls; restarting: %s", err)
                    return
            except StoppedError:
                return
            except DeviceError as err:
                self._last_error = str(err)
                return

    def _watch(self) -> None:
        since = time.monotonic()
        while not self._stop.wait(0.05):
            if self._line.lost.is_set():
                return
            latest = self._line.latest
            stamp = None if latest is None else latest.stamp
            if went_silent(time.monotonic(), since, stamp, self.config.silence_s):
                self._last_error = f"no scan for {self.config.silence_s:g} s in continuous mode"
                logger.warning("LMS200 on %s went silent; restarting", self.config.url)
                return


def driver_stats(
    config: LMS200Config,
    line: Mapping[str, int],
    counters: Mapping[str, int],
    *,
    baud: int,
    variant: Variant,
    connected: bool,
    age_ms: float | None,
    stale: bool,
    last_error: str | None,
) -> dict[str, Any]:
    """The driver's ``/status.json`` section from the session's ``line`` counters and its own."""
    return {
        "url": config.url,
        "mode": config.mode,
        "baud": baud,
        "variant": f"{variant.angle},{variant.resolution}",
        "connected": connected,
        "scans": line["scans"],
        "age_ms": None if age_ms is None else round(age_ms, 1),
        "stale": stale,
        "dropped_frames": line["bad_crc"] + line["bad_length"] + line["bad_command"],
        "bad_crc": line["bad_crc"],
        "bad_length": line["bad_length"],
        "bad_command": line["bad_command"],
        "garbage_bytes": line["garbage_bytes"],
        "bad_scans": line["bad_scans"],
        **counters,
        "last_error": last_error,
    }
