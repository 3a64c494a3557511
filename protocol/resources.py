"""The Morduc resource grammar: ``/<service>[.<move>].<ext>`` (docs/protocol.md section 1)."""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field

from protocol.errors import ResourceError


class Service(enum.StrEnum):
    """The services of the Morduc server (thesis table 4.2), plus ours."""

    STEREO = "stereo"
    LASER = "laser"
    LASERIMG = "laserimg"
    DATILASERANDIMG = "datilaserandimg"
    STEREOLASER = "stereolaser"  # ours: the stereo-derived scan as laser.txt does it


class Move(enum.StrEnum):
    """One step of the robot, applied before the sensors are read for the reply."""

    FORWARD = "fow"
    BACKWARD = "bak"
    LEFT = "lft"
    RIGHT = "rgh"


class Extension(enum.StrEnum):
    """The resource's extension: an image or a text body."""

    JPG = "jpg"
    TXT = "txt"


@dataclass(frozen=True, slots=True)
class Parts:
    """What a reply to a resource carries (thesis table 4.2)."""

    laser_map: bool
    image: bool
    laser_data: bool
    odometry: bool


# Thesis table 4.2, in its column order: laser map, image, laser data, odometry.
_PARTS: dict[tuple[Service, Extension], Parts] = {
    (Service.STEREO, Extension.JPG): Parts(False, True, False, True),
    (Service.LASER, Extension.JPG): Parts(True, False, False, True),
    (Service.LASERIMG, Extension.JPG): Parts(True, True, False, True),
    (Service.LASER, Extension.TXT): Parts(False, False, True, False),
    (Service.DATILASERANDIMG, Extension.JPG): Parts(False, True, True, True),
    (Service.STEREOLASER, Extension.TXT): Parts(False, False, True, False),
}

VALID_FORMS = (
    "valid forms: /<service>[.<move>].<ext> with "
    + ", ".join(f"{s.value}.{e.value}" for s, e in _PARTS)
    + "; <move> one of "
    + ", ".join(m.value for m in Move)
    + " (case-insensitive)"
)

# "/stereo.fow.jpg", "/datilaserandImg.MOV.jpg": one path segment, two or three dotted words.
_RESOURCE = re.compile(r"/?(?P<service>[A-Za-z]+)(?:\.(?P<move>[A-Za-z]+))?\.(?P<ext>[A-Za-z]+)")


@dataclass(frozen=True, slots=True)
class Resource:
    """One Morduc resource: a service, an optional move and an extension."""

    service: Service
    move: Move | None
    extension: Extension
    name: str = field(init=False, repr=False, compare=False)
    """The canonical lower-case name, e.g. ``datilaserandimg.fow.jpg`` (made once: the
    server keys each frame's replies by it)."""

    def __post_init__(self) -> None:
        if (self.service, self.extension) not in _PARTS:
            raise ResourceError(
                f"no resource {self.service.value}.{self.extension.value}; {VALID_FORMS}"
            )
        object.__setattr__(self, "name", build_resource(self).lstrip("/"))

    @property
    def parts(self) -> Parts:
        """What a reply to this resource carries."""
        return _PARTS[(self.service, self.extension)]

    @property
    def content_type(self) -> str:
        """The reply's ``Content-Type``."""
        return "image/jpeg" if self.extension is Extension.JPG else "text/plain"

    def without_move(self) -> Resource:
        """The same resource with no movement."""
        return Resource(self.service, None, self.extension)


def all_resources() -> list[Resource]:
    """Every valid resource: each service with no move and with each move."""
    return [Resource(s, m, e) for s, e in _PARTS for m in (None, *Move)]


def parse_resource(path: str) -> Resource:
    """Parse a request path such as ``/datilaserandImg.fow.jpg`` (case-insensitive).

    A query string is ignored. Raises :class:`ResourceError` naming what was wrong.
    """
    return parse_path(path.split("?", 1)[0].split("#", 1)[0])


def parse_path(path: str) -> Resource:
    """Parse an already decoded request path, with no query: ``/laser.fow.txt``.

    Every character must be the grammar's: a ``?`` or ``#`` that arrived percent-encoded
    (``/laser.fow.txt%3fx``) is part of the path, not the start of a query, and is refused.
    """
    match = _RESOURCE.fullmatch(path)
    if match is None:
        raise ResourceError(f"illegal resource {path!r}; {VALID_FORMS}")
    try:
        service = Service(match["service"].lower())
    except ValueError:
        raise ResourceError(f"unknown service {match['service']!r}; {VALID_FORMS}") from None
    move = None
    if match["move"] is not None:
        try:
            move = Move(match["move"].lower())
        except ValueError:
            raise ResourceError(f"unknown move {match['move']!r}; {VALID_FORMS}") from None
    try:
        extension = Extension(match["ext"].lower())
    except ValueError:
        raise ResourceError(f"unknown extension {match['ext']!r}; {VALID_FORMS}") from None
    return Resource(service, move, extension)


def build_resource(resource: Resource) -> str:
    """The request path of ``resource``, e.g. ``/laser.bak.txt``."""
    middle = f".{resource.move.value}" if resource.move is not None else ""
    return f"/{resource.service.value}{middle}.{resource.extension.value}"
