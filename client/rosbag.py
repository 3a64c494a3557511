"""A drive as a ROS 2 bag in MCAP storage: the Morduc replies as messages robotics tools open.

Written with ``rosbags`` (pure Python, no ROS installation) from the messages of
:class:`client.ros.drive.DriveMessages`, the ones the live Foxglove bridge publishes too:
which topics, frames and stamps is docs/bags.md. ``picks`` (``--topics``) chooses the
topics, ``max_rate_hz`` (``--max-rate``) thins them. The bag is a folder (``metadata.yaml``
and the ``.mcap`` that Foxglove opens); its name should not end in ``.bag``, which rosbags'
``AnyReader`` takes for a ROS 1 bag.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from client.pipeline import MAX_FRAME_PIXELS
from client.ros import messages
from client.ros.clock import TickClock
from client.ros.drive import Augmented, DriveMessages, Outgoing
from client.ros.topics import DEFAULT_PICKS, TOPICS, Thinning, Topic
from protocol.camera import StereoHeadModel
from protocol.closing import Closing
from protocol.drive import DriveModel
from protocol.laserscan import LaserScan as Scan
from protocol.laserscan import ScanHeader
from protocol.reply import MorducReply
from protocol.resources import Resource

__all__ = ["TOPICS", "BagError", "DriveBag", "TickClock"]

logger = logging.getLogger(__name__)


class BagError(RuntimeError):
    """The bag cannot be written (the folder exists, a write failed)."""


_LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    False,
)


class DriveBag(Closing):
    """Writes one drive as a ROS 2 bag (MCAP) at ``path``, a folder that must not exist yet."""

    def __init__(
        self,
        path: Path,
        camera: StereoHeadModel | None = None,
        *,
        picks: Iterable[str] = DEFAULT_PICKS,
        max_rate_hz: float | None = None,
        drive: DriveModel | None = None,
        max_pixels: int = MAX_FRAME_PIXELS,
    ) -> None:
        self.path = path
        if path.suffix == ".bag":
            logger.warning(
                "%s: rosbags' AnyReader takes a folder named *.bag for a ROS 1 bag; "
                "open the .mcap inside it",
                path,
            )
        self.messages = 0
        self.thinned = 0
        self.drive_messages = DriveMessages(camera, drive, picks=picks, max_pixels=max_pixels)
        self.thinning = Thinning(max_rate_hz)
        try:
            self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"cannot write the bag {path}: {err}") from err
        self._connections: dict[str, Connection] = {}
        self._closed = False
        self._anchored = self._ticked = False

    @property
    def camera(self) -> StereoHeadModel | None:
        """The head's camera model: ``/tf_static`` and each image's ``camera_info``."""
        return self.drive_messages.camera

    @camera.setter
    def camera(self, model: StereoHeadModel | None) -> None:
        self.drive_messages.camera = model

    @property
    def drive(self) -> DriveModel | None:
        """The drive's encoder model: the odometry's covariance."""
        return self.drive_messages.drive

    @drive.setter
    def drive(self, model: DriveModel | None) -> None:
        self.drive_messages.drive = model

    # -- life cycle ---------------------------------------------------------------------
    def close(self) -> None:
        """Finish the bag (its metadata.yaml); idempotent."""
        if self._closed:
            return
        self._closed = True
        eyes = self.drive_messages.eyes
        if eyes.lossless or eyes.reencoded:
            self._custom("eyes_cut_lossless", eyes.lossless)
            self._custom("eyes_reencoded", eyes.reencoded)
        self._writer.close()

    # -- what is written ----------------------------------------------------------------
    def add_reply(
        self,
        reply: MorducReply,
        resource: Resource | None = None,
        *,
        received_wall_s: float | None = None,
        augmented_jpeg: bytes | None = None,
        augmented_eye: str = "left",
    ) -> int:
        """Write the messages ``reply`` (to ``resource``, where known) carries; its stamp in ns.

        ``received_wall_s`` (``time.time()`` when it arrived) anchors the stamps at the first
        reply and stamps a reply without TickCount (``laser.txt``); without it such a reply
        takes the previous stamp. Raises :class:`ProtocolError` for malformed headers.
        """
        augmented = None if augmented_jpeg is None else Augmented(augmented_jpeg, augmented_eye)
        out = self.drive_messages.reply(
            reply, resource, received_wall_s=received_wall_s, augmented=augmented
        )
        clock = self.drive_messages.clock
        if not self._anchored and clock.first_wall_ns is not None:
            self._anchored = True
            self._custom("wall_time_of_first_reply_ns", clock.first_wall_ns)
        if not self._ticked and clock.first_tick_ms is not None:
            self._ticked = True
            self._custom("tick_count_of_first_reply_ms", clock.first_tick_ms)
        self._write_all(out)
        return self.drive_messages.stamp_ns

    def add_stereo_scan(self, header: ScanHeader, scan: Scan, etag: str | None) -> int:
        """Write a ``/scan.json?source=stereo`` reply as ``/stereo_scan``; messages written."""
        return self._write_all(self.drive_messages.stereo_scan(header, scan, etag))

    def add_motion(self, verdict: str, stamp_ns: int) -> None:
        """Write why a move was not made (a refusal that had no reply to carry it)."""
        self._write_all([self.drive_messages.motion(verdict, stamp_ns)])

    def _custom(self, key: str, value: int) -> None:
        self._writer.set_custom_data(f"morduc.{key}", str(value))

    def _write_all(self, out: Iterable[Outgoing]) -> int:
        written = 0
        picks = self.drive_messages.picks
        for outgoing in out:
            if outgoing.topic.pick not in picks and outgoing.topic is not TOPICS["tf_static"]:
                continue
            if not self.thinning.keep(outgoing.topic, outgoing.stamp_ns):
                self.thinned += 1
                continue
            self._write(outgoing.topic, outgoing.stamp_ns, outgoing.cdr())
            written += 1
        return written

    def _write(self, topic: Topic, stamp_ns: int, data: bytes) -> None:
        if self._closed:
            raise BagError(f"the bag {self.path} is closed")
        connection = self._connections.get(topic.name)
        if connection is None:
            qos = (_LATCHED,) if topic.latched else ()
            connection = self._writer.add_connection(
                topic.name, topic.msgtype, typestore=messages.typestore(), offered_qos_profiles=qos
            )
            self._connections[topic.name] = connection
        self._writer.write(connection, stamp_ns, data)
        self.messages += 1
