"""What a bag or the live bridge fetches beside the Morduc replies, and keeps beside a recording.

The robot's JSON documents: ``/drive.json`` (the encoder model, for the odometry's
covariance), ``/scan.json?source=stereo`` (the stereo scan in its own window and frame, for
``/stereo_scan``) and ``/status.json`` (the live ``/diagnostics``). Each is one GET with no
retries (the next frame asks again), its body capped at :data:`MAX_DOCUMENT_BYTES`.

Beside a recording (``record``) they are kept so that ``convert`` writes the same bag:
``drive.json``, and ``stereo_scan.jsonl`` with one line per frame's stereo scan
(``{"wall_time": s, "etag": "\\"1234\\"", "scan": {...}}``).
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Self, TextIO

import aiohttp
from yarl import URL

from client.fetch import read_json_body
from client.inputs import read_lines, read_regular_file
from protocol.drive import (
    DRIVE_MODEL_PATH,
    DriveModel,
    DriveModelError,
    build_drive_model,
    parse_drive_model,
)
from protocol.errors import JsonError, JsonSizeError, ProtocolError
from protocol.jsondoc import MAX_JSON_BYTES, parse_json_object
from protocol.laserscan import LaserScan, ScanHeader, header_from_document, scan_from_document

if TYPE_CHECKING:
    from client.rosbag import DriveBag

logger = logging.getLogger(__name__)

MAX_DOCUMENT_BYTES = 1 << 20
"""A JSON document of the robot's longer than this is refused (1 MiB)."""
STEREO_SCAN_PATH = "/scan.json?source=stereo"
DRIVE_MODEL_FILE = "drive.json"
STEREO_SCAN_FILE = "stereo_scan.jsonl"
STEREO_MODES = ("stereo", "both", "fused")
"""The server's laser modes that have a stereo scan (``/status.json``'s ``laser_mode``)."""


@dataclass(frozen=True, slots=True)
class Document:
    """One reply to a document request."""

    status: int
    etag: str | None
    body: bytes


class RobotDocuments:
    """GETs the robot's JSON documents over one aiohttp session (``async with``)."""

    def __init__(
        self, base_url: URL, timeout_s: float = 5.0, max_json_bytes: int = MAX_JSON_BYTES
    ) -> None:
        self.base_url = base_url
        self.timeout_s = timeout_s
        self.max_json_bytes = max_json_bytes
        self._session: aiohttp.ClientSession | None = None

    async def __aenter__(self) -> Self:
        self._session = aiohttp.ClientSession(auto_decompress=False)
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Close the session; idempotent."""
        if self._session is not None:
            await self._session.close()
            self._session = None

    def url_of(self, path: str) -> URL:
        """The URL of ``path`` (with its query) on the robot, under the robot URL's path."""
        where, _, query = path.partition("?")
        base = self.base_url
        url = base.with_path(base.path.rstrip("/") + where, encoded=False)
        return url.with_query(query) if query else url

    async def get(self, path: str) -> Document | None:
        """``GET path``; ``None`` when the robot did not answer or the body was too long
        (logged), so a caller goes on with the next frame."""
        if self._session is None:
            raise RuntimeError("RobotDocuments used outside 'async with'")
        url = self.url_of(path)
        try:
            async with (
                asyncio.timeout(self.timeout_s),
                self._session.get(url, allow_redirects=False) as response,
            ):
                body = await read_json_body(response, path, self.max_json_bytes)
                return Document(response.status, response.headers.get("ETag"), body.data)
        except JsonSizeError as err:
            logger.warning("%s", err)
        except (OSError, TimeoutError, aiohttp.ClientError) as err:
            logger.debug("%s did not answer: %s", url, str(err) or type(err).__name__)
        return None


async def fetch_drive_model(documents: RobotDocuments) -> DriveModel | None:
    """The robot's ``/drive.json``; ``None`` (said once in the log) when it has none."""
    document = await documents.get(DRIVE_MODEL_PATH)
    if document is None or document.status != 200:
        status = "no answer" if document is None else f"status {document.status}"
        logger.info("no drive model (%s): the odometry's covariance is unknown", status)
        return None
    try:
        return parse_drive_model(document.body, DRIVE_MODEL_PATH, documents.max_json_bytes)
    except DriveModelError as err:
        logger.warning("%s", err)
        return None


@dataclass(frozen=True, slots=True)
class StereoScan:
    """One ``/scan.json?source=stereo`` reply, parsed."""

    header: ScanHeader
    scan: LaserScan
    etag: str | None
    document: object
    """The JSON as served (what ``stereo_scan.jsonl`` keeps)."""


def parse_stereo_scan(
    body: bytes | str, etag: str | None, max_json_bytes: int = MAX_JSON_BYTES
) -> StereoScan:
    """A stereo scan document (bounded, :func:`protocol.jsondoc.parse_json`);
    :class:`ProtocolError` naming what is wrong."""
    document = parse_json_object(
        body, STEREO_SCAN_PATH, max_bytes=max_json_bytes, allow_non_finite=True
    )
    return stereo_scan_of(document, etag)


def stereo_scan_of(document: object, etag: str | None) -> StereoScan:
    """A parsed stereo scan document as a :class:`StereoScan`."""
    return StereoScan(header_from_document(document), scan_from_document(document), etag, document)


class StereoScanFeed:
    """The stereo scan of the robot's latest frame, asked for after each reply while the
    robot has one (its ``laser_mode`` in ``/status.json``, else the first answer says)."""

    def __init__(self, documents: RobotDocuments) -> None:
        self.documents = documents
        self.enabled: bool | None = None
        """``None`` until known."""
        self.refused = 0

    async def probe(self) -> bool:
        """Whether the robot serves a stereo scan (from ``/status.json``, else one try)."""
        status = await self.documents.get("/status.json")
        ok = status is not None and status.status == 200
        mode = _laser_mode(status.body, self.documents.max_json_bytes) if status and ok else None
        if mode is not None:
            self.enabled = mode in STEREO_MODES
        else:
            document = await self.documents.get(STEREO_SCAN_PATH)
            self.enabled = document is not None and document.status == 200
            if document is not None and self.enabled:
                try:
                    parse_stereo_scan(document.body, document.etag, self.documents.max_json_bytes)
                except ProtocolError:
                    self.enabled = False  # not a Morduc server's scan: not asked again
        return self.enabled

    async def latest(self) -> StereoScan | None:
        """The latest frame's stereo scan; ``None`` when there is none now (counted)."""
        if self.enabled is None:
            await self.probe()
        if not self.enabled:
            return None
        document = await self.documents.get(STEREO_SCAN_PATH)
        if document is None or document.status != 200:
            self.refused += 1
            return None
        try:
            return parse_stereo_scan(document.body, document.etag, self.documents.max_json_bytes)
        except ProtocolError as err:
            self.refused += 1
            logger.warning("%s: %s", STEREO_SCAN_PATH, err)
            return None


def _laser_mode(body: bytes, max_json_bytes: int) -> str | None:
    try:
        status = parse_json_object(body, "/status.json", max_bytes=max_json_bytes)
    except JsonError:
        return None
    robot = status.get("robot")
    sources = robot.get("sources") if isinstance(robot, dict) else None
    mode = sources.get("laser_mode") if isinstance(sources, dict) else None
    return mode if isinstance(mode, str) else None


# -- beside a recording ------------------------------------------------------------------
def save_drive_model(model: DriveModel | None, folder: Path) -> Path | None:
    """Write ``folder/drive.json`` (a stale one is removed when none is known)."""
    path = folder / DRIVE_MODEL_FILE
    if model is None:
        path.unlink(missing_ok=True)
        return None
    path.write_text(build_drive_model(model), encoding="utf-8")
    return path


def recorded_drive_model(folder: Path, max_json_bytes: int = MAX_JSON_BYTES) -> DriveModel | None:
    """``folder/drive.json`` where a recording has one (a bad one is logged and ignored)."""
    path = folder / DRIVE_MODEL_FILE
    if not path.is_file():
        return None
    try:
        return parse_drive_model(read_regular_file(path, max_json_bytes), str(path), max_json_bytes)
    except (OSError, DriveModelError) as err:
        logger.warning("%s: %s", path, err)
        return None


def stereo_scan_line(scan: StereoScan, wall_time_s: float) -> str:
    """The ``stereo_scan.jsonl`` line of one stereo scan."""
    entry = {"wall_time": round(wall_time_s, 6), "etag": scan.etag, "scan": scan.document}
    return json.dumps(entry, allow_nan=False)


def recorded_stereo_scans(
    folder: Path, max_json_bytes: int = MAX_JSON_BYTES
) -> Iterator[tuple[float, StereoScan]]:
    """``(wall_time, scan)`` of each good line of ``folder/stereo_scan.jsonl`` (each line
    bounded like a JSON document); a bad line is logged and skipped."""
    path = folder / STEREO_SCAN_FILE
    if not path.is_file():
        return
    try:
        for number, line in read_lines(path, max_json_bytes):
            try:
                if line is None:
                    raise ProtocolError(f"longer than {max_json_bytes} bytes")
                entry = parse_json_object(line, f"{path} line {number}", max_bytes=max_json_bytes)
                wall = entry.get("wall_time")
                if isinstance(wall, bool) or not isinstance(wall, int | float):
                    raise ProtocolError("not a stereo scan line: no wall_time")
                etag = entry.get("etag")
                scan = stereo_scan_of(entry.get("scan"), etag if isinstance(etag, str) else None)
            except ProtocolError as err:
                logger.warning("%s line %d skipped: %s", path, number, err)
                continue
            yield float(wall), scan
    except OSError as err:
        logger.warning("%s: %s", path, err)


class DriveExtras:
    """The documents a drive's bag and recording keep beside the replies (``async with``).

    On entry: the drive model (``bag.drive``, ``folder/drive.json``) and whether the robot
    has a stereo scan; then :meth:`after_reply` fetches the latest frame's stereo scan into
    the bag (``/stereo_scan``) and ``folder/stereo_scan.jsonl``. Without a bag or a folder
    it asks for nothing.
    """

    def __init__(
        self,
        base_url: URL,
        timeout_s: float,
        bag: DriveBag | None,
        folder: Path | None = None,
        max_json_bytes: int = MAX_JSON_BYTES,
    ) -> None:
        self.bag = bag
        self.folder = folder
        self.documents = RobotDocuments(base_url, timeout_s, max_json_bytes)
        self.feed = StereoScanFeed(self.documents)
        self.scans = 0
        self._lines: TextIO | None = None

    @property
    def wanted(self) -> bool:
        """Whether anything keeps what is fetched."""
        return self.bag is not None or self.folder is not None

    async def __aenter__(self) -> Self:
        if not self.wanted:
            return self
        await self.documents.__aenter__()
        drive = await fetch_drive_model(self.documents)
        if self.bag is not None:
            self.bag.drive = drive
        stereo = self.bag is None or "stereo_scan" in self.bag.drive_messages.picks
        if self.folder is not None:
            save_drive_model(drive, self.folder)
            (self.folder / STEREO_SCAN_FILE).unlink(missing_ok=True)
            stereo = True
        if stereo and await self.feed.probe() and self.folder is not None:
            self._lines = (self.folder / STEREO_SCAN_FILE).open("w", encoding="utf-8")
        else:
            self.feed.enabled = self.feed.enabled and stereo
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._lines is not None:
            self._lines.close()
            self._lines = None
        await self.documents.close()

    async def after_reply(self) -> None:
        """Keep the latest frame's stereo scan, where the robot has one."""
        if not self.wanted or not self.feed.enabled:
            return
        scan = await self.feed.latest()
        if scan is None:
            return
        if self.bag is not None:
            self.scans += self.bag.add_stereo_scan(scan.header, scan.scan, scan.etag)
        if self._lines is not None:
            self._lines.write(stereo_scan_line(scan, time.time()) + "\n")
            self._lines.flush()
