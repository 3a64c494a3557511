"""LMS200 telegrams: the frame, its codes and operating modes, the host's requests.

Sans-IO (docs/protocol.md section 4): nothing here touches a port. The host side (the driver)
and the scanner side (the emulator) share this one codec. A frame is
``STX | ADR | LEN (u16 LE) | CMD | data | [STATUS] | CRC (u16 LE)``; LEN counts CMD, data and
STATUS. Telegrams sent by the scanner (address bit 7 set) carry the STATUS byte, host requests
do not.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import ClassVar, Final

from protocol.errors import TelegramError
from protocol.lms200.crc import crc16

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


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Seconds ``n_bytes`` take on an 8N1 line at ``baud``."""
    return n_bytes * BYTE_BITS_ON_WIRE / baud


def check_byte(what: str, value: object) -> int:
    """``value`` if it is a byte 0..255; else a :class:`TelegramError` naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise TelegramError(f"telegram {what} must be a byte 0..255, got {value!r}")
    return value


def read_u16(data: bytes | bytearray, offset: int) -> int:
    """The little-endian 16-bit word at ``offset``."""
    return data[offset] | data[offset + 1] << 8


def pack_u16(value: int) -> bytes:
    """``value`` as a little-endian 16-bit word."""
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
        check_byte("address", self.address)
        check_byte("command", self.command)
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
            check_byte("status", self.status)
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
        body += pack_u16(crc16(body))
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
        length = read_u16(raw, 2)
        minimum = 2 if address & 0x80 else 1
        if not minimum <= length <= MAX_LENGTH:
            raise TelegramError(f"telegram LEN {length} outside {minimum}..{MAX_LENGTH}")
        expected_size = HEADER_SIZE + length + CRC_SIZE
        if len(raw) != expected_size:
            raise TelegramError(
                f"telegram LEN {length} needs {expected_size} bytes, got {len(raw)}"
            )
        body_end = HEADER_SIZE + length
        sent_crc = read_u16(raw, body_end)
        computed = crc16(raw[:body_end])
        if sent_crc != computed:
            raise TelegramError(
                f"telegram CRC 0x{sent_crc:04X} does not match 0x{computed:04X}: "
                f"{raw[:16].hex(' ')}"
            )
        return cls.from_checked(raw, address, length)

    @classmethod
    def from_checked(cls, raw: bytes | bytearray, address: int, length: int) -> Telegram:
        """The telegram in ``raw``, a frame whose header and CRC were already checked."""
        end = HEADER_SIZE + length
        if address & 0x80:
            return cls(raw[4], bytes(raw[5 : end - 1]), address, raw[end - 1])
        return cls(raw[4], bytes(raw[5:end]), address, None)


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
    return Telegram(Command.VARIANT, pack_u16(variant.angle) + pack_u16(variant.resolution))


def decode_variant_request(telegram: Telegram) -> Variant:
    """The variant a ``0x3B`` request asks for (raises when it is not a valid one)."""
    if telegram.command != Command.VARIANT or len(telegram.data) != 4:
        raise TelegramError(f"not a variant request: {telegram!r}")
    return Variant(read_u16(telegram.data, 0), read_u16(telegram.data, 2))
