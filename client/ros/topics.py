"""Every topic the robot is published on, its message type, and how a user picks them.

``--topics`` names topics by their key (``scan,odom,left``); a camera's ``camera_info``
goes with its image, ``/tf_static`` is always there. ``--max-rate HZ`` thins each sensor
topic to at most HZ messages a second by their stamps; verdicts, diagnostics and
``/tf_static`` are never thinned.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

LASER_SCAN = "sensor_msgs/msg/LaserScan"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
UINT16 = "std_msgs/msg/UInt16"
STRING = "std_msgs/msg/String"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TWIST = "geometry_msgs/msg/Twist"

CAMERAS = ("left", "right", "stereo", "augmented")
"""Image topics by key: each eye, the side-by-side frame as served, the fused frame."""


class TopicError(ValueError):
    """``--topics`` names a topic that does not exist."""


@dataclass(frozen=True, slots=True)
class Topic:
    """One topic: its name and message type, the ``--topics`` key that picks it."""

    name: str
    msgtype: str
    pick: str
    latched: bool = False
    thinned: bool = True


def _camera_topics(camera: str) -> dict[str, Topic]:
    base = f"/camera/{camera}" if camera != "augmented" else "/augmented"
    return {
        camera: Topic(f"{base}/image_raw/compressed", COMPRESSED_IMAGE, camera),
        f"{camera}_info": Topic(f"{base}/camera_info", CAMERA_INFO, camera),
    }


TOPICS: dict[str, Topic] = {
    "scan": Topic("/scan", LASER_SCAN, "scan"),
    "stereo_scan": Topic("/stereo_scan", LASER_SCAN, "stereo_scan"),
    "odom": Topic("/odom", ODOMETRY, "odom"),
    "tf": Topic("/tf", TF_MESSAGE, "tf"),
    "tf_static": Topic("/tf_static", TF_MESSAGE, "tf_static", latched=True, thinned=False),
    "bumpers": Topic("/bumpers", UINT16, "bumpers"),
    "motion": Topic("/motion", STRING, "motion", thinned=False),
    "diagnostics": Topic("/diagnostics", DIAGNOSTIC_ARRAY, "diagnostics", thinned=False),
    **{key: topic for camera in CAMERAS for key, topic in _camera_topics(camera).items()},
}
"""Every topic by the key its messages are made under."""

PICKS = tuple(dict.fromkeys(t.pick for t in TOPICS.values() if t.pick != "tf_static"))
"""What ``--topics`` may name."""
DEFAULT_PICKS = frozenset(
    ("scan", "stereo_scan", "odom", "tf", "bumpers", "motion", "left", "right", "augmented")
)
"""A bag's topics unless ``--topics`` says otherwise: the side-by-side frame is there as
its eyes (cut from it without re-encoding), not a second time."""
LIVE_PICKS = DEFAULT_PICKS | {"diagnostics"}
"""The live bridge's: the bag's and ``/diagnostics``."""


def parse_topics(words: str | Iterable[str]) -> frozenset[str]:
    """The picks of ``--topics`` (``scan,odom`` or a list of words; ``all`` for every one).

    >>> sorted(parse_topics("scan, /odom"))
    ['odom', 'scan']
    """
    items = [words] if isinstance(words, str) else list(words)
    names = [name for item in items for name in item.replace(",", " ").split()]
    by_name = {t.name: t.pick for t in TOPICS.values()}
    picked: set[str] = set()
    for name in names:
        if name == "all":
            picked.update(PICKS)
        elif name in PICKS:
            picked.add(name)
        elif name in by_name and by_name[name] != "tf_static":
            picked.add(by_name[name])
        else:
            raise TopicError(f"unknown topic {name!r}: choose from {', '.join(PICKS)} or all")
    if not picked:
        raise TopicError(f"--topics names no topic: choose from {', '.join(PICKS)} or all")
    return frozenset(picked)


class Thinning:
    """At most ``max_rate_hz`` messages a second per thinned topic, by stamp; ``None``: all.

    >>> thin = Thinning(10.0)
    >>> [thin.keep(TOPICS["scan"], ns) for ns in (0, 50_000_000, 100_000_000)]
    [True, False, True]
    """

    def __init__(self, max_rate_hz: float | None = None) -> None:
        if max_rate_hz is not None and not (max_rate_hz > 0 and max_rate_hz < float("inf")):
            raise ValueError(f"max_rate_hz must be a positive finite number, got {max_rate_hz!r}")
        self.period_ns = None if max_rate_hz is None else round(1e9 / max_rate_hz)
        self._last: dict[str, int] = {}

    def keep(self, topic: Topic, stamp_ns: int) -> bool:
        """Whether a message of ``topic`` stamped ``stamp_ns`` is kept (then counted)."""
        if self.period_ns is None or not topic.thinned:
            return True
        last = self._last.get(topic.name)
        if last is not None and 0 <= stamp_ns - last < self.period_ns:
            return False
        self._last[topic.name] = stamp_ns
        return True
