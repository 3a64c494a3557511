"""A software LMS200 on a pseudo-terminal: the peer the driver and its tests talk to.

It answers the host's telegrams as the scanner does (ACK, then the reply; NAK for a bad
CRC; ``0x92`` for a request it refuses), streams scans in continuous mode, follows line-rate
switches and paces its output at the line's current rate (10 bits a byte), since a pty does
not. When the host's end of the pty is set to another rate than the scanner's, the bytes
each way are lost as on a real line. Faults can be injected, seeded: garbage bursts,
corrupted CRCs, dropped bytes, and the device disappearing and coming back.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import random
import select
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from protocol.errors import TelegramError
from protocol.headers import LASER_SAMPLES, NO_RETURN_CODES, LaserData
from protocol.lms200 import (
    ACK,
    BAUD_MODES,
    HOST_ADDRESS,
    MIRROR_PERIOD_S,
    NAK,
    PASSWORD,
    POWER_UP_BAUD,
    Command,
    MeasuredValues,
    ModeReply,
    ModeResult,
    OperatingMode,
    Refused,
    StatusReply,
    StreamReader,
    Telegram,
    Units,
    Variant,
    VariantReply,
    decode_variant_request,
    wire_time_s,
)

logger = logging.getLogger(__name__)

ScanProvider = Callable[[], LaserData]
DAZZLE = 8190
"""The LMS200's code for a value it could not measure because it was dazzled."""
_BAUD_BY_MODE = {mode: baud for baud, mode in BAUD_MODES.items()}
_TERMIOS_RATES = {
    getattr(termios, f"B{rate}"): rate for rate in BAUD_MODES if hasattr(termios, f"B{rate}")
}
_PACING_QUANTUM_S = 0.005
_IDLE_WAIT_S = 0.05


def room_scan(width_mm: float = 4000.0, depth_mm: float = 6000.0) -> LaserData:
    """A scan from the middle of an empty rectangular room (the scene without a simulator)."""
    samples = []
    half = width_mm / 2
    for bearing in range(LASER_SAMPLES):
        angle = math.radians(bearing)
        dx, dy = math.cos(angle), math.sin(angle)
        hits = []
        if abs(dx) > 1e-9:
            hits.append(half / abs(dx))
        if dy > 1e-9:
            hits.append(depth_mm / 2 / dy)
        distance = min(hits) if hits else math.inf
        samples.append(distance if distance < 8000 else math.inf)
    return LaserData.from_ranges_mm(samples)


@dataclass(frozen=True, slots=True)
class Faults:
    """What goes wrong on the emulated line, per telegram the scanner sends.

    ``garbage_rate``: chance of a burst of 1..32 random bytes before it; ``corrupt_rate``:
    chance its CRC is damaged; ``drop_rate``: chance one of its bytes is lost;
    ``disconnect_every_s``/``disconnect_for_s``: the device vanishes (the pty and its link
    are removed) for a while, then returns at the same path. ``seed`` makes runs repeatable.

    Faults of the scan itself: ``delay_ms``, the time between a scan's measurement and its
    first byte on the line (a slow device or a buffering adapter; replies to other commands
    are not delayed, and a delay beyond the poll reply timeout makes polls time out);
    ``error_rate``, the chance each measured value is replaced by ``error_code`` (one of the
    no-return codes 8183..8191, default 8190, dazzle): 1.0 replaces every value.
    """

    garbage_rate: float = 0.0
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    disconnect_every_s: float | None = None
    disconnect_for_s: float = 1.0
    seed: int = 0
    delay_ms: float = 0.0
    error_rate: float = 0.0
    error_code: int = DAZZLE

    def __post_init__(self) -> None:
        for name in ("garbage_rate", "corrupt_rate", "drop_rate", "error_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within 0..1, got {value!r}")
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            raise ValueError(f"delay_ms must be a finite number >= 0, got {self.delay_ms!r}")
        if self.error_code not in NO_RETURN_CODES:
            raise ValueError(
                f"error_code must be one of the LMS200 codes {NO_RETURN_CODES.start}.."
                f"{NO_RETURN_CODES.stop - 1}, got {self.error_code!r}"
            )
        if self.disconnect_every_s is not None and self.disconnect_every_s <= 0:
            raise ValueError(f"disconnect_every_s must be positive, got {self.disconnect_every_s}")
        if self.disconnect_for_s < 0:
            raise ValueError(f"disconnect_for_s must be >= 0, got {self.disconnect_for_s}")


@dataclass(frozen=True, slots=True)
class _Until:
    """In the output queue: the line stays idle until ``at`` (``time.monotonic()``)."""

    at: float


class LMS200Emulator:
    """A pty peer that behaves like an LMS200 at the other end of the host's serial port.

    ``scan_provider`` gives the scene's 181-sample scan each time the scanner measures.
    ``link``, when given, is a symlink to the pty's slave that the host opens (it is
    replaced while the emulator runs and removed when it stops).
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
        if baud not in BAUD_MODES:
            raise ValueError(
                f"the LMS200 has no {baud} baud rate; choose one of {sorted(BAUD_MODES)}"
            )
        self.scan_provider = scan_provider
        self.link = Path(link) if link is not None else None
        self.units = units
        self.faults = faults or Faults()
        self.enforce_baud = enforce_baud
        self.power_cycle_on_return = power_cycle_on_return
        self._baud = baud
        self._mode = mode
        self._variant = variant or Variant()
        self._random = random.Random(self.faults.seed)
        self._reader = StreamReader(address=HOST_ADDRESS)
        self._out: deque[bytes | Callable[[], None] | _Until] = deque()
        self._line_busy_until = 0.0
        self._next_scan = 0.0
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._reconnect_at: float | None = None
        self._next_disconnect: float | None = None
        self._disconnect_request: float | None = None
        self._started = time.monotonic()
        self._counters = dict.fromkeys(
            (
                "telegrams_in",
                "telegrams_out",
                "scans_out",
                "acks",
                "naks",
                "refused",
                "bytes_out",
                "rx_wrong_rate",
                "garbage_bursts",
                "corrupted",
                "dropped",
                "disconnects",
                "delayed_scans",
                "error_values",
            ),
            0,
        )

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
        logger.info("LMS200 emulator on %s at %s baud (%s)", self.path, self._baud, self._mode.name)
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

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def path(self) -> str:
        """What the host opens: the link where given, else the pty's slave device."""
        return str(self.link) if self.link is not None else self._slave_name

    @property
    def baud(self) -> int:
        """The scanner's current line rate."""
        return self._baud

    @property
    def mode(self) -> OperatingMode:
        """The scanner's current operating mode."""
        return self._mode

    @property
    def variant(self) -> Variant:
        """The scanner's current angle and resolution."""
        return self._variant

    @property
    def connected(self) -> bool:
        """The pty exists (false while a disconnect is emulated)."""
        return self._master is not None

    def stats(self) -> dict[str, object]:
        """Counters of what the emulator received, sent and injected."""
        with self._lock:
            out: dict[str, object] = dict(self._counters)
        out.update(baud=self._baud, mode=self._mode.name.lower(), connected=self.connected)
        out["bad_crc_in"] = self._reader.bad_crc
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
        self._reader.reset()
        self._out.clear()
        self._line_busy_until = 0.0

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
        return host is None or host == self._baud

    # --- the loop ------------------------------------------------------------------------

    def _run(self) -> None:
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
            if self._mode is OperatingMode.CONTINUOUS and not self._out and now >= self._next_scan:
                self._next_scan = max(self._next_scan + MIRROR_PERIOD_S, now)
                self._send_scan()
            self._pump(now)

    def _schedule_disconnects(self, now: float) -> None:
        faults = self.faults
        with self._lock:
            request, self._disconnect_request = self._disconnect_request, None
        if request is not None and self._master is not None:
            self._disconnect_now(request)
        if self._reconnect_at is not None and now >= self._reconnect_at:
            self._reconnect_at = None
            if self.power_cycle_on_return:
                self._baud = POWER_UP_BAUD
                self._mode = OperatingMode.ON_REQUEST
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
        if self._out and isinstance(self._out[0], _Until):
            return max(0.0005, self._out[0].at - now)
        if self._out:
            return max(0.0005, self._line_busy_until - now - _PACING_QUANTUM_S)
        if self._mode is OperatingMode.CONTINUOUS:
            return max(0.0, min(_IDLE_WAIT_S, self._next_scan - now))
        return _IDLE_WAIT_S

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
        bad_before = self._reader.bad_crc
        events = self._reader.feed(data)
        for _ in range(self._reader.bad_crc - bad_before):
            self._counters["naks"] += 1
            self._out.append(bytes((NAK,)))
        for event in events:
            if isinstance(event, Telegram):
                self._counters["telegrams_in"] += 1
                self._handle(event)

    # --- answering -----------------------------------------------------------------------

    def _handle(self, request: Telegram) -> None:
        self._counters["acks"] += 1
        self._out.append(bytes((ACK,)))
        command, data = request.command, request.data
        if command == Command.MODE and data:
            self._handle_mode(data)
        elif command == Command.REQUEST_VALUES and data == b"\x01":
            self._send_scan()
        elif command == Command.STATUS and not data:
            self._send(self._status().to_telegram())
        elif command == Command.VARIANT and len(data) == 4:
            self._handle_variant(request)
        else:
            self._refuse(request)

    def _handle_mode(self, data: bytes) -> None:
        try:
            mode = OperatingMode(data[0])
        except ValueError:
            self._send(Refused(data[:1]).to_telegram())
            self._counters["refused"] += 1
            return
        if mode is OperatingMode.INSTALLATION:
            if data[1:] != PASSWORD:
                self._send(ModeReply(ModeResult.WRONG_PASSWORD).to_telegram())
                return
        elif len(data) != 1:
            self._send(Refused(data[:1]).to_telegram())
            self._counters["refused"] += 1
            return
        self._send(ModeReply().to_telegram())
        if mode in _BAUD_BY_MODE:
            new_baud = _BAUD_BY_MODE[mode]
            self._out.append(lambda: self._set_baud(new_baud))
        else:
            self._mode = mode
            self._next_scan = time.monotonic()

    def _set_baud(self, baud: int) -> None:
        logger.debug("LMS200 emulator line rate %s -> %s baud", self._baud, baud)
        self._baud = baud

    def _handle_variant(self, request: Telegram) -> None:
        try:
            variant = decode_variant_request(request)
        except TelegramError:
            self._send(VariantReply(False, self._variant).to_telegram())
            return
        self._variant = variant
        self._send(VariantReply(True, variant).to_telegram())

    def _refuse(self, request: Telegram) -> None:
        self._counters["refused"] += 1
        self._send(Refused(bytes((request.command,))).to_telegram())

    def _status(self) -> StatusReply:
        revolutions = int((time.monotonic() - self._started) / MIRROR_PERIOD_S) & 0xFFFF
        return StatusReply(
            operating_mode=self._mode,
            variant=self._variant,
            units=self.units,
            baud=self._baud,
            motor_revolutions=revolutions,
        )

    def _send_scan(self) -> None:
        laser = self._with_errors(self.scan_provider())
        values = MeasuredValues.from_laser_data(laser, self._variant, self.units)
        self._counters["scans_out"] += 1
        if self.faults.delay_ms > 0:
            self._counters["delayed_scans"] += 1
            self._out.append(_Until(time.monotonic() + self.faults.delay_ms / 1000.0))
        self._send(values.to_telegram())

    def _with_errors(self, laser: LaserData) -> LaserData:
        """``laser`` with each value replaced by the error code at ``error_rate``."""
        rate, code = self.faults.error_rate, self.faults.error_code
        if rate <= 0:
            return laser
        rng = self._random
        samples = tuple(
            code if rate >= 1 or rng.random() < rate else sample for sample in laser.samples
        )
        self._counters["error_values"] += sum(
            1 for new, old in zip(samples, laser.samples, strict=True) if new != old
        )
        return LaserData(samples)

    def _send(self, telegram: Telegram) -> None:
        frame = bytearray(telegram.build())
        faults, rng = self.faults, self._random
        if faults.garbage_rate and rng.random() < faults.garbage_rate:
            self._counters["garbage_bursts"] += 1
            self._out.append(rng.randbytes(rng.randint(1, 32)))
        if faults.corrupt_rate and rng.random() < faults.corrupt_rate:
            self._counters["corrupted"] += 1
            frame[-1 - rng.randint(0, 1)] ^= 1 << rng.randint(0, 7)
        if faults.drop_rate and rng.random() < faults.drop_rate:
            self._counters["dropped"] += 1
            del frame[rng.randrange(len(frame))]
        self._counters["telegrams_out"] += 1
        self._out.append(bytes(frame))

    def _pump(self, now: float) -> None:
        """Write what the line can have carried by now, at the scanner's line rate."""
        master = self._master
        if master is None:
            return
        self._line_busy_until = max(self._line_busy_until, now)
        while self._out:
            head = self._out[0]
            if isinstance(head, _Until):
                if now < head.at:
                    return
                self._out.popleft()
                self._line_busy_until = max(self._line_busy_until, now)
                continue
            if callable(head):
                if now < self._line_busy_until - _PACING_QUANTUM_S:
                    return
                self._out.popleft()
                head()
                continue
            budget = int((now + _PACING_QUANTUM_S - self._line_busy_until) * self._baud / 10)
            if budget <= 0:
                return
            chunk = head[:budget]
            if not self._rates_match():
                chunk = bytes(byte ^ 0xA5 for byte in chunk)
            try:
                written = os.write(master, chunk)
            except BlockingIOError:
                return
            except OSError:
                self._out.clear()
                return
            self._counters["bytes_out"] += written
            self._line_busy_until += wire_time_s(written, self._baud)
            if written < len(head):
                self._out[0] = head[written:]
                if written < len(chunk):
                    return
            else:
                self._out.popleft()
