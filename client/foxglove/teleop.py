"""A ``geometry_msgs/Twist`` from a Foxglove client as one Morduc step (pure).

Each message is one step: ``linear.x > 0`` is ``fow``, ``< 0`` ``bak``; else ``angular.z > 0``
is ``lft`` (counter-clockwise, REP 103), ``< 0`` ``rgh``; zero (or not a number) is no move.
The encodings a client may publish in are :data:`DECODERS`' keys.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from client.ros import messages
from client.ros.topics import TWIST
from protocol.errors import JsonError, ProtocolError
from protocol.jsondoc import parse_json_object
from protocol.resources import Move

CMD_VEL = "/cmd_vel"
MAX_TWIST_BYTES = 4096
"""A ``/cmd_vel`` message longer than this is refused unread (a Twist is 52 bytes of CDR)."""
TWIST_NAMES = frozenset({TWIST, "geometry_msgs/Twist"})
"""The schema names a ``/cmd_vel`` channel may carry (ROS 2's and ROS 1's spelling)."""


class TeleopError(ProtocolError):
    """A ``/cmd_vel`` message that is not a Twist."""


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TeleopError(f"{name} is {value!r:.40}: not a number")
    return float(value)


def twist_from_json(data: bytes) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a JSON Twist (missing parts are zero).

    >>> twist_from_json(b'{"linear": {"x": 0.2}, "angular": {"z": 0}}')
    (0.2, 0.0)
    """
    try:
        document = parse_json_object(data, CMD_VEL, max_bytes=MAX_TWIST_BYTES)
    except JsonError as err:
        raise TeleopError(str(err)) from err
    parts = []
    for part, axis in (("linear", "x"), ("angular", "z")):
        vector = document.get(part, {})
        if not isinstance(vector, Mapping):
            raise TeleopError(f"cmd_vel {part} is {vector!r:.40}: not an object")
        parts.append(_number(vector.get(axis, 0.0), f"{part}.{axis}"))
    return parts[0], parts[1]


def twist_from_cdr(data: bytes) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a CDR-encoded ``geometry_msgs/msg/Twist``."""
    try:
        twist = messages.deserialize(data, TWIST)
    except Exception as err:  # rosbags raises assorted errors on bytes that are no Twist
        raise TeleopError(f"cmd_vel is not a CDR Twist: {type(err).__name__}: {err}") from err
    assert isinstance(twist, messages.Twist)
    return float(twist.linear.x), float(twist.angular.z)


DECODERS: Mapping[str, Callable[[bytes], tuple[float, float]]] = {
    "json": twist_from_json,
    "cdr": twist_from_cdr,
}
"""``/cmd_vel`` encodings the bridge advertises, and how each is read."""


def move_of(linear_x: float, angular_z: float) -> Move | None:
    """The step a Twist asks for; ``None`` for none.

    >>> move_of(0.1, 1.0), move_of(-0.1, 0.0), move_of(0.0, 0.5), move_of(0.0, -0.5)
    (<Move.FORWARD: 'fow'>, <Move.BACKWARD: 'bak'>, <Move.LEFT: 'lft'>, <Move.RIGHT: 'rgh'>)
    >>> move_of(0.0, 0.0), move_of(float("nan"), 0.0)
    (None, None)
    """
    if linear_x > 0:
        return Move.FORWARD
    if linear_x < 0:
        return Move.BACKWARD
    if angular_z > 0:
        return Move.LEFT
    if angular_z < 0:
        return Move.RIGHT
    return None
