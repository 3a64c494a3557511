"""The camera model the server publishes as ``/camera.json``: the camera's own, or a real head's.

A camera that knows its intrinsics and mounting says so (the simulated one:
:meth:`~server.sources.base.CameraSource.head_model`). A real head
needs ``--calib`` (its rectified intrinsics and baseline) plus ``--head-forward-mm``,
``--head-height-mm`` and ``--laser-height-mm`` (where it sits relative to the laser); without
all four no model is published and ``/camera.json`` says which are missing.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import TYPE_CHECKING

from protocol.camera import EyeIntrinsics, StereoHeadModel
from server.config import ServerSettings
from server.sources.base import CameraSource

if TYPE_CHECKING:
    from server.sim.laser import LaserSpec
    from server.sim.render import CameraSpec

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


def sim_mounting(settings: ServerSettings) -> tuple[CameraSpec, LaserSpec]:
    """The simulated head's and laser's specs moved where the mounting flags say, if given."""
    from server.sim.laser import LaserSpec
    from server.sim.render import CameraSpec

    laser = LaserSpec(height_mm=settings.laser_height_mm)
    camera = CameraSpec(height_mm=settings.head_height_mm)
    if settings.head_forward_mm is not None:
        camera = replace(camera, forward_mm=laser.forward_mm + settings.head_forward_mm)
    return camera, laser


def published_camera_model(
    settings: ServerSettings, camera: CameraSource
) -> StereoHeadModel | None:
    """The model to publish, ``None`` when the server does not know one (blocking IO)."""
    if settings.calib is not None:
        return _from_calibration(settings)
    return camera.head_model()


def no_model_reason(settings: ServerSettings) -> str:
    """Why there is no ``/camera.json``, for the 404's text."""
    if settings.calib is not None:
        return "no camera model: --calib needs " + ", ".join(missing_mounting(settings))
    return (
        f"no camera model: camera {settings.camera!r} has none; give --calib FILE with "
        "--head-forward-mm, --head-height-mm and --laser-height-mm"
    )
