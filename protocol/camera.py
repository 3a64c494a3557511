"""The stereo head's camera model as ``/camera.json`` carries it: what registers laser on video.

Per eye the pinhole intrinsics of the rectified image (pixels: ``fx``, ``fy``, ``cx``,
``cy``, the image size), the baseline, and where the head sits relative to the laser: its
optical centre ``head_forward_mm`` ahead of the laser's centre, ``head_height_mm`` above the
floor, and the laser plane ``laser_height_mm`` above the floor. The head is centred on the
robot's axis: the left eye is half a baseline left of it, the right eye half a baseline right.

Shared by the server (which publishes it), the client (which fuses with it and saves it
beside a recording) and the tests. :func:`parse_camera_model` raises
:class:`CameraModelError` naming what was wrong.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from protocol.errors import JsonError, ProtocolError
from protocol.jsondoc import MAX_JSON_BYTES, parse_json_object

CAMERA_MODEL_PATH = "/camera.json"
CAMERA_MODEL_FILE = "camera.json"
"""Its name beside a recording."""


class CameraModelError(ProtocolError):
    """A ``camera.json`` document that is not JSON or not a valid camera model."""


class EyeSide(enum.StrEnum):
    """One eye of the stereo head."""

    LEFT = "left"
    RIGHT = "right"


class EyeIntrinsics(BaseModel):
    """One rectified eye's pinhole model, in pixels."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    width: int = Field(gt=0, description="image width, px")
    height: int = Field(gt=0, description="image height, px")
    fx: float = Field(gt=0, description="focal length along the rows, px")
    fy: float = Field(gt=0, description="focal length along the columns, px")
    cx: float = Field(description="principal point, column")
    cy: float = Field(description="principal point, row")


class StereoHeadModel(BaseModel):
    """The whole ``/camera.json`` document."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    left: EyeIntrinsics
    right: EyeIntrinsics
    baseline_mm: float = Field(gt=0, description="distance between the eyes' optical centres")
    head_forward_mm: float = Field(description="the head's optical centre ahead of the laser")
    head_height_mm: float = Field(gt=0, description="the head's optical centre above the floor")
    laser_height_mm: float = Field(ge=0, description="the laser plane above the floor")

    def eye(self, side: EyeSide) -> EyeIntrinsics:
        """The intrinsics of one eye."""
        return self.left if side is EyeSide.LEFT else self.right

    def eye_left_mm(self, side: EyeSide) -> float:
        """How far left of the laser's axis an eye's optical centre sits."""
        half = self.baseline_mm / 2.0
        return half if side is EyeSide.LEFT else -half


@dataclass(frozen=True, slots=True)
class CameraInfoFields:
    """The fields of a ``sensor_msgs/CameraInfo`` for one image (row-major matrices).

    The eyes are rectified, so ``d`` is zero (``plumb_bob``) and ``r`` the identity; ``p``
    carries the stereo pair: ``p[3]`` is ``-fx * baseline`` in metres for the right eye, 0 for
    the left. All zeros in ``k`` means uncalibrated (ROS's convention).
    """

    width: int
    height: int
    k: tuple[float, ...]
    p: tuple[float, ...]
    d: tuple[float, ...] = (0.0,) * 5
    r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    distortion_model: str = "plumb_bob"

    @classmethod
    def uncalibrated(cls, width: int, height: int) -> CameraInfoFields:
        """An image of this size whose camera model is not known."""
        return cls(width, height, (0.0,) * 9, (0.0,) * 12, d=(), r=(0.0,) * 9)


def camera_info(
    model: StereoHeadModel, side: EyeSide, width: int | None = None
) -> CameraInfoFields:
    """One eye's ``CameraInfo``; ``width`` widens the image (the side-by-side frame: the
    left eye's model then places a point in its left half).

    >>> eye = EyeIntrinsics(width=640, height=480, fx=400.0, fy=400.0, cx=319.5, cy=239.5)
    >>> head = StereoHeadModel(left=eye, right=eye, baseline_mm=120.0, head_forward_mm=100.0,
    ...                        head_height_mm=1000.0, laser_height_mm=300.0)
    >>> camera_info(head, EyeSide.RIGHT).p[3]
    -48.0
    """
    eye = model.eye(side)
    tx = -eye.fx * model.baseline_mm / 1000.0 if side is EyeSide.RIGHT else 0.0
    k = (eye.fx, 0.0, eye.cx, 0.0, eye.fy, eye.cy, 0.0, 0.0, 1.0)
    p = (eye.fx, 0.0, eye.cx, tx, 0.0, eye.fy, eye.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
    return CameraInfoFields(eye.width if width is None else width, eye.height, k, p)


def build_camera_model(model: StereoHeadModel) -> str:
    """The model as strict JSON text."""
    return json.dumps(model.model_dump(mode="json"), indent=1, allow_nan=False) + "\n"


def parse_camera_model(
    data: bytes | str, what: str = "camera model", max_bytes: int = MAX_JSON_BYTES
) -> StereoHeadModel:
    """Read a ``camera.json`` document (bounded: :func:`protocol.jsondoc.parse_json`);
    :class:`CameraModelError` names ``what`` and what is wrong."""
    try:
        document = parse_json_object(data, what, max_bytes=max_bytes)
    except JsonError as err:
        raise CameraModelError(str(err)) from err
    try:
        return StereoHeadModel.model_validate(document)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'document'}: {e['msg']}" for e in err.errors()
        )
        raise CameraModelError(f"{what}: {problems}") from err
