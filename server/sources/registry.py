"""Open the robot's sources from URL-like strings (``sim``, ``v4l2:0,1``, ``lms200:URL``...).

- camera: ``sim``, ``v4l2:N``, ``v4l2:N,M``, ``file:PATH``
- laser: ``sim``, ``lms200:<pyserial URL>``, ``stereo``, ``both[:PRIMARY]``, ``fused[:PRIMARY]``
- drive: ``sim``

The simulator is one world behind every ``sim`` source, so the camera, the laser and the
drive all see the same robot. Adding a backend is one branch here and one subclass of
:mod:`server.sources.base`.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from server.clock import StepClock
from server.config import ServerSettings
from server.errors import SourceSpecError
from server.robot import LaserRig, Robot
from server.sources.base import CameraModel, CameraSource, DriveSource, LaserSource
from server.sources.camera import FileCamera, V4L2Camera

CAMERA_FORMS = "sim, v4l2:N, v4l2:N,M or file:PATH"
LASER_FORMS = "sim, lms200:<pyserial URL>, stereo, both[:PRIMARY] or fused[:PRIMARY]"
DRIVE_FORMS = "sim"


@dataclass
class Sources:
    """The opened sources of one server."""

    camera: CameraSource
    drive: DriveSource
    laser: LaserRig
    sim: Any = None
    """The simulator rig where any source is simulated."""


def _sim(settings: ServerSettings, holder: dict[str, Any]) -> Any:
    if "sim" not in holder:
        from server.head import sim_mounting
        from server.sim.sources import open_sim

        holder["sim"] = open_sim(
            scene=settings.scene,
            seed=settings.seed,
            fps=settings.fps,
            width=settings.width,
            height=settings.height,
            baseline_mm=settings.baseline_mm,
            step_mm=settings.step_mm,
            step_deg=settings.step_deg,
            **sim_mounting(settings),
            noise_per_pose=settings.clock == "steps",
        )
    return holder["sim"]


def open_camera(spec: str, settings: ServerSettings, holder: dict[str, Any]) -> CameraSource:
    """The camera named by ``spec``."""
    scheme, _, rest = spec.partition(":")
    if spec == "sim":
        camera: CameraSource = _sim(settings, holder).camera
        return camera
    if scheme == "v4l2" and rest:
        try:
            devices = [int(p) for p in rest.split(",")]
        except ValueError:
            raise SourceSpecError(f"camera {spec!r}: device numbers must be integers") from None
        return V4L2Camera(devices, fps=settings.fps)
    if scheme == "file" and rest:
        return FileCamera(rest, fps=settings.fps)
    raise SourceSpecError(f"unknown camera {spec!r}; use {CAMERA_FORMS}")


def open_primary_laser(
    spec: str, settings: ServerSettings, holder: dict[str, Any]
) -> LaserSource:
    """A laser that measures by itself: the simulator's LMS200 or a real one."""
    if spec == "sim":
        laser: LaserSource = _sim(settings, holder).laser
        return laser
    if spec.startswith("lms200:") and len(spec) > len("lms200:"):
        from server.lms200.source import LMS200Laser

        source: LaserSource = LMS200Laser.from_spec(spec, max_age_ms=settings.laser_max_age_ms)
        return source
    raise SourceSpecError(f"unknown laser {spec!r}; use {LASER_FORMS}")


def open_drive(spec: str, settings: ServerSettings, holder: dict[str, Any]) -> DriveSource:
    """The drive named by ``spec``."""
    if spec == "sim":
        drive: DriveSource = _sim(settings, holder).drive
        return drive
    raise SourceSpecError(f"unknown drive {spec!r}; use {DRIVE_FORMS}")


def _stereo_offset(settings: ServerSettings, holder: dict[str, Any]) -> tuple[float, float]:
    """Where the left eye sits from the laser (ahead, left), mm: the scan is moved there."""
    if settings.stereo_offset_mm is not None:
        ahead, left = (float(p) for p in settings.stereo_offset_mm.split(","))
        return ahead, left
    if "sim" in holder and settings.camera == "sim":
        robot = holder["sim"].robot
        camera, laser = robot.renderer.spec, robot.scanner.spec
        return camera.forward_mm - laser.forward_mm, camera.baseline_mm / 2.0
    return 0.0, 0.0


def open_stereo(settings: ServerSettings, camera: CameraSource, holder: dict[str, Any]) -> Any:
    """The stereo-derived scan for ``camera``: its own model, or ``--calib``."""
    from server.stereo.scan import ScanConfig
    from server.stereo.source import StereoLaser

    config = ScanConfig(
        scan_row=settings.scan_row,
        method=settings.scan_method,
        num_disparities=settings.stereo_disparities,
    )
    offset = _stereo_offset(settings, holder)
    model: CameraModel | None = camera.model
    if settings.calib is not None:
        return StereoLaser.from_calibration_file(settings.calib, config, offset)
    if model is None:
        raise SourceSpecError(
            f"the stereo scan needs the camera's calibration: {camera.name} has none, "
            "give --calib FILE"
        )
    return StereoLaser.from_camera_model(model, config, offset)


def open_laser(
    spec: str, settings: ServerSettings, camera: CameraSource, holder: dict[str, Any]
) -> LaserRig:
    """The laser rig named by ``spec``."""
    mode, _, primary_spec = spec.partition(":")
    if mode in ("both", "fused"):
        if primary_spec in ("stereo", "both", "fused"):
            raise SourceSpecError(
                f"laser {spec!r}: {mode} pairs the stereo scan with a measuring laser; "
                f"use {mode}, {mode}:sim or {mode}:lms200:<pyserial URL>"
            )
        primary = open_primary_laser(primary_spec or "sim", settings, holder)
        from server.stereo.source import fuse_nearest

        try:
            stereo = open_stereo(settings, camera, holder)
        except BaseException:
            primary.close()  # a real LMS200 holds a port and a reader thread
            raise
        return LaserRig("both" if mode == "both" else "fused", primary, stereo, fuse_nearest)
    if spec == "stereo":
        return LaserRig("stereo", None, open_stereo(settings, camera, holder))
    return LaserRig("primary", open_primary_laser(spec, settings, holder))


def open_sources(settings: ServerSettings) -> Sources:
    """Open every source of ``settings`` (blocking: call it from a worker thread).

    Raises :class:`SourceSpecError` for a spec naming no backend and
    :class:`DeviceError` for a device that cannot be opened; nothing stays open then.
    """
    simulated = (settings.camera, settings.laser, settings.drive) == ("sim", "sim", "sim")
    if settings.clock == "steps" and not simulated:
        raise SourceSpecError(
            "--clock steps needs the simulated camera, laser and drive (sim): a device's "
            "time cannot be stepped"
        )
    holder: dict[str, Any] = {}
    opened: list[Any] = []
    try:
        camera = open_camera(settings.camera, settings, holder)
        opened.append(camera)
        drive = open_drive(settings.drive, settings, holder)
        opened.append(drive)
        laser = open_laser(settings.laser, settings, camera, holder)
    except BaseException:
        for source in opened:
            source.close()
        if "sim" in holder:
            holder["sim"].close()
        raise
    return Sources(camera, drive, laser, holder.get("sim"))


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
