"""The robot's coordinate frames as ROS names them, and where the sensors sit in them.

REP 103 and REP 105: ``odom`` is the odometry's fixed frame (the pose where the robot
started), ``base_footprint`` the robot's centre on the floor, ``base_link`` the body (here
the same point: the Morduc protocol measures everything from the robot's centre, where the
laser turns), x ahead, y left, z up. ``laser`` is the scan plane at ``laser_height_mm``.
Each eye has a body frame ``camera_<side>`` (x ahead) at its optical centre and an optical
frame ``camera_<side>_optical_frame`` (z ahead, x right, y down) that its image and camera
model name. ``camera_stereo`` is the side-by-side frame's: it coincides with the left eye's
optical frame, so the left eye's model places a point in the image's left half.

The stereo scan is measured in the left eye's horizontal plane, from its optical centre,
with angle 0 along the eye's axis: its frame is ``camera_left``
(:data:`STEREO_SCAN_FRAME`), at the head's height, not the laser's.

Shared by the server (the ``frame_id`` of ``/scan.json``) and the client (bags, the live
Foxglove bridge); pure: the placements come from a :class:`protocol.camera.StereoHeadModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.camera import EyeSide, StereoHeadModel

ODOM_FRAME = "odom"
BASE_FOOTPRINT_FRAME = "base_footprint"
BASE_FRAME = "base_link"
LASER_FRAME = "laser"
STEREO_FRAME = "camera_stereo"

Quaternion = tuple[float, float, float, float]
"""(x, y, z, w)."""
Vector = tuple[float, float, float]

IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)
OPTICAL_ROTATION: Quaternion = (-0.5, 0.5, -0.5, 0.5)
"""A camera's optical frame (z ahead, x right, y down) in its body frame (x ahead, z up)."""


def camera_frame(side: EyeSide) -> str:
    """An eye's body frame (REP 103: x ahead, y left, z up) at its optical centre."""
    return f"camera_{side.value}"


def optical_frame(side: EyeSide) -> str:
    """An eye's optical frame (z ahead, x right, y down): what its image names."""
    return f"camera_{side.value}_optical_frame"


STEREO_SCAN_FRAME = camera_frame(EyeSide.LEFT)
"""The stereo scan's frame: the left eye's, at the head's height."""


@dataclass(frozen=True, slots=True)
class Placement:
    """Where ``child`` sits in ``parent``: a translation in metres and a rotation."""

    parent: str
    child: str
    translation_m: Vector = (0.0, 0.0, 0.0)
    rotation: Quaternion = IDENTITY


def yaw_quaternion(theta_rad: float) -> Quaternion:
    """A rotation of ``theta_rad`` about z (counter-clockwise seen from above).

    >>> yaw_quaternion(math.pi)
    (0.0, 0.0, 1.0, 6.123233995736766e-17)
    """
    half = theta_rad / 2.0
    return 0.0, 0.0, math.sin(half), math.cos(half)


def static_placements(model: StereoHeadModel | None) -> tuple[Placement, ...]:
    """Every fixed frame under ``base_link``: the laser, and with a camera model the eyes,
    their optical frames and ``camera_stereo``.

    Without a model the laser's height is unknown and it sits at the floor (z = 0).

    >>> [p.child for p in static_placements(None)]
    ['laser']
    """
    laser_z = model.laser_height_mm / 1000.0 if model is not None else 0.0
    placements = [Placement(BASE_FRAME, LASER_FRAME, (0.0, 0.0, laser_z))]
    if model is None:
        return tuple(placements)
    for side in EyeSide:
        eye = (
            model.head_forward_mm / 1000.0,
            model.eye_left_mm(side) / 1000.0,
            model.head_height_mm / 1000.0,
        )
        placements.append(Placement(BASE_FRAME, camera_frame(side), eye))
        placements.append(
            Placement(camera_frame(side), optical_frame(side), rotation=OPTICAL_ROTATION)
        )
    placements.append(Placement(optical_frame(EyeSide.LEFT), STEREO_FRAME))
    return tuple(placements)


def odometry_placements(x_m: float, y_m: float, theta_rad: float) -> tuple[Placement, ...]:
    """The moving chain of one odometry pose: ``odom -> base_footprint -> base_link``."""
    return (
        Placement(ODOM_FRAME, BASE_FOOTPRINT_FRAME, (x_m, y_m, 0.0), yaw_quaternion(theta_rad)),
        Placement(BASE_FOOTPRINT_FRAME, BASE_FRAME),
    )
