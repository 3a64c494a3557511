"""The composition root: the settings' sources opened and put together into one robot.

First the three specs are read (:func:`plan`): each backend's options are put in force in
the settings (:mod:`server.sources.options`), and the laser's mode is told apart from its
measuring laser. A mode carries the stereo scan's options before the colon of its primary,
whose own query stays whole: ``fused?row=240:lms200:/dev/ttyUSB0?baud=38400``
(:func:`server.sources.spec.parse_pair`). Then the sources open in an
:class:`~contextlib.ExitStack` (a failure closes every one opened before it), the backends'
own errors become the server's tree (:mod:`server.errors`), and the app receives one
:class:`~server.robot.Robot`, whose ``close()`` closes what it owns.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from protocol.camera import StereoHeadModel
from server.clock import StepClock
from server.config import ServerSettings
from server.errors import SourceSetupError, SourceSpecError
from server.head import published_camera_model
from server.laser_rig import LaserMode, LaserRig, StereoRanging
from server.robot import Robot
from server.sources import registry
from server.sources.base import CameraModel, CameraSource, DriveSource
from server.sources.options import Given, settings_with
from server.sources.registry import LASER_FORMS, STEREO_OPTIONS, World, takes_argument
from server.sources.spec import SCHEME, SourceSpec, parse_pair, parse_spec

if TYPE_CHECKING:
    from server.sim.sources import SimRig

PAIRED: tuple[Literal["both", "fused"], ...] = ("both", "fused")
"""The laser modes pairing the stereo scan with a measuring laser (``sim`` when not named)."""


@dataclass(frozen=True, slots=True)
class LaserPlan:
    """The laser of the replies: its mode and the spec of its measuring laser, if any."""

    mode: LaserMode
    primary: SourceSpec | None


@dataclass(frozen=True, slots=True)
class Plan:
    """The three specs read, and the settings with their options in force."""

    settings: ServerSettings
    camera: SourceSpec
    laser: LaserPlan
    drive: SourceSpec

    @property
    def simulated(self) -> bool:
        """Whether the camera, the laser and the drive are all the simulator's."""
        primary = self.laser.primary
        schemes = (self.camera.scheme, primary.scheme if primary else "", self.drive.scheme)
        return self.laser.mode == "primary" and schemes == ("sim", "sim", "sim")


def laser_plan(text: str) -> tuple[LaserPlan, list[Given]]:
    """The laser spec ``text`` read: its plan, and the specs whose options it sets."""
    where = f"laser {text!r}"
    name = SCHEME.match(text)
    word = name.group() if name else ""
    for mode in PAIRED:
        if word == mode:
            outer, inner = parse_pair(text, "laser")
            inner_name = SCHEME.match(inner)
            if inner_name is not None and inner_name.group() in ("stereo", *PAIRED):
                raise SourceSpecError(
                    f"{where}: {mode} pairs the stereo scan with a measuring laser; "
                    f"use {mode}, {mode}:sim or {mode}:lms200:<pyserial URL>"
                )
            primary = registry.LASERS.parse(inner or "sim")
            stereo = Given(where, outer, STEREO_OPTIONS)
            return LaserPlan(mode, primary.spec), [primary, stereo]
    if word == "stereo":
        spec = parse_spec(text, "laser")
        takes_argument(where, spec, "none", LASER_FORMS)
        return LaserPlan("stereo", None), [Given(where, spec, STEREO_OPTIONS)]
    primary = registry.LASERS.parse(text)
    return LaserPlan("primary", primary.spec), [primary]


def plan(settings: ServerSettings) -> Plan:
    """The specs of ``settings`` read, their options in force (:class:`SourceSpecError` for
    a spec no backend takes, an option it does not take, a bad value, or two specs giving one
    setting two values)."""
    camera = registry.CAMERAS.parse(settings.camera)
    laser, lasers = laser_plan(settings.laser)
    drive = registry.DRIVES.parse(settings.drive)
    in_force = settings_with(settings, [camera, *lasers, drive])
    return Plan(in_force, camera.spec, laser, drive.spec)


def settings_in_force(settings: ServerSettings) -> ServerSettings:
    """``settings`` with the options of its specs in force (what ``/status.json`` shows)."""
    return plan(settings).settings


@dataclass
class Sources:
    """The opened sources of one server."""

    camera: CameraSource
    drive: DriveSource
    laser: LaserRig
    sim: SimRig | None = None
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


def _stereo_offset(plan: Plan, camera: CameraSource) -> tuple[float, float]:
    """Where the left eye sits from the laser (ahead, left), mm: the scan is moved there.
    ``--stereo-offset-mm``, else where the camera says its head sits, else the laser's place."""
    settings = plan.settings
    if settings.stereo_offset_mm is not None:
        ahead, left = (float(p) for p in settings.stereo_offset_mm.split(","))
        return ahead, left
    head = camera.head_model()
    if head is not None:
        return head.head_forward_mm, head.baseline_mm / 2.0
    return 0.0, 0.0


def open_stereo(plan: Plan, camera: CameraSource) -> StereoRanging:
    """The stereo-derived scan for ``camera``: its own model, or ``--calib``."""
    from server.stereo.scan import ScanConfig
    from server.stereo.source import StereoLaser

    settings = plan.settings
    config = ScanConfig(
        scan_row=settings.scan_row,
        method=settings.scan_method,
        num_disparities=settings.stereo_disparities,
    )
    offset = _stereo_offset(plan, camera)
    model: CameraModel | None = camera.model
    if settings.calib is not None:
        return StereoLaser.from_calibration_file(settings.calib, config, offset)
    if model is None:
        raise SourceSpecError(
            f"the stereo scan needs the camera's calibration: {camera.name} has none, "
            "give --calib FILE"
        )
    return StereoLaser.from_camera_model(model, config, offset)


def open_laser(plan: Plan, camera: CameraSource, world: World) -> LaserRig:
    """The laser rig of ``plan``; its sources are closed with ``world.stack``."""
    stack, settings, laser = world.stack, plan.settings, plan.laser
    primary = None
    if laser.primary is not None:
        # a real LMS200 holds a port and a reader thread: closed if the stereo scan fails
        primary = stack.enter_context(registry.open_primary_laser(laser.primary, settings, world))
    if laser.mode == "primary":
        return LaserRig("primary", primary)
    stereo = open_stereo(plan, camera)
    stack.callback(stereo.close)
    if laser.mode == "stereo":
        return LaserRig("stereo", None, stereo)
    from server.stereo.source import fuse_nearest

    return LaserRig(laser.mode, primary, stereo, fuse_nearest)


def open_sources(settings: ServerSettings) -> Sources:
    """Open every source of ``settings`` (blocking: call it from a worker thread).

    Raises :class:`SourceSpecError` for a spec naming no backend or a bad option,
    :class:`SourceSetupError` for a source's bad setting and :class:`DeviceError` for a
    device that cannot be opened; nothing stays open then.
    """
    read = plan(settings)
    if settings.clock == "steps" and not read.simulated:
        raise SourceSpecError(
            "--clock steps needs the simulated camera, laser and drive (sim): a device's "
            "time cannot be stepped"
        )
    in_force = read.settings
    with backend_errors(), contextlib.ExitStack() as stack:
        world = World(stack)
        camera = stack.enter_context(registry.open_camera(read.camera, in_force, world))
        drive = stack.enter_context(registry.open_drive(read.drive, in_force, world))
        laser = open_laser(read, camera, world)
        stack.pop_all()  # opened: the robot owns them now
    return Sources(camera, drive, laser, world.rig)


async def open_robot(settings: ServerSettings) -> Robot:
    """The robot of ``settings``, its sources opened off the event loop."""
    settings = settings_in_force(settings)
    sources = await asyncio.to_thread(open_sources, settings)
    clock = None
    if settings.clock == "steps":
        assert sources.sim is not None  # plan() let only a simulated robot step its clock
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
