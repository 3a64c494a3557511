"""Fixtures for server tests: an app over the simulated robot, on aiohttp's test client."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from server.app import make_app
from server.config import ServerSettings, load_settings

MakeClient = Callable[..., Awaitable[TestClient[Any, web.Application]]]


@pytest.fixture
def make_client(aiohttp_client: Any) -> MakeClient:
    """``await make_client(scene="empty", ...)``: a test client of a fresh server."""

    async def make(**overrides: Any) -> TestClient[Any, web.Application]:
        settings: ServerSettings = load_settings(**{"fps": 30.0, **overrides})
        client: TestClient[Any, web.Application] = await aiohttp_client(make_app(settings))
        return client

    return make
