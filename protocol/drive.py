"""The drive's model as ``/drive.json`` carries it: the base and its encoders.

A differential drive integrates odometry from two wheel encoders. What makes that odometry
uncertain is each wheel's travel: counted in whole pulses (``mm_per_pulse`` of travel each)
and, on a real floor, slipping by a fraction of it (``slip_sigma``, one standard deviation).
A client turns those into a pose covariance that grows with the distance driven (the bags'
``/odom``). The hull and the steps are there for whoever draws or plans the robot.

Shared by the server (which publishes it) and the client; :func:`parse_drive_model` raises
:class:`DriveModelError` naming what was wrong.
"""

from __future__ import annotations

import json

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from protocol.errors import JsonError, ProtocolError
from protocol.jsondoc import MAX_JSON_BYTES, parse_json_object

DRIVE_MODEL_PATH = "/drive.json"


class DriveModelError(ProtocolError):
    """A ``drive.json`` document that is not JSON or not a valid drive model."""


class DriveModel(BaseModel):
    """The whole ``/drive.json`` document."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    radius_mm: float = Field(gt=0, description="the round hull's radius")
    wheelbase_mm: float = Field(gt=0, description="between the wheels' contact points")
    mm_per_pulse: float = Field(gt=0, description="wheel travel of one encoder pulse")
    slip_sigma: float = Field(
        ge=0, le=1, description="a wheel's slip, one standard deviation, as a share of its travel"
    )
    step_mm: float = Field(gt=0, description="one fow or bak step")
    step_deg: float = Field(gt=0, description="one lft or rgh turn")

    def wheel_variance_mm2(self, travel_mm: float) -> float:
        """The variance of one wheel's measured travel over a step of ``travel_mm``: its
        slip and the rounding to whole pulses (uniform over one pulse).

        >>> DriveModel(radius_mm=250, wheelbase_mm=400, mm_per_pulse=1.2, slip_sigma=0.01,
        ...            step_mm=100, step_deg=10).wheel_variance_mm2(100.0)
        1.12
        """
        return (self.slip_sigma * travel_mm) ** 2 + self.mm_per_pulse**2 / 12.0


def build_drive_model(model: DriveModel) -> str:
    """The model as strict JSON text."""
    return json.dumps(model.model_dump(mode="json"), indent=1, allow_nan=False) + "\n"


def parse_drive_model(
    data: bytes | str, what: str = "drive model", max_bytes: int = MAX_JSON_BYTES
) -> DriveModel:
    """Read a ``drive.json`` document (bounded: :func:`protocol.jsondoc.parse_json`);
    :class:`DriveModelError` names ``what`` and what is wrong."""
    try:
        document = parse_json_object(data, what, max_bytes=max_bytes)
    except JsonError as err:
        raise DriveModelError(str(err)) from err
    try:
        return DriveModel.model_validate(document)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'document'}: {e['msg']}" for e in err.errors()
        )
        raise DriveModelError(f"{what}: {problems}") from err
