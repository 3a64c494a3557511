"""The Morduc reply headers: odometry in ``Server: Morduc/...``, laser in ``Data: Laser/...``.

docs/protocol.md section 3. Decoders are tolerant where the thesis is (the 5-field ``Server``
form, no space after the colon); encoders always write the canonical 6-field form.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol._grammar import bounded, decimal
from protocol.errors import HeaderError, LaserDataError

LASER_SAMPLES = 181
"""Samples per scan: one per degree, 0 = robot's right, 90 = ahead, 180 = left."""
AHEAD_BEARING = LASER_SAMPLES // 2
"""The bearing straight ahead of the robot, in degrees (sample 90)."""
NO_RETURN = 8191
"""LMS200 code: no echo."""
BEYOND_MAX = 8183
"""LMS200 code: beyond the maximum range (8.183 m in mm mode)."""
NO_RETURN_CODES = range(BEYOND_MAX, NO_RETURN + 1)
"""8183..8191: the LMS200's "no valid return" codes; they pass through unchanged."""
MAX_SAMPLE = 0xFFFF
TICK_WRAP = 1 << 32
"""TickCount wraps like Win32 GetTickCount (unsigned 32-bit milliseconds)."""
BUMPER_MASK = 0xFFFF
"""16 bumper switches."""


def _bearing_directions() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    bearings = np.radians(np.arange(LASER_SAMPLES, dtype=np.float64))
    ahead, left = np.sin(bearings), -np.cos(bearings)
    ahead.flags.writeable = False
    left.flags.writeable = False
    return ahead, left


BEARING_AHEAD, BEARING_LEFT = _bearing_directions()
"""Unit vector of each bearing in the robot's frame, (181,) each, read-only: the ``ahead``
and ``left`` components (bearing 0 points right: ahead 0, left -1; 90 ahead: 1, 0). A sample
``r`` mm at bearing ``i`` is the point ``(r * BEARING_AHEAD[i], r * BEARING_LEFT[i])``."""


def is_no_return(sample: int) -> bool:
    """True where ``sample`` is one of the LMS200 no-return codes, not a distance."""
    return BEYOND_MAX <= sample <= NO_RETURN


def _quantise(value: float) -> float:
    """Pose values travel with two decimals; ``-0.0`` becomes ``0.0``."""
    return round(value, 2) + 0.0


def _fmt(value: float) -> str:
    if value == int(value):
        return str(int(value))
    return f"{value:.2f}".rstrip("0")


def normalise_degrees(theta: float) -> float:
    """Wrap an angle in degrees into (-180, 180]."""
    wrapped = math.fmod(theta, 360.0)
    if wrapped <= -180.0:
        wrapped += 360.0
    elif wrapped > 180.0:
        wrapped -= 360.0
    return wrapped


@dataclass(frozen=True, slots=True)
class Odometry:
    """The robot's state as the ``Server`` header carries it.

    ``tick_count_ms`` is milliseconds since the server started (unsigned 32-bit, wrapping);
    ``x_mm``/``y_mm`` the position in the odometry frame (``x_mm`` is ``None`` when a
    5-field legacy header left it out); ``theta_deg`` the heading, counter-clockwise, in
    (-180, 180]; ``collisions`` the bitmask of the 16 bumpers pressed now; ``min_laser_mm``
    the smallest valid laser range. Pose values are kept to two decimals.
    """

    tick_count_ms: int
    x_mm: float | None
    y_mm: float
    theta_deg: float
    collisions: int
    min_laser_mm: int

    def __post_init__(self) -> None:
        _check_int("tick count", self.tick_count_ms, 0, TICK_WRAP - 1)
        _check_int("collisions bitmask", self.collisions, 0, BUMPER_MASK)
        _check_int("minimum laser range", self.min_laser_mm, 0, MAX_SAMPLE)
        for name in ("x_mm", "y_mm", "theta_deg"):
            value = getattr(self, name)
            if value is None and name == "x_mm":
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise HeaderError(f"odometry {name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise HeaderError(f"odometry {name} must be finite, got {value!r}")
            if name == "theta_deg":
                value = normalise_degrees(float(value))
            object.__setattr__(self, name, _quantise(float(value)))

    def bumpers(self) -> list[int]:
        """Indices of the pressed bumpers (0 = straight ahead, counter-clockwise)."""
        return [i for i in range(16) if self.collisions >> i & 1]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return {
            "tick_count_ms": self.tick_count_ms,
            "x_mm": self.x_mm,
            "y_mm": self.y_mm,
            "theta_deg": self.theta_deg,
            "collisions": self.collisions,
            "bumpers": self.bumpers(),
            "min_laser_mm": self.min_laser_mm,
        }


def _check_int(what: str, value: object, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise HeaderError(f"{what} must be an integer, got {value!r}")
    if not low <= value <= high:
        raise HeaderError(f"{what} {value} is outside {low}..{high}")


# Thesis 4.2: "Server:Morduc/<TickCount>\<PoseY>\<PoseTheta>\<Collisions>\<minlas>"; ours adds
# <PoseX> before <PoseY> (docs/protocol.md section 3). Numbers are decimal.
_INT = r"\d+"
_NUMBER = r"-?\d+(?:\.\d+)?"
_SERVER_NAME = re.compile(r"Server:", re.IGNORECASE)
_SERVER_6 = re.compile(
    rf"Morduc/(?P<tick>{_INT})\\(?P<x>{_NUMBER})\\(?P<y>{_NUMBER})\\(?P<theta>{_NUMBER})"
    rf"\\(?P<collisions>{_INT})\\(?P<minlas>{_INT})"
)
_SERVER_5 = re.compile(
    rf"Morduc/(?P<tick>{_INT})\\(?P<y>{_NUMBER})\\(?P<theta>{_NUMBER})"
    rf"\\(?P<collisions>{_INT})\\(?P<minlas>{_INT})"
)
_SERVER_HELP = (
    "expected Morduc/<TickCount>\\<PoseX>\\<PoseY>\\<PoseTheta>\\<Collisions>\\<minlas> "
    "(or the thesis's 5-field form without <PoseX>)"
)


def _header_value(name: re.Pattern[str], text: str) -> str:
    """``text`` stripped, without a leading header ``name`` (a header line or its value)."""
    text = text.strip()
    match = name.match(text)
    return text[match.end() :].strip() if match else text


def build_server_header(odometry: Odometry) -> str:
    """The ``Server`` header value, always the 6-field form."""
    x = odometry.x_mm if odometry.x_mm is not None else 0.0
    fields = (
        str(odometry.tick_count_ms),
        _fmt(x),
        _fmt(odometry.y_mm),
        _fmt(odometry.theta_deg),
        str(odometry.collisions),
        str(odometry.min_laser_mm),
    )
    return "Morduc/" + "\\".join(fields)


def parse_server_header(text: str) -> Odometry:
    """Parse a ``Server`` header value or whole line, 6- or 5-field, space or none."""
    value = _header_value(_SERVER_NAME, text)
    match = _SERVER_6.fullmatch(value) or _SERVER_5.fullmatch(value)
    if match is None:
        raise HeaderError(f"illegal Server header {value[:80]!r}: {_SERVER_HELP}")
    groups = match.groupdict()
    x = groups.get("x")

    def number(name: str, what: str) -> float:
        return float(bounded(groups[name], f"Server header {what}", HeaderError))

    return Odometry(
        tick_count_ms=decimal(groups["tick"], "Server header TickCount", HeaderError),
        x_mm=number("x", "PoseX") if x is not None else None,
        y_mm=number("y", "PoseY"),
        theta_deg=number("theta", "PoseTheta"),
        collisions=decimal(groups["collisions"], "Server header Collisions", HeaderError),
        min_laser_mm=decimal(groups["minlas"], "Server header minlas", HeaderError),
    )


@dataclass(frozen=True, slots=True)
class LaserData:
    """Exactly 181 laser samples in millimetres, index = bearing in degrees.

    0 is the robot's right, 90 straight ahead, 180 its left. Values 8183..8191 are the
    LMS200's no-return codes (:data:`NO_RETURN_CODES`), not distances.
    """

    samples: tuple[int, ...]
    _raw: npt.NDArray[np.int64] | None = field(default=None, init=False, repr=False, compare=False)
    """The samples as a read-only ``int64`` array, made once (:meth:`array`)."""

    def __post_init__(self) -> None:
        samples = self.samples
        if not isinstance(samples, tuple):
            object.__setattr__(self, "samples", samples := tuple(samples))
        if len(samples) != LASER_SAMPLES:
            raise LaserDataError(f"expected {LASER_SAMPLES} laser samples, got {len(samples)}")
        if {int}.issuperset(map(type, samples)) and (  # every one an int (no bool), in C
            0 <= min(samples) and max(samples) <= MAX_SAMPLE
        ):
            return  # the common case, checked at once; the loop below names the bad sample
        for index, value in enumerate(samples):
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not (0 <= value <= MAX_SAMPLE)
            ):
                raise LaserDataError(
                    f"laser sample {index} is {value!r}: not an integer in 0..{MAX_SAMPLE} mm "
                    f"(expected {LASER_SAMPLES} samples)"
                )

    @classmethod
    def from_ranges_mm(
        cls,
        ranges: Sequence[float] | npt.NDArray[np.floating[Any]],
        no_return: int | npt.NDArray[np.integer[Any]] = NO_RETURN,
    ) -> LaserData:
        """Build from 181 ranges in mm, rounded; beyond 8183 mm becomes 8183.

        NaN and infinite ranges take ``no_return``: one code, or one per bearing (181,).

        >>> LaserData.from_ranges_mm([1234.4, float("inf")] + [9000.0] * 179).samples[:3]
        (1234, 8191, 8183)
        """
        values = np.asarray(ranges, dtype=np.float64)
        if values.shape != (LASER_SAMPLES,):
            raise LaserDataError(
                f"expected {LASER_SAMPLES} laser samples, got shape {values.shape}"
            )
        finite = np.isfinite(values)
        mm = np.clip(np.rint(np.where(finite, values, 0.0)), 0, BEYOND_MAX)
        return cls.from_array(np.where(finite, mm, no_return))

    @classmethod
    def from_array(cls, samples: npt.ArrayLike) -> LaserData:
        """Build from 181 samples in an array (codes included), each made an ``int``.

        >>> LaserData.from_array(np.full(181, 8191.0)).samples[0]
        8191
        """
        raw = np.asarray(samples).astype(np.int64)  # a copy: this scan's own
        laser = cls(tuple(raw.tolist()))
        raw.flags.writeable = False
        object.__setattr__(laser, "_raw", raw)
        return laser

    def array(self, copy: bool = True) -> npt.NDArray[np.int64]:
        """The raw samples as an ``int64`` array of shape (181,): a copy of one's own, or with
        ``copy=False`` the scan's shared read-only one, made once however often it is read
        (the safety stop, the odometry's nearest range and the fusion each read it)."""
        raw = self._raw
        if raw is None:
            raw = np.asarray(self.samples, dtype=np.int64)
            raw.flags.writeable = False
            object.__setattr__(self, "_raw", raw)
        return raw.copy() if copy else raw

    def valid(self) -> npt.NDArray[np.bool_]:
        """Mask of the samples that are distances (not no-return codes)."""
        raw = self.array(copy=False)
        return (raw < BEYOND_MAX) | (raw > NO_RETURN)

    def ranges_mm(self) -> npt.NDArray[np.float64]:
        """Distances in mm, NaN where the sample is a no-return code."""
        out = self.array(copy=False).astype(np.float64)
        out[~self.valid()] = np.nan
        return out

    @property
    def min_mm(self) -> int | None:
        """The smallest valid range, ``None`` when nothing returned."""
        raw = self.array(copy=False)[self.valid()]
        return int(raw.min()) if raw.size else None

    @property
    def no_return_count(self) -> int:
        """How many samples are no-return codes."""
        return int((~self.valid()).sum())

    def summary(self) -> dict[str, Any]:
        """Count, minimum and no-return count, JSON-ready."""
        return {
            "count": len(self.samples),
            "min_mm": self.min_mm,
            "no_return": self.no_return_count,
        }


# Thesis 4.2: "Data: Laser/<laserdata_1>/<laserdata_2>/...<laserdata_181>/".
_DATA_NAME = re.compile(r"Data:", re.IGNORECASE)
_DATA = re.compile(r"Laser/(?P<samples>.*?)/?")
_DATA_WELL_FORMED = re.compile(rf"Laser/(?:[0-9]{{1,5}}/){{{LASER_SAMPLES - 1}}}[0-9]{{1,5}}/?")
"""A value that is certainly 181 short decimals: split at once (the live client's case)."""


def build_data_header(laser: LaserData) -> str:
    """The ``Data`` header value (and the ``laser.txt`` body): ``Laser/1/2/.../181/``."""
    return "Laser/" + "/".join(map(str, laser.samples)) + "/"


def parse_data_header(text: str) -> LaserData:
    """Parse a ``Data`` header value, whole line or ``laser.txt`` body."""
    value = _header_value(_DATA_NAME, text)
    if _DATA_WELL_FORMED.fullmatch(value):
        return LaserData(tuple(map(int, value[6:].rstrip("/").split("/"))))
    match = _DATA.fullmatch(value)
    if match is None:
        head = value[:40]
        raise LaserDataError(
            f"illegal laser data {head!r}: expected Laser/<1>/<2>/.../<{LASER_SAMPLES}>/"
        )
    body = match["samples"]
    if not body:
        raise LaserDataError(f"expected {LASER_SAMPLES} laser samples, got 0")
    return LaserData(tuple(_parse_samples(body.split("/"))))


def _parse_samples(words: Iterable[str]) -> Iterable[int]:
    count = 0
    for index, word in enumerate(words):
        count = index + 1
        try:
            sample = decimal(word, f"laser sample {index}", LaserDataError)
        except LaserDataError as err:
            raise LaserDataError(f"{err} (expected {LASER_SAMPLES} samples)") from None
        yield sample
    if count != LASER_SAMPLES:
        raise LaserDataError(f"expected {LASER_SAMPLES} laser samples, got {count}")
