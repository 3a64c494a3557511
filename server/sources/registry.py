"""The schemes of the robot's source strings (``sim:corridor?seed=5``, ``v4l2:0,1``...).

- camera: ``sim[:SCENE]``, ``v4l2:N``, ``v4l2:N,M``, ``file:PATH``
- laser (a measuring one): ``sim[:SCENE]``, ``lms200:<pyserial URL>``
- drive: ``sim[:SCENE]``

Each kind is a table from scheme to factory, with the options its spec takes
(:class:`~server.sources.options.Options`: key -> the settings field it overrides); adding a
backend is one entry here and one subclass of :mod:`server.sources.base`. The grammar is
:mod:`server.sources.spec`. The simulator is one world behind every ``sim`` source, so the
camera, the laser and the drive all see the same robot, and every ``sim`` spec takes the
world's options. How the sources are put together into a robot (the stereo scan, the laser
modes) is :mod:`server.wiring`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeVar

from server.config import ServerSettings
from server.errors import SourceSpecError
from server.lms200.config import OPTION_KEYS
from server.sources.base import CameraSource, DriveSource, LaserSource, Source
from server.sources.options import NO_OPTIONS, Given, Options
from server.sources.spec import SCHEME, SourceSpec, malformed_options, parse_spec

if TYPE_CHECKING:
    from server.sim.sources import SimRig

CAMERA_FORMS = "sim, v4l2:N, v4l2:N,M or file:PATH"
LASER_FORMS = "sim, lms200:<pyserial URL>, stereo, both[:PRIMARY] or fused[:PRIMARY]"
DRIVE_FORMS = "sim"

SIM_OPTIONS = Options(
    {key: key for key in ("seed", "fps", "width", "height", "baseline_mm", "step_mm", "step_deg")},
    argument="scene",
)
"""The simulated world's: ``sim:SCENE?seed=3&fps=15&width=640&height=480&baseline_mm=120``."""
CAPTURE_OPTIONS = Options({"fps": "fps"})
"""A real camera's: ``v4l2:0,1?fps=15``, ``file:PATH?fps=5``."""
STEREO_OPTIONS = Options(
    {
        "row": "scan_row",
        "method": "scan_method",
        "disparities": "stereo_disparities",
        "calib": "calib",
        "offset_mm": "stereo_offset_mm",
    }
)
"""The stereo scan's, on ``stereo``, ``both`` and ``fused`` (:mod:`server.wiring`)."""
LMS200_OPTIONS = Options(
    own_query=True,
    note=f"its port URL's query, {', '.join(sorted(OPTION_KEYS))} for the driver and the "
    "rest for pyserial",
)
"""The LMS200 keeps its query: its own keys go to the driver, the rest to pyserial."""

S = TypeVar("S", bound=Source)


class World:
    """The one simulator behind every ``sim`` source, opened when a source first needs it
    and closed with ``stack``."""

    def __init__(self, stack: contextlib.ExitStack) -> None:
        self.stack = stack
        self.rig: SimRig | None = None
        """The simulator once opened."""

    def sim(self, settings: ServerSettings) -> SimRig:
        """The simulator rig of ``settings``, opened on first use."""
        if self.rig is None:
            from server.head import sim_mounting
            from server.sim.sources import open_sim

            camera, laser = sim_mounting(settings)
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
                    camera=camera,
                    laser=laser,
                    noise_per_pose=settings.clock == "steps",
                )
            )
        return self.rig


Factory = Callable[[SourceSpec, ServerSettings, World], S]
"""Builds a source from its spec, the settings (the specs' options in force) and the
simulator world."""

Argument = Literal["none", "optional", "required", "path"]
"""What a scheme's argument is: none, optional, required, or a required path or URL that
may hold a ``?`` of its own (a file glob's wildcard, a port URL's query)."""


@dataclass(frozen=True, slots=True)
class Scheme(Generic[S]):
    """One backend: its factory, its argument (``v4l2:0``) and the options it takes."""

    factory: Factory[S]
    argument: Argument = "none"
    options: Options = NO_OPTIONS


def _sim_camera(spec: SourceSpec, settings: ServerSettings, world: World) -> CameraSource:
    camera: CameraSource = world.sim(settings).camera
    return camera


V4L2_DEVICES = range(256)
"""The numbers N of ``/dev/videoN`` (the kernel's video device minors are 0 to 255)."""


def v4l2_devices(spec: SourceSpec) -> list[int]:
    """The device numbers of a ``v4l2:N`` or ``v4l2:N,M`` spec: one or two different ones,
    each of :data:`V4L2_DEVICES`; :class:`SourceSpecError` naming the spec otherwise."""
    parts = [p.strip() for p in spec.argument.split(",")]
    where = f"camera {spec.text!r}"
    if len(parts) > 2 or not all(p.isascii() and p.isdigit() for p in parts):
        raise SourceSpecError(f"{where}: expected v4l2:N or v4l2:N,M with device numbers N, M")
    for part in parts:
        if len(part) > 3 or int(part) not in V4L2_DEVICES:  # digits first: int() of any length
            shown = part if len(part) <= 12 else f"{part[:6]}...({len(part)} digits)"
            raise SourceSpecError(
                f"{where}: no device /dev/video{shown}; device numbers are "
                f"{V4L2_DEVICES.start} to {V4L2_DEVICES.stop - 1}"
            )
    devices = [int(p) for p in parts]
    if len(set(devices)) != len(devices):
        raise SourceSpecError(f"{where}: the two eyes are two different devices")
    return devices


def _v4l2_camera(spec: SourceSpec, settings: ServerSettings, world: World) -> CameraSource:
    from server.sources.camera import V4L2Camera

    return V4L2Camera(v4l2_devices(spec), fps=settings.fps)


def _file_camera(spec: SourceSpec, settings: ServerSettings, world: World) -> CameraSource:
    from server.sources.camera import FileCamera

    return FileCamera(spec.argument, fps=settings.fps)


def _sim_laser(spec: SourceSpec, settings: ServerSettings, world: World) -> LaserSource:
    laser: LaserSource = world.sim(settings).laser
    return laser


def _lms200_laser(spec: SourceSpec, settings: ServerSettings, world: World) -> LaserSource:
    from server.lms200.source import LMS200Laser

    laser: LaserSource = LMS200Laser.from_spec(spec.text, max_age_ms=settings.laser_max_age_ms)
    return laser


def _sim_drive(spec: SourceSpec, settings: ServerSettings, world: World) -> DriveSource:
    drive: DriveSource = world.sim(settings).drive
    return drive


@dataclass(frozen=True, slots=True)
class Backends(Generic[S]):
    """One kind of source: its schemes, and the forms an error lists."""

    kind: str
    forms: str
    schemes: dict[str, Scheme[S]]

    def parse(self, text: str) -> Given:
        """``text`` parsed for this kind; :class:`SourceSpecError` where no scheme takes it."""
        where = f"{self.kind} {text!r}"
        name = SCHEME.match(text)
        scheme = self.schemes.get(name.group()) if name else None
        if scheme is None:
            raise SourceSpecError(f"unknown {where}; use {self.forms}")
        spec = parse_spec(text, self.kind)
        takes_argument(where, spec, scheme.argument, self.forms)
        return Given(where, spec, scheme.options)

    def open(self, spec: SourceSpec, settings: ServerSettings, world: World) -> S:
        """The source of ``spec`` (parsed by :meth:`parse`), with ``settings`` in force."""
        return self.schemes[spec.scheme].factory(spec, settings, world)


def takes_argument(where: str, spec: SourceSpec, argument: Argument, forms: str) -> None:
    """:class:`SourceSpecError` unless ``spec``'s argument is what its scheme takes."""
    if "?" in spec.argument and argument != "path":
        raise malformed_options(where, spec.argument.partition("?")[2])
    given = bool(spec.argument)
    if (argument == "none" and given) or (argument in ("required", "path") and not given):
        raise SourceSpecError(f"unknown {where}; use {forms}")


CAMERAS: Backends[CameraSource] = Backends(
    "camera",
    CAMERA_FORMS,
    {
        "sim": Scheme(_sim_camera, "optional", SIM_OPTIONS),
        "v4l2": Scheme(_v4l2_camera, "required", CAPTURE_OPTIONS),
        "file": Scheme(_file_camera, "path", CAPTURE_OPTIONS),
    },
)
LASERS: Backends[LaserSource] = Backends(
    "laser",
    LASER_FORMS,
    {
        "sim": Scheme(_sim_laser, "optional", SIM_OPTIONS),
        "lms200": Scheme(_lms200_laser, "path", LMS200_OPTIONS),
    },
)
"""The lasers that measure by themselves; the stereo scan and the modes pairing it with
one of these are put together in :mod:`server.wiring`."""
DRIVES: Backends[DriveSource] = Backends(
    "drive", DRIVE_FORMS, {"sim": Scheme(_sim_drive, "optional", SIM_OPTIONS)}
)

KINDS: dict[str, Backends[Any]] = {"camera": CAMERAS, "laser": LASERS, "drive": DRIVES}


def open_camera(spec: SourceSpec, settings: ServerSettings, world: World) -> CameraSource:
    """The camera of ``spec``."""
    return CAMERAS.open(spec, settings, world)


def open_primary_laser(spec: SourceSpec, settings: ServerSettings, world: World) -> LaserSource:
    """A laser that measures by itself: the simulator's LMS200 or a real one."""
    return LASERS.open(spec, settings, world)


def open_drive(spec: SourceSpec, settings: ServerSettings, world: World) -> DriveSource:
    """The drive of ``spec``."""
    return DRIVES.open(spec, settings, world)


def options_help(kind: str) -> str:
    """What each scheme of ``kind`` takes after ``?``, for ``--help``."""
    backends = KINDS[kind]
    takes: dict[str, list[str]] = {}
    for name, scheme in backends.schemes.items():
        if scheme.options.help():
            takes.setdefault(scheme.options.help(), []).append(name)
    if kind == "laser":
        takes.setdefault(STEREO_OPTIONS.help(), []).extend(("stereo", "both", "fused"))
    return "; ".join(f"{'/'.join(names)}: {keys}" for keys, names in takes.items())
