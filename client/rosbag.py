"""A drive as a ROS 2 bag in MCAP storage: the Morduc replies as messages robotics tools open.

Written with ``rosbags`` (pure Python, no ROS installation). Each reply becomes, where it
carries them: ``/scan`` and ``/stereo_scan`` (``sensor_msgs/msg/LaserScan``, metres and
radians, REP 117's ``+inf`` for every no-return code), ``/odom`` (``nav_msgs/msg/Odometry``),
``/bumpers`` (``std_msgs/msg/UInt16``), ``/motion`` (``std_msgs/msg/String``, the
``X-Morduc-Motion`` verdict), the camera frame as served on ``/camera/stereo/image_raw/
compressed`` and each eye on ``/camera/{left,right}/image_raw/compressed``, and the fused
frame on ``/augmented/compressed``. ``/tf_static`` places the laser and the eyes on
``base_link``.

Stamps: TickCount (ms since the robot started, unwrapped across its 32-bit wrap) offset by
the wall-clock time of the first reply; both are in the bag's metadata. A JPEG cannot be cut
in two without re-encoding, so each eye is the served frame's half re-encoded (quality 95);
the served bytes themselves are the stereo topic's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol.camera import EyeSide, StereoHeadModel
from protocol.closing import Closing
from protocol.errors import ProtocolError
from protocol.headers import TICK_WRAP, LaserData, Odometry
from protocol.image import (
    MAX_IMAGE_PIXELS,
    ImageError,
    check_jpeg_pixels,
    decode_jpeg,
    encode_jpeg,
    split_stereo,
)
from protocol.laserscan import LaserScan
from protocol.names import MOTION_HEADER
from protocol.reply import MorducReply
from protocol.resources import Resource, Service

try:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.typesys import Stores, get_typestore

    HAVE_ROSBAGS = True
except ImportError:  # pragma: no cover - the [ros] extra is not installed
    HAVE_ROSBAGS = False

EYE_JPEG_QUALITY = 95
BASE_FRAME = "base_link"
LASER_FRAME = "laser"
ODOM_FRAME = "odom"
OPTICAL_ROTATION = (-0.5, 0.5, -0.5, 0.5)
"""(x, y, z, w): a camera's optical frame (z ahead, x right, y down) in a body frame."""


class BagError(RuntimeError):
    """The bag cannot be written (rosbags missing, the folder exists, a write failed)."""


@dataclass(frozen=True, slots=True)
class Topic:
    """One topic of the bag: its name and message type."""

    name: str
    msgtype: str
    latched: bool = False


TOPICS = {
    "scan": Topic("/scan", "sensor_msgs/msg/LaserScan"),
    "stereo_scan": Topic("/stereo_scan", "sensor_msgs/msg/LaserScan"),
    "stereo": Topic("/camera/stereo/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
    "left": Topic("/camera/left/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
    "right": Topic("/camera/right/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
    "augmented": Topic("/augmented/compressed", "sensor_msgs/msg/CompressedImage"),
    "odom": Topic("/odom", "nav_msgs/msg/Odometry"),
    "bumpers": Topic("/bumpers", "std_msgs/msg/UInt16"),
    "motion": Topic("/motion", "std_msgs/msg/String"),
    "tf_static": Topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True),
}
"""Every topic the bag may hold, by the key the writer uses."""


class TickClock:
    """Stamps in ns: TickCount unwrapped across its 32-bit wrap, after the first reply's wall time.

    A count smaller than the last is a wrap when the last was within an hour of 2**32, else
    the robot restarted: the clock then starts again from that reply's wall time. A reply
    without TickCount (``laser.txt``) takes the last stamp, or its wall time before any
    TickCount was seen, so it never moves the TickCount timeline.

    >>> clock = TickClock()
    >>> clock.stamp_ns(TICK_WRAP - 10, 10**9), clock.stamp_ns(5, 10**9), clock.stamp_ns(None, 0)
    (1000000000, 1015000000, 1015000000)
    """

    def __init__(self) -> None:
        self.first_wall_ns: int | None = None
        self.first_tick_ms: int | None = None
        self._anchor_ns = 0
        self._anchor_tick_ms = 0
        self._wraps = 0
        self._last_tick_ms: int | None = None
        self._last_ns = 0

    def stamp_ns(self, tick_count_ms: int | None, wall_ns: int) -> int:
        """The stamp of a reply with this TickCount (or none) that arrived at ``wall_ns``."""
        if self.first_wall_ns is None:
            self.first_wall_ns = self._anchor_ns = wall_ns
        if tick_count_ms is None:  # laser.txt: the last stamp, or the wall's before any tick
            stamp = wall_ns if self.first_tick_ms is None else self._last_ns
        else:
            if self.first_tick_ms is None:
                self.first_tick_ms = self._anchor_tick_ms = tick_count_ms
            elif self._last_tick_ms is not None and tick_count_ms < self._last_tick_ms:
                if self._last_tick_ms > TICK_WRAP - _WRAP_WINDOW_MS:
                    self._wraps += 1
                else:  # the robot restarted: its ticks begin again
                    self._anchor_ns = max(self._last_ns, wall_ns)
                    self._anchor_tick_ms, self._wraps = tick_count_ms, 0
            self._last_tick_ms = tick_count_ms
            elapsed_ms = tick_count_ms + self._wraps * TICK_WRAP - self._anchor_tick_ms
            stamp = self._anchor_ns + elapsed_ms * 1_000_000
        self._last_ns = max(self._last_ns, stamp)
        return self._last_ns


_WRAP_WINDOW_MS = 3_600_000
"""A TickCount falling back from within this of 2**32 wrapped; from lower, the robot restarted."""


def _quaternion_z(theta_deg: float) -> tuple[float, float, float, float]:
    half = math.radians(theta_deg) / 2.0
    return 0.0, 0.0, math.sin(half), math.cos(half)


class DriveBag(Closing):
    """Writes one drive as a ROS 2 bag (MCAP) at ``path``, a folder that must not exist yet."""

    def __init__(
        self, path: Path, camera: StereoHeadModel | None = None, max_pixels: int = MAX_IMAGE_PIXELS
    ) -> None:
        if not HAVE_ROSBAGS:
            raise BagError("writing a ROS 2 bag needs rosbags: pip install 'morduc[ros]'")
        self.path = path
        self.camera = camera
        self.max_pixels = max_pixels
        """A reply whose JPEG declares more pixels is refused before any of it is written."""
        self.messages = 0
        self._store = get_typestore(Stores.ROS2_HUMBLE)
        self._types: dict[str, Any] = self._store.types
        try:
            self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"cannot write the bag {path}: {err}") from err
        self._connections: dict[str, Any] = {}
        self._closed = False
        self._clock = TickClock()

    # -- life cycle ---------------------------------------------------------------------
    def close(self) -> None:
        """Finish the bag (its metadata.yaml); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()

    # -- one reply ----------------------------------------------------------------------
    def add_reply(
        self,
        reply: MorducReply,
        resource: Resource | None = None,
        *,
        received_wall_s: float | None = None,
        augmented_jpeg: bytes | None = None,
    ) -> int:
        """Write the messages ``reply`` (to ``resource``, where known) carries; its stamp in ns.

        ``received_wall_s`` (``time.time()`` when it arrived) anchors the stamps at the first
        reply and stamps a reply without TickCount (``laser.txt``); without it such a reply
        takes the previous stamp. Raises :class:`ProtocolError` for malformed headers and, before
        writing anything, for an image that is not a JPEG or declares over ``max_pixels``.
        """
        if reply.image is not None:
            check_jpeg_pixels(reply.image, self.max_pixels)
        odometry = reply.odometry
        laser = reply.laser
        stereo_laser = reply.stereo_laser
        stamp = self._stamp(odometry, received_wall_s)
        if odometry is not None:
            self._write("odom", stamp, self._odometry(odometry, stamp))
            self._write("bumpers", stamp, self._types["std_msgs/msg/UInt16"](odometry.collisions))
        service = resource.service if resource is not None else None
        if laser is not None:
            key = "stereo_scan" if service is Service.STEREOLASER else "scan"
            self._write(key, stamp, self._scan(laser, stamp))
        if stereo_laser is not None:
            self._write("stereo_scan", stamp, self._scan(stereo_laser, stamp))
        motion = reply.header(MOTION_HEADER)
        if motion is not None:
            self._write("motion", stamp, self._types["std_msgs/msg/String"](motion))
        image = reply.image
        if image is not None and service not in _LASER_MAPS:
            self._camera_frame(image, stamp)
        if augmented_jpeg is not None:
            self._write("augmented", stamp, self._compressed(augmented_jpeg, "camera_left", stamp))
        return stamp

    def _stamp(self, odometry: Odometry | None, received_wall_s: float | None) -> int:
        clock = self._clock
        wall_ns = round((received_wall_s if received_wall_s is not None else time.time()) * 1e9)
        if clock.first_wall_ns is None:
            self._writer_custom("wall_time_of_first_reply_ns", str(wall_ns))
            self._write_tf_static(wall_ns)
        tick = odometry.tick_count_ms if odometry is not None else None
        if tick is not None and clock.first_tick_ms is None:
            self._writer_custom("tick_count_of_first_reply_ms", str(tick))
        return clock.stamp_ns(tick, wall_ns)

    def _writer_custom(self, key: str, value: str) -> None:
        self._writer.set_custom_data(f"morduc.{key}", value)

    # -- messages -----------------------------------------------------------------------
    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        time_type = self._types["builtin_interfaces/msg/Time"]
        header_type = self._types["std_msgs/msg/Header"]
        return header_type(time_type(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000), frame_id)

    def _scan(self, laser: LaserData, stamp_ns: int) -> Any:
        scan = LaserScan.from_laser_data(laser)
        return self._types["sensor_msgs/msg/LaserScan"](
            self._header(stamp_ns, LASER_FRAME),
            scan.angle_min,
            scan.angle_max,
            scan.angle_increment,
            scan.time_increment,
            scan.scan_time,
            scan.range_min,
            scan.range_max,
            np.asarray(scan.ranges, dtype=np.float32),
            np.zeros(0, dtype=np.float32),
        )

    def _odometry(self, odometry: Odometry, stamp_ns: int) -> Any:
        t = self._types
        x = odometry.x_mm / 1000.0 if odometry.x_mm is not None else math.nan
        pose = t["geometry_msgs/msg/Pose"](
            t["geometry_msgs/msg/Point"](x, odometry.y_mm / 1000.0, 0.0),
            t["geometry_msgs/msg/Quaternion"](*_quaternion_z(odometry.theta_deg)),
        )
        covariance = np.zeros(36, dtype=np.float64)
        if odometry.x_mm is None:  # the 5-field Server form: x is unknown, not zero
            covariance[0] = math.inf
        twist = t["geometry_msgs/msg/Twist"](
            t["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
            t["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
        )
        return t["nav_msgs/msg/Odometry"](
            self._header(stamp_ns, ODOM_FRAME),
            BASE_FRAME,
            t["geometry_msgs/msg/PoseWithCovariance"](pose, covariance),
            t["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36, dtype=np.float64)),
        )

    def _compressed(self, jpeg: bytes, frame_id: str, stamp_ns: int) -> Any:
        return self._types["sensor_msgs/msg/CompressedImage"](
            self._header(stamp_ns, frame_id), "jpeg", np.frombuffer(jpeg, dtype=np.uint8)
        )

    def _camera_frame(self, jpeg: bytes, stamp_ns: int) -> None:
        self._write("stereo", stamp_ns, self._compressed(jpeg, "camera_left", stamp_ns))
        try:
            image = decode_jpeg(jpeg, self.max_pixels)
        except ImageError as err:
            raise ProtocolError(f"the reply's JPEG body does not decode: {err}") from err
        if image.shape[1] % 2:
            return  # not a side-by-side pair: the stereo topic holds it
        for side, eye in zip((EyeSide.LEFT, EyeSide.RIGHT), split_stereo(image), strict=True):
            try:
                data = encode_jpeg(eye, EYE_JPEG_QUALITY)
            except ValueError as err:
                raise ProtocolError(f"the {side.value} eye does not encode as JPEG: {err}") from err
            frame = f"camera_{side.value}"
            self._write(side.value, stamp_ns, self._compressed(data, frame, stamp_ns))

    def _write_tf_static(self, stamp_ns: int) -> None:
        t = self._types
        laser_z = self.camera.laser_height_mm / 1000.0 if self.camera is not None else 0.0
        transforms = [self._transform(stamp_ns, LASER_FRAME, (0.0, 0.0, laser_z), (0, 0, 0, 1))]
        camera = self.camera
        if camera is not None:
            for side in EyeSide:
                place = (
                    camera.head_forward_mm / 1000.0,
                    camera.eye_left_mm(side) / 1000.0,
                    camera.head_height_mm / 1000.0,
                )
                frame = f"camera_{side.value}"
                transforms.append(self._transform(stamp_ns, frame, place, OPTICAL_ROTATION))
        self._write("tf_static", stamp_ns, t["tf2_msgs/msg/TFMessage"](transforms))

    def _transform(
        self,
        stamp_ns: int,
        child: str,
        place: tuple[float, float, float],
        rotation: tuple[float, float, float, float],
    ) -> Any:
        t = self._types
        return t["geometry_msgs/msg/TransformStamped"](
            self._header(stamp_ns, BASE_FRAME),
            child,
            t["geometry_msgs/msg/Transform"](
                t["geometry_msgs/msg/Vector3"](*place),
                t["geometry_msgs/msg/Quaternion"](*rotation),
            ),
        )

    def _write(self, key: str, stamp_ns: int, message: Any) -> None:
        if self._closed:
            raise BagError(f"the bag {self.path} is closed")
        connection = self._connections.get(key)
        topic = TOPICS[key]
        if connection is None:
            qos = (_LATCHED,) if topic.latched else ()
            connection = self._writer.add_connection(
                topic.name, topic.msgtype, typestore=self._store, offered_qos_profiles=qos
            )
            self._connections[key] = connection
        data = self._store.serialize_cdr(message, topic.msgtype)
        self._writer.write(connection, stamp_ns, data)
        self.messages += 1


_LASER_MAPS = (Service.LASER, Service.LASERIMG)
"""Image services whose body is a laser map, not the camera's frame: no image topic."""

if HAVE_ROSBAGS:
    _LATCHED = Qos(
        QosHistory.KEEP_LAST,
        1,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        QosTime(0, 0),
        QosTime(0, 0),
        QosLiveliness.AUTOMATIC,
        QosTime(0, 0),
        False,
    )
