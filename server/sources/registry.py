"""The schemes of the robot's source strings (``sim``, ``v4l2:0,1``, ``lms200:URL``...).

- camera: ``sim``, ``v4l2:N``, ``v4l2:N,M``, ``file:PATH``
- laser (a measuring one): ``sim``, ``lms200:<pyserial URL>``
- drive: ``sim``

Each kind is a table from scheme to factory; adding a backend is one entry here and one
subclass of :mod:`server.sources.base`. The simulator is one world behind every ``sim``
source, so the camera, the laser and the drive all see the same robot. How the sources are
put together into a robot (the stereo scan, the laser modes) is :mod:`server.wiring`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from server.config import ServerSettings
from server.errors import SourceSpecError
from server.sources.base import CameraSource, DriveSource, LaserSource, Source
from server.sources.camera import FileCamera, V4L2Camera

CAMERA_FORMS = "sim, v4l2:N, v4l2:N,M or file:PATH"
LASER_FORMS = "sim, lms200:<pyserial URL>, stereo, both[:PRIMARY] or fused[:PRIMARY]"
DRIVE_FORMS = "sim"

S = TypeVar("S", bound=Source)


class World:
    """The one simulator behind every ``sim`` source, opened when a source first needs it
    and closed with ``stack``."""

    def __init__(self, stack: contextlib.ExitStack) -> None:
        self.stack = stack
        self.rig: Any = None
        """The :class:`server.sim.sources.SimRig` once opened."""

    def sim(self, settings: ServerSettings) -> Any:
        """The simulator rig of ``settings``, opened on first use."""
        if self.rig is None:
            from server.head import sim_mounting
            from server.sim.sources import open_sim

            self.rig = self.stack.enter_context(
                open_sim(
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
            )
        return self.rig


Factory = Callable[[str, ServerSettings, World], S]
"""Builds a source from its whole spec string, the settings and the simulator world."""


@dataclass(frozen=True, slots=True)
class Scheme(Generic[S]):
    """One backend: its factory, and whether its spec takes an argument (``v4l2:0``)."""

    factory: Factory[S]
    argument: bool = False


def _sim_camera(spec: str, settings: ServerSettings, world: World) -> CameraSource:
    camera: CameraSource = world.sim(settings).camera
    return camera


def _v4l2_camera(spec: str, settings: ServerSettings, world: World) -> CameraSource:
    try:
        devices = [int(p) for p in spec.partition(":")[2].split(",")]
    except ValueError:
        raise SourceSpecError(f"camera {spec!r}: device numbers must be integers") from None
    return V4L2Camera(devices, fps=settings.fps)


def _file_camera(spec: str, settings: ServerSettings, world: World) -> CameraSource:
    return FileCamera(spec.partition(":")[2], fps=settings.fps)


def _sim_laser(spec: str, settings: ServerSettings, world: World) -> LaserSource:
    laser: LaserSource = world.sim(settings).laser
    return laser


def _lms200_laser(spec: str, settings: ServerSettings, world: World) -> LaserSource:
    from server.lms200.source import LMS200Laser

    laser: LaserSource = LMS200Laser.from_spec(spec, max_age_ms=settings.laser_max_age_ms)
    return laser


def _sim_drive(spec: str, settings: ServerSettings, world: World) -> DriveSource:
    drive: DriveSource = world.sim(settings).drive
    return drive


@dataclass(frozen=True, slots=True)
class Backends(Generic[S]):
    """One kind of source: its schemes, and the forms an error lists."""

    kind: str
    forms: str
    schemes: dict[str, Scheme[S]]

    def open(self, spec: str, settings: ServerSettings, world: World) -> S:
        """The source named by ``spec``; :class:`SourceSpecError` where none is."""
        name, sep, rest = spec.partition(":")
        scheme = self.schemes.get(name)
        if scheme is None or not (bool(rest) if scheme.argument else not sep):
            raise SourceSpecError(f"unknown {self.kind} {spec!r}; use {self.forms}")
        return scheme.factory(spec, settings, world)


CAMERAS: Backends[CameraSource] = Backends(
    "camera",
    CAMERA_FORMS,
    {
        "sim": Scheme(_sim_camera),
        "v4l2": Scheme(_v4l2_camera, argument=True),
        "file": Scheme(_file_camera, argument=True),
    },
)
LASERS: Backends[LaserSource] = Backends(
    "laser",
    LASER_FORMS,
    {
        "sim": Scheme(_sim_laser),
        "lms200": Scheme(_lms200_laser, argument=True),
    },
)
"""The lasers that measure by themselves; the stereo scan and the modes pairing it with
one of these are put together in :mod:`server.wiring`."""
DRIVES: Backends[DriveSource] = Backends("drive", DRIVE_FORMS, {"sim": Scheme(_sim_drive)})


def open_camera(spec: str, settings: ServerSettings, world: World) -> CameraSource:
    """The camera named by ``spec``."""
    return CAMERAS.open(spec, settings, world)


def open_primary_laser(spec: str, settings: ServerSettings, world: World) -> LaserSource:
    """A laser that measures by itself: the simulator's LMS200 or a real one."""
    return LASERS.open(spec, settings, world)


def open_drive(spec: str, settings: ServerSettings, world: World) -> DriveSource:
    """The drive named by ``spec``."""
    return DRIVES.open(spec, settings, world)
