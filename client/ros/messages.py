"""ROS 2 messages built from the robot's data, and their CDR bytes and ``ros2msg`` schemas.

The messages are rosbags' typed dataclasses of ROS 2 Humble (pure Python, no ROS
installation); :func:`serialize` gives the CDR bytes a bag stores and a Foxglove channel
sends, :func:`schema_text` the ``ros2msg`` definition (with its dependencies) that MCAP and
the Foxglove WebSocket protocol carry beside a channel.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from rosbags.typesys.stores.ros2_humble import (
    builtin_interfaces__msg__Time as Time,
)
from rosbags.typesys.stores.ros2_humble import (
    diagnostic_msgs__msg__DiagnosticArray as DiagnosticArray,
)
from rosbags.typesys.stores.ros2_humble import (
    diagnostic_msgs__msg__DiagnosticStatus as DiagnosticStatus,
)
from rosbags.typesys.stores.ros2_humble import (
    diagnostic_msgs__msg__KeyValue as KeyValue,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Point as Point,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Pose as Pose,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__PoseWithCovariance as PoseWithCovariance,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Quaternion as QuaternionMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Transform as Transform,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__TransformStamped as TransformStamped,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Twist as Twist,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__TwistWithCovariance as TwistWithCovariance,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Vector3 as Vector3,
)
from rosbags.typesys.stores.ros2_humble import (
    nav_msgs__msg__Odometry as OdometryMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__CameraInfo as CameraInfo,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__CompressedImage as CompressedImage,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__LaserScan as LaserScanMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__RegionOfInterest as RegionOfInterest,
)
from rosbags.typesys.stores.ros2_humble import (
    std_msgs__msg__Header as Header,
)
from rosbags.typesys.stores.ros2_humble import (
    std_msgs__msg__String as StringMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    std_msgs__msg__UInt16 as UInt16,
)
from rosbags.typesys.stores.ros2_humble import (
    tf2_msgs__msg__TFMessage as TFMessage,
)

from client.ros.odometry import OdometryEstimate
from protocol.camera import CameraInfoFields
from protocol.frames import Placement
from protocol.laserscan import LaserScan

__all__ = [
    "DiagnosticArray",
    "DiagnosticStatus",
    "KeyValue",
    "Twist",
    "camera_info",
    "compressed_image",
    "diagnostics",
    "header",
    "laser_scan",
    "odometry",
    "schema_text",
    "serialize",
    "string",
    "tf_message",
    "typestore",
    "uint16",
]


@functools.cache
def typestore() -> Typestore:
    """ROS 2 Humble's message types (made once)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def serialize(message: object, msgtype: str) -> bytes:
    """The message's CDR bytes (little-endian, with the encapsulation header)."""
    return bytes(typestore().serialize_cdr(message, msgtype))


def deserialize(data: bytes, msgtype: str) -> object:
    """A message from its CDR bytes; rosbags raises on bytes that are not one."""
    return typestore().deserialize_cdr(data, msgtype)


@functools.cache
def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` definition of ``msgtype`` and every type it uses."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def header(stamp_ns: int, frame_id: str) -> Header:
    """A ``std_msgs/Header`` at ``stamp_ns`` (ns since the epoch)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return Header(Time(sec, nanosec), frame_id)


def laser_scan(scan: LaserScan, stamp_ns: int, frame_id: str) -> LaserScanMsg:
    """A ``sensor_msgs/LaserScan``, REP 117 values kept; no intensities."""
    return LaserScanMsg(
        header(stamp_ns, frame_id),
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


def odometry(
    position_m: tuple[float, float],
    rotation: tuple[float, float, float, float],
    estimate: OdometryEstimate,
    stamp_ns: int,
    frames: tuple[str, str],
) -> OdometryMsg:
    """A ``nav_msgs/Odometry``: the pose in ``frames[0]``, the twist in ``frames[1]``."""
    pose = Pose(Point(position_m[0], position_m[1], 0.0), QuaternionMsg(*rotation))
    twist = Twist(Vector3(estimate.linear_x, 0.0, 0.0), Vector3(0.0, 0.0, estimate.angular_z))
    return OdometryMsg(
        header(stamp_ns, frames[0]),
        frames[1],
        PoseWithCovariance(pose, np.asarray(estimate.pose_covariance, dtype=np.float64)),
        TwistWithCovariance(twist, np.asarray(estimate.twist_covariance, dtype=np.float64)),
    )


def tf_message(placements: Iterable[Placement], stamp_ns: int) -> TFMessage:
    """A ``tf2_msgs/TFMessage`` of these placements, each stamped ``stamp_ns``."""
    return TFMessage(
        [
            TransformStamped(
                header(stamp_ns, p.parent),
                p.child,
                Transform(Vector3(*p.translation_m), QuaternionMsg(*p.rotation)),
            )
            for p in placements
        ]
    )


def compressed_image(jpeg: bytes, stamp_ns: int, frame_id: str) -> CompressedImage:
    """A ``sensor_msgs/CompressedImage`` of JPEG bytes."""
    return CompressedImage(header(stamp_ns, frame_id), "jpeg", np.frombuffer(jpeg, dtype=np.uint8))


def camera_info(fields: CameraInfoFields, stamp_ns: int, frame_id: str) -> CameraInfo:
    """A ``sensor_msgs/CameraInfo`` (no binning, the whole image as its ROI)."""

    def array(values: Sequence[float]) -> np.ndarray[tuple[int], np.dtype[np.float64]]:
        return np.asarray(values, dtype=np.float64)

    return CameraInfo(
        header(stamp_ns, frame_id),
        fields.height,
        fields.width,
        fields.distortion_model,
        array(fields.d),
        array(fields.k),
        array(fields.r),
        array(fields.p),
        0,
        0,
        RegionOfInterest(0, 0, 0, 0, False),
    )


def string(text: str) -> StringMsg:
    """A ``std_msgs/String``."""
    return StringMsg(text)


def uint16(value: int) -> UInt16:
    """A ``std_msgs/UInt16``."""
    return UInt16(value)


def diagnostics(statuses: Iterable[DiagnosticStatus], stamp_ns: int) -> DiagnosticArray:
    """A ``diagnostic_msgs/DiagnosticArray``."""
    return DiagnosticArray(header(stamp_ns, ""), list(statuses))


def key_values(values: dict[str, object]) -> list[KeyValue]:
    """``diagnostic_msgs/KeyValue`` pairs; numbers as text, a missing value as ``""``."""
    out = []
    for key, value in values.items():
        if value is None:
            text = ""
        elif isinstance(value, float):
            text = f"{value:g}" if math.isfinite(value) else str(value)
        else:
            text = str(value)
        out.append(KeyValue(key, text))
    return out
