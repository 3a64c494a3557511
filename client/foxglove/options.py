"""What ``morduc-client foxglove`` can be told (flags and ``--config``; no heavy imports)."""

from __future__ import annotations

from pydantic import Field

from client.config import ClientConfig

DEFAULT_FOXGLOVE_PORT = 8765
"""The Foxglove WebSocket protocol's usual port."""


class FoxgloveConfig(ClientConfig):
    """Everything ``morduc-client foxglove`` can be told."""

    host: str = Field("127.0.0.1", description="address the Foxglove server listens on")
    port: int = Field(
        DEFAULT_FOXGLOVE_PORT, ge=0, le=65535, description="its port (0: any free one)"
    )
