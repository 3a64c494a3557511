"""One drive as ROS 2 messages: what each reply, stereo scan and verdict becomes.

Shared by the bag writer and the live Foxglove bridge, so both publish the same topics,
frames and stamps (docs/bags.md):

- a reply's ``Server`` header: ``/odom`` (pose, an honest covariance and the twist of the
  pose step, :mod:`client.ros.odometry`), ``/tf`` (``odom -> base_footprint -> base_link``)
  and ``/bumpers``; its ``Data``: ``/scan`` in ``laser``, stamped when it was measured (the
  reply's stamp less ``X-Laser-Age-Ms``), REP 117 (``protocol.laserscan``); its camera frame:
  each eye on ``/camera/<side>/image_raw/compressed`` (cut without re-encoding where the JPEG
  allows, :mod:`client.ros.eyes`), the frame as served on ``/camera/stereo/...`` when picked,
  each beside its ``camera_info`` (same stamp and frame); its verdict: ``/motion``;
- the stereo scan as ``/scan.json?source=stereo`` serves it (its own angle window and frame,
  stamped at its frame's TickCount, the reply's ``ETag``): ``/stereo_scan``; the 181-sample
  stereo forms (``X-Stereo-Laser``, ``stereolaser.txt``) are not used for it;
- ``/tf_static``: the laser and the eyes from the camera model, again when the model changes.

A reply is stamped by :class:`client.ros.clock.TickClock`. Raises :class:`ProtocolError`
for a malformed reply, and (before anything is made of it) for an image that is not a JPEG
or declares more than ``max_pixels`` (``--max-pixels``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass

from client.pipeline import MAX_FRAME_PIXELS
from client.ros import messages
from client.ros.clock import TickClock
from client.ros.eyes import EyeCutter
from client.ros.odometry import OdometryTracker
from client.ros.topics import DEFAULT_PICKS, TOPICS, Topic
from protocol.camera import CameraInfoFields, EyeSide, StereoHeadModel, camera_info
from protocol.drive import DriveModel
from protocol.errors import ProtocolError
from protocol.frames import (
    BASE_FOOTPRINT_FRAME,
    LASER_FRAME,
    ODOM_FRAME,
    STEREO_FRAME,
    odometry_placements,
    optical_frame,
    static_placements,
    yaw_quaternion,
)
from protocol.headers import LaserData, Odometry
from protocol.image import check_jpeg_pixels
from protocol.jpeg import jpeg_size
from protocol.laserscan import LaserScan, ScanHeader
from protocol.names import LASER_AGE_HEADER, MOTION_HEADER
from protocol.reply import MorducReply
from protocol.resources import Resource, Service

logger = logging.getLogger(__name__)

LASER_MAPS = (Service.LASER, Service.LASERIMG)
"""Image services whose body is a laser map, not the camera's frame: no image topic."""


@dataclass(frozen=True, slots=True)
class Outgoing:
    """One message to publish: its topic, stamp (ns since the epoch) and the message."""

    topic: Topic
    stamp_ns: int
    message: object

    def cdr(self) -> bytes:
        """The message's CDR bytes."""
        return messages.serialize(self.message, self.topic.msgtype)


@dataclass(frozen=True, slots=True)
class Augmented:
    """The fused frame of a reply and the eye it shows (``FusionOptions.eye``)."""

    jpeg: bytes
    eye: str


def laser_age_ms(reply: MorducReply) -> float:
    """How old the reply's scan was when the reply's frame was taken (``X-Laser-Age-Ms``; 0
    when absent or not a finite, non-negative number)."""
    text = reply.header(LASER_AGE_HEADER)
    try:
        age = float(text) if text is not None else 0.0
    except ValueError:
        return 0.0
    return age if math.isfinite(age) and age >= 0 else 0.0


def _tick_of_etag(etag: str | None) -> int | None:
    """The frame's TickCount an ``ETag`` such as ``"1234"`` names (docs/protocol.md)."""
    text = (etag or "").strip().removeprefix("W/").strip('"')
    return int(text) if text.isdigit() and len(text) <= 10 else None


def _image(key: str, jpeg: bytes, info: CameraInfoFields, frame: str, stamp: int) -> list[Outgoing]:
    """An image and its ``camera_info``, with the same stamp and frame."""
    return [
        Outgoing(TOPICS[key], stamp, messages.compressed_image(jpeg, stamp, frame)),
        Outgoing(TOPICS[f"{key}_info"], stamp, messages.camera_info(info, stamp, frame)),
    ]


class DriveMessages:
    """Turns one drive into :class:`Outgoing` messages (the module docstring says which).

    ``picks`` are the ``--topics`` keys wanted (work for the others is not done);
    ``camera`` and ``drive`` are the robot's models, settable once known.
    """

    def __init__(
        self,
        camera: StereoHeadModel | None = None,
        drive: DriveModel | None = None,
        *,
        picks: Iterable[str] = DEFAULT_PICKS,
        max_pixels: int = MAX_FRAME_PIXELS,
        lossless: bool = True,
    ) -> None:
        self.picks = frozenset(picks)
        self.clock = TickClock()
        self.odometry = OdometryTracker(drive)
        self.eyes = EyeCutter(max_pixels, lossless=lossless)
        self._camera = camera
        self._static_for: tuple[StereoHeadModel | None] | None = None
        self._restarts = 0
        self._last_stereo_tick: int | None = None
        self.stamp_ns = 0
        """The last reply's stamp."""

    @property
    def camera(self) -> StereoHeadModel | None:
        """The head's camera model (``/tf_static``, ``camera_info``)."""
        return self._camera

    @camera.setter
    def camera(self, model: StereoHeadModel | None) -> None:
        self._camera = model

    @property
    def drive(self) -> DriveModel | None:
        """The drive's encoder model (the odometry's covariance)."""
        return self.odometry.model

    @drive.setter
    def drive(self, model: DriveModel | None) -> None:
        self.odometry.model = model

    # -- what a reply carries -----------------------------------------------------------
    def reply(
        self,
        reply: MorducReply,
        resource: Resource | None = None,
        *,
        received_wall_s: float | None = None,
        augmented: Augmented | None = None,
    ) -> list[Outgoing]:
        """The messages of one reply (to ``resource`` where known), ``/tf_static`` first
        where it is due; the reply's stamp is ``self.clock``'s last."""
        if reply.image is not None:  # a JPEG bomb is refused before anything is made of it
            check_jpeg_pixels(reply.image, self.eyes.max_pixels)
        odometry, laser = reply.odometry, reply.laser
        wall = received_wall_s if received_wall_s is not None else time.time()
        stamp = self.clock.stamp_ns(
            odometry.tick_count_ms if odometry is not None else None, round(wall * 1e9)
        )
        self.stamp_ns = stamp
        if self.clock.restarts != self._restarts:
            self._restarts = self.clock.restarts
            self.odometry.reset()
            self._last_stereo_tick = None
        out = self.static(stamp)
        if odometry is not None:
            out += self._odometry(odometry, stamp)
        service = resource.service if resource is not None else None
        if laser is not None and service is not Service.STEREOLASER:
            out += self._scan(laser, stamp - round(laser_age_ms(reply) * 1e6))
        motion = reply.header(MOTION_HEADER)
        if motion is not None:
            out.append(self.motion(motion, stamp))
        if reply.image is not None and service not in LASER_MAPS:
            out += self._camera_frame(reply.image, stamp)
        if augmented is not None and "augmented" in self.picks:
            out += self._augmented(augmented, stamp)
        return out

    def static(self, stamp_ns: int) -> list[Outgoing]:
        """``/tf_static`` when it was not sent yet for the present camera model."""
        if self._static_for == (self._camera,):
            return []
        self._static_for = (self._camera,)
        message = messages.tf_message(static_placements(self._camera), stamp_ns)
        return [Outgoing(TOPICS["tf_static"], stamp_ns, message)]

    def motion(self, verdict: str, stamp_ns: int) -> Outgoing:
        """A verdict on ``/motion``: the ``X-Morduc-Motion`` text, or why a move was not sent."""
        return Outgoing(TOPICS["motion"], stamp_ns, messages.string(verdict))

    def stereo_scan(self, header: ScanHeader, scan: LaserScan, etag: str | None) -> list[Outgoing]:
        """``/stereo_scan`` from a ``/scan.json?source=stereo`` reply: its window and frame as
        served, stamped at its frame's TickCount (``etag``); nothing for a frame's scan
        already sent, or before the first reply anchored the clock."""
        tick = _tick_of_etag(etag)
        if "stereo_scan" not in self.picks or tick is None or tick == self._last_stereo_tick:
            return []
        stamp = self.clock.stamp_of(tick)
        if stamp is None:
            return []
        self._last_stereo_tick = tick
        message = messages.laser_scan(scan, stamp, header.frame_id)
        return [Outgoing(TOPICS["stereo_scan"], stamp, message)]

    # -- the parts ----------------------------------------------------------------------
    def _odometry(self, odometry: Odometry, stamp: int) -> list[Outgoing]:
        estimate = self.odometry.update(odometry.x_mm, odometry.y_mm, odometry.theta_deg, stamp)
        x = odometry.x_mm / 1000.0 if odometry.x_mm is not None else math.nan
        y, theta = odometry.y_mm / 1000.0, math.radians(odometry.theta_deg)
        frames = (ODOM_FRAME, BASE_FOOTPRINT_FRAME)
        message = messages.odometry((x, y), yaw_quaternion(theta), estimate, stamp, frames)
        out = [
            Outgoing(TOPICS["odom"], stamp, message),
            Outgoing(TOPICS["bumpers"], stamp, messages.uint16(odometry.collisions)),
        ]
        if math.isfinite(x):  # tf2 refuses a NaN translation: the 5-field form has no /tf
            placements = odometry_placements(x, y, theta)
            out.append(Outgoing(TOPICS["tf"], stamp, messages.tf_message(placements, stamp)))
        return out

    def _scan(self, laser: LaserData, stamp: int) -> list[Outgoing]:
        scan = messages.laser_scan(LaserScan.from_laser_data(laser), stamp, LASER_FRAME)
        return [Outgoing(TOPICS["scan"], stamp, scan)]

    def _camera_frame(self, jpeg: bytes, stamp: int) -> list[Outgoing]:
        out: list[Outgoing] = []
        if "stereo" in self.picks:
            out += _image("stereo", jpeg, self._stereo_info(jpeg), STEREO_FRAME, stamp)
        if not self.picks & {"left", "right"}:
            return out
        eyes = self.eyes.split(jpeg, "the camera frame")
        if eyes is None:
            return out  # not a side-by-side pair: only the stereo topic can hold it
        for side, data in ((EyeSide.LEFT, eyes.left), (EyeSide.RIGHT, eyes.right)):
            if side.value in self.picks:
                info = self._eye_info(side, eyes.width, eyes.height)
                out += _image(side.value, data, info, optical_frame(side), stamp)
        return out

    def _augmented(self, augmented: Augmented, stamp: int) -> list[Outgoing]:
        width, height = jpeg_size(augmented.jpeg)
        camera = self._camera
        if augmented.eye in ("left", "right"):
            side = EyeSide(augmented.eye)
            frame, info = optical_frame(side), self._eye_info(side, width, height)
        elif augmented.eye == "both" and camera is not None and camera.left.width * 2 == width:
            frame, info = STEREO_FRAME, camera_info(camera, EyeSide.LEFT, width)
        else:  # a composition no pinhole model describes
            frame, info = STEREO_FRAME, CameraInfoFields.uncalibrated(width, height)
        return _image("augmented", augmented.jpeg, info, frame, stamp)

    def _eye_info(self, side: EyeSide, width: int, height: int) -> CameraInfoFields:
        camera = self._camera
        eye = camera.eye(side) if camera is not None else None
        if camera is None or eye is None or (eye.width, eye.height) != (width, height):
            return CameraInfoFields.uncalibrated(width, height)
        return camera_info(camera, side)

    def _stereo_info(self, jpeg: bytes) -> CameraInfoFields:
        try:
            width, height = jpeg_size(jpeg)
        except ProtocolError as err:
            raise ProtocolError(f"the camera frame: {err}") from err
        camera = self._camera
        if camera is None or (camera.left.width * 2, camera.left.height) != (width, height):
            return CameraInfoFields.uncalibrated(width, height)
        return camera_info(camera, EyeSide.LEFT, width)
