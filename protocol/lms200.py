"""SICK LMS200 serial telegrams: CRC-16, frames, request builders, reply codecs, stream reader.

Sans-IO (docs/protocol.md section 4): nothing here touches a port. The host side (the driver) and
the scanner side (the emulator) share this one codec. A frame is
``STX | ADR | LEN (u16 LE) | CMD | data | [STATUS] | CRC (u16 LE)``; LEN counts CMD, data and
STATUS. Telegrams sent by the scanner (address bit 7 set) carry the STATUS byte, host requests
do not.

Measured values reach the robot as :class:`~protocol.headers.LaserData` in millimetres. The
scanner's no-return codes ``0x1FF7..0x1FFF`` map one to one onto the Morduc codes
``8183..8191`` (they are the same numbers: ``0x1FF7 == 8183``, ``0x1FFF == 8191``) in either
unit; a distance sent in centimetres is scaled by ten and, where that would reach the code
range, clamped to ``8183`` (beyond maximum) so a distance is never mistaken for a code.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import ClassVar, Final

import numpy as np
import numpy.typing as npt

from protocol.errors import TelegramError
from protocol.headers import BEYOND_MAX, LASER_SAMPLES, NO_RETURN, LaserData

STX: Final = 0x02
ACK: Final = 0x06
NAK: Final = 0x15
HOST_ADDRESS: Final = 0x00
"""Address of telegrams the host sends to the scanner."""
LMS_ADDRESS: Final = 0x80
"""Address of telegrams the scanner sends back (``0x80 | its own address 0``)."""
MAX_LENGTH: Final = 812
"""The largest LEN a telegram may carry."""
HEADER_SIZE: Final = 4
CRC_SIZE: Final = 2
PASSWORD: Final = b"SICK_LMS"
"""The factory password for installation mode."""
CRC_POLYNOMIAL: Final = 0x8005
BYTE_BITS_ON_WIRE: Final = 10
"""8N1: start bit, eight data bits, stop bit."""
MIRROR_PERIOD_S: Final = 0.01332
"""One mirror turn: the scanner measures at 75 Hz."""


class Command(enum.IntEnum):
    """Host request codes used by the Morduc driver."""

    MODE = 0x20
    REQUEST_VALUES = 0x30
    STATUS = 0x31
    VARIANT = 0x3B


class Reply(enum.IntEnum):
    """Scanner reply codes (request code + 0x80, and the refusal)."""

    REFUSED = 0x92
    MODE = 0xA0
    VALUES = 0xB0
    STATUS = 0xB1
    VARIANT = 0xBB


class OperatingMode(enum.IntEnum):
    """The byte after ``0x20``: what the scanner does next."""

    INSTALLATION = 0x00
    CONTINUOUS = 0x24
    """Continuous output of all measured values."""
    ON_REQUEST = 0x25
    """Measured values only on request (``0x30 0x01``)."""
    BAUD_38400 = 0x40
    BAUD_19200 = 0x41
    BAUD_9600 = 0x42
    BAUD_500000 = 0x48


BAUD_MODES: Final[dict[int, OperatingMode]] = {
    9600: OperatingMode.BAUD_9600,
    19200: OperatingMode.BAUD_19200,
    38400: OperatingMode.BAUD_38400,
    500000: OperatingMode.BAUD_500000,
}
"""Line rates the LMS200 supports and the mode byte that selects each."""
POWER_UP_BAUD: Final = 9600


class Units(enum.IntEnum):
    """Bits 14-15 of the measured-values count word."""

    CM = 0
    MM = 1


class ModeResult(enum.IntEnum):
    """The data byte of a ``0xA0`` reply."""

    DONE = 0x00
    WRONG_PASSWORD = 0x01
    LMS_FAULT = 0x02


def _shift(register: int) -> int:
    register <<= 1
    if register & 0x10000:
        register ^= CRC_POLYNOMIAL
    return register & 0xFFFF


_SHIFT_TABLE: Final = tuple(_shift(value) for value in range(0x10000))


def crc16(data: bytes | bytearray | memoryview) -> int:
    """The LMS200 CRC-16 over ``data`` (every byte from STX through STATUS).

    Per byte ``b``: shift the register left one bit (XOR ``0x8005`` when bit 15 falls out),
    then XOR in ``previous_byte << 8 | b``; both start at zero. ``02 00 02 00 30 01`` gives
    ``0x1831`` (sent as ``31 18``).
    """
    table = _SHIFT_TABLE
    register = 0
    previous = 0
    for byte in data:
        register = table[register] ^ (previous << 8 | byte)
        previous = byte
    return register


def _crc_by_position(size: int) -> npt.NDArray[np.uint16]:
    """Row ``i``, column ``b``: what byte ``b`` adds to the CRC with ``size - 1 - i`` after it.

    The register is linear over GF(2): byte ``j`` of ``n`` enters twice, as the low byte
    shifted ``n-1-j`` times and as the next word's high byte shifted ``n-2-j`` times.
    """
    low: npt.NDArray[np.int64] = np.arange(256, dtype=np.int64)
    high = low << 8
    rows = np.empty((size, 256), dtype=np.int64)
    rows[0] = low
    for k in range(1, size):
        low = _shift_array(low)
        high = _shift_array(high) if k > 1 else high
        rows[k] = low ^ high
    return rows[::-1].astype(np.uint16)


def _shift_array(register: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    shifted: npt.NDArray[np.int64] = register << 1
    carry = (shifted & 0x10000) != 0
    out: npt.NDArray[np.int64] = np.where(carry, shifted ^ CRC_POLYNOMIAL, shifted) & 0xFFFF
    return out


_LONGEST_BODY: Final = HEADER_SIZE + MAX_LENGTH
_CRC_ROWS: Final = _crc_by_position(_LONGEST_BODY).ravel()
_CRC_ROW_STARTS: Final = np.arange(_LONGEST_BODY, dtype=np.intp) * 256
_VECTOR_FROM: Final = 48
"""Bodies at least this long are checked with the position table (below it, byte by byte)."""


def crc16_fast(data: bytes | bytearray | memoryview) -> int:
    """:func:`crc16`, computed from a table of each byte's contribution at its position.

    One vectorised lookup and XOR reduction instead of a Python step per byte, for bodies
    up to the longest telegram; what the stream reader checks every frame start with.
    """
    size = len(data)
    if size < _VECTOR_FROM or size > _LONGEST_BODY:
        return crc16(data)
    index = _CRC_ROW_STARTS[_LONGEST_BODY - size :] + np.frombuffer(data, dtype=np.uint8)
    return int(np.bitwise_xor.reduce(_CRC_ROWS[index]))


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Seconds ``n_bytes`` take on an 8N1 line at ``baud``."""
    return n_bytes * BYTE_BITS_ON_WIRE / baud


def _check_byte(what: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise TelegramError(f"telegram {what} must be a byte 0..255, got {value!r}")
    return value


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | data[offset + 1] << 8


def _pack_u16(value: int) -> bytes:
    return bytes((value & 0xFF, value >> 8 & 0xFF))


@dataclass(frozen=True, slots=True)
class Telegram:
    """One LMS200 telegram: address, command (or reply) code, data and optional status.

    ``status`` is ``None`` exactly for host requests (address bit 7 clear).
    """

    command: int
    data: bytes = b""
    address: int = HOST_ADDRESS
    status: int | None = None

    def __post_init__(self) -> None:
        _check_byte("address", self.address)
        _check_byte("command", self.command)
        if not isinstance(self.data, bytes):
            if not isinstance(self.data, bytearray | memoryview):
                raise TelegramError(f"telegram data must be bytes, got {self.data!r}")
            object.__setattr__(self, "data", bytes(self.data))
        from_lms = bool(self.address & 0x80)
        if self.status is None and from_lms:
            raise TelegramError(
                f"a telegram from the scanner (address 0x{self.address:02X}) needs a status byte"
            )
        if self.status is not None:
            _check_byte("status", self.status)
            if not from_lms:
                raise TelegramError(
                    f"a host request (address 0x{self.address:02X}) carries no status byte"
                )
        if self.length > MAX_LENGTH:
            raise TelegramError(f"telegram LEN {self.length} exceeds the maximum {MAX_LENGTH}")

    @property
    def length(self) -> int:
        """The LEN field: command, data and status bytes."""
        return 1 + len(self.data) + (self.status is not None)

    @property
    def size(self) -> int:
        """Bytes on the wire, STX through CRC."""
        return HEADER_SIZE + self.length + CRC_SIZE

    def build(self) -> bytes:
        """The frame as sent on the line."""
        body = bytearray((STX, self.address, self.length & 0xFF, self.length >> 8, self.command))
        body += self.data
        if self.status is not None:
            body.append(self.status)
        body += _pack_u16(crc16(body))
        return bytes(body)

    @classmethod
    def parse(cls, frame: bytes | bytearray | memoryview) -> Telegram:
        """Decode exactly one whole frame; raises :class:`TelegramError` naming the fault."""
        raw = bytes(frame)
        if len(raw) < HEADER_SIZE + 1 + CRC_SIZE:
            raise TelegramError(f"telegram too short ({len(raw)} bytes): {raw.hex(' ')}")
        if raw[0] != STX:
            raise TelegramError(f"telegram must start with STX 0x02, got 0x{raw[0]:02X}")
        address = raw[1]
        length = _u16(raw, 2)
        minimum = 2 if address & 0x80 else 1
        if not minimum <= length <= MAX_LENGTH:
            raise TelegramError(f"telegram LEN {length} outside {minimum}..{MAX_LENGTH}")
        expected_size = HEADER_SIZE + length + CRC_SIZE
        if len(raw) != expected_size:
            raise TelegramError(
                f"telegram LEN {length} needs {expected_size} bytes, got {len(raw)}"
            )
        body_end = HEADER_SIZE + length
        sent_crc = _u16(raw, body_end)
        computed = crc16(raw[:body_end])
        if sent_crc != computed:
            raise TelegramError(
                f"telegram CRC 0x{sent_crc:04X} does not match 0x{computed:04X}: "
                f"{raw[:16].hex(' ')}"
            )
        return cls._from_body(raw, address, length)

    @classmethod
    def _from_body(cls, raw: bytes | bytearray, address: int, length: int) -> Telegram:
        end = HEADER_SIZE + length
        if address & 0x80:
            return cls(raw[4], bytes(raw[5 : end - 1]), address, raw[end - 1])
        return cls(raw[4], bytes(raw[5:end]), address, None)


def parse_telegram(frame: bytes | bytearray | memoryview) -> Telegram:
    """Decode one whole frame (see :meth:`Telegram.parse`)."""
    return Telegram.parse(frame)


# --- host requests -------------------------------------------------------------------------


def mode_request(mode: OperatingMode, password: bytes = PASSWORD) -> Telegram:
    """``0x20``: switch operating mode; installation mode sends the password after it."""
    mode = OperatingMode(mode)
    data = bytes((mode,))
    if mode is OperatingMode.INSTALLATION:
        if len(password) != len(PASSWORD):
            raise TelegramError(f"installation password must be 8 bytes, got {password!r}")
        data += password
    return Telegram(Command.MODE, data)


def baud_request(baud: int) -> Telegram:
    """``0x20 0x40/0x41/0x42/0x48``: switch the line to ``baud``."""
    try:
        mode = BAUD_MODES[baud]
    except KeyError:
        raise TelegramError(
            f"the LMS200 has no {baud} baud line rate; choose one of {sorted(BAUD_MODES)}"
        ) from None
    return mode_request(mode)


def values_request() -> Telegram:
    """``0x30 0x01``: send one scan of all measured values (reply ``0xB0``)."""
    return Telegram(Command.REQUEST_VALUES, b"\x01")


def status_request() -> Telegram:
    """``0x31``: send the status (reply ``0xB1``)."""
    return Telegram(Command.STATUS)


@dataclass(frozen=True, slots=True)
class Variant:
    """The scan's angular range (100 or 180 degrees) and resolution (1/100 degree)."""

    angle: int = 180
    resolution: int = 100

    VALID: ClassVar[frozenset[tuple[int, int]]] = frozenset(
        {(100, 25), (100, 50), (100, 100), (180, 50), (180, 100)}
    )

    def __post_init__(self) -> None:
        if (self.angle, self.resolution) not in self.VALID:
            raise TelegramError(
                f"no LMS200 variant {self.angle} deg at {self.resolution / 100:g} deg; valid: "
                + ", ".join(f"{a},{r}" for a, r in sorted(self.VALID))
            )

    @property
    def count(self) -> int:
        """Measured values per scan (181 for 180 degrees at 1 degree)."""
        return self.angle * 100 // self.resolution + 1

    @property
    def first_bearing_deg(self) -> float:
        """Bearing of the first value (0 = robot's right, counter-clockwise)."""
        return (180 - self.angle) / 2

    @classmethod
    def parse(cls, text: str) -> Variant:
        """``"180,100"`` (angle, resolution in 1/100 deg) as the driver's option spells it."""
        try:
            angle, resolution = (int(part) for part in text.split(","))
        except ValueError:
            raise TelegramError(
                f"illegal variant {text!r}: expected <angle>,<resolution>, e.g. 180,100"
            ) from None
        return cls(angle, resolution)


def variant_request(variant: Variant) -> Telegram:
    """``0x3B``: set angle and resolution (reply ``0xBB``)."""
    return Telegram(Command.VARIANT, _pack_u16(variant.angle) + _pack_u16(variant.resolution))


def decode_variant_request(telegram: Telegram) -> Variant:
    """The variant a ``0x3B`` request asks for (raises when it is not a valid one)."""
    if telegram.command != Command.VARIANT or len(telegram.data) != 4:
        raise TelegramError(f"not a variant request: {telegram!r}")
    return Variant(_u16(telegram.data, 0), _u16(telegram.data, 2))


# --- scanner replies -----------------------------------------------------------------------


def _reply(code: int, data: bytes, status: int) -> Telegram:
    return Telegram(code, data, LMS_ADDRESS, status)


def _expect(telegram: Telegram, code: Reply, min_data: int) -> bytes:
    if telegram.command != code:
        raise TelegramError(f"expected reply 0x{code:02X}, got 0x{telegram.command:02X}")
    if telegram.status is None:
        raise TelegramError(f"reply 0x{code:02X} has no status byte")
    if len(telegram.data) < min_data:
        raise TelegramError(
            f"reply 0x{code:02X} needs {min_data} data bytes, got {len(telegram.data)}"
        )
    return telegram.data


@dataclass(frozen=True, slots=True)
class ScannerStatus:
    """The status byte every reply ends with: bits 0-2 severity, bit 7 pollution."""

    raw: int = 0

    SEVERITIES: ClassVar[tuple[str, ...]] = ("ok", "info", "warning", "error", "fatal error")

    @property
    def severity(self) -> str:
        """``ok``, ``info``, ``warning``, ``error`` or ``fatal error``."""
        code = self.raw & 0x07
        return self.SEVERITIES[code] if code < len(self.SEVERITIES) else f"code {code}"

    @property
    def pollution(self) -> bool:
        """The front screen is dirty."""
        return bool(self.raw & 0x80)


@dataclass(frozen=True, slots=True)
class ModeReply:
    """``0xA0``: the outcome of a mode switch (operating mode or line rate)."""

    result: ModeResult = ModeResult.DONE
    status: int = 0

    @property
    def done(self) -> bool:
        """The switch took place."""
        return self.result is ModeResult.DONE

    def to_telegram(self) -> Telegram:
        """The scanner's reply frame."""
        return _reply(Reply.MODE, bytes((self.result,)), self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> ModeReply:
        """Decode a ``0xA0`` telegram."""
        data = _expect(telegram, Reply.MODE, 1)
        try:
            result = ModeResult(data[0])
        except ValueError:
            raise TelegramError(f"unknown mode switch result 0x{data[0]:02X}") from None
        return cls(result, telegram.status or 0)


COUNT_MASK: Final = 0x03FF
PARTIAL_SCAN_BIT: Final = 1 << 13
UNITS_SHIFT: Final = 14
DISTANCE_MASK: Final = 0x1FFF
FLAGS_SHIFT: Final = 13
FIRST_CODE: Final = 0x1FF7
"""The scanner's first no-return code; ``0x1FF7..0x1FFF`` are codes, not distances."""


def morduc_sample(distance: int, units: Units) -> int:
    """One measured value (bits 0-12) as a Morduc sample in mm.

    Codes ``0x1FF7..0x1FFF`` keep their number (Morduc 8183..8191) in either unit; a
    distance in cm is scaled to mm and clamped to 8183 (beyond maximum) where it would
    otherwise land in the code range.
    """
    if distance >= FIRST_CODE:
        return distance
    if units is Units.MM:
        return distance
    return min(distance * 10, BEYOND_MAX)


def scanner_distance(sample: int, units: Units) -> int:
    """A Morduc sample in mm as the scanner's 13-bit value in ``units`` (inverse of the above)."""
    if BEYOND_MAX <= sample <= NO_RETURN:
        return sample
    if units is Units.MM:
        return min(sample, BEYOND_MAX)
    return min(round(sample / 10), FIRST_CODE - 1)


@dataclass(frozen=True, slots=True)
class MeasuredValues:
    """``0xB0``: one scan as the scanner sends it.

    ``distances`` are bits 0-12 of each value word, in ``units``; ``flags`` bits 13-15
    (field or intensity bits, depending on the scanner's configuration).
    """

    distances: tuple[int, ...]
    units: Units = Units.MM
    partial: bool = False
    flags: tuple[int, ...] = ()
    status: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.distances, tuple):
            object.__setattr__(self, "distances", tuple(self.distances))
        if not self.flags:
            object.__setattr__(self, "flags", (0,) * len(self.distances))
        elif not isinstance(self.flags, tuple):
            object.__setattr__(self, "flags", tuple(self.flags))
        if len(self.distances) > COUNT_MASK:
            raise TelegramError(f"{len(self.distances)} measured values exceed {COUNT_MASK}")
        if len(self.flags) != len(self.distances):
            raise TelegramError(
                f"{len(self.flags)} flags for {len(self.distances)} measured values"
            )
        for index, value in enumerate(self.distances):
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not (0 <= value <= DISTANCE_MASK)
            ):
                raise TelegramError(f"measured value {index} is {value!r}: not in 0..8191")
        for index, flag in enumerate(self.flags):
            if not 0 <= flag <= 7:
                raise TelegramError(f"measured value {index} flags {flag!r}: not in 0..7")

    def samples_mm(self) -> list[int]:
        """Every value as a Morduc sample in mm (codes kept)."""
        units = self.units
        return [morduc_sample(value, units) for value in self.distances]

    def to_laser_data(self, variant: Variant | None = None) -> LaserData:
        """The 181 one-degree bearings in mm, whatever the unit and variant.

        Bearings outside a 100-degree scan, and any the scan did not reach, get 8191.
        """
        variant = variant or Variant()
        if len(self.distances) != variant.count:
            raise TelegramError(
                f"scan has {len(self.distances)} values, variant {variant.angle},"
                f"{variant.resolution} needs {variant.count}"
            )
        samples = self.samples_mm()
        if variant.angle == 180 and variant.resolution == 100:
            return LaserData(tuple(samples))
        out = [NO_RETURN] * LASER_SAMPLES
        step = 100 // variant.resolution
        first = int(variant.first_bearing_deg)
        for bearing in range(first, first + variant.angle + 1):
            out[bearing] = samples[(bearing - first) * step]
        return LaserData(tuple(out))

    def to_telegram(self) -> Telegram:
        """The scanner's ``0xB0`` frame."""
        count = len(self.distances) | (PARTIAL_SCAN_BIT if self.partial else 0)
        count |= int(self.units) << UNITS_SHIFT
        data = bytearray(_pack_u16(count))
        for value, flag in zip(self.distances, self.flags, strict=True):
            word = value | flag << FLAGS_SHIFT
            data.append(word & 0xFF)
            data.append(word >> 8)
        return _reply(Reply.VALUES, bytes(data), self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> MeasuredValues:
        """Decode a ``0xB0`` telegram."""
        data = _expect(telegram, Reply.VALUES, 2)
        word = _u16(data, 0)
        count = word & COUNT_MASK
        unit_bits = word >> UNITS_SHIFT
        if unit_bits > 1:
            raise TelegramError(f"measured values in unknown units (bits 14-15 = {unit_bits})")
        if len(data) != 2 + 2 * count:
            raise TelegramError(
                f"measured values: count word says {count} values, telegram holds "
                f"{(len(data) - 2) / 2:g}"
            )
        words = memoryview(data)[2:].cast("H") if _LITTLE_ENDIAN else None
        values: Sequence[int] = (
            words.tolist() if words is not None else [_u16(data, 2 + 2 * i) for i in range(count)]
        )
        return cls(
            distances=tuple(v & DISTANCE_MASK for v in values),
            units=Units(unit_bits),
            partial=bool(word & PARTIAL_SCAN_BIT),
            flags=tuple(v >> FLAGS_SHIFT for v in values),
            status=telegram.status or 0,
        )

    @classmethod
    def from_laser_data(
        cls,
        laser: LaserData,
        variant: Variant | None = None,
        units: Units = Units.MM,
        status: int = 0,
    ) -> MeasuredValues:
        """What a scanner with ``variant`` and ``units`` sends for the scene in ``laser``.

        Values between whole degrees take the sample of the degree below.
        """
        variant = variant or Variant()
        first = variant.first_bearing_deg
        distances = []
        for index in range(variant.count):
            bearing = int(first + index * variant.resolution / 100)
            distances.append(scanner_distance(laser.samples[bearing], units))
        return cls(tuple(distances), units, status=status)


_LITTLE_ENDIAN: Final = memoryview(b"\x01\x00").cast("H")[0] == 1


def _text(raw: bytes) -> str:
    return raw.split(b"\x00", 1)[0].decode("ascii", "replace").strip()


STATUS_DATA_SIZE: Final = 152
"""Data bytes of a ``0xB1`` reply (LMS2xx firmware 2.x)."""


def _baud_word(baud: int) -> int:
    return 0x8000 | (round(1_000_000 / baud) - 1)


def _baud_from_word(word: int) -> int:
    raw = 1_000_000 / ((word & 0x7FFF) + 1)
    return min(BAUD_MODES, key=lambda rate: abs(rate - raw))


@dataclass(frozen=True, slots=True)
class StatusReply:
    """``0xB1``: the fields of the status reply the robot cares about.

    Offsets (into the data after the reply code) as the telegram listing and sicktoolbox
    read them: software version 0-6, operating mode 7, variant type 17, motor revolutions
    66-67, measuring mode 101, angle 106-107, resolution 108-109, baud word 115-116,
    address 119, units 121, laser on 122, boot PROM version 123-129.
    """

    software_version: str = "V02.10"
    operating_mode: int = OperatingMode.ON_REQUEST
    variant: Variant = Variant()
    units: Units = Units.MM
    baud: int = POWER_UP_BAUD
    measuring_mode: int = 0
    motor_revolutions: int = 0
    address: int = 0
    laser_on: bool = True
    prom_version: str = "V01.00"
    status: int = 0

    def to_telegram(self) -> Telegram:
        """The scanner's ``0xB1`` frame."""
        data = bytearray(STATUS_DATA_SIZE)
        data[0:7] = self.software_version.encode("ascii")[:7].ljust(7)
        data[7] = self.operating_mode
        data[17] = 1  # standard variant
        data[66:68] = _pack_u16(self.motor_revolutions)
        data[101] = self.measuring_mode
        data[106:108] = _pack_u16(self.variant.angle)
        data[108:110] = _pack_u16(self.variant.resolution)
        data[115:117] = _pack_u16(_baud_word(self.baud))
        data[119] = self.address
        data[121] = self.units
        data[122] = int(self.laser_on)
        data[123:130] = self.prom_version.encode("ascii")[:7].ljust(7)
        return _reply(Reply.STATUS, bytes(data), self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> StatusReply:
        """Decode a ``0xB1`` telegram."""
        data = _expect(telegram, Reply.STATUS, 130)
        try:
            variant = Variant(_u16(data, 106), _u16(data, 108))
            units = Units(data[121])
        except (TelegramError, ValueError) as err:
            raise TelegramError(f"status reply with an impossible configuration: {err}") from err
        return cls(
            software_version=_text(data[0:7]),
            operating_mode=data[7],
            variant=variant,
            units=units,
            baud=_baud_from_word(_u16(data, 115)),
            measuring_mode=data[101],
            motor_revolutions=_u16(data, 66),
            address=data[119],
            laser_on=bool(data[122]),
            prom_version=_text(data[123:130]),
            status=telegram.status or 0,
        )

    def summary(self) -> dict[str, object]:
        """JSON-ready fields (what ``morduc-lms200 probe`` prints)."""
        status = ScannerStatus(self.status)
        try:
            mode = OperatingMode(self.operating_mode).name.lower()
        except ValueError:
            mode = f"0x{self.operating_mode:02X}"
        return {
            "software_version": self.software_version,
            "prom_version": self.prom_version,
            "operating_mode": mode,
            "angle_deg": self.variant.angle,
            "resolution_deg": self.variant.resolution / 100,
            "units": self.units.name.lower(),
            "baud": self.baud,
            "laser_on": self.laser_on,
            "severity": status.severity,
            "pollution": status.pollution,
        }


@dataclass(frozen=True, slots=True)
class VariantReply:
    """``0xBB``: whether the variant switch took place, and the variant now in force."""

    accepted: bool
    variant: Variant
    status: int = 0

    def to_telegram(self) -> Telegram:
        """The scanner's ``0xBB`` frame."""
        data = bytes((int(self.accepted),))
        data += _pack_u16(self.variant.angle) + _pack_u16(self.variant.resolution)
        return _reply(Reply.VARIANT, data, self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> VariantReply:
        """Decode a ``0xBB`` telegram."""
        data = _expect(telegram, Reply.VARIANT, 5)
        try:
            variant = Variant(_u16(data, 1), _u16(data, 3))
        except TelegramError as err:
            raise TelegramError(f"variant reply with an impossible variant: {err}") from err
        return cls(bool(data[0]), variant, telegram.status or 0)


@dataclass(frozen=True, slots=True)
class Refused:
    """``0x92``: a well-formed request the scanner would not carry out."""

    data: bytes = b""
    status: int = 0

    def to_telegram(self) -> Telegram:
        """The scanner's ``0x92`` frame."""
        return _reply(Reply.REFUSED, self.data, self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> Refused:
        """Decode a ``0x92`` telegram."""
        return cls(_expect(telegram, Reply.REFUSED, 0), telegram.status or 0)


ReplyModel = ModeReply | MeasuredValues | StatusReply | VariantReply | Refused

_DECODERS: Final[dict[Reply, Callable[[Telegram], ReplyModel]]] = {
    Reply.MODE: ModeReply.from_telegram,
    Reply.VALUES: MeasuredValues.from_telegram,
    Reply.STATUS: StatusReply.from_telegram,
    Reply.VARIANT: VariantReply.from_telegram,
    Reply.REFUSED: Refused.from_telegram,
}


def decode_reply(telegram: Telegram) -> ReplyModel:
    """Decode any reply the driver uses; raises :class:`TelegramError` for others."""
    try:
        decoder = _DECODERS[Reply(telegram.command)]
    except ValueError:
        raise TelegramError(f"unknown reply code 0x{telegram.command:02X}") from None
    return decoder(telegram)


def parse_laser_scan(frame: bytes, variant: Variant | None = None) -> LaserData:
    """One whole ``0xB0`` frame straight to the Morduc 181-sample form."""
    return MeasuredValues.from_telegram(Telegram.parse(frame)).to_laser_data(variant)


# --- the stream reader ---------------------------------------------------------------------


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
    ``telegrams``. ``checksum`` is the CRC function (the reference :func:`crc16` for
    comparison; the default computes the same faster).
    """

    def __init__(
        self,
        address: int = LMS_ADDRESS,
        max_length: int = MAX_LENGTH,
        checksum: Callable[[bytearray], int] = crc16_fast,
    ) -> None:
        self.address = _check_byte("address", address)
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
            events.append((Telegram._from_body(body, address, length), base + pos))
            self.telegrams += 1
            pos = body_end + CRC_SIZE
        if pos:
            del buf[:pos]
            self._buffer_offset += pos
        return events


def frames(events: Iterable[Event]) -> list[Telegram]:
    """Only the telegrams among ``events``."""
    return [event for event in events if isinstance(event, Telegram)]
