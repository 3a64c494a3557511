"""A typed fan-out of the console's events to whoever subscribes (pages, a Foxglove bridge).

:class:`Feed` publishes without waiting; each subscriber reads its own bounded queue, and a
subscriber that falls behind loses its oldest items (counted), never the publisher's time.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import AsyncIterator, Callable
from types import TracebackType
from typing import Generic, Self, TypeVar

T = TypeVar("T")

DEFAULT_KEPT = 8
"""Items a subscriber may fall behind by before its oldest are dropped."""


class Subscription(Generic[T]):
    """One subscriber's queue: ``async for item in subscription`` (or :meth:`get`)."""

    def __init__(self, feed: Feed[T], kept: int, wants_frames: bool) -> None:
        self._feed = feed
        self._items: collections.deque[T] = collections.deque(maxlen=kept)
        self._ready = asyncio.Event()
        self.wants_frames = wants_frames
        """Whether this subscriber wants every camera frame fetched (the console then asks
        the robot for each frame, as for an open page)."""
        self.dropped = 0
        """Items lost because this subscriber fell behind."""
        self.closed = False

    def put(self, item: T) -> None:
        """Queue ``item`` (the oldest goes when the queue is full)."""
        if len(self._items) == self._items.maxlen:
            self.dropped += 1
        self._items.append(item)
        self._ready.set()

    async def get(self) -> T:
        """The next item, waiting for it; :class:`EOFError` once closed and drained."""
        while not self._items:
            if self.closed:
                raise EOFError("the feed is closed")
            self._ready.clear()
            await self._ready.wait()
        return self._items.popleft()

    def close(self) -> None:
        """Stop receiving; :meth:`get` ends once the queue is drained. Idempotent."""
        self.closed = True
        self._ready.set()
        self._feed.discard(self)

    def __aiter__(self) -> AsyncIterator[T]:
        return self._iterate()

    async def _iterate(self) -> AsyncIterator[T]:
        while True:
            try:
                yield await self.get()
            except EOFError:
                return

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Feed(Generic[T]):
    """Items of one kind, published to every open :class:`Subscription`."""

    def __init__(self, on_subscribe: Callable[[], None] | None = None) -> None:
        self._subscriptions: set[Subscription[T]] = set()
        self._on_subscribe = on_subscribe
        """Called at each new subscription (the console starts fetching frames for it)."""

    def subscribe(self, kept: int = DEFAULT_KEPT, *, wants_frames: bool = True) -> Subscription[T]:
        """A new subscription receiving every item published from now on."""
        if kept < 1:
            raise ValueError(f"a subscription keeps at least one item, not {kept}")
        subscription = Subscription(self, kept, wants_frames)
        self._subscriptions.add(subscription)
        if self._on_subscribe is not None:
            self._on_subscribe()
        return subscription

    def publish(self, item: T) -> None:
        """Give ``item`` to every subscriber, without waiting for any."""
        for subscription in self._subscriptions:
            subscription.put(item)

    def discard(self, subscription: Subscription[T]) -> None:
        """Forget ``subscription`` (its :meth:`~Subscription.close` does this)."""
        self._subscriptions.discard(subscription)

    @property
    def wants_frames(self) -> bool:
        """Whether a subscriber wants every camera frame."""
        return any(subscription.wants_frames for subscription in self._subscriptions)

    def close(self) -> None:
        """End every subscription."""
        for subscription in list(self._subscriptions):
            subscription.close()

    def __len__(self) -> int:
        return len(self._subscriptions)
