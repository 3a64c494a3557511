"""What a source string's argument and options set: each backend's table of keys to the
settings fields they override, and the settings with every spec's values in force.

A value is checked by the settings field it overrides (its type, range and validator), so
``sim?fps=0`` fails as ``--fps 0`` does, and the error names the key, the value and what
was expected. A spec's value wins over the flag's; two specs giving one setting two values
(``--camera sim:lab --drive sim:corridor``: one simulated world, one scene) is an error
naming both.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from server.config import ServerSettings
from server.errors import SourceSpecError
from server.sources.spec import SourceSpec


@dataclass(frozen=True, slots=True)
class Options:
    """One backend's options.

    ``keys`` maps each option key to the :class:`ServerSettings` field it overrides;
    ``argument`` is the field the spec's argument sets (``sim:corridor``: ``scene``), if any;
    ``own_query`` leaves the query to the backend itself (the LMS200's port URL), which
    ``note`` then describes for ``--help``.
    """

    keys: Mapping[str, str] = field(default_factory=dict)
    argument: str | None = None
    own_query: bool = False
    note: str = ""

    def help(self) -> str:
        """What the spec takes after ``?``, for ``--help``."""
        return self.note or ", ".join(self.keys)

    def given(self, where: str, spec: SourceSpec) -> dict[str, tuple[str, str]]:
        """``field -> (key, text)`` that ``spec`` sets; ``where`` names it in errors."""
        if self.own_query:
            return {}
        values: dict[str, tuple[str, str]] = {}
        if self.argument is not None and spec.argument:
            values[self.argument] = (self.argument, spec.argument)
        seen: set[str] = set()
        for key, text in spec.options:
            if key not in self.keys:
                takes = f"takes {', '.join(self.keys)}" if self.keys else "takes no options"
                raise SourceSpecError(f"{where}: unknown option {key!r}; {spec.scheme} {takes}")
            if key in seen:
                raise SourceSpecError(f"{where}: option {key!r} given twice")
            seen.add(key)
            values[self.keys[key]] = (key, text)
        return values


NO_OPTIONS = Options()


@dataclass(frozen=True, slots=True)
class Given:
    """One spec of the server's settings, with the options its backend takes."""

    where: str
    """How errors name it: ``camera 'sim:corridor?seed=5'``."""
    spec: SourceSpec
    options: Options


def _checked(base: dict[str, Any], given: Given) -> dict[str, tuple[str, Any]]:
    """``field -> (key, value)`` of ``given``, each value checked by its settings field."""
    texts = given.options.given(given.where, given.spec)
    if not texts:
        return {}
    try:
        checked = ServerSettings.model_validate(
            {**base, **{name: text for name, (_, text) in texts.items()}}
        )
    except ValidationError as err:
        first = err.errors()[0]
        name = str(first["loc"][0]) if first["loc"] else ""
        key, text = texts.get(name, (name, first.get("input")))
        why = first["msg"].removeprefix("Value error, ")
        raise SourceSpecError(f"{given.where}: {key}={text!r}: {why}") from err
    return {name: (key, getattr(checked, name)) for name, (key, _) in texts.items()}


def settings_with(settings: ServerSettings, specs: Sequence[Given]) -> ServerSettings:
    """``settings`` with what each of ``specs`` sets in force (``settings`` itself if none).

    Raises :class:`SourceSpecError` for an option the backend does not take, a bad value,
    or two specs giving one setting different values.
    """
    base = settings.model_dump()
    chosen: dict[str, tuple[Any, Given, str]] = {}
    for given in specs:
        for name, (key, value) in _checked(base, given).items():
            if name in chosen and chosen[name][0] != value:
                first_value, first, first_key = chosen[name]
                raise SourceSpecError(
                    f"{first.where} and {given.where} disagree: {first_key}={first_value!r} "
                    f"against {key}={value!r}; the robot has one {name}"
                )
            chosen[name] = (value, given, key)
    if not chosen:
        return settings
    return settings.model_copy(update={name: value for name, (value, _, _) in chosen.items()})
