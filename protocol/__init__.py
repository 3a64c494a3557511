"""Sans-IO codec of the Morduc teleguide wire protocol.

Pure functions and frozen models only: no sockets, no serial ports, no event loop.
The server, the client, the LMS200 driver and the tests all share it.
"""

from protocol.errors import (
    HeaderError,
    JsonError,
    JsonSizeError,
    LaserDataError,
    ProtocolError,
    ReplyError,
    ResourceError,
    StatusError,
    TelegramError,
)
from protocol.headers import (
    BEYOND_MAX,
    LASER_SAMPLES,
    NO_RETURN,
    LaserData,
    Odometry,
    build_data_header,
    build_server_header,
    is_no_return,
    parse_data_header,
    parse_server_header,
)
from protocol.resources import (
    Extension,
    Move,
    Resource,
    Service,
    build_resource,
    parse_path,
    parse_resource,
)

__all__ = [
    "BEYOND_MAX",
    "LASER_SAMPLES",
    "NO_RETURN",
    "Extension",
    "HeaderError",
    "JsonError",
    "JsonSizeError",
    "LaserData",
    "LaserDataError",
    "Move",
    "Odometry",
    "ProtocolError",
    "ReplyError",
    "Resource",
    "ResourceError",
    "Service",
    "StatusError",
    "TelegramError",
    "build_data_header",
    "build_resource",
    "build_server_header",
    "is_no_return",
    "parse_data_header",
    "parse_path",
    "parse_resource",
    "parse_server_header",
]
