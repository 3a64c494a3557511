"""The console's options: one model for the flags, ``--config`` and the page's options form.

:class:`TeleguideConfig` is the client's :class:`~client.config.ClientConfig` plus the
console's own keys (``[teleguide]`` table of ``--config``). The options panel is generated
from the same fields (:func:`form_fields`), a change is validated by the same model
(:func:`apply_changes`), and "Save" writes the TOML that ``--config`` reads (:func:`to_toml`).
"""

from __future__ import annotations

import argparse
import enum
import math
from pathlib import Path
from typing import Any, get_args

import annotated_types
from pydantic import Field, ValidationError, field_validator
from pydantic.fields import FieldInfo

from client.config import ClientConfig, validation_message
from client.fusion import FusionOptions
from client.plan import parse_server_url

TELEGUIDE_TABLE = "teleguide"
"""The ``--config`` table of the console's own keys."""


class TeleguideConfig(ClientConfig):
    """Everything ``morduc-client teleguide`` can be told."""

    host: str = Field(
        "127.0.0.1",
        max_length=253,
        pattern=r"^[A-Za-z0-9.:\-]+$",
        description="address the console listens on (loopback)",
    )
    port: int = Field(8090, ge=0, le=65535, description="port of the console (0: any free one)")
    repeat_hz: float = Field(
        5.0, gt=0, le=50, description="moves a second while a key or button is held"
    )
    max_pages: int = Field(
        8, ge=1, le=64, description="pages open at once; beyond it a page load is a 503"
    )

    @field_validator("url")
    @classmethod
    def _check_url(cls, url: str | None) -> str | None:
        return None if url is None else robot_url(url)


MAX_URL_LENGTH = 200


def robot_url(text: str) -> str:
    """The robot's base URL in its plain ASCII form, ``http://host[:port]``.

    An international host name is written in its ``xn--`` form (so a saved TOML reads back);
    credentials, a path, a query or a fragment are refused: the console talks to the robot's
    root, and a secret goes in ``token``.
    """
    if len(text) > MAX_URL_LENGTH:
        raise ValueError(f"the robot's URL is over {MAX_URL_LENGTH} characters")
    url = parse_server_url(text)
    if url.user is not None or url.password is not None:
        raise ValueError("the robot's URL takes no user or password (the move token: token)")
    if url.path not in ("", "/") or url.query_string or url.fragment:
        raise ValueError(f"the robot's URL is http://host[:port] alone, not {text!r}")
    host = (url.raw_host or "").lower()  # names are case-blind: one spelling, saved and read
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}" + ("" if url.explicit_port is None else f":{url.port}")


# The options panel, in the thesis's order (5.3-5.7): which form each field belongs to.
# Fusion options not listed here (new ones) appear under "Fusion" by themselves.
NETWORK_FIELDS = ("url", "token", "timeout", "backoff")
TELEGUIDE_FIELDS = ("repeat_hz", "jpeg_quality")
"""The console's editable non-fusion options (the others need a restart)."""
FIELD_GROUPS: dict[str, str] = {
    **dict.fromkeys(NETWORK_FIELDS, "Network"),
    "min_laser_dist_mm": "Laser",
    "max_laser_dist_mm": "Laser",
    "laser_disparity": "Laser",
    "object_threshold_mm": "Teleguide",
    "max_line_dist_mm": "Teleguide",
    "map_top_px": "Teleguide",
    "surface_height_px": "Teleguide",
    "mode": "Teleguide",
    "eye": "Teleguide",
    **dict.fromkeys(TELEGUIDE_FIELDS, "Teleguide"),
    "laser_left_deg": "Laser map alignment",
    "laser_right_deg": "Laser map alignment",
    "alpha": "Laser map alignment",
    "canny_blur_px": "Edge detection",
    "canny_low_threshold": "Edge detection",
    "canny_high_threshold": "Edge detection",
    "canny_aperture": "Edge detection",
    "edge_dilation": "Edge detection",
}
GROUP_ORDER = ("Network", "Laser", "Teleguide", "Laser map alignment", "Edge detection")
DEFAULT_GROUP = "Fusion"
FUSION_PREFIX = "fusion."
"""Form names of fusion options: ``fusion.<field>``; the others are the config's names."""

_BOUNDS: dict[type, tuple[str, str]] = {
    annotated_types.Ge: ("min", "ge"),
    annotated_types.Gt: ("min", "gt"),
    annotated_types.Le: ("max", "le"),
    annotated_types.Lt: ("max", "lt"),
}
"""The form's bound for each of pydantic's constraints (and the constraint's attribute)."""


def _field_form(name: str, info: FieldInfo, value: Any) -> dict[str, Any]:
    """How one field is edited: its kind (number, choice, text, secret), bounds and value."""
    annotation = info.annotation
    kinds = [kind for kind in get_args(annotation) if kind is not type(None)] or [annotation]
    kind = kinds[0]
    field: dict[str, Any] = {
        "name": name,
        "label": name.removeprefix(FUSION_PREFIX).replace("_", " "),
        "description": info.description or "",
        "group": FIELD_GROUPS.get(name.removeprefix(FUSION_PREFIX), DEFAULT_GROUP),
    }
    if isinstance(kind, type) and issubclass(kind, enum.Enum):
        field.update(kind="choice", choices=[member.value for member in kind])
    elif kind is bool:
        field.update(kind="choice", choices=["true", "false"])
    elif kind in (int, float):
        field.update(kind="number", step=1 if kind is int else "any")
        for bound in info.metadata:
            form_bound = _BOUNDS.get(type(bound))
            if form_bound is not None:
                field[form_bound[0]] = getattr(bound, form_bound[1])
    else:
        field.update(kind="secret" if name == "token" else "text")
    field["value"] = _form_value(value)
    return field


def _form_value(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if value is None:
        return ""
    return value


def form_fields(config: TeleguideConfig) -> list[dict[str, Any]]:
    """The options panel's fields, grouped in the thesis's order, with current values."""
    fields = [
        _field_form(name, TeleguideConfig.model_fields[name], getattr(config, name))
        for name in (*NETWORK_FIELDS, *TELEGUIDE_FIELDS)
    ]
    fields += [
        _field_form(FUSION_PREFIX + name, info, getattr(config.fusion, name))
        for name, info in FusionOptions.model_fields.items()
    ]
    order = {group: index for index, group in enumerate((*GROUP_ORDER, DEFAULT_GROUP))}
    fields.sort(key=lambda field: order[field["group"]])
    if config.token is not None:
        token = next(field for field in fields if field["name"] == "token")
        token["value"] = ""  # never sent to a page
        token["set"] = True
    return fields


class OptionsError(ValueError):
    """A change refused; ``errors`` maps each form name to why."""

    def __init__(self, errors: dict[str, str]) -> None:
        super().__init__("; ".join(f"{name}: {why}" for name, why in errors.items()))
        self.errors = errors


EDITABLE = frozenset((*NETWORK_FIELDS, *TELEGUIDE_FIELDS))


def apply_changes(config: TeleguideConfig, changes: dict[str, Any]) -> TeleguideConfig:
    """``config`` with the form's ``changes`` (form names to values), validated as a whole.

    Raises :class:`OptionsError` naming each refused field; nothing is applied then. An empty
    text for an optional field (the token) means "unset"; an omitted token stays as it is,
    unless the robot's URL changes: then it is cleared (it was given for the other robot).
    """
    top: dict[str, Any] = {}
    fusion: dict[str, Any] = {}
    unknown: dict[str, str] = {}
    for name, value in changes.items():
        bare = name.removeprefix(FUSION_PREFIX)
        if name.startswith(FUSION_PREFIX) and bare in FusionOptions.model_fields:
            fusion[bare] = value
        elif name in EDITABLE:
            top[name] = None if value == "" and name == "token" else value
        else:
            unknown[name] = "not an option of the console"
    if unknown:
        raise OptionsError(unknown)
    data = config.model_dump(exclude={"fusion"})
    if "url" in top and "token" not in top:
        top["token"] = None  # the token goes only to the robot it was given for
    data.update(top)
    fusion_data = {**config.fusion.model_dump(), **fusion}
    try:
        return TeleguideConfig.model_validate({**data, "fusion": fusion_data})
    except ValidationError as err:
        changed = [*top, *(FUSION_PREFIX + name for name in fusion)]
        raise OptionsError(_field_errors(err, changed)) from err


def _field_errors(err: ValidationError, changed: list[str]) -> dict[str, str]:
    """Each error under the form name of its field; a whole-model one under the changed ones."""
    errors: dict[str, str] = {}
    for error in err.errors():
        loc = [str(part) for part in error["loc"]]
        message = error["msg"].removeprefix("Value error, ")
        if loc and loc[0] == "fusion" and len(loc) > 1:
            names = [FUSION_PREFIX + loc[1]]
        elif loc and loc[0] != "fusion":
            names = [loc[0]]
        else:  # a check across fields (e.g. low above high): shown by each field it names
            named = [n for n in changed if n.removeprefix(FUSION_PREFIX) in message]
            names = named or changed or ["options"]
        for name in names:
            errors.setdefault(name, message)
    return errors or {"options": validation_message(err)}


SAVED_TOP = ("url", "timeout", "backoff", "jpeg_quality")
"""Keys every client command reads at the top level of ``--config``."""
SAVED_TELEGUIDE = ("host", "port", "repeat_hz", "max_pages")


def _toml_value(value: Any) -> str:
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value!r} has no TOML form here")
        return repr(value)
    return toml_string(str(value))


_TOML_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped,
    everything else as it is (TOML files are UTF-8)."""
    out = []
    for char in text:
        if char in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04X}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def to_toml(config: TeleguideConfig) -> str:
    """The ``--config`` file of ``config``: top-level keys, ``[teleguide]``, ``[fusion]``.

    The move token is left out (a secret does not belong in a saved file).
    """
    lines = ["# morduc-client teleguide --config FILE.toml (run and replay read [fusion] too)"]

    def table(keys: Any, values: Any) -> None:
        for key in keys:
            value = getattr(values, key)
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")

    table(SAVED_TOP, config)
    lines += ["", f"[{TELEGUIDE_TABLE}]"]
    table(SAVED_TELEGUIDE, config)
    lines += ["", "[fusion]"]
    table(FusionOptions.model_fields, config.fusion)
    return "\n".join(lines) + "\n"


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The console's own flags (the fusion flags and --out/--config are added beside them)."""
    parser.add_argument(
        "--url", metavar="URL", help="the Morduc server, e.g. http://127.0.0.1:8080"
    )
    parser.add_argument("--host", metavar="ADDR", help="address of the console (default 127.0.0.1)")
    parser.add_argument("--port", type=int, metavar="P", help="port of the console (default 8090)")
    parser.add_argument("--token", metavar="T", help="X-Morduc-Token sent with every move")
    parser.add_argument(
        "--repeat-hz",
        type=float,
        metavar="HZ",
        help="moves a second while a key is held (default 5, never above the robot's move rate)",
    )
    parser.add_argument("--backoff", type=float, metavar="S", help="first reconnect delay")
    parser.add_argument("--timeout", type=float, metavar="S", help="seconds to wait for a reply")
    parser.add_argument(
        "--rosbag", type=Path, metavar="DIR", help="write a ROS 2 bag (MCAP) of the drive as well"
    )
    parser.add_argument(
        "--max-pages",
        type=int,
        metavar="N",
        help="pages open at once (default 8); one more is answered 503",
    )
