"""A software LMS200 on a pseudo-terminal: the peer the driver and its tests talk to.

A thin thread around the pure :class:`~server.lms200.scanner.ScannerModel` (what the scanner
answers, streams and garbles): it owns the pty and its link, reads the host's bytes, hands
them to the model with the time, writes what the model releases at its line rate, and sleeps
until the model's next due time. What is IO stays here: when the host's end of the pty is set
to another rate than the scanner's, the bytes each way are lost as on a real line, and the
device can disappear (pty and link removed) and come back.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import termios
import threading
import time
import tty
from pathlib import Path
from typing import Self

from protocol.closing import Closing
from protocol.lms200.replies import Units
from protocol.lms200.telegram import BAUD_MODES, POWER_UP_BAUD, OperatingMode, Variant
from server.lms200.scanner import Faults, ScannerModel, ScanProvider, room_scan

logger = logging.getLogger(__name__)

_TERMIOS_RATES = {
    getattr(termios, f"B{rate}"): rate for rate in BAUD_MODES if hasattr(termios, f"B{rate}")
}
_IDLE_WAIT_S = 0.05
_SHORTEST_WAIT_S = 0.0005


class LMS200Emulator(Closing):
    """A pty peer that behaves like an LMS200 at the other end of the host's serial port.

    ``scan_provider`` gives the scene's 181-sample scan each time the scanner measures.
    ``link``, when given, is a symlink to the pty's slave that the host opens (it is
    replaced while the emulator runs and removed when it stops). The scanner's own
    behaviour (``baud``, ``units``, ``variant``, ``mode``, the line ``faults``) is the
    :class:`ScannerModel`'s; ``enforce_baud`` loses the bytes when the host's end is at
    another rate; ``power_cycle_on_return`` powers the scanner up afresh after a disconnect.
    """

    def __init__(
        self,
        scan_provider: ScanProvider = room_scan,
        link: str | os.PathLike[str] | None = None,
        *,
        baud: int = POWER_UP_BAUD,
        units: Units = Units.MM,
        variant: Variant | None = None,
        mode: OperatingMode = OperatingMode.ON_REQUEST,
        faults: Faults | None = None,
        enforce_baud: bool = True,
        power_cycle_on_return: bool = False,
    ) -> None:
        self.faults = faults or Faults()
        self.model = ScannerModel(
            scan_provider,
            baud=baud,
            units=units,
            variant=variant,
            mode=mode,
            faults=self.faults,
            powered_on=time.monotonic(),
        )
        self.link = Path(link) if link is not None else None
        self.enforce_baud = enforce_baud
        self.power_cycle_on_return = power_cycle_on_return
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._reconnect_at: float | None = None
        self._next_disconnect: float | None = None
        self._disconnect_request: float | None = None
        self._counters = dict.fromkeys(("rx_wrong_rate", "disconnects"), 0)

    # --- life cycle ----------------------------------------------------------------------

    def start(self) -> Self:
        """Create the pty (and its link) and start answering."""
        if self._thread is not None:
            return self
        if self.link is not None and self.link.exists() and not self.link.is_symlink():
            raise FileExistsError(f"link {self.link} exists and is not a symlink: not replacing it")
        self._open_pty()
        if self.faults.disconnect_every_s is not None:
            self._next_disconnect = time.monotonic() + self.faults.disconnect_every_s
        self._thread = threading.Thread(target=self._run, name="lms200-emulator", daemon=True)
        self._thread.start()
        logger.info("LMS200 emulator on %s at %s baud (%s)", self.path, self.baud, self.mode.name)
        return self

    def close(self) -> None:
        """Stop answering, close the pty and remove the link; calling it twice is harmless."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        self._close_pty()

    def __enter__(self) -> Self:
        return self.start()

    @property
    def path(self) -> str:
        """What the host opens: the link where given, else the pty's slave device."""
        return str(self.link) if self.link is not None else self._slave_name

    @property
    def baud(self) -> int:
        """The scanner's current line rate."""
        return self.model.baud

    @property
    def mode(self) -> OperatingMode:
        """The scanner's current operating mode."""
        return self.model.mode

    @property
    def variant(self) -> Variant:
        """The scanner's current angle and resolution."""
        return self.model.variant

    @property
    def connected(self) -> bool:
        """The pty exists (false while a disconnect is emulated)."""
        return self._master is not None

    def stats(self) -> dict[str, object]:
        """Counters of what the emulator received, sent and injected."""
        with self._lock:
            out: dict[str, object] = {**self.model.stats(), **self._counters}
        out.update(baud=self.baud, mode=self.mode.name.lower(), connected=self.connected)
        return out

    def disconnect(self, duration_s: float) -> None:
        """Vanish (pty and link removed) and come back after ``duration_s``.

        The emulator's own thread carries it out at its next turn (within a few ms).
        """
        with self._lock:
            self._disconnect_request = duration_s

    def _disconnect_now(self, duration_s: float) -> None:
        self._reconnect_at = time.monotonic() + duration_s
        self._close_pty()
        self._counters["disconnects"] += 1
        logger.info("LMS200 emulator disconnected for %.2f s", duration_s)

    # --- the pty -------------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_name = os.ttyname(slave)
        if self.link is not None:
            temporary = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                temporary.unlink()
            temporary.symlink_to(self._slave_name)
            os.replace(temporary, self.link)
        self.model.new_line()

    def _close_pty(self) -> None:
        if self.link is not None and self.link.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    def _host_baud(self) -> int | None:
        if self._master is None:
            return None
        try:
            speed = termios.tcgetattr(self._master)[4]
        except termios.error:
            return None
        return _TERMIOS_RATES.get(speed)

    def _rates_match(self) -> bool:
        if not self.enforce_baud:
            return True
        host = self._host_baud()
        return host is None or host == self.model.baud

    # --- the loop ------------------------------------------------------------------------

    def _run(self) -> None:
        model = self.model
        while not self._stop.is_set():
            now = time.monotonic()
            self._schedule_disconnects(now)
            master = self._master
            if master is None:
                self._stop.wait(0.01)
                continue
            readable, _, _ = select.select([master], [], [], self._wait_s(now))
            if readable:
                self._receive(master)
            now = time.monotonic()
            model.poll(now)
            self._pump(master, now)

    def _schedule_disconnects(self, now: float) -> None:
        faults = self.faults
        with self._lock:
            request, self._disconnect_request = self._disconnect_request, None
        if request is not None and self._master is not None:
            self._disconnect_now(request)
        if self._reconnect_at is not None and now >= self._reconnect_at:
            self._reconnect_at = None
            if self.power_cycle_on_return:
                self.model.power_cycle()
            self._open_pty()
            logger.info("LMS200 emulator back on %s", self.path)
        if (
            faults.disconnect_every_s is not None
            and self._next_disconnect is not None
            and now >= self._next_disconnect
            and self._master is not None
        ):
            self._next_disconnect = now + faults.disconnect_every_s + faults.disconnect_for_s
            self._disconnect_now(faults.disconnect_for_s)

    def _wait_s(self, now: float) -> float:
        due = self.model.due()
        if due is None:
            return _IDLE_WAIT_S
        return min(_IDLE_WAIT_S, max(_SHORTEST_WAIT_S, due - now))

    def _receive(self, master: int) -> None:
        try:
            data = os.read(master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            # EIO: nobody holds the slave open; the host will reopen it.
            time.sleep(0.005)
            return
        if not data:
            return
        if not self._rates_match():
            self._counters["rx_wrong_rate"] += len(data)
            return
        self.model.receive(data, time.monotonic())

    def _pump(self, master: int, now: float) -> None:
        """Write what the model releases by ``now``; garbled when the rates differ."""
        model = self.model
        while chunk := model.outgoing(now):
            if not self._rates_match():
                chunk = bytes(byte ^ 0xA5 for byte in chunk)
            try:
                written = os.write(master, chunk)
            except BlockingIOError:
                return
            except OSError:
                model.discard_output()
                return
            model.wrote(written)
            if written < len(chunk):
                return
