"""The simulated SICK LMS200: 181 one-degree beams in a horizontal plane, in millimetres.

Beam i points i degrees counter-clockwise from the robot's right (0 = right, 90 = ahead,
180 = left). Only faces taller than the mounting height are hit. A reading is the true
range plus seeded Gaussian noise, rounded to the resolution; a hit beyond 8.183 m reads
8183 (``BEYOND_MAX``) and a beam that hits nothing reads 8191 (``NO_RETURN``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.headers import AHEAD_BEARING, BEYOND_MAX, LASER_SAMPLES, NO_RETURN, LaserData
from server.sim.geometry import Array, WorldGeometry, ray_segment_hits, unit_directions
from server.sim.scene import Pose, Scene

DEFAULT_LASER_HEIGHT_MM = 300.0
BEARINGS_DEG = np.arange(LASER_SAMPLES, dtype=np.float64)
"""Bearing of each sample in the LMS200 convention (0 = right, 90 = ahead)."""


@dataclass(frozen=True, slots=True)
class LaserSpec:
    """Mounting and error model of the scanner.

    ``height_mm`` ``None`` means the scene's rig height, else 300 mm; ``forward_mm`` is how
    far ahead of the robot's centre the mirror sits.
    """

    height_mm: float | None = None
    forward_mm: float = 0.0
    sigma_mm: float = 10.0
    resolution_mm: float = 10.0
    max_range_mm: float = float(BEYOND_MAX)

    def __post_init__(self) -> None:
        if self.sigma_mm < 0:
            raise ValueError(f"sigma_mm must not be negative, got {self.sigma_mm}")
        if self.resolution_mm <= 0:
            raise ValueError(f"resolution_mm must be positive, got {self.resolution_mm}")


class LaserScanner:
    """Ray-casts the 181 beams of one scan against the scene's faces.

    Parameters
    ----------
    scene
        The world.
    spec
        Mounting and error model.
    laser_height_mm
        Overrides ``spec.height_mm`` and the scene's rig.
    """

    def __init__(
        self, scene: Scene, spec: LaserSpec | None = None, laser_height_mm: float | None = None
    ) -> None:
        spec = spec or LaserSpec()
        self.spec = spec
        self.height_mm = float(
            laser_height_mm
            or spec.height_mm
            or scene.rig.laser_height_mm
            or DEFAULT_LASER_HEIGHT_MM
        )
        geometry = WorldGeometry.from_scene(scene)
        tall = geometry.seg_height > self.height_mm
        self._seg_start = geometry.seg_start[tall]
        self._seg_end = geometry.seg_end[tall]
        self._offsets = np.radians(BEARINGS_DEG - AHEAD_BEARING)
        self._last: tuple[Pose, Array] | None = None
        """The last pose cast and its ranges: a standing robot's scans re-draw only noise."""

    def origin(self, pose: Pose) -> tuple[float, float]:
        """The mirror's world position in mm."""
        theta = pose.theta_rad
        return (
            pose.x_mm + self.spec.forward_mm * math.cos(theta),
            pose.y_mm + self.spec.forward_mm * math.sin(theta),
        )

    def true_ranges_mm(self, pose: Pose) -> Array:
        """Truth: the exact range of each beam in mm, shape (181,), ``inf`` where none hits.

        Read-only: the same pose as the last call gives the same array, not cast again.
        """
        last = self._last
        if last is not None and last[0] == pose:
            return last[1]
        if len(self._seg_start) == 0:
            ranges: Array = np.full(LASER_SAMPLES, np.inf)
        else:
            directions = unit_directions(pose.theta_rad + self._offsets)
            origin = np.asarray(self.origin(pose))
            t, _ = ray_segment_hits(origin, directions, self._seg_start, self._seg_end)
            ranges = t.min(axis=1)
        ranges.flags.writeable = False
        self._last = (pose, ranges)
        return ranges

    def scan(self, pose: Pose, rng: np.random.Generator) -> LaserData:
        """One noisy scan in the Morduc form, drawing the noise from ``rng``."""
        return self.encode(self.true_ranges_mm(pose), rng)

    def encode(self, ranges_mm: Array, rng: np.random.Generator) -> LaserData:
        """Noise, resolution and the LMS200's codes applied to true ranges (181,)."""
        noisy = ranges_mm + rng.normal(0.0, self.spec.sigma_mm, LASER_SAMPLES)
        step = self.spec.resolution_mm
        quantised = np.maximum(np.round(noisy / step) * step, 0.0)
        samples = np.where(quantised > self.spec.max_range_mm, BEYOND_MAX, quantised)
        return LaserData.from_array(np.where(np.isfinite(ranges_mm), samples, NO_RETURN))
