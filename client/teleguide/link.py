"""The console's connection to one robot URL: its replies and its JSON documents.

One aiohttp session without retries (the console retries itself, and a move is never sent
twice), the move token only to the URL it was given for, and each JSON document read by the
bounded reader (:mod:`protocol.jsondoc`, ``--max-json-bytes``) into a bounded model
(:mod:`client.teleguide.documents`). A bad document raises a
:class:`~protocol.errors.ProtocolError` naming it and what was wrong.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Mapping

import aiohttp
from yarl import URL

from client.fetch import Fetched, HttpFetcher, client_session, read_json_body
from client.plan import RetryPolicy
from client.teleguide.documents import (
    DocumentError,
    RobotStatus,
    SafetyView,
    robot_status,
    safety_view,
)
from client.teleguide.options import TeleguideConfig
from protocol.names import ROBOT_HEADER
from protocol.resources import Resource

logger = logging.getLogger(__name__)

STATUS_PATH = "/status.json"
SAFETY_PATH = "/safety.json"


class Unpublished(Exception):  # noqa: N818 - a condition, not a failure
    """The robot does not publish this document (a 404: an older server)."""


class RobotLink:
    """Fetch replies and documents from the robot at ``config.url``."""

    def __init__(self, config: TeleguideConfig) -> None:
        self.url = config.url or ""
        policy = RetryPolicy(retries=0, timeout_s=config.timeout)
        self._fetcher = HttpFetcher(self.url, policy, config.token)
        self._documents: aiohttp.ClientSession | None = None
        """The documents' own session: they never carry the move token."""
        self.timeout_s = config.timeout
        self.max_json_bytes = config.max_json_bytes

    @property
    def base_url(self) -> URL:
        """The robot's base URL."""
        return self._fetcher.base_url

    @property
    def host(self) -> str:
        """``host:port`` of the robot, as the operator gave it."""
        return self._fetcher.host_header

    async def open(self) -> None:
        """Open the sessions."""
        await self._fetcher.__aenter__()
        self._documents = client_session()

    async def close(self) -> None:
        """Close the sessions; idempotent."""
        await self._fetcher.close()
        documents, self._documents = self._documents, None
        if documents is not None:
            await documents.close()

    async def fetch(self, resource: Resource, headers: Mapping[str, str] | None = None) -> Fetched:
        """One try at ``resource`` (:class:`~client.plan.FetchError` when it fails,
        :class:`~protocol.errors.ProtocolError` for a reply that cannot be read)."""
        return await self._fetcher.fetch(resource, headers)

    async def status(self) -> tuple[RobotStatus, str | None]:
        """``/status.json`` and the robot's run identity (a ``ProtocolError`` for a bad
        document, :class:`Unpublished`, ``OSError``/``TimeoutError`` without an answer)."""
        value, robot = await self._document(STATUS_PATH)
        return robot_status(value), robot

    async def safety(self) -> SafetyView:
        """``/safety.json``: the verdict each move would get now."""
        value, _ = await self._document(SAFETY_PATH)
        return safety_view(value)

    async def _document(self, path: str) -> tuple[object, str | None]:
        session = self._documents
        if session is None:
            raise RuntimeError("RobotLink used before open()")
        url = self.base_url.with_path(path)
        async with asyncio.timeout(self.timeout_s):
            async with session.get(url, allow_redirects=False) as response:
                robot = response.headers.get(ROBOT_HEADER)
                if response.status == 404:
                    raise Unpublished(f"the robot has no {path}")
                if response.status != 200:
                    raise DocumentError(f"{path}: the robot answered {response.status}")
                body = await read_json_body(response, path, self.max_json_bytes)
        return body.document(), robot
