"""``/diagnostics`` from the robot's ``/status.json`` (pure): what an operator watching in
Foxglove must know is wrong before driving.

Three ``diagnostic_msgs/DiagnosticStatus``, their values as ``/status.json`` names them:
``morduc laser`` (its age and stale flag, its error, the nearest return; ERROR with an error
or no scan, WARN when stale), ``morduc camera`` (its error and frame rate; ERROR with an
error) and ``morduc lms200`` (the LMS200 driver's counters, where the laser is one; WARN
when the driver reports an error). A part the document lacks is STALE with "not reported".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from client.ros import messages

OK, WARN, ERROR, STALE = 0, 1, 2, 3
"""``diagnostic_msgs/DiagnosticStatus`` levels."""


def _at(document: object, *path: str) -> object:
    for key in path:
        if not isinstance(document, Mapping):
            return None
        document = document.get(key)
    return document


def _flat(prefix: str, value: object) -> dict[str, object]:
    if isinstance(value, Mapping):
        out: dict[str, object] = {}
        for key, inner in value.items():
            out.update(_flat(f"{prefix}.{key}" if prefix else str(key), inner))
        return out
    return {prefix: value}


@dataclass(frozen=True, slots=True)
class Part:
    """One status: its name and the ``/status.json`` values it shows."""

    name: str
    values: Mapping[str, tuple[str, ...]]


LASER = Part(
    "morduc laser",
    {
        "age_ms": ("robot", "laser", "age_ms"),
        "stale": ("robot", "laser", "stale"),
        "error": ("robot", "laser", "error"),
        "min_mm": ("robot", "laser", "min_mm"),
        "laser": ("robot", "sources", "laser"),
        "laser_mode": ("robot", "sources", "laser_mode"),
    },
)
CAMERA = Part(
    "morduc camera",
    {
        "error": ("robot", "camera_error"),
        "frame_rate_hz": ("robot", "frame_rate_hz"),
        "camera": ("robot", "sources", "camera"),
    },
)


def _level_of_laser(values: Mapping[str, object]) -> tuple[int, str]:
    if values["error"]:
        return ERROR, f"laser error: {values['error']}"
    if values["age_ms"] is None:
        return ERROR, "no laser scan"
    if values["stale"]:
        return WARN, f"laser stale: {values['age_ms']} ms old"
    return OK, f"laser scan {values['age_ms']} ms old"


def _level_of_camera(values: Mapping[str, object]) -> tuple[int, str]:
    if values["error"]:
        return ERROR, f"camera error: {values['error']}"
    return OK, f"camera at {values['frame_rate_hz']} Hz"


def statuses(status: object, hardware_id: str) -> list[messages.DiagnosticStatus]:
    """The ``/diagnostics`` statuses of one ``/status.json`` document."""
    out = []
    for part, judge in ((LASER, _level_of_laser), (CAMERA, _level_of_camera)):
        values = {key: _at(status, *path) for key, path in part.values.items()}
        if _at(status, "robot") is None:
            level, message = STALE, "not reported"
        else:
            level, message = judge(values)
        out.append(
            messages.DiagnosticStatus(
                level, part.name, message, hardware_id, messages.key_values(values)
            )
        )
    laser_name = _at(status, "robot", "sources", "laser")
    if isinstance(laser_name, str) and "lms200" in laser_name:
        device = _at(status, "robot", "laser", "device")
        counters = _flat("", device) if isinstance(device, Mapping) else {}
        error = counters.get("error") or counters.get("last_error")
        level, message = (WARN, f"LMS200: {error}") if error else (OK, "LMS200 counters")
        if not counters:
            level, message = STALE, "not reported"
        out.append(
            messages.DiagnosticStatus(
                level, "morduc lms200", message, hardware_id, messages.key_values(counters)
            )
        )
    return out
