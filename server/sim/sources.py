"""The simulator behind the three source interfaces: camera, laser and drive share one robot.

``open_sim`` builds a :class:`SimRig`: one :class:`SimRobot` and the three sources. The
camera paces ``read`` to its frame rate (so the server's frame loop runs at the camera's
rate, as with a real camera); ``capture`` renders at once.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import Self

from protocol.resources import Move
from server.errors import DeviceError
from server.sim.laser import LaserSpec
from server.sim.render import CameraSpec
from server.sim.robot import RobotSpec, SimRobot
from server.sim.scene import DEFAULT_SCENE, Scene, load_scene
from server.sources.base import (
    BaseGeometry,
    CameraModel,
    CameraSource,
    DriveSource,
    DriveState,
    LaserReading,
    LaserSource,
    Source,
    StereoFrame,
)

DEFAULT_FPS = 30.0


class _Closable:
    _closed = False

    def close(self) -> None:
        """Stop serving; idempotent."""
        self._closed = True

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise DeviceError(f"simulated {what} is closed")


class SimCamera(_Closable, CameraSource):
    """The simulated stereo head.

    Parameters
    ----------
    robot
        The robot whose pose the camera sees from.
    fps
        ``read`` returns at most this many frames per second; ``None`` or 0 means unpaced.
    """

    name = "sim"

    def __init__(self, robot: SimRobot, fps: float | None = DEFAULT_FPS) -> None:
        if fps is not None and fps < 0:
            raise ValueError(f"fps must not be negative, got {fps}")
        self.robot = robot
        self.period_s = 1.0 / fps if fps else 0.0
        self._next = time.monotonic()
        self._pace_lock = threading.Lock()

    @property
    def model(self) -> CameraModel:
        """Intrinsics of one eye and the baseline."""
        return self.robot.camera_model

    def capture(self) -> StereoFrame:
        """Render the frame now, without pacing."""
        self._check_open("camera")
        stamp = time.monotonic()
        return StereoFrame(image=self.robot.render_stereo(), stamp=stamp)

    def read(self) -> StereoFrame:
        """Wait for the next frame time, then capture."""
        self._check_open("camera")
        if self.period_s:
            with self._pace_lock:
                now = time.monotonic()
                wait = self._next - now
                self._next = max(self._next, now) + self.period_s
            if wait > 0:
                time.sleep(wait)
        return self.capture()


class SimLaser(_Closable, LaserSource):
    """The simulated LMS200: every read is a fresh noisy scan."""

    name = "sim"

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot

    def read(self) -> LaserReading:
        """A scan from the robot's pose now."""
        self._check_open("laser")
        stamp = time.monotonic()
        return LaserReading(laser=self.robot.laser_scan(), stamp=stamp)


class SimDrive(_Closable, DriveSource):
    """The simulated base: one step per call."""

    name = "sim"

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot

    def step(self, move: Move) -> DriveState:
        """Make one step and return the state after it."""
        self._check_open("drive")
        return self.robot.step(move)

    def state(self) -> DriveState:
        """The odometry pose and the bumpers pressed now."""
        self._check_open("drive")
        return self.robot.state()

    @property
    def geometry(self) -> BaseGeometry:
        """The simulated base's radius, step and 16 bumpers."""
        return self.robot.spec.geometry


@dataclass(slots=True)
class SimRig:
    """One simulated robot and its three sources; closing the rig closes them all."""

    robot: SimRobot
    camera: SimCamera
    laser: SimLaser
    drive: SimDrive

    @property
    def sources(self) -> tuple[Source, Source, Source]:
        """The camera, laser and drive."""
        return (self.camera, self.laser, self.drive)

    def close(self) -> None:
        """Close every source; idempotent."""
        for source in self.sources:
            source.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open_sim(
    scene: Scene | str | Path = DEFAULT_SCENE,
    seed: int = 0,
    *,
    fps: float | None = DEFAULT_FPS,
    robot: RobotSpec | None = None,
    camera: CameraSpec | None = None,
    laser: LaserSpec | None = None,
    width: int | None = None,
    height: int | None = None,
    baseline_mm: float | None = None,
    step_mm: float | None = None,
    step_deg: float | None = None,
) -> SimRig:
    """A simulated robot in ``scene`` (a built-in name, a ``.toml`` path or a Scene).

    Parameters
    ----------
    scene
        The world, ``lab`` by default.
    seed
        Seeds the laser noise and wheel slip.
    fps
        The camera's frame rate for ``read``; ``None`` for unpaced.
    robot, camera, laser
        Base, stereo head and scanner parameters.
    width, height, baseline_mm
        Override the camera spec's image size per eye and baseline.
    step_mm, step_deg
        Override the robot spec's step sizes.
    """
    world = scene if isinstance(scene, Scene) else load_scene(scene)
    camera = camera or CameraSpec()
    camera = replace(
        camera,
        width=camera.width if width is None else width,
        height=camera.height if height is None else height,
        baseline_mm=camera.baseline_mm if baseline_mm is None else baseline_mm,
    )
    robot = robot or RobotSpec()
    robot = replace(
        robot,
        step_mm=robot.step_mm if step_mm is None else step_mm,
        step_deg=robot.step_deg if step_deg is None else step_deg,
    )
    sim = SimRobot(world, seed=seed, spec=robot, camera=camera, laser=laser)
    return SimRig(robot=sim, camera=SimCamera(sim, fps), laser=SimLaser(sim), drive=SimDrive(sim))
