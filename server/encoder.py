"""A snapshot's views as JPEG bytes: each encoded once, when first asked for, then shared.

A frame nobody asks for is never encoded; an image-only view of the same image as its
previous encode (a camera that gave the same image again) reuses that JPEG. Encodes run on
a pool of their own; while more than :data:`MAX_ENCODES` are queued or running the frame
loop waits (:meth:`ViewEncoder.backlog`) rather than pile up more.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import weakref

import numpy as np
import numpy.typing as npt

from protocol.image import encode_jpeg
from server.counters import Counters
from server.snapshot import RobotStoppedError, Snapshot, UnavailableError
from server.views import VIEWS, View

MAX_ENCODES = 4
"""Encodes queued or running beyond which the loop waits before its next capture: a busy
machine lowers the frame rate instead of piling up encodes (and the moves behind them)."""


class ViewEncoder:
    """The JPEGs of every snapshot's views, and the back-pressure their encodes put on
    the frame loop."""

    def __init__(self, counters: Counters, jpeg_quality: int = 80) -> None:
        self.counters = counters
        self.jpeg_quality = jpeg_quality
        self._pool = concurrent.futures.ThreadPoolExecutor(2, "morduc-encode")
        self._encoding = 0
        self._encoded = asyncio.Event()
        self._stopped = False
        self._jpegs: weakref.WeakKeyDictionary[Snapshot, dict[View, asyncio.Future[bytes]]] = (
            weakref.WeakKeyDictionary()
        )
        """Each snapshot's encodes, for as long as the snapshot lives."""
        self._image_views: dict[View, tuple[npt.NDArray[np.uint8], asyncio.Future[bytes]]] = {}
        """The last encode of each image-only view, with the image it was made from."""

    async def jpeg(self, snapshot: Snapshot, view: View) -> bytes:
        """JPEG bytes of one view of ``snapshot``, encoded when first asked for, then shared.

        :class:`UnavailableError` when the snapshot lacks what the view needs.
        """
        encodes = self._jpegs.setdefault(snapshot, {})
        future = encodes.get(view)
        if future is None:
            check_view(snapshot, view)
            future = self._reused(snapshot, view)
            if future is None:
                loop = asyncio.get_running_loop()
                future = loop.run_in_executor(self._pool, self.render, snapshot, view)
                self._encoding += 1
                future.add_done_callback(self._done)
                if VIEWS[view].image_only and snapshot.frame is not None:
                    self._image_views[view] = (snapshot.frame.image, future)
            encodes[view] = future
        try:
            return await asyncio.shield(future)
        except asyncio.CancelledError:
            if future.cancelled() and self._stopped:  # the pool shut down under us
                raise RobotStoppedError() from None
            raise

    async def backlog(self) -> None:
        """Wait while more than :data:`MAX_ENCODES` encodes are queued or running."""
        while self._encoding > MAX_ENCODES:
            self._encoded.clear()
            await self._encoded.wait()

    def render(self, snapshot: Snapshot, view: View) -> bytes:
        """Render and encode one view (worker thread)."""
        spec = VIEWS[view]
        jpeg = encode_jpeg(spec.render(snapshot.frame, snapshot.laser), self.jpeg_quality)
        self.counters.count(spec.counter)
        return jpeg

    def shutdown(self) -> None:
        """Cancel the queued encodes and wait for the running ones."""
        self._stopped = True
        self._pool.shutdown(wait=True, cancel_futures=True)

    def _done(self, _: asyncio.Future[bytes]) -> None:
        self._encoding -= 1
        self._encoded.set()

    def _reused(self, snapshot: Snapshot, view: View) -> asyncio.Future[bytes] | None:
        previous = self._image_views.get(view)
        if previous is None or snapshot.frame is None or previous[0] is not snapshot.frame.image:
            return None
        if previous[1].cancelled():
            return None
        self.counters.count("jpeg_reuses")
        return previous[1]


def check_view(snapshot: Snapshot, view: View) -> None:
    """:class:`UnavailableError` naming the part ``view`` needs that ``snapshot`` lacks."""
    spec = VIEWS[view]
    if spec.needs_frame and snapshot.frame is None:
        raise UnavailableError(f"camera unavailable: {snapshot.camera_error or 'no frame'}")
    if spec.needs_laser and snapshot.laser is None:
        raise UnavailableError(snapshot.laser_error or "no laser scan yet")
