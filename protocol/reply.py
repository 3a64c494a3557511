"""Whole Morduc replies as recorded on the wire: an incremental reader and a writer.

The reader is sans-IO in the manner of h11: ``feed`` bytes, then ``next_reply`` returns a
:class:`MorducReply` or ``None`` when it needs more bytes. It is hand-written rather than
h11 because recorded Morduc replies are legacy HTTP that h11 refuses on purpose: the
thesis's ``Content-Lenght`` spelling, and bodies framed by the end of the connection.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from protocol._grammar import MAX_NUMBER_DIGITS
from protocol.errors import HeaderError, ReplyError, StatusError
from protocol.headers import (
    LaserData,
    Odometry,
    build_data_header,
    build_server_header,
    parse_data_header,
    parse_server_header,
)
from protocol.names import DATA_HEADER, SERVER_HEADER, STEREO_LASER_HEADER
from protocol.resources import Resource

JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"
MAX_HEADER_BYTES = 64 * 1024
MAX_BODY_BYTES = 64 * 1024 * 1024

# RFC 9112: status-line = HTTP-version SP status-code SP [ reason-phrase ]
_STATUS_LINE = re.compile(r"HTTP/(?P<version>\d\.\d) (?P<status>\d{3})(?: (?P<reason>[^\r\n]*))?")
# RFC 9110 token; the thesis writes "Server:Morduc/..." with no space after the colon.
_HEADER_LINE = re.compile(
    r"(?P<name>[!#$%&'*+\-.^_`|~0-9A-Za-z]+):[ \t]*(?P<value>[^\r\n]*?)[ \t]*"
)
_CONTENT_LENGTH_NAMES = ("content-length", "content-lenght")  # thesis 4.2 spells it so


@dataclass(frozen=True, slots=True)
class MorducReply:
    """One HTTP reply from a Morduc server, with accessors for the resource's parts."""

    status: int
    reason: str
    headers: tuple[tuple[str, str], ...]
    body: bytes
    http_version: str = "1.1"
    _lower: dict[str, str] = field(init=False, repr=False, compare=False)
    _lasers: dict[str, LaserData | None] = field(init=False, repr=False, compare=False)
    """The scans parsed so far, by header: a reply is read by several parts of the client."""

    def __post_init__(self) -> None:
        lower: dict[str, str] = {}
        for name, value in self.headers:
            lower.setdefault(name.lower(), value)
        object.__setattr__(self, "_lower", lower)
        object.__setattr__(self, "_lasers", {})

    def _scan(self, name: str) -> LaserData | None:
        """The scan of header ``name`` (``None`` without one), parsed once."""
        if name not in self._lasers:
            value = self.header(name)
            self._lasers[name] = parse_data_header(value) if value is not None else None
        return self._lasers[name]

    def header(self, name: str) -> str | None:
        """The first header called ``name`` (case-insensitive), or ``None``."""
        return self._lower.get(name.lower())

    @property
    def content_type(self) -> str | None:
        """The media type without parameters, lower case (``image/jpeg``)."""
        value = self.header("content-type")
        return value.split(";", 1)[0].strip().lower() if value else None

    @property
    def odometry(self) -> Odometry | None:
        """The odometry of a ``Server: Morduc/...`` header; ``None`` when absent.

        A ``Server`` header of another product (``Python/3.11 aiohttp``) is not odometry.
        Raises :class:`HeaderError` for a malformed ``Morduc/`` header.
        """
        value = self.header(SERVER_HEADER)
        if value is None or not value.lower().startswith("morduc/"):
            return None
        return parse_server_header(value)

    @property
    def laser(self) -> LaserData | None:
        """The 181 samples of the ``Data`` header, else of a ``laser.txt`` body."""
        if self.header(DATA_HEADER) is not None:
            return self._scan(DATA_HEADER)
        if self.content_type == "text/plain" and self.body.lstrip().startswith(b"Laser/"):
            return parse_data_header(self.text or "")
        return None

    @property
    def stereo_laser(self) -> LaserData | None:
        """The stereo-derived scan of an ``X-Stereo-Laser`` header, when sent."""
        return self._scan(STEREO_LASER_HEADER)

    @property
    def image(self) -> bytes | None:
        """The JPEG body of an image reply, ``None`` for other content types."""
        return self.body if self.content_type == "image/jpeg" else None

    @property
    def text(self) -> str | None:
        """The body of a ``text/plain`` reply, decoded."""
        if self.content_type != "text/plain":
            return None
        try:
            return self.body.decode("ascii")
        except UnicodeDecodeError as err:
            raise ReplyError(f"text body is not ASCII at byte {err.start}") from err

    def check(self, resource: Resource) -> None:
        """Raise :class:`ReplyError` unless this reply carries every part ``resource`` needs."""
        name = resource.name
        if self.status != 200:
            raise StatusError(f"{name}: status {self.status} {self.reason}".rstrip(), self.status)
        parts = resource.parts
        try:
            if parts.odometry and self.odometry is None:
                raise ReplyError(f"{name}: no 'Server: Morduc/...' odometry header")
            if parts.laser_data and self.laser is None:
                raise ReplyError(f"{name}: no 'Data: Laser/...' header")
        except HeaderError as err:
            raise ReplyError(f"{name}: {err}") from err
        if self.content_type != resource.content_type:
            raise ReplyError(
                f"{name}: Content-Type {self.content_type!r}, expected {resource.content_type!r}"
            )
        if resource.content_type == "image/jpeg" and not (
            self.body.startswith(JPEG_SOI) and self.body.rstrip(b"\r\n\0").endswith(JPEG_EOI)
        ):
            raise ReplyError(
                f"{name}: body of {len(self.body)} bytes is not a JPEG "
                f"(starts {self.body[:4].hex(' ') or 'empty'})"
            )


def morduc_headers(
    resource: Resource, odometry: Odometry | None, laser: LaserData | None
) -> list[tuple[str, str]]:
    """The Morduc headers of a reply to ``resource``, in the thesis's order.

    ``Server`` where the resource carries odometry, ``Data`` where it carries laser data,
    then ``Content-Type``. Raises :class:`ReplyError` if a needed part is missing.
    """
    parts = resource.parts
    headers: list[tuple[str, str]] = []
    if parts.odometry:
        if odometry is None:
            raise ReplyError(f"{resource.name} needs odometry")
        headers.append((SERVER_HEADER, build_server_header(odometry)))
    if parts.laser_data:
        if laser is None:
            raise ReplyError(f"{resource.name} needs laser data")
        headers.append((DATA_HEADER, build_data_header(laser)))
    headers.append(("Content-Type", resource.content_type))
    return headers


def build_reply(
    body: bytes,
    headers: Iterable[tuple[str, str]],
    status: int = 200,
    reason: str = "OK",
) -> bytes:
    """Raw HTTP/1.1 reply bytes, always with a correct ``Content-Length``."""
    lines = [f"HTTP/1.1 {status} {reason}"]
    for name, value in headers:
        if name.lower() in _CONTENT_LENGTH_NAMES:
            continue
        if "\r" in value or "\n" in value or not _HEADER_LINE.fullmatch(f"{name}:{value}"):
            raise ReplyError(f"illegal header {name!r}: {value[:40]!r}")
        lines.append(f"{name}: {value}")
    lines.append(f"Content-Length: {len(body)}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + body


def build_morduc_reply(
    resource: Resource,
    body: bytes,
    odometry: Odometry | None = None,
    laser: LaserData | None = None,
    extra: Sequence[tuple[str, str]] = (),
) -> bytes:
    """A whole Morduc reply to ``resource`` as the server sends it."""
    return build_reply(body, [*morduc_headers(resource, odometry, laser), *extra])


@dataclass(frozen=True, slots=True)
class _Head:
    """A parsed status line and headers, and where the body starts."""

    status: int
    reason: str
    version: str
    headers: tuple[tuple[str, str], ...]
    body_start: int
    length: int | None
    """The body's length; ``None`` for a body that ends with the connection."""


class ReplyReader:
    """Incremental reader of raw HTTP replies (recorded files or a socket's bytes).

    ``feed`` any number of bytes, ``feed_eof`` at the end of the stream, and call
    ``next_reply`` until it returns ``None`` (it needs more bytes). Bytes after a reply stay
    buffered for the next one (:attr:`trailing`). Each byte is looked at once: the search
    for the end of the header resumes where it stopped, and the header is parsed once.
    """

    def __init__(
        self, max_header_bytes: int = MAX_HEADER_BYTES, max_body_bytes: int = MAX_BODY_BYTES
    ) -> None:
        self._buffer = bytearray()
        self._eof = False
        self._max_header = max_header_bytes
        self._max_body = max_body_bytes
        self._searched = 0
        """How far the search for the end of the header has looked without finding it."""
        self._head: _Head | None = None

    def feed(self, data: bytes) -> None:
        """Append received bytes."""
        if self._eof and data:
            raise ReplyError("bytes fed after the end of the stream")
        self._buffer += data

    def feed_eof(self) -> None:
        """Mark the end of the stream: a reply without ``Content-Length`` ends here."""
        self._eof = True

    @property
    def trailing(self) -> bytes:
        """The bytes not consumed by a reply yet."""
        return bytes(self._buffer)

    def next_reply(self) -> MorducReply | None:
        """The next complete reply, or ``None`` when more bytes are needed.

        Raises :class:`ReplyError` for bytes that cannot be a reply, for a body over the
        size limit (announced or received), and for a reply cut short by the end of the
        stream.
        """
        head = self._head if self._head is not None else self._read_head()
        if head is None:
            return None
        buffer = self._buffer
        received = len(buffer) - head.body_start
        length = head.length
        if length is None:
            if received > self._max_body:
                raise ReplyError(f"body without Content-Length exceeds {self._max_body} bytes")
            if not self._eof:
                return None
            length = received
        if received < length:
            if self._eof:
                raise ReplyError(f"body cut short: {received} of {length} bytes")
            return None
        body = bytes(buffer[head.body_start : head.body_start + length])
        del buffer[: head.body_start + length]
        self._head = None
        self._searched = 0
        return MorducReply(head.status, head.reason, head.headers, body, head.version)

    def _read_head(self) -> _Head | None:
        buffer = self._buffer
        if not buffer:
            return None
        if not buffer.startswith(b"HTTP/"[: len(buffer)]):
            raise ReplyError(f"not an HTTP reply: starts {bytes(buffer[:16])!r}")
        head_end, sep_len = _find_head_end(buffer, max(0, self._searched - 3))
        if head_end < 0:
            self._searched = len(buffer)
            if len(buffer) > self._max_header:
                raise ReplyError(f"reply header longer than {self._max_header} bytes")
            if self._eof:
                raise ReplyError(f"reply header cut short after {len(buffer)} bytes")
            return None
        status, reason, version, headers = _parse_head(bytes(buffer[:head_end]))
        length = _content_length(headers)
        if length is None and (status < 200 or status in (204, 304)):
            length = 0
        if length is None and _is_chunked(headers):
            raise ReplyError("chunked transfer coding is not a Morduc reply framing")
        if length is not None and length > self._max_body:
            raise ReplyError(f"Content-Length {length} exceeds {self._max_body} bytes")
        self._head = _Head(status, reason, version, headers, head_end + sep_len, length)
        return self._head


def parse_reply(data: bytes) -> MorducReply:
    """Parse exactly one whole reply (``curl -si`` output); raise on anything else."""
    reader = ReplyReader()
    reader.feed(data)
    reader.feed_eof()
    reply = reader.next_reply()
    if reply is None:
        raise ReplyError("empty input: no reply")
    if reader.trailing:
        raise ReplyError(f"{len(reader.trailing)} bytes after the end of the reply")
    return reply


def _find_head_end(buffer: bytearray, start: int = 0) -> tuple[int, int]:
    crlf = buffer.find(b"\r\n\r\n", start)
    lf = buffer.find(b"\n\n", start)
    if crlf >= 0 and (lf < 0 or crlf < lf):
        return crlf, 4
    if lf >= 0:
        return lf, 2
    return -1, 0


def _parse_head(head: bytes) -> tuple[int, str, str, tuple[tuple[str, str], ...]]:
    try:
        text = head.decode("latin-1")
    except UnicodeDecodeError as err:  # pragma: no cover - latin-1 decodes every byte
        raise ReplyError("reply header is not text") from err
    lines = text.replace("\r\n", "\n").split("\n")
    status_match = _STATUS_LINE.fullmatch(lines[0])
    if status_match is None:
        raise ReplyError(f"illegal status line {lines[0][:60]!r}: expected 'HTTP/1.1 200 OK'")
    headers: list[tuple[str, str]] = []
    for line in lines[1:]:
        match = _HEADER_LINE.fullmatch(line)
        if match is None:
            raise ReplyError(f"illegal header line {line[:60]!r}: expected 'Name: value'")
        headers.append((match["name"], match["value"]))
    return (
        int(status_match["status"]),
        status_match["reason"] or "",
        status_match["version"],
        tuple(headers),
    )


def _content_length(headers: Sequence[tuple[str, str]]) -> int | None:
    values = {value.strip() for name, value in headers if name.lower() in _CONTENT_LENGTH_NAMES}
    if not values:
        return None
    if len(values) > 1:
        raise ReplyError(f"conflicting Content-Length values {sorted(v[:24] for v in values)}")
    value = values.pop()
    if len(value) > MAX_NUMBER_DIGITS or not value.isascii() or not value.isdigit():
        raise ReplyError(f"illegal Content-Length {value[:24]!r}: expected a decimal byte count")
    return int(value)


def _is_chunked(headers: Sequence[tuple[str, str]]) -> bool:
    return any(
        name.lower() == "transfer-encoding" and "chunked" in value.lower()
        for name, value in headers
    )
