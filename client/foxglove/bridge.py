"""The Foxglove WebSocket server (``foxglove-sdk``): one channel per topic, ``ros2msg``
schemas and CDR messages as in the bag, and ``/cmd_vel`` from the clients.

foxglove-sdk runs the server on its own threads and calls :class:`_Listener` there; a
``/cmd_vel`` message is decoded there and handed to the asyncio loop with
``call_soon_threadsafe``, where ``on_twist`` gets ``(linear.x, angular.z)`` or the error
saying why the message is not a Twist.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable, Iterable

import foxglove
from foxglove import Capability, Channel, Context, Schema
from foxglove.websocket import ChannelView, Client, ClientChannel, ServerListener, WebSocketServer

from client.foxglove.teleop import CMD_VEL, DECODERS, MAX_TWIST_BYTES, TWIST_NAMES, TeleopError
from client.ros import messages
from client.ros.drive import Outgoing
from client.ros.topics import TOPICS, Topic
from protocol.closing import Closing

logger = logging.getLogger(__name__)

TwistHandler = Callable[[tuple[float, float] | TeleopError], None]
"""Called in the event loop with each ``/cmd_vel`` Twist, or why one could not be read."""


class _Listener(ServerListener):
    """foxglove-sdk's callbacks (its threads): keeps the clients' ``/cmd_vel`` channels."""

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        on_twist: TwistHandler,
        on_subscribe: Callable[[str], None],
    ) -> None:
        self._loop = loop
        self._on_twist = on_twist
        self._on_subscribe = on_subscribe
        self._lock = threading.Lock()
        self._encodings: dict[tuple[int, int], str] = {}
        self.subscriptions = 0

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self.subscriptions += 1
        self._loop.call_soon_threadsafe(self._on_subscribe, channel.topic)

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        if channel.topic != CMD_VEL:
            logger.info("a client advertised %s: only %s is read", channel.topic, CMD_VEL)
            return
        if channel.encoding not in DECODERS or (
            channel.schema_name and channel.schema_name not in TWIST_NAMES
        ):
            logger.warning(
                "client %d: %s in %s (%s) is not read: publish a geometry_msgs/msg/Twist in %s",
                client.id,
                CMD_VEL,
                channel.encoding,
                channel.schema_name,
                " or ".join(DECODERS),
            )
            return
        with self._lock:
            self._encodings[(client.id, channel.id)] = channel.encoding

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        with self._lock:
            self._encodings.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            encoding = self._encodings.get((client.id, client_channel_id))
        if encoding is None:
            return
        result: tuple[float, float] | TeleopError
        try:
            if len(data) > MAX_TWIST_BYTES:
                raise TeleopError(f"{len(data)} bytes: a Twist is at most {MAX_TWIST_BYTES}")
            result = DECODERS[encoding](bytes(data))
        except TeleopError as err:
            result = err
        self._loop.call_soon_threadsafe(self._on_twist, result)


class FoxgloveBridge(Closing):
    """A Foxglove WebSocket server on ``host:port`` (0: any free port) advertising
    ``topics``; :meth:`publish` sends a message to the clients subscribed to its topic."""

    def __init__(
        self,
        host: str,
        port: int,
        topics: Iterable[Topic],
        on_twist: TwistHandler,
        *,
        name: str = "morduc",
    ) -> None:
        self.context = Context()
        self._listener = _Listener(asyncio.get_running_loop(), on_twist, self._subscribed)
        self._server: WebSocketServer | None = foxglove.start_server(
            name=name,
            host=host,
            port=port,
            capabilities=[Capability.ClientPublish],
            supported_encodings=list(DECODERS),
            server_listener=self._listener,
            context=self.context,
        )
        self._channels: dict[str, Channel] = {}
        for topic in topics:
            schema = Schema(
                name=topic.msgtype,
                encoding="ros2msg",
                data=messages.schema_text(topic.msgtype).encode("utf-8"),
            )
            self._channels[topic.name] = Channel(
                topic.name, schema=schema, message_encoding="cdr", context=self.context
            )
        self.published = 0
        self._latched: dict[str, Outgoing] = {}

    @property
    def port(self) -> int:
        """The port the server listens on."""
        if self._server is None:
            raise RuntimeError("the Foxglove server is closed")
        return self._server.port

    @property
    def subscriptions(self) -> int:
        """Subscriptions the clients have made so far."""
        return self._listener.subscriptions

    def publish(self, outgoing: Outgoing) -> None:
        """Send ``outgoing`` on its topic's channel (nothing when the topic is not served)."""
        channel = self._channels.get(outgoing.topic.name)
        if channel is None:
            return
        if outgoing.topic.latched:
            self._latched[outgoing.topic.name] = outgoing
        if not channel.has_sinks():
            return  # nobody subscribed: not even serialised
        channel.log(outgoing.cdr(), log_time=outgoing.stamp_ns)
        self.published += 1

    def _subscribed(self, topic: str) -> None:
        """A client subscribed to ``topic``: a latched topic's last message goes again (the
        WebSocket protocol has no latching; ``/tf_static`` is sent once otherwise)."""
        outgoing = self._latched.get(topic)
        channel = self._channels.get(topic)
        if outgoing is not None and channel is not None and self._server is not None:
            channel.log(outgoing.cdr(), log_time=outgoing.stamp_ns)

    def close(self) -> None:
        """Stop the server and close the channels; idempotent."""
        server, self._server = self._server, None
        if server is None:
            return
        for channel in self._channels.values():
            channel.close()
        server.stop()


def served_topics(picks: Iterable[str]) -> list[Topic]:
    """The topics the bridge advertises for these ``--topics`` picks (``/tf_static`` too)."""
    wanted = set(picks) | {"tf_static"}
    return [topic for topic in TOPICS.values() if topic.pick in wanted]
