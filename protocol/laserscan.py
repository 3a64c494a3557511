"""A planar scan in the ``sensor_msgs/LaserScan`` form, and its bridge to the Morduc 181 samples.

docs/protocol.md section 5. Field names and units follow ROS: angles in radians, angle 0 straight
ahead, counter-clockwise positive (so Morduc bearing ``i`` degrees is the angle ``i - 90``
degrees), ranges in metres. Special values follow REP 117: ``+inf`` no return, ``-inf`` a
target closer than ``range_min``, ``NaN`` an invalid (erroneous) measurement.

Decisions of ours, binding for the server, client and tests:

- **Morduc -> scan** (:meth:`LaserScan.from_laser_data`): the 181 samples become a scan from
  -pi/2 to +pi/2 in steps of one degree. A no-return code becomes what :data:`CODE_RANGES`
  says: ``+inf`` only for the two codes that mean nothing is there (8183 beyond the maximum,
  8191 no echo); every other code (dazzle, read error, overflow, reserved) is ``NaN``, a
  bearing the laser could not measure, never free space (docs/protocol.md section 3).
- **Scan -> Morduc** (:func:`to_laser_data`): each one-degree bearing takes the *nearest* scan
  ray when that ray lies within half an increment of it (never an interpolation, which would
  invent phantom points across depth edges); bearings without such a ray, i.e. outside the
  scan's window, get 8191 (no echo). ``+inf`` -> 8191, ``NaN`` -> 8186 (the LMS200's "read
  error", still a no-return code, kept apart from "nothing there"), ``-inf`` -> ``range_min``
  in millimetres (an obstacle at most that near, never hidden as "no return"); finite ranges
  are rounded to millimetres and clipped to 8183 (beyond maximum), like
  :meth:`protocol.headers.LaserData.from_ranges_mm`. The Morduc form has no window, so a
  scan with one (the stereo scan's) travels whole as :class:`LaserScan` (``/scan.json``).
- **JSON** (:func:`to_json`, :func:`from_json`): strict RFC 8259 JSON, so browsers and strict
  parsers read it. A non-finite range travels as one of the strings ``"Infinity"``,
  ``"-Infinity"``, ``"NaN"``; both ``float()`` in Python and ``Number()`` in JavaScript turn
  them back into the value. :func:`from_json` also accepts Python's bare ``Infinity``/``NaN``
  tokens.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol.errors import ProtocolError
from protocol.headers import BEYOND_MAX, LASER_SAMPLES, NO_RETURN, NO_RETURN_CODES, LaserData
from protocol.jsondoc import json_kind, parse_json

READ_ERROR = 8186
"""LMS200 code "read error": what an invalid (``NaN``) range becomes in the Morduc form."""
MORDUC_ANGLE_MIN = -math.pi / 2
"""Morduc bearing 0 (the robot's right) as a scan angle."""
MORDUC_ANGLE_INCREMENT = math.radians(1.0)
"""One degree between Morduc samples."""
LMS200_RANGE_MAX = (BEYOND_MAX - 1) / 1000.0
"""The largest distance the Morduc form carries, in metres (8182 mm)."""

CODE_RANGES: Mapping[int, float] = {BEYOND_MAX: math.inf, NO_RETURN: math.inf}
"""REP 117 range of each no-return code that has one: ``+inf``, nothing there. The other
codes 8183..8191 are unknown and become ``NaN``; one home for that decision."""

# The paper's window (seed 000, section 2.2), in radians.
PAPER_ANGLE_MIN = -0.83776
PAPER_ANGLE_MAX = 0.79412
PAPER_ANGLE_INCREMENT = 0.00873

_NAN = math.nan  # one canonical NaN object: tuple equality and hashing then treat NaN == NaN
_ANGLE_SLACK = 1e-9
_JSON_NONFINITE = {"Infinity": math.inf, "-Infinity": -math.inf, "NaN": math.nan}
_FIELDS = (
    "angle_min",
    "angle_max",
    "angle_increment",
    "time_increment",
    "scan_time",
    "range_min",
    "range_max",
)


def ray_count(angle_min: float, angle_max: float, angle_increment: float) -> int:
    """How many rays a window holds: ``angle_min + k * angle_increment <= angle_max``.

    The paper's window gives 187 rays (the last at 0.78602 rad).
    """
    if not angle_increment > 0:
        raise ProtocolError(f"angle_increment must be positive, got {angle_increment!r}")
    if not angle_max >= angle_min:
        raise ProtocolError(f"angle_max {angle_max!r} is below angle_min {angle_min!r}")
    return math.floor((angle_max - angle_min) / angle_increment + _ANGLE_SLACK) + 1


def _finite_number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError(f"laser scan {name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ProtocolError(f"laser scan {name} must be finite, got {value!r}")
    return float(value)


@dataclass(frozen=True, slots=True)
class ScanHeader:
    """A ``std_msgs/Header``: when the scan was measured (ns since the epoch) and its frame.

    >>> ScanHeader(1_700_000_000_250_000_000).to_dict()
    {'stamp': {'sec': 1700000000, 'nanosec': 250000000}, 'frame_id': 'laser'}
    """

    stamp_ns: int
    frame_id: str = "laser"

    def to_dict(self) -> dict[str, Any]:
        """The header as ROS names its fields."""
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": self.frame_id}


@dataclass(frozen=True, slots=True)
class LaserScan:
    """One planar scan with the fields of ``sensor_msgs/LaserScan`` (no header).

    Ray ``k`` points at ``angle_min + k * angle_increment`` radians (0 ahead, counter-
    clockwise positive); ``ranges[k]`` is its range in metres, or a REP 117 value (``+inf``
    no return, ``-inf`` closer than ``range_min``, ``NaN`` invalid). The number of rays
    must put the last one within one increment of ``angle_max`` (ROS drivers differ on
    whether ``angle_max`` is the last ray or the window's edge; both are accepted).
    ``time_increment`` and ``scan_time`` are seconds.
    """

    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in _FIELDS:
            object.__setattr__(self, name, _finite_number(name, getattr(self, name)))
        if not self.angle_increment > 0:
            raise ProtocolError(
                f"laser scan angle_increment must be positive, got {self.angle_increment!r}"
            )
        if self.angle_max < self.angle_min:
            raise ProtocolError(
                f"laser scan angle_max {self.angle_max!r} is below angle_min {self.angle_min!r}"
            )
        if self.time_increment < 0 or self.scan_time < 0:
            raise ProtocolError(
                f"laser scan times must be non-negative, got time_increment "
                f"{self.time_increment!r}, scan_time {self.scan_time!r}"
            )
        if not 0 <= self.range_min <= self.range_max:
            raise ProtocolError(
                f"laser scan needs 0 <= range_min <= range_max, got {self.range_min!r}, "
                f"{self.range_max!r}"
            )
        ranges = self.ranges
        if isinstance(ranges, str | bytes) or not isinstance(ranges, Sequence | np.ndarray):
            raise ProtocolError(f"laser scan ranges must be a sequence, got {ranges!r:.60}")
        values: list[float] = []
        for index, item in enumerate(ranges):
            value = float(item) if isinstance(item, np.floating | np.integer) else item
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ProtocolError(f"laser scan range {index} is {value!r}: not a number")
            if math.isnan(value):
                values.append(_NAN)
            elif math.isfinite(value) and value < 0:
                raise ProtocolError(f"laser scan range {index} is {value!r}: negative")
            else:
                values.append(float(value))
        if not values:
            raise ProtocolError("laser scan has no ranges")
        last = self.angle_min + (len(values) - 1) * self.angle_increment
        if abs(last - self.angle_max) >= self.angle_increment + _ANGLE_SLACK:
            raise ProtocolError(
                f"laser scan has {len(values)} ranges: its last ray at {last:.6f} rad is not "
                f"within one increment of angle_max {self.angle_max:.6f} rad (expected "
                f"{ray_count(self.angle_min, self.angle_max, self.angle_increment)})"
            )
        object.__setattr__(self, "ranges", tuple(values))

    @classmethod
    def from_ranges(
        cls,
        ranges: Sequence[float] | npt.NDArray[np.floating[Any]],
        *,
        angle_min: float,
        angle_increment: float,
        angle_max: float | None = None,
        time_increment: float = 0.0,
        scan_time: float = 0.0,
        range_min: float = 0.0,
        range_max: float = LMS200_RANGE_MAX,
    ) -> LaserScan:
        """Build from ranges of shape (N,); ``angle_max`` defaults to the last ray's angle."""
        values = tuple(float(v) for v in np.asarray(ranges, dtype=np.float64).ravel())
        if angle_max is None:
            angle_max = angle_min + (len(values) - 1) * angle_increment
        return cls(
            angle_min=angle_min,
            angle_max=angle_max,
            angle_increment=angle_increment,
            time_increment=time_increment,
            scan_time=scan_time,
            range_min=range_min,
            range_max=range_max,
            ranges=values,
        )

    @classmethod
    def from_laser_data(cls, laser: LaserData, *, scan_time: float = 0.0) -> LaserScan:
        """The 181-sample Morduc form as a scan from -pi/2 to +pi/2; each no-return code
        becomes its :data:`CODE_RANGES` value, else ``NaN``.

        >>> scan = LaserScan.from_laser_data(LaserData((8191, 8190, 8183, 1500) + (0,) * 177))
        >>> scan.ranges[:4]
        (inf, nan, inf, 1.5)
        """
        return cls.from_ranges(
            rep117_ranges(laser),
            angle_min=MORDUC_ANGLE_MIN,
            angle_max=-MORDUC_ANGLE_MIN,
            angle_increment=MORDUC_ANGLE_INCREMENT,
            scan_time=scan_time,
        )

    def angles(self) -> npt.NDArray[np.float64]:
        """The angle of each ray in radians, shape (N,)."""
        return self.angle_min + np.arange(len(self.ranges), dtype=np.float64) * self.angle_increment

    def array(self) -> npt.NDArray[np.float64]:
        """The ranges in metres as an array of shape (N,), REP 117 values kept."""
        return np.asarray(self.ranges, dtype=np.float64)

    def to_laser_data(self) -> LaserData:
        """The scan on the 181 Morduc bearings; see :func:`to_laser_data`."""
        return to_laser_data(self)

    def to_dict(self, header: ScanHeader | None = None) -> dict[str, Any]:
        """A strict-JSON-ready dictionary (non-finite ranges as ``"Infinity"`` etc.).

        With ``header``, the message's ``header`` comes first; ``intensities`` is always
        there, empty (neither laser reports them).
        """
        out: dict[str, Any] = {} if header is None else {"header": header.to_dict()}
        out.update({name: getattr(self, name) for name in _FIELDS})
        out["ranges"] = [_encode_range(value) for value in self.ranges]
        out["intensities"] = []
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LaserScan:
        """Inverse of :meth:`to_dict`; also accepts float ``inf``/``nan`` values."""
        if not isinstance(data, Mapping):
            raise ProtocolError(f"laser scan must be a JSON object, got {data!r:.60}")
        missing = [name for name in (*_FIELDS, "ranges") if name not in data]
        if missing:
            raise ProtocolError(f"laser scan lacks {', '.join(missing)}")
        ranges = data["ranges"]
        if not isinstance(ranges, list | tuple):
            raise ProtocolError(f"laser scan ranges must be a list, got {ranges!r:.60}")
        kwargs = {name: data[name] for name in _FIELDS}
        return cls(**kwargs, ranges=tuple(_decode_range(i, v) for i, v in enumerate(ranges)))


_CODE_TABLE = np.array(
    [CODE_RANGES.get(code, math.nan) for code in NO_RETURN_CODES], dtype=np.float64
)


def rep117_ranges(laser: LaserData) -> npt.NDArray[np.float64]:
    """The 181 samples in metres, shape (181,), each no-return code as :data:`CODE_RANGES`
    says (``+inf`` nothing there, ``NaN`` unknown); values above 8191 are distances."""
    raw = laser.array(copy=False)
    coded = (raw >= NO_RETURN_CODES.start) & (raw < NO_RETURN_CODES.stop)
    ranges = raw / 1000.0
    ranges[coded] = _CODE_TABLE[raw[coded] - NO_RETURN_CODES.start]
    return ranges


def _encode_range(value: float) -> float | str:
    if math.isfinite(value):
        return value
    if math.isnan(value):
        return "NaN"
    return "Infinity" if value > 0 else "-Infinity"


def _decode_range(index: int, value: object) -> float:
    if isinstance(value, str):
        if value not in _JSON_NONFINITE:
            raise ProtocolError(
                f"laser scan range {index} is {value!r}: expected a number, "
                f'"Infinity", "-Infinity" or "NaN"'
            )
        return _JSON_NONFINITE[value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError(f"laser scan range {index} is {value!r}: not a number")
    return float(value)


def to_laser_data(scan: LaserScan) -> LaserData:
    """Resample a scan onto the 181 one-degree Morduc bearings (0 right, 90 ahead, 180 left).

    Each bearing takes the nearest ray within half an increment; bearings with none (outside
    the scan's window) get 8191. ``+inf`` -> 8191, ``NaN`` -> 8186, ``-inf`` -> ``range_min``;
    finite ranges are rounded to millimetres and clipped to 8183.
    """
    bearings = MORDUC_ANGLE_MIN + np.arange(LASER_SAMPLES) * MORDUC_ANGLE_INCREMENT
    position = (bearings - scan.angle_min) / scan.angle_increment
    nearest = np.rint(position).astype(np.int64)
    covered = (
        (nearest >= 0)
        & (nearest < len(scan.ranges))
        & (np.abs(position - nearest) <= 0.5 + _ANGLE_SLACK)
    )
    picked = np.full(LASER_SAMPLES, math.inf)
    picked[covered] = scan.array()[nearest[covered]]
    codes = np.where(np.isnan(picked), READ_ERROR, NO_RETURN)
    picked[np.isneginf(picked)] = scan.range_min
    return LaserData.from_ranges_mm(picked * 1000.0, no_return=codes)


def to_json(scan: LaserScan, *, header: ScanHeader | None = None, indent: int | None = None) -> str:
    """The scan as strict JSON; non-finite ranges as ``"Infinity"``, ``"-Infinity"``, ``"NaN"``."""
    return json.dumps(scan.to_dict(header), indent=indent, allow_nan=False)


def from_json(text: str | bytes) -> LaserScan:
    """Parse :func:`to_json` output (bare ``Infinity``/``NaN`` tokens accepted too), bounded
    as every JSON document is (:func:`protocol.jsondoc.parse_json`)."""
    return scan_from_document(_load(text))


def _load(text: str | bytes) -> object:
    return parse_json(text, "laser scan", allow_non_finite=True)


def scan_from_document(data: object) -> LaserScan:
    """The scan of a parsed ``/scan.json`` document (its ``header`` is not read)."""
    if not isinstance(data, dict):
        raise ProtocolError(f"laser scan must be a JSON object, got {json_kind(data)}")  # type: ignore[arg-type]
    return LaserScan.from_dict(data)


def header_from_document(data: object) -> ScanHeader:
    """The ``header`` of a parsed ``/scan.json`` document: its stamp and frame.

    >>> header_from_document({"header": {"stamp": {"sec": 2, "nanosec": 5}, "frame_id": "a"}})
    ScanHeader(stamp_ns=2000000005, frame_id='a')
    """
    header = data.get("header") if isinstance(data, Mapping) else None
    stamp = header.get("stamp") if isinstance(header, Mapping) else None
    if not isinstance(header, Mapping) or not isinstance(stamp, Mapping):
        raise ProtocolError("laser scan has no header with a stamp")
    sec, nanosec, frame_id = stamp.get("sec"), stamp.get("nanosec"), header.get("frame_id")
    for name, value in (("sec", sec), ("nanosec", nanosec)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ProtocolError(f"laser scan header stamp {name} is {value!r}: not a count")
    if not isinstance(frame_id, str) or not frame_id:
        raise ProtocolError(f"laser scan header frame_id is {frame_id!r}: not a frame name")
    assert isinstance(sec, int) and isinstance(nanosec, int)
    if nanosec >= 1_000_000_000:
        raise ProtocolError(f"laser scan header stamp nanosec is {nanosec}: not below 10**9")
    return ScanHeader(sec * 1_000_000_000 + nanosec, frame_id)


def from_json_document(text: str | bytes) -> tuple[ScanHeader, LaserScan]:
    """A whole ``/scan.json`` reply: its header (stamp, frame) and its scan."""
    data = _load(text)
    return header_from_document(data), scan_from_document(data)
