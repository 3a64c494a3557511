"""The simulator behind the three source interfaces: camera, laser and drive share one robot.

``open_sim`` builds a :class:`SimRig`: one :class:`SimRobot` and the three sources. The
camera paces ``read`` to its frame rate (so the server's frame loop runs at the camera's
rate, as with a real camera); ``capture`` takes a frame at once. The world stands still and the
simulated camera draws no image noise, so one pose always renders the same pixels: the
camera renders only when the robot's pose changed (or, where ``refresh_s`` is set, once the
last render is that old); otherwise the last image is given again, stamped now.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol.camera import EyeIntrinsics, StereoHeadModel
from protocol.closing import Closing
from protocol.drive import DriveModel
from protocol.resources import Move
from server.errors import DeviceError
from server.sim.laser import LaserSpec
from server.sim.render import CameraSpec
from server.sim.robot import RobotSpec, SimRobot
from server.sim.scene import DEFAULT_SCENE, Pose, Scene, load_scene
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
DEFAULT_REFRESH_S = math.inf
"""A standing robot's view is never rendered again: it would be the same pixels, and each
render of the lab is tens of milliseconds of numpy beside the server's event loop."""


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
    refresh_s
        An unchanged pose gives the last image again for at most this long (by default for
        ever); 0 renders every frame.
    """

    name = "sim"

    def __init__(
        self, robot: SimRobot, fps: float | None = DEFAULT_FPS, refresh_s: float = DEFAULT_REFRESH_S
    ) -> None:
        if fps is not None and fps < 0:
            raise ValueError(f"fps must not be negative, got {fps}")
        if refresh_s < 0:
            raise ValueError(f"refresh_s must not be negative, got {refresh_s}")
        self.robot = robot
        self.period_s = 1.0 / fps if fps else 0.0
        self.refresh_s = refresh_s
        self._next = time.monotonic()
        self._pace_lock = threading.Lock()
        self._render_lock = threading.Lock()
        self._last: tuple[Pose, float, npt.NDArray[np.uint8]] | None = None
        """The last render: pose, when, image (read-only, shared by the frames)."""
        self.renders = 0
        self.reuses = 0

    @property
    def model(self) -> CameraModel:
        """Intrinsics of one eye and the baseline."""
        return self.robot.camera_model

    def head_model(self) -> StereoHeadModel:
        """The simulated head as ``/camera.json`` publishes it: its eyes, and where the
        simulator mounted it (ahead of the laser, above the floor, the laser's plane)."""
        robot = self.robot
        model = robot.camera_model
        eye = EyeIntrinsics(
            width=model.width,
            height=model.height,
            fx=model.fx,
            fy=model.fy,
            cx=model.cx,
            cy=model.cy,
        )
        return StereoHeadModel(
            left=eye,
            right=eye,
            baseline_mm=model.baseline_mm,
            head_forward_mm=robot.renderer.spec.forward_mm - robot.scanner.spec.forward_mm,
            head_height_mm=robot.camera_height_mm,
            laser_height_mm=robot.laser_height_mm,
        )

    def capture(self) -> StereoFrame:
        """The frame now, without pacing: rendered anew only if the pose changed (or the
        last render is ``refresh_s`` old), else the last image again."""
        self._check_open("camera")
        stamp = time.monotonic()  # before the pose is read: a step after it is not in view
        pose = self.robot.true_pose
        with self._render_lock:
            last = self._last
            if last is not None and last[0] == pose and stamp - last[1] < self.refresh_s:
                self.reuses += 1
                return StereoFrame(image=last[2], stamp=stamp)
            image = self.robot.renderer.render(pose)
            image.flags.writeable = False
            self._last = (pose, stamp, image)
            self.renders += 1
        return StereoFrame(image=image, stamp=stamp)

    def stats(self) -> dict[str, Any]:
        """Renders and reused images so far."""
        return {"renders": self.renders, "reuses": self.reuses}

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
    """The simulated LMS200: every read is a fresh noisy scan.

    With ``pose_seed`` the noise is drawn from that seed and the pose alone, so the same
    pose always gives the same scan however many scans were taken before (``--clock
    steps``: a recording then repeats byte for byte).
    """

    name = "sim"

    def __init__(self, robot: SimRobot, pose_seed: int | None = None) -> None:
        self.robot = robot
        self.pose_seed = pose_seed

    def read(self) -> LaserReading:
        """A scan from the robot's pose now."""
        self._check_open("laser")
        stamp = time.monotonic()
        if self.pose_seed is None:
            return LaserReading(laser=self.robot.laser_scan(), stamp=stamp)
        pose = self.robot.true_pose
        key = f"{self.pose_seed}/{pose.x_mm!r}/{pose.y_mm!r}/{pose.theta_deg!r}".encode()
        noise = np.random.default_rng(int.from_bytes(hashlib.blake2b(key, digest_size=8).digest()))
        scanner = self.robot.scanner
        return LaserReading(laser=scanner.encode(scanner.true_ranges_mm(pose), noise), stamp=stamp)


class SimDrive(_Closable, DriveSource):
    """The simulated base: one step per call."""

    name = "sim"

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot
        self.steps = 0
        """Steps made so far (a :class:`server.clock.StepClock` counts time by them)."""

    def step(self, move: Move) -> DriveState:
        """Make one step and return the state after it."""
        self._check_open("drive")
        state = self.robot.step(move)
        self.steps += 1
        return state

    def state(self) -> DriveState:
        """The odometry pose and the bumpers pressed now."""
        self._check_open("drive")
        return self.robot.state()

    @property
    def geometry(self) -> BaseGeometry:
        """The simulated base's radius, step and 16 bumpers."""
        return self.robot.spec.geometry

    def drive_model(self) -> DriveModel:
        """The simulated base's wheels, encoders and slip."""
        spec = self.robot.spec
        return DriveModel(
            radius_mm=spec.radius_mm,
            wheelbase_mm=spec.wheelbase_mm,
            mm_per_pulse=spec.mm_per_pulse,
            slip_sigma=spec.slip_sigma,
            step_mm=spec.step_mm,
            step_deg=spec.step_deg,
        )


@dataclass(slots=True)
class SimRig(Closing):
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
    noise_per_pose: bool = False,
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
    noise_per_pose
        The laser's noise follows the pose alone (see :class:`SimLaser`).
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
    laser_source = SimLaser(sim, pose_seed=seed if noise_per_pose else None)
    return SimRig(robot=sim, camera=SimCamera(sim, fps), laser=laser_source, drive=SimDrive(sim))
