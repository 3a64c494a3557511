"""The one error tree of the Morduc codec: every error names the input that was wrong."""


class ProtocolError(ValueError):
    """Anything on the wire that does not follow the Morduc protocol."""


class ResourceError(ProtocolError):
    """A request path outside the resource grammar (the server answers 404)."""


class HeaderError(ProtocolError):
    """A malformed ``Server: Morduc/...`` or ``Data: Laser/...`` header."""


class LaserDataError(HeaderError):
    """Laser data that is not exactly 181 non-negative integer samples."""


class ReplyError(ProtocolError):
    """A raw HTTP reply that cannot be framed or lacks a part its resource needs."""


class StatusError(ReplyError):
    """A well-framed reply whose status is not 200: the server refused (403, 404, 429, 503)."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


class TelegramError(ProtocolError):
    """A SICK LMS200 serial telegram that cannot be built or decoded."""


class JsonError(ProtocolError):
    """A JSON document (``/camera.json``, ``/status.json``...) that cannot be used: not JSON,
    nested too deep, a number too long or not finite (:mod:`protocol.jsondoc`)."""


class JsonSizeError(JsonError):
    """A JSON document over its byte limit, announced or received."""

    def __init__(self, message: str, limit: int) -> None:
        super().__init__(message)
        self.limit = limit
