"""The simulated 3MORDUC: a round differential-drive base, its encoders, bumpers and sensors.

Assumed dimensions (the thesis gives only the encoder resolution and the bumper count):

- footprint: a disc of radius 250 mm, centred between the wheels;
- wheel radius 75 mm, wheelbase (distance between the wheels' contact points) 400 mm;
- incremental encoders of 500 pulses per wheel turn (thesis 1.1), so one pulse is
  2*pi*75/500 = 0.942 mm of wheel travel;
- 16 bumper switches evenly round the perimeter, switch i centred i*22.5 degrees
  counter-clockwise from straight ahead (bit 0 ahead, bit 4 left, bit 8 behind, bit 12
  right); each covers a 22.5 degree arc, and the belt gives 10 mm, so a flat wall met head on
  presses the switch facing it and, geometry permitting, its neighbours;
- the laser mirror at the centre, 300 mm up; the stereo head 100 mm ahead of the centre,
  1000 mm up (a scene's rig section may move both heights).

The true pose (world frame, mm and degrees) is what the sensors see. The reported pose is
odometry: integrated from the encoder pulses of each step, in the frame of the pose where
the robot was placed (0, 0, 0 there). With ``slip_sigma`` > 0 each wheel turns by a seeded
random fraction more or less than the ground it covers, so odometry drifts from the truth.

A move is one step: ``fow``/``bak`` drive ``step_mm`` along the heading, ``lft``/``rgh``
turn ``step_deg`` in place. A drive that would hit an obstacle stops where the disc touches
it (every wall and box stops the base, whatever its height); turning in place is always
free for a round base.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from protocol.headers import LaserData, normalise_degrees
from protocol.resources import Move
from server.sim.geometry import Array, WorldGeometry, disc_sweep, point_segment_distance
from server.sim.laser import LaserScanner, LaserSpec
from server.sim.render import CameraSpec, StereoRenderer
from server.sim.scene import DEFAULT_SCENE, Pose, Scene, load_scene
from server.sources.base import BaseGeometry, CameraModel, DriveState

logger = logging.getLogger(__name__)

BUMPER_COUNT = 16
BUMPER_SAMPLES = 8
"""Points per bumper arc at which contact is tested."""
CONTACT_TOLERANCE_MM = 0.5
"""An obstacle this close to the rim counts as touching."""


class PlacementError(ValueError):
    """A pose where the robot's footprint would overlap an obstacle."""


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """The base's dimensions, encoders, bumpers and step sizes (see the module docstring)."""

    radius_mm: float = 250.0
    wheel_radius_mm: float = 75.0
    wheelbase_mm: float = 400.0
    pulses_per_turn: int = 500
    bumper_travel_mm: float = 10.0
    step_mm: float = 100.0
    step_deg: float = 10.0
    slip_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ("radius_mm", "wheel_radius_mm", "wheelbase_mm", "bumper_travel_mm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.pulses_per_turn < 1:
            raise ValueError(f"pulses_per_turn must be positive, got {self.pulses_per_turn}")
        if self.step_mm <= 0 or self.step_deg <= 0:
            raise ValueError(f"steps must be positive, got {self.step_mm} mm, {self.step_deg} deg")
        if self.slip_sigma < 0:
            raise ValueError(f"slip_sigma must not be negative, got {self.slip_sigma}")

    @property
    def geometry(self) -> BaseGeometry:
        """The hull radius, step and bumper positions, as the safety stop reads them."""
        width = 360.0 / BUMPER_COUNT
        return BaseGeometry(
            radius_mm=self.radius_mm,
            step_mm=self.step_mm,
            bumper_angles_deg=tuple(i * width for i in range(BUMPER_COUNT)),
        )

    @property
    def mm_per_pulse(self) -> float:
        """Wheel travel of one encoder pulse."""
        return 2 * math.pi * self.wheel_radius_mm / self.pulses_per_turn


@dataclass(frozen=True, slots=True)
class Encoders:
    """Pulse counts of the left and right wheels since the robot was placed."""

    left: int
    right: int


def _bumper_angles() -> Array:
    width = 2 * math.pi / BUMPER_COUNT
    offsets = (np.arange(BUMPER_SAMPLES) + 0.5) / BUMPER_SAMPLES - 0.5
    centres = np.arange(BUMPER_COUNT) * width
    angles: Array = (centres[:, None] + offsets[None, :] * width).ravel()
    return angles


class SimRobot:
    """The simulated robot, its world and its sensors; thread-safe.

    Parameters
    ----------
    scene
        A :class:`Scene` or a name or path for :func:`load_scene`.
    seed
        Seeds the laser noise and the wheel slip.
    spec, camera, laser
        Base, stereo head and scanner parameters.

    Notes
    -----
    One lock guards the pose, the odometry and the random generator; rendering and laser
    casting work on a snapshot of the pose outside it, so a step never waits for a frame.
    """

    def __init__(
        self,
        scene: Scene | str | Path = DEFAULT_SCENE,
        *,
        seed: int = 0,
        spec: RobotSpec | None = None,
        camera: CameraSpec | None = None,
        laser: LaserSpec | None = None,
    ) -> None:
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.spec = spec = spec or RobotSpec()
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self._geometry = WorldGeometry.from_scene(self.scene)
        self._renderer = StereoRenderer(self.scene, camera)
        self._laser = LaserScanner(self.scene, laser)
        self._bumper_angles = _bumper_angles()
        self._pressed: tuple[Pose, int] | None = None
        """The last pose whose bumpers were found and their bitmask (a standing robot's)."""
        self._pose = self.scene.start
        self._origin = self.scene.start
        self._wheel_rad = np.zeros(2)
        self._ticks = np.zeros(2, np.int64)
        self._odometry = np.zeros(3)
        self._check_free(self._pose)
        logger.info(
            "simulated robot in scene %s at (%.0f, %.0f, %.1f deg)",
            self.scene.name,
            self._pose.x_mm,
            self._pose.y_mm,
            self._pose.theta_deg,
        )

    @classmethod
    def from_scene(cls, scene: Scene | str | Path = DEFAULT_SCENE, seed: int = 0) -> SimRobot:
        """A robot with default dimensions and sensors in ``scene`` (name, path or Scene)."""
        return cls(scene, seed=seed)

    # -- placement --------------------------------------------------------------------------

    def _clearance(self, pose: Pose) -> float:
        if len(self._geometry.seg_start) == 0:
            return math.inf
        centre = np.array([[pose.x_mm, pose.y_mm]])
        distance = point_segment_distance(centre, self._geometry.seg_start, self._geometry.seg_end)
        return float(distance.min()) - self.spec.radius_mm

    def _inside_box(self, pose: Pose) -> bool:
        g = self._geometry
        if len(g.box_centre) == 0:
            return False
        rel = np.array([pose.x_mm, pose.y_mm]) - g.box_centre
        lx = g.box_cos * rel[:, 0] + g.box_sin * rel[:, 1]
        ly = -g.box_sin * rel[:, 0] + g.box_cos * rel[:, 1]
        return bool(np.any((np.abs(lx) < g.box_half[:, 0]) & (np.abs(ly) < g.box_half[:, 1])))

    def _check_free(self, pose: Pose) -> None:
        if self._clearance(pose) < -CONTACT_TOLERANCE_MM or self._inside_box(pose):
            raise PlacementError(
                f"the robot (radius {self.spec.radius_mm:g} mm) at ({pose.x_mm:g}, "
                f"{pose.y_mm:g}) would overlap an obstacle of scene {self.scene.name}"
            )

    def set_pose(self, pose: Pose) -> None:
        """Place the robot at world pose ``pose``; odometry and encoders restart at zero there.

        Raises
        ------
        PlacementError
            Where the footprint would overlap an obstacle.
        """
        self._check_free(pose)
        with self._lock:
            self._pose = pose
            self._origin = pose
            self._wheel_rad[:] = 0.0
            self._ticks[:] = 0
            self._odometry[:] = 0.0

    def move_to(self, pose: Pose) -> None:
        """Teleport to world pose ``pose`` keeping the odometry frame: the reported pose jumps
        exactly as the true one does (no encoder error).

        Raises
        ------
        PlacementError
            Where the footprint would overlap an obstacle.
        """
        self._check_free(pose)
        with self._lock:
            self._pose = pose
            self._odometry[:] = _relative(self._origin, pose)

    @property
    def true_pose(self) -> Pose:
        """Truth: the pose in the world frame."""
        with self._lock:
            return self._pose

    @property
    def encoders(self) -> Encoders:
        """The wheels' pulse counts since the robot was placed."""
        with self._lock:
            return Encoders(int(self._ticks[0]), int(self._ticks[1]))

    # -- driving ----------------------------------------------------------------------------

    def step(self, move: Move) -> DriveState:
        """Make one step and return the odometry and bumpers after it."""
        with self._lock:
            pose = self._pose
            if move in (Move.FORWARD, Move.BACKWARD):
                sign = 1.0 if move is Move.FORWARD else -1.0
                wanted = sign * self.spec.step_mm
                theta = pose.theta_rad
                motion = wanted * np.array([math.cos(theta), math.sin(theta)])
                free = disc_sweep(
                    np.array([pose.x_mm, pose.y_mm]),
                    motion,
                    self.spec.radius_mm,
                    self._geometry.seg_start,
                    self._geometry.seg_end,
                )
                travel = wanted * free
                self._pose = Pose(
                    x_mm=pose.x_mm + float(motion[0]) * free,
                    y_mm=pose.y_mm + float(motion[1]) * free,
                    theta_deg=pose.theta_deg,
                )
                self._turn_wheels(travel, travel)
                if free < 1.0:
                    logger.info("bumped after %.1f of %.0f mm", travel, wanted)
            else:
                sign = 1.0 if move is Move.LEFT else -1.0
                turn = sign * self.spec.step_deg
                arc = math.radians(turn) * self.spec.wheelbase_mm / 2
                self._pose = Pose(x_mm=pose.x_mm, y_mm=pose.y_mm, theta_deg=pose.theta_deg + turn)
                self._turn_wheels(-arc, arc)
            return self._state()

    def _turn_wheels(self, left_mm: float, right_mm: float) -> None:
        """Turn the wheels for the given ground travel, count pulses, integrate odometry."""
        travel = np.array([left_mm, right_mm])
        if self.spec.slip_sigma > 0:
            travel = travel * (1.0 + self._rng.normal(0.0, self.spec.slip_sigma, 2))
        self._wheel_rad += travel / self.spec.wheel_radius_mm
        pulses_per_rad = self.spec.pulses_per_turn / (2 * math.pi)
        ticks = np.rint(self._wheel_rad * pulses_per_rad).astype(np.int64)
        delta = (ticks - self._ticks) * self.spec.mm_per_pulse
        self._ticks = ticks
        distance = (delta[0] + delta[1]) / 2
        dtheta = (delta[1] - delta[0]) / self.spec.wheelbase_mm
        heading = self._odometry[2] + dtheta / 2
        self._odometry += (distance * math.cos(heading), distance * math.sin(heading), dtheta)

    def bumpers(self, pose: Pose | None = None) -> int:
        """The bitmask of the bumper switches an obstacle presses at ``pose`` (default: now)."""
        pose = self.true_pose if pose is None else pose
        last = self._pressed
        if last is not None and last[0] == pose:
            return last[1]
        mask = self._bumper_mask(pose)
        self._pressed = (pose, mask)
        return mask

    def _bumper_mask(self, pose: Pose) -> int:
        g = self._geometry
        if len(g.seg_start) == 0:
            return 0
        centre = np.array([[pose.x_mm, pose.y_mm]])
        near = point_segment_distance(centre, g.seg_start, g.seg_end)[0]
        touching = near <= self.spec.radius_mm + CONTACT_TOLERANCE_MM
        if not np.any(touching):
            return 0
        angles = pose.theta_rad + self._bumper_angles
        rim = centre + self.spec.radius_mm * np.stack((np.cos(angles), np.sin(angles)), axis=-1)
        gap = point_segment_distance(rim, g.seg_start[touching], g.seg_end[touching])
        pressed = (gap.min(axis=1) <= self.spec.bumper_travel_mm).reshape(
            BUMPER_COUNT, BUMPER_SAMPLES
        )
        bits = np.flatnonzero(pressed.any(axis=1))
        return int(sum(1 << int(b) for b in bits))

    def _state(self) -> DriveState:
        x, y, theta = self._odometry
        return DriveState(
            x_mm=float(x),
            y_mm=float(y),
            theta_deg=normalise_degrees(math.degrees(theta)),
            collisions=self.bumpers(self._pose),
        )

    def state(self) -> DriveState:
        """The odometry pose (mm, degrees in (-180, 180]) and the bumpers pressed now."""
        with self._lock:
            return self._state()

    # -- sensors ----------------------------------------------------------------------------

    @property
    def camera_model(self) -> CameraModel:
        """Intrinsics of one eye and the baseline."""
        return self._renderer.model

    @property
    def camera_height_mm(self) -> float:
        """The stereo head's optical centre above the floor."""
        return self._renderer.height_mm

    @property
    def laser_height_mm(self) -> float:
        """The laser plane above the floor."""
        return self._laser.height_mm

    @property
    def renderer(self) -> StereoRenderer:
        """The stereo renderer (for tools that render from arbitrary poses)."""
        return self._renderer

    @property
    def scanner(self) -> LaserScanner:
        """The laser ray caster (for tools that scan from arbitrary poses)."""
        return self._laser

    def render_stereo(self) -> npt.NDArray[np.uint8]:
        """The stereo frame now: (H, 2W, 3) BGR ``uint8``, left eye first."""
        return self._renderer.render(self.true_pose)

    def depth_left_mm(self) -> npt.NDArray[np.float32]:
        """Truth: the left eye's depth image now, (H, W) mm along the optical axis."""
        return self._renderer.depth_left(self.true_pose)

    def true_ranges_mm(self) -> Array:
        """Truth: the exact range of each of the 181 beams now, ``inf`` where none hits."""
        return self._laser.true_ranges_mm(self.true_pose)

    def laser_scan(self) -> LaserData:
        """One noisy LMS200 scan now."""
        ranges = self.true_ranges_mm()
        with self._lock:  # the robot's one generator: no new one seeded per scan
            return self._laser.encode(ranges, self._rng)


def _relative(origin: Pose, pose: Pose) -> tuple[float, float, float]:
    """``pose`` in the frame of ``origin``: (x mm, y mm, theta rad)."""
    theta = origin.theta_rad
    dx, dy = pose.x_mm - origin.x_mm, pose.y_mm - origin.y_mm
    c, s = math.cos(theta), math.sin(theta)
    return (c * dx + s * dy, -s * dx + c * dy, math.radians(pose.theta_deg - origin.theta_deg))
