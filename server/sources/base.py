"""The three small interfaces every sensor and drive backend implements.

A backend is context-managed and its ``close()`` is idempotent. ``read``/``step`` may block:
the robot calls them from a worker thread, never on the event loop. To add a real base or
sensor, subclass one of these and register a scheme in :mod:`server.sources.registry`.
What a source may or may not be able to do is declared here with a default (a camera's
counters, its intrinsics and where it sits, a laser's counters), so the server asks every
source the same way.
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from protocol.camera import StereoHeadModel
from protocol.closing import Closing
from protocol.drive import DriveModel
from protocol.headers import BUMPER_MASK, LaserData, normalise_degrees
from protocol.resources import Move

log = logging.getLogger(__name__)

Stats = dict[str, object]
"""A source's own counters for ``/status.json`` (JSON values by name)."""


@dataclass(frozen=True, slots=True)
class CameraModel:
    """A rectified stereo head: pinhole intrinsics of one eye (pixels) and the baseline."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_mm: float


@dataclass(frozen=True, slots=True)
class StereoFrame:
    """One capture: left and right eye side by side, BGR ``uint8`` of shape (H, 2W, 3)."""

    image: npt.NDArray[np.uint8]
    stamp: float
    """``time.monotonic()`` when the frame was taken."""


@dataclass(frozen=True, slots=True)
class LaserReading:
    """One scan in the Morduc form and when it was taken (``time.monotonic()``)."""

    laser: LaserData
    stamp: float


@dataclass(frozen=True, slots=True)
class BaseGeometry:
    """The base's shape as the safety stop needs it: a round hull, its step, its bumpers.

    ``bumper_angles_deg[i]`` is where bumper switch ``i`` (bit ``i`` of the collisions
    mask) sits on the rim, degrees counter-clockwise from straight ahead.
    """

    radius_mm: float
    step_mm: float
    bumper_angles_deg: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (self.radius_mm > 0 and self.step_mm > 0):
            raise ValueError(
                f"base radius and step must be positive, got {self.radius_mm}, {self.step_mm}"
            )
        if len(self.bumper_angles_deg) > BUMPER_MASK.bit_length():
            raise ValueError(
                f"{len(self.bumper_angles_deg)} bumpers: the collisions mask holds "
                f"{BUMPER_MASK.bit_length()}"
            )

    def bumpers_toward(self, direction_deg: float, within_deg: float = 45.0) -> int:
        """The mask of the bumpers within ``within_deg`` of ``direction_deg`` (0 ahead)."""
        mask = 0
        for bit, angle in enumerate(self.bumper_angles_deg):
            if abs(normalise_degrees(angle - direction_deg)) <= within_deg:
                mask |= 1 << bit
        return mask


@dataclass(frozen=True, slots=True)
class DriveState:
    """What the drive knows: the odometry pose and the bumper bitmask pressed now."""

    x_mm: float
    y_mm: float
    theta_deg: float
    collisions: int


class Source(Closing):
    """Common life cycle: open on construction, ``close()`` idempotent, context-managed."""

    name: str = "source"

    def close(self) -> None:
        """Release the device; calling it twice is harmless."""


class CameraSource(Source):
    """A stereo camera. ``read`` blocks until the next frame; raises ``DeviceError``.

    ``read`` may return the same image object again when nothing in view changed: the robot
    then reuses that image's JPEG.
    """

    @abc.abstractmethod
    def read(self) -> StereoFrame:
        """Capture the next side-by-side frame."""

    def stats(self) -> Stats:
        """The camera's own counters for ``/status.json`` (none by default)."""
        return {}

    @property
    def model(self) -> CameraModel | None:
        """The camera's intrinsics and baseline where known."""
        return None

    def head_model(self) -> StereoHeadModel | None:
        """The head's published camera model (``/camera.json``): intrinsics and where it sits
        from the laser and the floor, where the camera knows them itself (a simulated head
        does; a real one needs ``--calib`` and the mounting flags)."""
        return None


class LaserSource(Source):
    """A planar range sensor in the Morduc form (181 one-degree bearings, mm)."""

    period_s: float = 0.1
    """How often the sensor has a new scan (the LMS200 at 38,400 baud: about 10 a
    second); the robot reads it this often while no one asks for frames."""

    @abc.abstractmethod
    def read(self) -> LaserReading | None:
        """The latest scan, or ``None`` when none has arrived yet."""

    def stats(self) -> Stats:
        """The laser's own counters for ``/status.json`` (none by default)."""
        return {}


class DriveSource(Source):
    """The robot's base: one step per call, its odometry, and its own shape."""

    @abc.abstractmethod
    def step(self, move: Move) -> DriveState:
        """Make one step (blocking until it ends) and return the state after it."""

    @abc.abstractmethod
    def state(self) -> DriveState:
        """The current odometry pose and bumpers."""

    @property
    @abc.abstractmethod
    def geometry(self) -> BaseGeometry:
        """The base's own hull radius, step length and bumper positions."""

    def drive_model(self) -> DriveModel | None:
        """The base and its encoders as ``/drive.json`` publishes them (none by default)."""
        return None


class Closable(Protocol):
    """Anything with a ``close()`` (a source, the stereo scan)."""

    def close(self) -> None:
        """Release what is held; calling it twice is harmless."""


def close_each(sources: Iterable[Closable | None]) -> None:
    """Close every source given (``None`` skipped, each object once), going on past one
    that fails to close (logged)."""
    closed: set[int] = set()
    for source in sources:
        if source is not None and id(source) not in closed:
            closed.add(id(source))
            try:
                source.close()
            except Exception:  # closing must go on for the others
                log.exception("closing %s failed", getattr(source, "name", source))
