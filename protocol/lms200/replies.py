"""LMS200 scanner replies: mode switch, measured values, status, variant and refusal.

Each reply is a frozen model with ``to_telegram`` (what the emulator sends) and
``from_telegram`` (what the driver reads). Measured values reach the robot as
:class:`~protocol.headers.LaserData` in millimetres. The scanner's no-return codes
``0x1FF7..0x1FFF`` map one to one onto the Morduc codes ``8183..8191`` (they are the same
numbers: ``0x1FF7 == 8183``, ``0x1FFF == 8191``) in either unit; a distance sent in
centimetres is scaled by ten and, where that would reach the code range, clamped to ``8183``
(beyond maximum) so a distance is never mistaken for a code.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Final

from protocol.errors import TelegramError
from protocol.headers import BEYOND_MAX, LASER_SAMPLES, NO_RETURN, LaserData
from protocol.lms200.telegram import (
    BAUD_MODES,
    LMS_ADDRESS,
    POWER_UP_BAUD,
    OperatingMode,
    Reply,
    Telegram,
    Variant,
    pack_u16,
    read_u16,
)


class Units(enum.IntEnum):
    """Bits 14-15 of the measured-values count word."""

    CM = 0
    MM = 1


class ModeResult(enum.IntEnum):
    """The data byte of a ``0xA0`` reply."""

    DONE = 0x00
    WRONG_PASSWORD = 0x01
    LMS_FAULT = 0x02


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
        data = bytearray(pack_u16(count))
        for value, flag in zip(self.distances, self.flags, strict=True):
            word = value | flag << FLAGS_SHIFT
            data.append(word & 0xFF)
            data.append(word >> 8)
        return _reply(Reply.VALUES, bytes(data), self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> MeasuredValues:
        """Decode a ``0xB0`` telegram."""
        data = _expect(telegram, Reply.VALUES, 2)
        word = read_u16(data, 0)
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
            words.tolist()
            if words is not None
            else [read_u16(data, 2 + 2 * i) for i in range(count)]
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
    variant: Variant = field(default_factory=Variant)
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
        data[66:68] = pack_u16(self.motor_revolutions)
        data[101] = self.measuring_mode
        data[106:108] = pack_u16(self.variant.angle)
        data[108:110] = pack_u16(self.variant.resolution)
        data[115:117] = pack_u16(_baud_word(self.baud))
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
            variant = Variant(read_u16(data, 106), read_u16(data, 108))
            units = Units(data[121])
        except (TelegramError, ValueError) as err:
            raise TelegramError(f"status reply with an impossible configuration: {err}") from err
        return cls(
            software_version=_text(data[0:7]),
            operating_mode=data[7],
            variant=variant,
            units=units,
            baud=_baud_from_word(read_u16(data, 115)),
            measuring_mode=data[101],
            motor_revolutions=read_u16(data, 66),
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
        data += pack_u16(self.variant.angle) + pack_u16(self.variant.resolution)
        return _reply(Reply.VARIANT, data, self.status)

    @classmethod
    def from_telegram(cls, telegram: Telegram) -> VariantReply:
        """Decode a ``0xBB`` telegram."""
        data = _expect(telegram, Reply.VARIANT, 5)
        try:
            variant = Variant(read_u16(data, 1), read_u16(data, 3))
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
