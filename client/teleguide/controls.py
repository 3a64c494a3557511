"""The console's controls: which key or button does what (thesis 5.8), in one table.

The page builds its key handling, its buttons and its legend from :data:`CONTROLS`; the
client turns a control's name into a move, a mode or an eye with :func:`control_of`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from client.fusion import Eye, Mode
from protocol.resources import Move

Action = Literal["move", "mode", "eye", "stop"]


@dataclass(frozen=True, slots=True)
class Control:
    """One control: its name, the keys that press it, what it does and its legend text."""

    name: str
    keys: tuple[str, ...]
    action: Action
    value: str
    legend: str
    button: str

    def to_dict(self) -> dict[str, Any]:
        """The page's form of the control."""
        return asdict(self)


CONTROLS: tuple[Control, ...] = (
    Control("fow", ("ArrowUp", "w", "W"), "move", Move.FORWARD.value, "forward one step", "\u25b2"),
    Control("lft", ("ArrowLeft", "a", "A"), "move", Move.LEFT.value, "turn left", "\u25c0"),
    Control("bak", ("ArrowDown", "s", "S"), "move", Move.BACKWARD.value, "back one step", "\u25bc"),
    Control("rgh", ("ArrowRight", "d", "D"), "move", Move.RIGHT.value, "turn right", "\u25b6"),
    Control("stop", (" ",), "stop", "", "stop repeating", "stop"),
    Control("mode1", ("1",), "mode", Mode.COLORS_AND_LINES.value, "colors and lines", "1"),
    Control("mode2", ("2",), "mode", Mode.LINES.value, "lines", "2"),
    Control("mode3", ("3",), "mode", Mode.COLORS.value, "colors", "3"),
    Control("eye", ("e", "E"), "eye", "cycle", f"eye: {', '.join(Eye)}", "E"),
)
"""Arrows and W/A/S/D move (held: repeated), 1/2/3 the thesis's modes, E the eye."""

EYE_CYCLE = tuple(Eye)
"""E goes through every eye choice of the fusion, in the order :class:`Eye` names them."""
_BY_NAME = {control.name: control for control in CONTROLS}


def control_of(name: str) -> Control:
    """The control called ``name``; ``KeyError`` naming the valid ones otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown control {name!r}; valid: {', '.join(_BY_NAME)}") from None


def next_eye(eye: Eye) -> Eye:
    """The eye after ``eye`` in :data:`EYE_CYCLE`."""
    return EYE_CYCLE[(EYE_CYCLE.index(eye) + 1) % len(EYE_CYCLE)]
