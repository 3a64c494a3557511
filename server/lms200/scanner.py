"""The LMS200 scanner's behaviour as a pure model: what it answers, streams and garbles.

No pty, thread or clock: the owner hands :meth:`ScannerModel.receive` the host's bytes with
the time they arrived, calls :meth:`ScannerModel.poll` with the time now for the continuous
stream, and writes what :meth:`ScannerModel.outgoing` offers, telling :meth:`ScannerModel.wrote`
how much went out. The model paces its output at its line rate (10 bits a byte), switches its
rate only once the reply to the switch has left, and injects the faults it is given from the
random generator it is given (docs/protocol.md section 4 for the telegrams and their answers).
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from protocol.errors import TelegramError
from protocol.headers import LASER_SAMPLES, NO_RETURN_CODES, LaserData
from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import (
    MeasuredValues,
    ModeReply,
    ModeResult,
    Refused,
    StatusReply,
    Units,
    VariantReply,
)
from protocol.lms200.telegram import (
    ACK,
    BAUD_MODES,
    HOST_ADDRESS,
    MIRROR_PERIOD_S,
    NAK,
    PASSWORD,
    POWER_UP_BAUD,
    Command,
    OperatingMode,
    Telegram,
    Variant,
    decode_variant_request,
    wire_time_s,
)

ScanProvider = Callable[[], LaserData]
DAZZLE: Final = 8190
"""The LMS200's code for a value it could not measure because it was dazzled."""
PACING_QUANTUM_S: Final = 0.005
"""Output is released this far ahead of the line (a writer wakes at most this late)."""
_BAUD_BY_MODE: Final = {mode: baud for baud, mode in BAUD_MODES.items()}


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
    """In the output queue: the line stays idle until ``at``."""

    at: float


@dataclass(frozen=True, slots=True)
class _SwitchBaud:
    """In the output queue: the line rate changes once everything before it has left."""

    baud: int


_Output = bytes | _Until | _SwitchBaud
COUNTERS: Final = (
    "telegrams_in",
    "telegrams_out",
    "scans_out",
    "acks",
    "naks",
    "refused",
    "bytes_out",
    "garbage_bursts",
    "corrupted",
    "dropped",
    "delayed_scans",
    "error_values",
)
"""What the model counts (:meth:`ScannerModel.stats` adds ``bad_crc_in``)."""


class ScannerModel:
    """One LMS200 at the far end of the host's line, without IO.

    A good request is acknowledged (``0x06``) and answered; a frame with a bad CRC gets a
    NAK (``0x15``); a request the scanner will not do gets ``0x92`` (docs/protocol.md
    section 4). ``scan_provider`` gives the scene's 181-sample scan each time the scanner
    measures. ``rng`` draws the faults (default: seeded with ``faults.seed``);
    ``powered_on`` is the time the motor started (the status counts its revolutions).
    """

    def __init__(
        self,
        scan_provider: ScanProvider = room_scan,
        *,
        baud: int = POWER_UP_BAUD,
        units: Units = Units.MM,
        variant: Variant | None = None,
        mode: OperatingMode = OperatingMode.ON_REQUEST,
        faults: Faults | None = None,
        rng: random.Random | None = None,
        powered_on: float = 0.0,
    ) -> None:
        if baud not in BAUD_MODES:
            raise ValueError(
                f"the LMS200 has no {baud} baud rate; choose one of {sorted(BAUD_MODES)}"
            )
        self.scan_provider = scan_provider
        self.units = units
        self.faults = faults or Faults()
        self.baud = baud
        self.mode = mode
        self.variant = variant or Variant()
        self.powered_on = powered_on
        self._random = rng if rng is not None else random.Random(self.faults.seed)
        self._reader = StreamReader(address=HOST_ADDRESS)
        self._out: deque[_Output] = deque()
        self._line_busy_until = 0.0
        self._next_scan = 0.0
        self._counters = dict.fromkeys(COUNTERS, 0)

    # --- the line ------------------------------------------------------------------------

    def new_line(self) -> None:
        """The line was (re)connected: bytes half-received and output not yet sent are lost."""
        self._reader.reset()
        self._out.clear()
        self._line_busy_until = 0.0

    def discard_output(self) -> None:
        """The host's end went away: the output not yet sent is lost."""
        self._out.clear()

    def power_cycle(self) -> None:
        """Power off and on: back at 9600 baud, measured values on request."""
        self.baud = POWER_UP_BAUD
        self.mode = OperatingMode.ON_REQUEST

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host at time ``now``: their NAKs and answers join the output."""
        reader = self._reader
        bad_before = reader.bad_crc
        events = reader.feed(data)
        for _ in range(reader.bad_crc - bad_before):
            self._counters["naks"] += 1
            self._out.append(bytes((NAK,)))
        for event in events:
            if isinstance(event, Telegram):
                self._counters["telegrams_in"] += 1
                self._answer(event, now)

    def poll(self, now: float) -> None:
        """The continuous stream: a scan joins the output each mirror turn the line is free."""
        if self.mode is OperatingMode.CONTINUOUS and not self._out and now >= self._next_scan:
            self._next_scan = max(self._next_scan + MIRROR_PERIOD_S, now)
            self._send_scan(now)

    def due(self) -> float | None:
        """When the model next has something to do (output to release, a scan to measure)."""
        if self._out:
            head = self._out[0]
            return head.at if isinstance(head, _Until) else self._line_busy_until - PACING_QUANTUM_S
        if self.mode is OperatingMode.CONTINUOUS:
            return self._next_scan
        return None

    def outgoing(self, now: float) -> bytes:
        """The bytes the line can have carried by ``now`` (report them with :meth:`wrote`).

        Empty while the line is busy or idle; a pending rate switch takes effect here, once
        every byte queued before it has been written.
        """
        out = self._out
        self._line_busy_until = max(self._line_busy_until, now)
        while out:
            head = out[0]
            if isinstance(head, _Until):
                if now < head.at:
                    return b""
                out.popleft()
                self._line_busy_until = max(self._line_busy_until, now)
            elif isinstance(head, _SwitchBaud):
                if now < self._line_busy_until - PACING_QUANTUM_S:
                    return b""
                out.popleft()
                self.baud = head.baud
            else:
                budget = int((now + PACING_QUANTUM_S - self._line_busy_until) * self.baud / 10)
                return head[:budget] if budget > 0 else b""
        return b""

    def wrote(self, count: int) -> None:
        """``count`` bytes of what :meth:`outgoing` offered went onto the line."""
        head = self._out[0] if self._out else b""
        if not isinstance(head, bytes) or count > len(head):
            raise ValueError(f"wrote {count} bytes, but the line offered {head!r}")
        self._counters["bytes_out"] += count
        self._line_busy_until += wire_time_s(count, self.baud)
        if count < len(head):
            self._out[0] = head[count:]
        else:
            self._out.popleft()

    def stats(self) -> dict[str, int]:
        """Counters of what the scanner received, sent and injected."""
        return {**self._counters, "bad_crc_in": self._reader.bad_crc}

    # --- answering -----------------------------------------------------------------------

    def _answer(self, request: Telegram, now: float) -> None:
        self._counters["acks"] += 1
        self._out.append(bytes((ACK,)))
        entry = _ANSWERS.get(request.command)
        if entry is not None and entry[0](request.data):
            entry[1](self, request, now)
        else:
            self._refuse(request)

    def _answer_mode(self, request: Telegram, now: float) -> None:
        data = request.data
        try:
            mode = OperatingMode(data[0])
        except ValueError:
            self._refuse_mode(data)
            return
        if mode is OperatingMode.INSTALLATION:
            if data[1:] != PASSWORD:
                self._send(ModeReply(ModeResult.WRONG_PASSWORD).to_telegram())
                return
        elif len(data) != 1:
            self._refuse_mode(data)
            return
        self._send(ModeReply().to_telegram())
        if mode in _BAUD_BY_MODE:
            self._out.append(_SwitchBaud(_BAUD_BY_MODE[mode]))
        else:
            self.mode = mode
            self._next_scan = now

    def _refuse_mode(self, data: bytes) -> None:
        self._counters["refused"] += 1
        self._send(Refused(data[:1]).to_telegram())

    def _answer_values(self, request: Telegram, now: float) -> None:
        self._send_scan(now)

    def _answer_status(self, request: Telegram, now: float) -> None:
        revolutions = int((now - self.powered_on) / MIRROR_PERIOD_S) & 0xFFFF
        status = StatusReply(
            operating_mode=self.mode,
            variant=self.variant,
            units=self.units,
            baud=self.baud,
            motor_revolutions=revolutions,
        )
        self._send(status.to_telegram())

    def _answer_variant(self, request: Telegram, now: float) -> None:
        try:
            variant = decode_variant_request(request)
        except TelegramError:
            self._send(VariantReply(False, self.variant).to_telegram())
            return
        self.variant = variant
        self._send(VariantReply(True, variant).to_telegram())

    def _refuse(self, request: Telegram) -> None:
        self._counters["refused"] += 1
        self._send(Refused(bytes((request.command,))).to_telegram())

    # --- sending, with the faults --------------------------------------------------------

    def _send_scan(self, now: float) -> None:
        laser = self._with_errors(self.scan_provider())
        values = MeasuredValues.from_laser_data(laser, self.variant, self.units)
        self._counters["scans_out"] += 1
        if self.faults.delay_ms > 0:
            self._counters["delayed_scans"] += 1
            self._out.append(_Until(now + self.faults.delay_ms / 1000.0))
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


_Answer = Callable[[ScannerModel, Telegram, float], None]
_ANSWERS: Final[dict[int, tuple[Callable[[bytes], bool], _Answer]]] = {
    Command.MODE: (bool, ScannerModel._answer_mode),
    Command.REQUEST_VALUES: (lambda data: data == b"\x01", ScannerModel._answer_values),
    Command.STATUS: (lambda data: not data, ScannerModel._answer_status),
    Command.VARIANT: (lambda data: len(data) == 4, ScannerModel._answer_variant),
}
"""Request code -> the data it must carry (else refused with ``0x92``) and its answer."""
