"""The composition root: the settings' sources opened and put together into one robot.

The sources open in an :class:`~contextlib.ExitStack` (a failure closes every one opened
before it), the backends' own errors become the server's tree (:mod:`server.errors`), and
the app receives one :class:`~server.robot.Robot`, whose ``close()`` closes what it owns.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from protocol.camera import StereoHeadModel
from server.clock import StepClock
from server.config import ServerSettings
from server.errors import SourceSetupError, SourceSpecError
from server.head import published_camera_model
from server.laser_rig import LaserRig
from server.robot import Robot
from server.sources import registry
from server.sources.base import CameraModel, CameraSource, DriveSource
from server.sources.registry import World


@dataclass
class Sources:
    """The opened sources of one server."""

    camera: CameraSource
    drive: DriveSource
    laser: LaserRig
    sim: Any = None
    """The simulator rig where any source is simulated."""


@contextlib.contextmanager
def backend_errors() -> Iterator[None]:
    """The backends' setting errors (a scene, a calibration, the scan's settings) raised
    inside as :class:`SourceSetupError`, with the same message."""
    from server.sim.scene import SceneError
    from server.stereo.calibration import CalibrationError
    from server.stereo.scan import StereoScanError

    try:
        yield
    except (SceneError, CalibrationError, StereoScanError) as err:
        raise SourceSetupError(str(err)) from err


def _stereo_offset(settings: ServerSettings, world: World) -> tuple[float, float]:
    """Where the left eye sits from the laser (ahead, left), mm: the scan is moved there."""
    if settings.stereo_offset_mm is not None:
        ahead, left = (float(p) for p in settings.stereo_offset_mm.split(","))
        return ahead, left
    if world.rig is not None and settings.camera == "sim":
        robot = world.rig.robot
        camera, laser = robot.renderer.spec, robot.scanner.spec
        return camera.forward_mm - laser.forward_mm, camera.baseline_mm / 2.0
    return 0.0, 0.0


def open_stereo(settings: ServerSettings, camera: CameraSource, world: World) -> Any:
    """The stereo-derived scan for ``camera``: its own model, or ``--calib``."""
    from server.stereo.scan import ScanConfig
    from server.stereo.source import StereoLaser

    config = ScanConfig(
        scan_row=settings.scan_row,
        method=settings.scan_method,
        num_disparities=settings.stereo_disparities,
    )
    offset = _stereo_offset(settings, world)
    model: CameraModel | None = camera.model
    if settings.calib is not None:
        return StereoLaser.from_calibration_file(settings.calib, config, offset)
    if model is None:
        raise SourceSpecError(
            f"the stereo scan needs the camera's calibration: {camera.name} has none, "
            "give --calib FILE"
        )
    return StereoLaser.from_camera_model(model, config, offset)


def open_laser(spec: str, settings: ServerSettings, camera: CameraSource, world: World) -> LaserRig:
    """The laser rig named by ``spec``; its sources are closed with ``world.stack``."""
    stack = world.stack
    mode, _, primary_spec = spec.partition(":")
    if mode in ("both", "fused"):
        if primary_spec in ("stereo", "both", "fused"):
            raise SourceSpecError(
                f"laser {spec!r}: {mode} pairs the stereo scan with a measuring laser; "
                f"use {mode}, {mode}:sim or {mode}:lms200:<pyserial URL>"
            )
        # a real LMS200 holds a port and a reader thread: closed if the stereo scan fails
        primary = stack.enter_context(
            registry.open_primary_laser(primary_spec or "sim", settings, world)
        )
        from server.stereo.source import fuse_nearest

        stereo = stack.enter_context(open_stereo(settings, camera, world))
        return LaserRig("both" if mode == "both" else "fused", primary, stereo, fuse_nearest)
    if spec == "stereo":
        return LaserRig("stereo", None, stack.enter_context(open_stereo(settings, camera, world)))
    return LaserRig(
        "primary", stack.enter_context(registry.open_primary_laser(spec, settings, world))
    )


def open_sources(settings: ServerSettings) -> Sources:
    """Open every source of ``settings`` (blocking: call it from a worker thread).

    Raises :class:`SourceSpecError` for a spec naming no backend, :class:`SourceSetupError`
    for a source's bad setting and :class:`DeviceError` for a device that cannot be opened;
    nothing stays open then.
    """
    simulated = (settings.camera, settings.laser, settings.drive) == ("sim", "sim", "sim")
    if settings.clock == "steps" and not simulated:
        raise SourceSpecError(
            "--clock steps needs the simulated camera, laser and drive (sim): a device's "
            "time cannot be stepped"
        )
    with backend_errors(), contextlib.ExitStack() as stack:
        world = World(stack)
        camera = stack.enter_context(registry.open_camera(settings.camera, settings, world))
        drive = stack.enter_context(registry.open_drive(settings.drive, settings, world))
        laser = open_laser(settings.laser, settings, camera, world)
        stack.pop_all()  # opened: the robot owns them now
    return Sources(camera, drive, laser, world.rig)


async def open_robot(settings: ServerSettings) -> Robot:
    """The robot of ``settings``, its sources opened off the event loop."""
    sources = await asyncio.to_thread(open_sources, settings)
    clock = None
    if settings.clock == "steps":
        drive = sources.sim.drive
        clock = StepClock(lambda: drive.steps, 1000.0 / settings.fps)
    return Robot(
        sources.camera,
        sources.drive,
        sources.laser,
        clock=clock,
        jpeg_quality=settings.jpeg_quality,
        laser_max_age_ms=settings.laser_max_age_ms,
    )


def camera_model(settings: ServerSettings, camera: CameraSource) -> StereoHeadModel | None:
    """The camera model the server publishes (blocking IO), its errors in the server's tree."""
    with backend_errors():
        return published_camera_model(settings, camera)
