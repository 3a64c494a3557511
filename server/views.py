"""The image views of a snapshot: one table from view name to how it is rendered and what
it needs (the frame, the laser), and which Morduc services reply with it.

A new image service is one entry in :data:`VIEWS` plus its resource in
:mod:`protocol.resources`; the robot (:meth:`server.robot.Robot.view_jpeg`), the replies
and ``/stream.mjpg?view=`` all read this table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from protocol.headers import LaserData
from protocol.image import split_stereo
from protocol.resources import Service
from server import images
from server.sources.base import StereoFrame

View = Literal["stereo", "left", "laser", "laserimg"]
Image = npt.NDArray[np.uint8]
NO_FRAME_SIZE = (480, 1280)
"""(height, width) of the laser map when no camera frame gives its size."""


@dataclass(frozen=True, slots=True)
class ViewSpec:
    """How one view is rendered, what it needs, where it is counted and served."""

    render: Callable[[StereoFrame | None, LaserData | None], Image]
    """The image from the snapshot's frame and laser (those it needs are not ``None``)."""
    needs_frame: bool
    needs_laser: bool
    counter: str
    """The ``/status.json`` counter of its encodes."""
    services: tuple[Service, ...] = ()
    """The Morduc services whose JPEG this view is."""

    @property
    def image_only(self) -> bool:
        """Made from the camera image alone: the same image again reuses its JPEG."""
        return self.needs_frame and not self.needs_laser


def _stereo(frame: StereoFrame | None, laser: LaserData | None) -> Image:
    assert frame is not None  # the view needs it: the robot checked
    return frame.image


def _left(frame: StereoFrame | None, laser: LaserData | None) -> Image:
    assert frame is not None  # the view needs it: the robot checked
    return split_stereo(frame.image, "stereo")[0]


def _laser_map(frame: StereoFrame | None, laser: LaserData | None) -> Image:
    assert laser is not None  # the view needs it: the robot checked
    height, width = frame.image.shape[:2] if frame is not None else NO_FRAME_SIZE
    return images.laser_map(laser, width, height)


def _laserimg(frame: StereoFrame | None, laser: LaserData | None) -> Image:
    assert frame is not None and laser is not None  # the view needs both: the robot checked
    return images.laserimg(frame.image, laser)


VIEWS: dict[View, ViewSpec] = {
    "stereo": ViewSpec(
        _stereo,
        needs_frame=True,
        needs_laser=False,
        counter="jpeg_encodes",
        services=(Service.STEREO, Service.DATILASERANDIMG),
    ),
    "left": ViewSpec(_left, needs_frame=True, needs_laser=False, counter="jpeg_encodes_left"),
    "laser": ViewSpec(
        _laser_map,
        needs_frame=False,
        needs_laser=True,
        counter="jpeg_encodes_laser",
        services=(Service.LASER,),
    ),
    "laserimg": ViewSpec(
        _laserimg,
        needs_frame=True,
        needs_laser=True,
        counter="jpeg_encodes_laserimg",
        services=(Service.LASERIMG,),
    ),
}
VIEW_NAMES: tuple[View, ...] = tuple(VIEWS)
"""The views in the order the index page and the errors list them."""
SERVICE_VIEWS: dict[Service, View] = {
    service: name for name, spec in VIEWS.items() for service in spec.services
}
"""The view whose JPEG answers each image service."""
