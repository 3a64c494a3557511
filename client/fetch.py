"""The request loop: ask a Morduc server for resources the way the thesis's client does.

:class:`HttpFetcher` uses an aiohttp session (the live ``run``); :class:`RawFetcher` writes
the thesis's request on a plain asyncio stream and keeps every reply's bytes exactly as they
came off the wire (``record``). Both retry connection errors with exponential back-off; a
reply that cannot be framed raises :class:`~protocol.errors.ReplyError` for the caller to
count and skip.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import aiohttp
from yarl import URL

from client.camera import KnownCamera, read_camera_model
from client.fusion import FusionOptions
from client.fusion.options import Registration
from client.pacing import retry_after_s
from client.plan import FetchError, RetryPolicy, parse_server_url
from protocol.camera import CAMERA_MODEL_PATH, CameraModelError, parse_camera_model
from protocol.errors import JsonSizeError, ProtocolError, ReplyError
from protocol.jsondoc import MAX_JSON_BYTES, JsonBody
from protocol.names import TOKEN_HEADER
from protocol.reply import MAX_BODY_BYTES, MorducReply, ReplyReader
from protocol.resources import Resource, build_resource

logger = logging.getLogger(__name__)

USER_AGENT = "MorducTeleGuide/0.1"
"""The thesis's client names itself so (section 4.2)."""
_READ_CHUNK = 64 * 1024
RETRY_STATUSES = frozenset({429, 503})
"""Statuses that mean "not now" (rate limit, no sensor data yet): asked again after their
``Retry-After``, else with back-off."""


def thesis_request(
    resource: Resource,
    host: str,
    token: str | None = None,
    headers: Mapping[str, str] | None = None,
) -> bytes:
    """The client's request exactly as the thesis prints it (docs/protocol.md section 2), with
    the move token on a move when one is given, and ``headers`` after it."""
    path = build_resource(resource)
    lines = [f"GET {path} HTTP/1.1", f"Host: {host}", f"User-agent: {USER_AGENT}"]
    lines += [f"{TOKEN_HEADER}: {value}" for value in move_token(resource, token).values()]
    lines += [f"{name}: {value}" for name, value in (headers or {}).items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("ascii")


def move_token(resource: Resource, token: str | None) -> dict[str, str]:
    """The token header to send with ``resource``: only moves need it."""
    return {TOKEN_HEADER: token} if token is not None and resource.move is not None else {}


@dataclass(frozen=True, slots=True)
class Fetched:
    """One reply and how it was fetched."""

    resource: Resource
    reply: MorducReply
    raw: bytes | None
    """The reply's bytes as received (``RawFetcher`` only)."""
    elapsed_s: float
    attempts: int


class Fetcher(abc.ABC):
    """The retry loop shared by both fetchers."""

    def __init__(
        self, base_url: URL | str, policy: RetryPolicy | None = None, token: str | None = None
    ) -> None:
        self.base_url = base_url if isinstance(base_url, URL) else parse_server_url(base_url)
        self.policy = policy or RetryPolicy()
        self.token = token
        self.retried = 0
        """Connection errors retried so far."""
        self.busy_retried = 0
        """429/503 replies asked again so far."""

    @property
    def host_header(self) -> str:
        """The ``Host`` header value: ``host[:port]``."""
        url = self.base_url
        host = url.raw_host or ""
        return host if url.explicit_port is None else f"{host}:{url.port}"

    def url_of(self, resource: Resource) -> URL:
        """The full URL of ``resource`` on this server."""
        return self.base_url.with_path(
            self.base_url.path.rstrip("/") + build_resource(resource), encoded=False
        )

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the connection or session; idempotent."""

    @abc.abstractmethod
    async def _attempt(
        self, resource: Resource, headers: Mapping[str, str] | None = None
    ) -> tuple[MorducReply, bytes | None]:
        """One try: send the request (with ``headers`` besides the thesis's), return the
        reply (and its raw bytes when kept)."""

    async def _drop_connection(self) -> None:  # noqa: B027 - a pooled session keeps none
        """Forget a connection after an error (nothing for a pooled session)."""

    async def fetch(self, resource: Resource, headers: Mapping[str, str] | None = None) -> Fetched:
        """Request ``resource`` (``headers`` added to the request, e.g. ``If-None-Match``),
        retrying connection errors with back-off and 429/503 after their ``Retry-After``
        (back-off without one).

        Raises :class:`FetchError` when every try failed, :class:`ReplyError` for a reply
        that cannot be framed (the caller counts and skips it).
        """
        started = time.perf_counter()
        attempt = 0
        while True:
            attempt += 1
            try:
                async with asyncio.timeout(self.policy.timeout_s):
                    reply, raw = await self._attempt(resource, headers)
            except (OSError, TimeoutError, aiohttp.ClientConnectionError) as err:
                await self._drop_connection()
                reason = _reason(err)
                if attempt > self.policy.retries:
                    raise FetchError(
                        f"cannot fetch {self.url_of(resource)} after {attempt} tries: {reason}"
                    ) from err
                delay = self.policy.delay(attempt)
                self.retried += 1
                logger.warning(
                    "%s: %s; retry %d of %d in %.2f s",
                    resource.name,
                    reason,
                    attempt,
                    self.policy.retries,
                    delay,
                )
                await asyncio.sleep(delay)
                continue
            except ProtocolError:
                await self._drop_connection()
                raise
            if reply.status in RETRY_STATUSES and attempt <= self.policy.retries:
                asked = retry_after_s(reply)
                delay = self.policy.delay(attempt) if asked is None else asked
                self.busy_retried += 1
                logger.warning(
                    "%s: status %d %s; retry %d of %d in %.2f s%s",
                    resource.name,
                    reply.status,
                    reply.reason,
                    attempt,
                    self.policy.retries,
                    delay,
                    "" if asked is None else " (Retry-After)",
                )
                await asyncio.sleep(delay)
                continue
            return Fetched(resource, reply, raw, time.perf_counter() - started, attempt)


def _reason(err: BaseException) -> str:
    if isinstance(err, TimeoutError):
        return "timed out"
    text = str(err) or type(err).__name__
    return text.splitlines()[0]


def _one_line(text: str) -> str:
    """aiohttp's parser errors on one line: the message and the bad bytes, no caret line."""
    lines = (line.strip() for line in text.splitlines())
    return " ".join(line for line in lines if line and set(line) != {"^"})


def client_session() -> aiohttp.ClientSession:
    """A session sending the thesis's request headers and nothing else.

    No ``Accept-Encoding``, and bodies taken as they come (a compressed body is not
    inflated): every cap on a body is a cap on the bytes received.
    """
    return aiohttp.ClientSession(
        headers={"User-agent": USER_AGENT},
        skip_auto_headers=("Accept", "Accept-Encoding", "User-Agent"),
        auto_decompress=False,
    )


async def read_json_body(
    response: aiohttp.ClientResponse, what: str, max_bytes: int = MAX_JSON_BYTES
) -> JsonBody:
    """The bytes of a JSON reply, read no further than ``max_bytes`` (``--max-json-bytes``).

    Raises :class:`~protocol.errors.JsonSizeError` for a ``Content-Length`` over the limit
    before reading the body, and the moment an unannounced body passes it; call
    ``.document()`` on the result for the value (:func:`protocol.jsondoc.parse_json`).
    """
    try:
        body = JsonBody(what, max_bytes, response.content_length)
        async for chunk in response.content.iter_chunked(_READ_CHUNK):
            body.feed(chunk)
    except JsonSizeError as err:
        raise JsonSizeError(f"{err} (--max-json-bytes)", err.limit) from err
    return body


class HttpFetcher(Fetcher):
    """Fetch with an aiohttp client session, sending the thesis's request headers."""

    def __init__(
        self, base_url: URL | str, policy: RetryPolicy | None = None, token: str | None = None
    ) -> None:
        super().__init__(base_url, policy, token)
        self._session: aiohttp.ClientSession | None = None

    async def __aenter__(self) -> Self:
        self._session = client_session()
        return self

    async def close(self) -> None:
        """Close the session; idempotent."""
        if self._session is not None:
            await self._session.close()
            self._session = None

    async def _attempt(
        self, resource: Resource, headers: Mapping[str, str] | None = None
    ) -> tuple[MorducReply, bytes | None]:
        if self._session is None:
            raise RuntimeError("HttpFetcher used outside 'async with'")
        try:
            async with self._session.get(
                self.url_of(resource),
                allow_redirects=False,
                headers={**move_token(resource, self.token), **(headers or {})},
            ) as response:
                body = await _read_body(response, resource.name)
                received = tuple(
                    (name.decode("latin-1"), value.decode("latin-1"))
                    for name, value in response.raw_headers
                )
                http = response.version
                version = f"{http.major}.{http.minor}" if http is not None else "1.1"
                reply = MorducReply(response.status, response.reason or "", received, body, version)
        except aiohttp.ClientPayloadError as err:
            raise ReplyError(f"{resource.name}: body cut short: {_reason(err)}") from err
        except aiohttp.ClientResponseError as err:
            raise ReplyError(
                f"{resource.name}: not an HTTP reply: {_one_line(err.message)}"
            ) from err
        return reply, None


async def _read_body(response: aiohttp.ClientResponse, what: str) -> bytes:
    """The body of ``response``, refused (:class:`ReplyError`) past ``MAX_BODY_BYTES``,
    whether its ``Content-Length`` says so or the bytes keep coming."""
    declared = response.content_length
    if declared is not None and declared > MAX_BODY_BYTES:
        raise ReplyError(f"{what}: Content-Length {declared} exceeds {MAX_BODY_BYTES} bytes")
    body = bytearray()
    async for chunk in response.content.iter_chunked(_READ_CHUNK):
        body += chunk
        if len(body) > MAX_BODY_BYTES:
            raise ReplyError(f"{what}: body exceeds {MAX_BODY_BYTES} bytes")
    return bytes(body)


class RawFetcher(Fetcher):
    """Fetch over a plain asyncio stream, keeping each reply's bytes as received.

    The connection is kept open between requests (HTTP/1.1) and reopened when the server
    closes it.
    """

    def __init__(
        self, base_url: URL | str, policy: RetryPolicy | None = None, token: str | None = None
    ) -> None:
        super().__init__(base_url, policy, token)
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def __aenter__(self) -> Self:
        return self

    async def close(self) -> None:
        """Close the connection; idempotent."""
        await self._drop_connection()

    async def _drop_connection(self) -> None:
        writer, self._writer, self._reader = self._writer, None, None
        if writer is not None:
            writer.close()
            try:
                await writer.wait_closed()
            except OSError:
                logger.debug("connection closed with an error", exc_info=True)

    async def _attempt(
        self, resource: Resource, headers: Mapping[str, str] | None = None
    ) -> tuple[MorducReply, bytes | None]:
        if self._writer is None or self._writer.is_closing():
            host = self.base_url.host or "127.0.0.1"
            self._reader, self._writer = await asyncio.open_connection(host, self.base_url.port)
        reader, writer = self._reader, self._writer
        assert reader is not None
        writer.write(thesis_request(resource, self.host_header, self.token, headers))
        await writer.drain()
        parser = ReplyReader(max_body_bytes=MAX_BODY_BYTES)
        received = bytearray()
        while True:
            reply = parser.next_reply()
            if reply is not None:
                break
            chunk = await reader.read(_READ_CHUNK)
            if not chunk:
                if not received:
                    raise ConnectionResetError("server closed the connection before replying")
                parser.feed_eof()
                reply = parser.next_reply()
                if reply is None:
                    raise ReplyError(f"{resource.name}: connection closed mid-reply")
                break
            received += chunk
            parser.feed(chunk)
        raw = bytes(received[: len(received) - len(parser.trailing)])
        if parser.trailing:
            raise ReplyError(
                f"{resource.name}: {len(parser.trailing)} unexpected bytes after the reply"
            )
        if _closes(reply) or reader.at_eof():
            await self._drop_connection()
        return reply, raw


def _closes(reply: MorducReply) -> bool:
    connection = (reply.header("connection") or "").lower()
    return reply.http_version == "1.0" or "close" in connection


async def fetch_camera_model(
    base_url: URL, policy: RetryPolicy, max_json_bytes: int = MAX_JSON_BYTES
) -> KnownCamera:
    """``GET /camera.json`` once; a server without one (or unreachable) gives no model.

    A document that is not a camera model (too long, not JSON, out of bounds) gives none
    either, with the :class:`~protocol.camera.CameraModelError` naming what was wrong as
    its ``problem``, for the command to count and say.
    """
    url = base_url.with_path(base_url.path.rstrip("/") + CAMERA_MODEL_PATH, encoded=False)
    try:
        async with (
            client_session() as session,
            asyncio.timeout(policy.timeout_s),
            session.get(url, allow_redirects=False) as response,
        ):
            status = response.status
            body = (
                await read_json_body(response, CAMERA_MODEL_PATH, max_json_bytes)
                if status == 200
                else None
            )
    except JsonSizeError as err:
        return _not_a_model(url, CameraModelError(str(err)))
    except (OSError, TimeoutError, aiohttp.ClientError) as err:
        return KnownCamera(None, f"{url} did not answer: {str(err) or type(err).__name__}")
    if body is None:
        return KnownCamera(None, f"the server has no {CAMERA_MODEL_PATH} (status {status})")
    try:
        model = parse_camera_model(body.data, CAMERA_MODEL_PATH, max_json_bytes)
    except CameraModelError as err:
        return _not_a_model(url, err)
    return KnownCamera(model, f"camera model from {url}")


def _not_a_model(url: URL, problem: CameraModelError) -> KnownCamera:
    return KnownCamera(None, f"{url} is not a camera model", problem)


async def camera_for(
    options: FusionOptions,
    given: Path | None,
    base_url: URL,
    policy: RetryPolicy,
    max_json_bytes: int = MAX_JSON_BYTES,
) -> KnownCamera:
    """The model a live command uses: ``--camera-model FILE``, else the server's.

    Nothing is fetched when the thesis's method was asked for.
    """
    if given is not None:
        model = read_camera_model(given, max_json_bytes)
        return KnownCamera(model, f"camera model from {given}")
    if options.registration is Registration.THESIS:
        return KnownCamera(None, "asked for")
    return await fetch_camera_model(base_url, policy, max_json_bytes)
