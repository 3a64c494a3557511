"""Whether a step is safe to make: the safety stop, a pure predicate.

:func:`check_step` sees the range scans (each with the odometry pose at which it was
measured), the drive's state now, the motion and the base's own geometry, and nothing else:
no clock, no IO. Who may move at all is :mod:`server.access`'s business.

The rule, in the README's words: a forward step is allowed only when every laser return in
the path (ahead of the robot's centre, within ``robot_width_mm / 2 + path_margin_mm`` of its
centre line) stays farther than ``safety_stop_mm`` from the hull at every point of the step.
A bearing the sensor cannot vouch for (an error code, "too near to measure") refuses when its
ray crosses that region. Backward steps are refused only with a rear bumper pressed; turning
in place is always allowed for the round base.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from protocol.headers import (
    BEARING_AHEAD,
    BEARING_LEFT,
    BEYOND_MAX,
    LASER_SAMPLES,
    NO_RETURN,
    LaserData,
)
from protocol.resources import Move
from server.config import ServerSettings
from server.sources.base import BaseGeometry, DriveState

FloatArray = npt.NDArray[np.float64]

FREE_CODES = frozenset({BEYOND_MAX, NO_RETURN})
"""The LMS200 codes that mean nothing is there within range: 8183 (beyond the maximum) and
8191 (no echo). Every other code (dazzle, read error, overflow, ...) is unknown."""
BUMPER_REACH_DEG = 45.0
"""A bumper within this of the direction of travel blocks that direction."""
RAY_STEP_MM = 10.0
"""Spacing of the points at which an unknown bearing's ray is tested against the path."""


@dataclass(frozen=True, slots=True)
class MotionVerdict:
    """Whether a move was made, and why not; the ``X-Morduc-Motion`` header's value."""

    allowed: bool
    reason: str = ""
    distance_mm: float | None = None

    def header(self) -> str:
        """``ok``, ``blocked``, ``refused obstacle 40``, ``refused laser unknown``, ..."""
        if self.allowed:
            return self.reason or "ok"
        if self.distance_mm is not None:
            return f"refused {self.reason} {round(self.distance_mm)}"
        return f"refused {self.reason}"


OK = MotionVerdict(True)
BLOCKED = MotionVerdict(True, "blocked")
"""The step was allowed and made, but the base did not move (odometry unchanged)."""


NOTHING_NEAR = np.zeros(LASER_SAMPLES)
"""The default ``near_mm``: one shared, read-only array rather than a new one per scan."""
NOTHING_NEAR.flags.writeable = False
SEEN_EVERYWHERE = np.ones(LASER_SAMPLES, dtype=bool)
"""The default ``seen``: a sensor that sees every bearing (shared, read-only)."""
SEEN_EVERYWHERE.flags.writeable = False


@dataclass(frozen=True, slots=True, eq=False)
class RangeScan:
    """One sensor's scan on the 181 Morduc bearings of the robot's laser frame, for the stop.

    ``ranges_mm[i]`` follows REP 117: a finite return, ``+inf`` nothing within range, ``NaN``
    unknown, ``-inf`` something nearer than ``near_mm[i]`` that could not be measured.
    ``seen[i]`` is False where bearing ``i`` is outside the sensor's view (it says nothing
    there). ``stamp`` is the ``time.monotonic()`` of the measurement.
    """

    sensor: str
    ranges_mm: FloatArray
    stamp: float
    near_mm: FloatArray = field(default_factory=lambda: NOTHING_NEAR)
    seen: npt.NDArray[np.bool_] = field(default_factory=lambda: SEEN_EVERYWHERE)

    def __post_init__(self) -> None:
        for name in ("ranges_mm", "near_mm", "seen"):
            shape = np.shape(getattr(self, name))
            if shape != (LASER_SAMPLES,):
                raise ValueError(f"range scan {name} must have shape (181,), got {shape}")

    @classmethod
    def from_laser_data(cls, laser: LaserData, stamp: float, sensor: str) -> RangeScan:
        """A Morduc-form scan (LMS200, simulator): :data:`FREE_CODES` free, other codes unknown."""
        raw = laser.array(copy=False)
        ranges = raw.astype(np.float64)
        codes = ~laser.valid()
        if codes.any():  # most scans have none, and isin costs tens of us even then
            ranges[codes] = np.where(np.isin(raw[codes], list(FREE_CODES)), math.inf, math.nan)
        return cls(sensor, ranges, stamp)


@dataclass(frozen=True, slots=True)
class PosedScan:
    """A scan and the odometry pose at which it was measured."""

    scan: RangeScan
    pose: DriveState


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """The stop's settings: how far from the hull, how wide the path, how old a scan."""

    stop_mm: float
    margin_mm: float
    max_age_ms: float
    width_mm: float | None = None
    """The path's width less the margins; ``None``: the base's own (twice its radius)."""
    latency_ms: float = 0.0
    """How long before its stamp a scan may have been measured: the robot checks it from
    every pose of that window (one :class:`PosedScan` each)."""

    @classmethod
    def from_settings(cls, settings: ServerSettings) -> SafetyLimits:
        """``--safety-stop-mm``, ``--path-margin-mm``, ``--laser-max-age-ms``, width."""
        return cls(
            stop_mm=settings.safety_stop_mm,
            margin_mm=settings.path_margin_mm,
            max_age_ms=settings.laser_max_age_ms,
            width_mm=settings.robot_width_mm,
            latency_ms=settings.laser_latency_ms,
        )

    def half_width_mm(self, base: BaseGeometry) -> float:
        """Half the path's width: half the robot's width plus one margin."""
        width = 2.0 * base.radius_mm if self.width_mm is None else self.width_mm
        return width / 2.0 + self.margin_mm


def laser_points(
    ranges_mm: FloatArray,
    taken: DriveState | None = None,
    now: DriveState | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The returns as (ahead, left) mm in the robot's frame, moved from ``taken`` to ``now``.

    A scan taken at the odometry pose ``taken`` is carried by the odometry into the frame of
    the pose ``now``, so a move can be checked against the scan before a newer one exists.

    Parameters
    ----------
    ranges_mm : (181,) float array, index = bearing; non-finite where there is no return.

    Returns
    -------
    ahead, left : (181,) float arrays (NaN where there is no return).
    """
    returns = np.where(np.isfinite(ranges_mm), ranges_mm, np.nan)
    ahead = returns * BEARING_AHEAD
    left = returns * BEARING_LEFT
    if taken is None or now is None:
        return ahead, left
    return _carry(ahead, left, taken, now)


def path_clearance(
    ahead: FloatArray, left: FloatArray, base: BaseGeometry, half_width_mm: float
) -> FloatArray:
    """Each point's distance from the hull swept over one forward step; NaN outside the path.

    The path is ahead of the centre (``ahead > 0``) and within ``half_width_mm`` of the
    centre line; the swept hull is every disc of the base's radius centred on the segment
    from the centre now to the centre one step ahead. Negative inside the swept hull.
    """
    along = np.clip(ahead, 0.0, base.step_mm)
    clearance = np.hypot(ahead - along, left) - base.radius_mm
    with np.errstate(invalid="ignore"):
        inside = (ahead > 0) & (np.abs(left) <= half_width_mm)
    return np.where(inside, clearance, np.nan)


def nearest_in_path(
    ahead: FloatArray,
    left: FloatArray,
    base: BaseGeometry,
    half_width_mm: float,
    stop_mm: float,
) -> float | None:
    """The distance from the hull now of the nearest point that the step would bring nearer
    than ``stop_mm`` to the hull, ``None`` when there is none."""
    clearance = path_clearance(ahead, left, base, half_width_mm)
    with np.errstate(invalid="ignore"):
        hit = clearance < stop_mm
    if not np.any(hit):
        return None
    return max(0.0, float(np.min(np.hypot(ahead[hit], left[hit]))) - base.radius_mm)


def _unknown_reach(posed: PosedScan, others: Sequence[PosedScan]) -> tuple[FloatArray, FloatArray]:
    """How far out each bearing is unknown (NaN codes) and too near (-inf), 0 where known.

    An unknown bearing another sensor measured (a return or nothing there) is known: the
    nearer valid return of the two is what counts, as in ``--laser fused``.
    """
    ranges = posed.scan.ranges_mm
    vouched = np.zeros(LASER_SAMPLES, bool)
    for other in others:
        vouched |= other.scan.seen & ~np.isnan(other.scan.ranges_mm)
    seen = posed.scan.seen
    unknown = np.where(seen & np.isnan(ranges) & ~vouched, float(BEYOND_MAX), 0.0)
    too_near = np.where(seen & np.isneginf(ranges), posed.scan.near_mm, 0.0)
    return unknown, too_near


def _ray_in_path(
    reach_mm: FloatArray,
    taken: DriveState,
    now: DriveState,
    *,
    base: BaseGeometry,
    half_width_mm: float,
    stop_mm: float,
) -> bool:
    """Whether any bearing's ray, out to ``reach_mm`` of it, crosses the checked region."""
    bearings = np.flatnonzero(reach_mm > 0)
    if bearings.size == 0:
        return False
    # beyond this no point of a ray can be within stop_mm of the swept hull
    travel = math.hypot(now.x_mm - taken.x_mm, now.y_mm - taken.y_mm)
    limit = travel + math.hypot(base.step_mm + base.radius_mm + stop_mm, half_width_mm)
    radii = np.arange(0.0, limit + RAY_STEP_MM, RAY_STEP_MM)
    along = np.minimum(radii[None, :], reach_mm[bearings, None])  # (rays, points)
    ahead, left = _carry(
        along * BEARING_AHEAD[bearings, None], along * BEARING_LEFT[bearings, None], taken, now
    )
    clearance = path_clearance(ahead, left, base, half_width_mm)
    with np.errstate(invalid="ignore"):
        outside_hull = np.hypot(ahead, left) > base.radius_mm
        return bool(np.any((clearance < stop_mm) & outside_hull))


def _carry(
    ahead: FloatArray, left: FloatArray, taken: DriveState, now: DriveState
) -> tuple[FloatArray, FloatArray]:
    t0, t1 = math.radians(taken.theta_deg), math.radians(now.theta_deg)
    world_x = taken.x_mm + ahead * math.cos(t0) - left * math.sin(t0)
    world_y = taken.y_mm + ahead * math.sin(t0) + left * math.cos(t0)
    dx, dy = world_x - now.x_mm, world_y - now.y_mm
    return dx * math.cos(t1) + dy * math.sin(t1), -dx * math.sin(t1) + dy * math.cos(t1)


def check_step(
    move: Move,
    scans: Sequence[PosedScan],
    now: DriveState,
    base: BaseGeometry,
    limits: SafetyLimits,
    *,
    sensors: int = 1,
    ages_ms: Sequence[float] = (),
) -> MotionVerdict:
    """Whether ``move`` may be made from where the robot is (``now``).

    Parameters
    ----------
    scans
        The latest scan of each range sensor with the pose at which it was measured (a
        scan may come several times, from each pose it may have been measured at: every
        one must allow the step).
    now
        The drive's state now: odometry pose and bumpers.
    base, limits
        The base's geometry; the stop's settings.
    sensors
        How many range sensors the robot has: fewer scans means a sensor is missing.
    ages_ms
        Each scan's age now (same order as ``scans``).
    """
    if move is Move.BACKWARD:
        if now.collisions & base.bumpers_toward(180.0, BUMPER_REACH_DEG):
            return MotionVerdict(False, "bumper")
        return OK
    if move is not Move.FORWARD:
        return OK
    if now.collisions & base.bumpers_toward(0.0, BUMPER_REACH_DEG):
        return MotionVerdict(False, "bumper")
    if len({id(posed.scan) for posed in scans}) < sensors or not scans:
        return MotionVerdict(False, "laser missing")
    if any(age > limits.max_age_ms for age in ages_ms):
        return MotionVerdict(False, "laser stale")
    half = limits.half_width_mm(base)
    nearest: float | None = None
    for posed in scans:
        ahead, left = laser_points(posed.scan.ranges_mm, posed.pose, now)
        found = nearest_in_path(ahead, left, base, half, limits.stop_mm)
        if found is not None:
            nearest = found if nearest is None else min(nearest, found)
    if nearest is not None:
        return MotionVerdict(False, "obstacle", nearest)
    for posed in scans:
        unknown, too_near = _unknown_reach(posed, [s for s in scans if s is not posed])
        for reach, reason in ((too_near, "laser too near"), (unknown, "laser unknown")):
            if _ray_in_path(
                reach, posed.pose, now, base=base, half_width_mm=half, stop_mm=limits.stop_mm
            ):
                return MotionVerdict(False, reason)
    return OK


class MotionGate:
    """The safety stop with the server's settings bound: see :func:`check_step`."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.limits = SafetyLimits.from_settings(settings)

    def check(
        self,
        move: Move,
        scans: Sequence[PosedScan],
        now: DriveState,
        base: BaseGeometry,
        *,
        sensors: int = 1,
        ages_ms: Sequence[float] = (),
    ) -> MotionVerdict:
        """:func:`check_step` under this server's limits."""
        return check_step(move, scans, now, base, self.limits, sensors=sensors, ages_ms=ages_ms)
