"""What the live bridge publishes for one robot, whoever fetches its replies.

:class:`LivePublisher` takes each fetched reply (and each move's verdict), turns it into the
bag's messages (:class:`client.ros.drive.DriveMessages`, so the topics, schemas and stamps
are the bag's), asks for the frame's stereo scan where the robot has one, and publishes
``/diagnostics`` from ``/status.json`` once a second. ``morduc-client foxglove`` feeds it
from its own fetch loop (:mod:`client.foxglove.command`).
"""

from __future__ import annotations

import asyncio
import logging
import time

from client.foxglove.bridge import FoxgloveBridge
from client.foxglove.diagnostics import statuses
from client.ros import messages
from client.ros.drive import Augmented, DriveMessages, Outgoing
from client.ros.feeds import RobotDocuments, StereoScanFeed, fetch_drive_model
from client.ros.topics import TOPICS, Thinning
from protocol.camera import StereoHeadModel
from protocol.errors import JsonError, ProtocolError
from protocol.jsondoc import parse_json_object
from protocol.reply import MorducReply
from protocol.resources import Resource

logger = logging.getLogger(__name__)

DIAGNOSTICS_PERIOD_S = 1.0
STATUS_PATH = "/status.json"


class LivePublisher:
    """Publishes one robot's drive on ``bridge`` (the module docstring says what)."""

    def __init__(
        self,
        bridge: FoxgloveBridge,
        drive: DriveMessages,
        documents: RobotDocuments,
        thinning: Thinning | None = None,
    ) -> None:
        self.bridge = bridge
        self.thinning = thinning or Thinning()
        self.drive = drive
        self.documents = documents
        self.stereo = StereoScanFeed(documents)
        self.replies = 0
        self.malformed = 0
        self._hardware_id = documents.base_url.host or "robot"

    async def start(self, camera: StereoHeadModel | None) -> None:
        """Learn the robot's models and whether it has a stereo scan."""
        self.drive.camera = camera
        self.drive.drive = await fetch_drive_model(self.documents)
        if "stereo_scan" in self.drive.picks:
            await self.stereo.probe()
        else:
            self.stereo.enabled = False

    def publish(self, out: list[Outgoing]) -> None:
        """Send messages of the picked topics."""
        for outgoing in out:
            picked = outgoing.topic.pick in self.drive.picks
            if picked or outgoing.topic is TOPICS["tf_static"]:
                if self.thinning.keep(outgoing.topic, outgoing.stamp_ns):
                    self.bridge.publish(outgoing)

    async def reply(
        self,
        reply: MorducReply,
        resource: Resource,
        *,
        received_wall_s: float | None = None,
        augmented: Augmented | None = None,
    ) -> None:
        """Publish one fetched reply's messages, then its frame's stereo scan."""
        try:
            reply.check(resource)
            out = await asyncio.to_thread(
                self.drive.reply,
                reply,
                resource,
                received_wall_s=received_wall_s if received_wall_s is not None else time.time(),
                augmented=augmented,
            )
        except ProtocolError as err:
            self.malformed += 1
            logger.warning("%s: %s", resource.name, err)
            return
        self.replies += 1
        self.publish(out)
        if self.stereo.enabled:
            scan = await self.stereo.latest()
            if scan is not None:
                self.publish(self.drive.stereo_scan(scan.header, scan.scan, scan.etag))

    def verdict(self, text: str) -> None:
        """A move's verdict that came without a reply to carry it (a refusal, no answer)."""
        stamp = self.drive.stamp_ns or time.time_ns()
        self.publish([self.drive.motion(text, stamp)])

    def _stamp_of(self, status: object) -> int:
        """The document's TickCount on the drive's timeline, else now."""
        robot = status.get("robot") if isinstance(status, dict) else None
        tick = robot.get("tick_count_ms") if isinstance(robot, dict) else None
        if isinstance(tick, int) and not isinstance(tick, bool) and 0 <= tick < 1 << 32:
            stamp = self.drive.clock.stamp_of(tick)
            if stamp is not None:
                return stamp
        return time.time_ns()

    async def diagnostics(self) -> None:
        """``/diagnostics`` from ``/status.json``, once a second until cancelled."""
        if "diagnostics" not in self.drive.picks:
            return
        while True:
            started = time.monotonic()
            document = await self.documents.get(STATUS_PATH)
            status: object = None
            if document is not None and document.status == 200:
                try:
                    status = parse_json_object(
                        document.body, STATUS_PATH, max_bytes=self.documents.max_json_bytes
                    )
                except JsonError as err:
                    logger.warning("%s", err)
            stamp = self._stamp_of(status)
            message = messages.diagnostics(statuses(status, self._hardware_id), stamp)
            self.bridge.publish(Outgoing(TOPICS["diagnostics"], stamp, message))
            await asyncio.sleep(max(0.0, DIAGNOSTICS_PERIOD_S - (time.monotonic() - started)))
