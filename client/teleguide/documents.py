"""The robot's JSON documents the console reads, as bounded models: ``/status.json`` and
``/safety.json``.

Pure: bytes in, a model out. A field that is missing, not a finite number or out of its
bounds is left out (``None``) and named in the model's ``problems``; the rest of the document
still counts, so one bad value from the robot (``"move_rate": 1e999``) costs only itself.
"""

from __future__ import annotations

import copy
from typing import Any, Literal, TypeVar, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from protocol.errors import ProtocolError
from protocol.headers import TICK_WRAP

MAX_TEXT = 200
"""The longest verdict text (``X-Morduc-Motion``) the console takes from ``/safety.json``."""
_MAX_MM = 1.0e6
_MAX_HZ = 1000.0


class DocumentError(ProtocolError):
    """A robot document that is not a JSON object of the expected shape."""


class _Part(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore", allow_inf_nan=False)


class StatusRobot(_Part):
    """``/status.json``'s ``robot`` part, as far as the console reads it."""

    frame_rate_hz: float | None = Field(None, ge=0, le=_MAX_HZ)
    tick_count_ms: int | None = Field(None, ge=0, lt=TICK_WRAP)


class StatusSettings(_Part):
    """``/status.json``'s ``settings`` (shown to clients that may move the robot)."""

    fps: float | None = Field(None, gt=0, le=_MAX_HZ)
    move_rate: float | None = Field(None, gt=0, le=_MAX_HZ)
    step_mm: float | None = Field(None, gt=0, le=_MAX_MM)
    safety_stop_mm: float | None = Field(None, ge=0, le=_MAX_MM)
    robot_width_mm: float | None = Field(None, gt=0, le=_MAX_MM)
    path_margin_mm: float | None = Field(None, ge=0, le=_MAX_MM)


class RobotStatus(_Part):
    """What the console learns from ``/status.json``: rates, the step and the stop."""

    robot: StatusRobot = Field(default_factory=StatusRobot)
    settings: StatusSettings = Field(default_factory=StatusSettings)
    problems: tuple[str, ...] = ()
    """The fields left out, each with why."""


class SafetyMoves(_Part):
    """The verdict each move would get now: the exact ``X-Morduc-Motion`` text."""

    fow: str = Field(max_length=MAX_TEXT)
    bak: str = Field(max_length=MAX_TEXT)
    lft: str = Field(max_length=MAX_TEXT)
    rgh: str = Field(max_length=MAX_TEXT)


class SafetyNearest(_Part):
    """The return nearest the hull along the forward path, and which sensor saw it."""

    bearing_deg: float = Field(ge=-360, le=360)
    range_mm: float = Field(ge=0, le=_MAX_MM)
    source: Literal["laser", "stereo", "memory"]


class SafetyView(_Part):
    """``GET /safety.json`` (issue 31): the verdicts before the move, the clearance ahead."""

    moves: SafetyMoves
    clearance_mm: float | None = Field(None, ge=-_MAX_MM, le=_MAX_MM)
    """The hull's clearance along the forward path, mm (``None``: nothing in it)."""
    nearest: SafetyNearest | None = None
    problems: tuple[str, ...] = ()


ModelT = TypeVar("ModelT", bound=_Part)
_MAX_PASSES = 32
"""A document with more bad fields than this is refused as a whole."""


def read_document(value: object, model: type[ModelT], what: str) -> ModelT:
    """``value`` (parsed JSON) as ``model``, leaving out the fields that fail their bounds.

    Raises :class:`DocumentError` when ``value`` is not an object or a required field fails.
    """
    if not isinstance(value, dict):
        raise DocumentError(f"{what} is not a JSON object but {type(value).__name__}")
    data: dict[str, Any] = copy.deepcopy(value)
    data.pop("problems", None)
    problems: list[str] = []
    for _ in range(_MAX_PASSES):
        try:
            return model.model_validate({**data, "problems": tuple(problems)})
        except ValidationError as err:
            if not _drop_bad_fields(data, err, model, what, problems):
                raise DocumentError(f"{what}: {_first_problem(err)}") from err
    raise DocumentError(f"{what}: more than {_MAX_PASSES} bad fields")


def _drop_bad_fields(
    data: dict[str, Any],
    err: ValidationError,
    model: type[_Part],
    what: str,
    problems: list[str],
) -> bool:
    """Drop the smallest optional field around each failure; False when none may go."""
    for error in err.errors():
        loc = [str(part) for part in error["loc"]]
        depth = _drop_depth(model, loc)
        if depth is None:
            return False
        parent: Any = data
        for part in loc[: depth - 1]:
            parent = parent.get(part) if isinstance(parent, dict) else None
        if not isinstance(parent, dict) or loc[depth - 1] not in parent:
            return False
        del parent[loc[depth - 1]]
        problems.append(f"{what} {'.'.join(loc)}: {error['msg']}")
    return True


def _drop_depth(model: type[BaseModel], loc: list[str]) -> int | None:
    """How much of ``loc`` names the innermost field with a default (``None``: none has)."""
    found: int | None = None
    current: type[BaseModel] | None = model
    for depth, part in enumerate(loc, start=1):
        info = current.model_fields.get(part) if current is not None else None
        if info is None:
            break
        if not info.is_required():
            found = depth
        current = _model_in(info.annotation)
    return found


def _model_in(annotation: object) -> type[BaseModel] | None:
    """The model a field holds (``Model`` or ``Model | None``), if any."""
    for kind in (annotation, *get_args(annotation)):
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            return kind
    return None


def _first_problem(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "document"
    return f"{where}: {first['msg']}"


def robot_status(value: object) -> RobotStatus:
    """``/status.json`` as the console reads it."""
    return read_document(value, RobotStatus, "/status.json")


def safety_view(value: object) -> SafetyView:
    """``/safety.json`` as the console reads it."""
    return read_document(value, SafetyView, "/safety.json")
