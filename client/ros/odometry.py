"""An odometry message's uncertainty and velocity, from the pose steps the robot reports.

The robot reports its integrated pose; what it does not report is how far to trust it. Each
step between two reports is taken apart into the wheels' travels (a differential drive's
``d_r = ds + dtheta * b / 2``, ``d_l = ds - dtheta * b / 2``); each travel's variance comes
from the drive's encoder model (``/drive.json``: pulse rounding and slip), and the pose
covariance is carried through the step like an EKF prediction: ``S' = Fp S Fp^T + Fw W
Fw^T``. It only grows, with the distance driven and the angle turned, from zero at the
start pose (the odometry frame's origin is known exactly there); the first report seen is
reached from there by one straight step (a lower bound where the drive began earlier). The
twist is the step over the time between the two reports, in the robot's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.drive import DriveModel
from protocol.headers import normalise_degrees

UNKNOWN_VARIANCE = 1e6
"""What a variance the robot gives no model for is written as (m^2, rad^2)."""
PLANAR_VARIANCE = 1e-9
"""z, roll and pitch of a base on a floor: known, but not singular for who inverts it."""
_STILL = 1e-9
_PLANAR = (2, 3, 4)
_POSE_INDEX = (0, 1, 5)
"""x, y, yaw in ROS's 6x6 (x, y, z, roll, pitch, yaw) row-major covariance."""

Matrix = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class OdometryEstimate:
    """What one odometry message says beyond the pose: covariances (36, row-major) and the
    twist in the robot's frame (m/s, rad/s)."""

    pose_covariance: tuple[float, ...]
    linear_x: float
    angular_z: float
    twist_covariance: tuple[float, ...]


def _six(planar: Matrix) -> tuple[float, ...]:
    out = np.zeros((6, 6))
    out[np.ix_(_POSE_INDEX, _POSE_INDEX)] = planar
    for index in _PLANAR:
        out[index, index] = PLANAR_VARIANCE
    return tuple(float(v) for v in out.ravel())


_UNKNOWN = _six(np.eye(3) * UNKNOWN_VARIANCE)


@dataclass(frozen=True, slots=True)
class _Pose:
    x_m: float
    y_m: float
    theta_rad: float
    stamp_ns: int


class OdometryTracker:
    """The covariance and twist of each odometry report of one run of the robot.

    ``model`` is the drive's (``None``: unknown, every variance :data:`UNKNOWN_VARIANCE`);
    :meth:`reset` starts again (the robot restarted: its odometry frame is new).
    """

    def __init__(self, model: DriveModel | None = None) -> None:
        self.model = model
        self._covariance = np.zeros((3, 3))
        self._last: _Pose | None = None
        self._twist: tuple[float, float, tuple[float, ...]] = (0.0, 0.0, _UNKNOWN)

    def reset(self) -> None:
        """Forget the run: the next report is a start pose again."""
        self._covariance = np.zeros((3, 3))
        self._last = None
        self._twist = (0.0, 0.0, _UNKNOWN)

    def update(
        self, x_mm: float | None, y_mm: float, theta_deg: float, stamp_ns: int
    ) -> OdometryEstimate:
        """The estimate of the report of this pose at ``stamp_ns``; ``x_mm`` ``None`` is the
        5-field form's unknown x (its variance infinite)."""
        if x_mm is None:
            covariance = list(_UNKNOWN if self.model is None else _six(self._covariance))
            covariance[0] = math.inf
            return OdometryEstimate(tuple(covariance), 0.0, 0.0, _UNKNOWN)
        pose = _Pose(x_mm / 1000.0, y_mm / 1000.0, math.radians(theta_deg), stamp_ns)
        last, self._last = self._last, pose
        if last is None:  # from the start pose (the odometry's origin), at an unknown time
            self._step(_Pose(0.0, 0.0, 0.0, stamp_ns), pose)
        else:
            self._step(last, pose)
        linear, angular, twist_covariance = self._twist
        pose_covariance = _UNKNOWN if self.model is None else _six(self._covariance)
        return OdometryEstimate(pose_covariance, linear, angular, twist_covariance)

    def _step(self, last: _Pose, pose: _Pose) -> None:
        dx, dy = pose.x_m - last.x_m, pose.y_m - last.y_m
        dtheta = math.radians(normalise_degrees(math.degrees(pose.theta_rad - last.theta_rad)))
        heading = last.theta_rad + dtheta / 2.0
        ds = dx * math.cos(heading) + dy * math.sin(heading)
        dt_s = (pose.stamp_ns - last.stamp_ns) / 1e9
        model = self.model
        if abs(ds) < _STILL and abs(dtheta) < _STILL:
            if dt_s > 0:
                self._twist = (0.0, 0.0, self._twist[2] if model is None else _six(np.zeros(3)))
            return
        variance_r = variance_l = math.nan
        if model is not None:
            b = model.wheelbase_mm / 1000.0
            d_r, d_l = ds + dtheta * b / 2.0, ds - dtheta * b / 2.0
            variance_r = model.wheel_variance_mm2(abs(d_r) * 1000.0) * 1e-6
            variance_l = model.wheel_variance_mm2(abs(d_l) * 1000.0) * 1e-6
            self._covariance = _propagate(
                self._covariance, ds, heading, b, (variance_r, variance_l)
            )
        if dt_s > 0:
            self._twist = (
                ds / dt_s,
                dtheta / dt_s,
                _twist_covariance(model, variance_r, variance_l, dt_s),
            )


def _propagate(
    covariance: Matrix, ds: float, heading: float, b: float, wheel_variances: tuple[float, float]
) -> Matrix:
    """The pose covariance after a step ``ds`` along ``heading`` (its mid-step heading) with
    the right and left wheels' travel variances (m^2), ``b`` the wheelbase (m)."""
    cos, sin = math.cos(heading), math.sin(heading)
    pose_jacobian = np.array([[1.0, 0.0, -ds * sin], [0.0, 1.0, ds * cos], [0.0, 0.0, 1.0]])
    k = ds / (2.0 * b)
    wheel_jacobian = np.array(
        [
            [0.5 * cos - k * sin, 0.5 * cos + k * sin],
            [0.5 * sin + k * cos, 0.5 * sin - k * cos],
            [1.0 / b, -1.0 / b],
        ]
    )
    wheels = np.diag(wheel_variances)
    out: Matrix = (
        pose_jacobian @ covariance @ pose_jacobian.T + wheel_jacobian @ wheels @ wheel_jacobian.T
    )
    return out


def _twist_covariance(
    model: DriveModel | None, variance_r: float, variance_l: float, dt_s: float
) -> tuple[float, ...]:
    if model is None:
        return _UNKNOWN
    b = model.wheelbase_mm / 1000.0
    scale = 1.0 / dt_s**2
    linear = (variance_r + variance_l) / 4.0 * scale
    angular = (variance_r + variance_l) / b**2 * scale
    both = (variance_r - variance_l) / (2.0 * b) * scale
    planar = np.array([[linear, 0.0, both], [0.0, PLANAR_VARIANCE, 0.0], [both, 0.0, angular]])
    return _six(planar)
