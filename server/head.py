"""The camera model the server publishes as ``/camera.json``: the simulator's, or a real head's.

A simulated camera knows its intrinsics and where the simulator mounted it. A real head
needs ``--calib`` (its rectified intrinsics and baseline) plus ``--head-forward-mm``,
``--head-height-mm`` and ``--laser-height-mm`` (where it sits relative to the laser); without
all four no model is published and ``/camera.json`` says which are missing.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

from protocol.camera import EyeIntrinsics, StereoHeadModel
from server.config import ServerSettings
from server.sources.base import CameraSource

log = logging.getLogger(__name__)

MOUNTING_FLAGS = ("head_forward_mm", "head_height_mm", "laser_height_mm")


def missing_mounting(settings: ServerSettings) -> list[str]:
    """The mounting flags a real head still needs, as flags (``--head-height-mm``)."""
    return [
        "--" + name.replace("_", "-") for name in MOUNTING_FLAGS if getattr(settings, name) is None
    ]


def _from_calibration(settings: ServerSettings) -> StereoHeadModel | None:
    from server.stereo.calibration import Rectification, load_calibration

    assert settings.calib is not None
    missing = missing_mounting(settings)
    if missing:
        log.warning(
            "no /camera.json: --calib gives the intrinsics, the mounting needs %s",
            ", ".join(missing),
        )
        return None
    rectified = Rectification.from_calibration(load_calibration(settings.calib))
    width, height = rectified.image_size
    left = EyeIntrinsics(
        width=width,
        height=height,
        fx=rectified.focal_px,
        fy=rectified.focal_px,
        cx=rectified.cx,
        cy=rectified.cy,
    )
    return StereoHeadModel(
        left=left,
        right=left.model_copy(update={"cx": rectified.cx + rectified.doffs}),
        baseline_mm=rectified.baseline_mm,
        head_forward_mm=settings.head_forward_mm,
        head_height_mm=settings.head_height_mm,
        laser_height_mm=settings.laser_height_mm,
    )


def _from_simulator(camera: CameraSource) -> StereoHeadModel | None:
    from server.sim.sources import SimCamera

    if not isinstance(camera, SimCamera):
        return None
    robot = camera.robot
    model = robot.camera_model
    eye = EyeIntrinsics(
        width=model.width, height=model.height, fx=model.fx, fy=model.fy, cx=model.cx, cy=model.cy
    )
    return StereoHeadModel(
        left=eye,
        right=eye,
        baseline_mm=model.baseline_mm,
        head_forward_mm=robot.renderer.spec.forward_mm - robot.scanner.spec.forward_mm,
        head_height_mm=robot.camera_height_mm,
        laser_height_mm=robot.laser_height_mm,
    )


def sim_mounting(settings: ServerSettings) -> dict[str, Any]:
    """``open_sim``'s ``camera``/``laser`` specs moved where the mounting flags say, if given."""
    from server.sim.laser import LaserSpec
    from server.sim.render import CameraSpec

    laser = LaserSpec(height_mm=settings.laser_height_mm)
    camera = CameraSpec(height_mm=settings.head_height_mm)
    if settings.head_forward_mm is not None:
        camera = replace(camera, forward_mm=laser.forward_mm + settings.head_forward_mm)
    return {"camera": camera, "laser": laser}


def published_camera_model(
    settings: ServerSettings, camera: CameraSource
) -> StereoHeadModel | None:
    """The model to publish, ``None`` when the server does not know one (blocking IO)."""
    if settings.calib is not None:
        return _from_calibration(settings)
    return _from_simulator(camera)


def no_model_reason(settings: ServerSettings) -> str:
    """Why there is no ``/camera.json``, for the 404's text."""
    if settings.calib is not None:
        return "no camera model: --calib needs " + ", ".join(missing_mounting(settings))
    return (
        f"no camera model: camera {settings.camera!r} has none; give --calib FILE with "
        "--head-forward-mm, --head-height-mm and --laser-height-mm"
    )
