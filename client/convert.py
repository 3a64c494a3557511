"""``morduc-client convert``: an existing ``.http`` recording as a ROS 2 bag (MCAP).

The replies are taken in their recorded order (the file names' numbers); a ``camera.json``
beside them places the eyes in ``/tf_static``. Each reply is anchored in wall-clock time by
``record.jsonl``'s ``wall_time`` where the recording has it, else by its file's modification
time. A malformed reply, ``record.jsonl`` line or ``camera.json`` is named, counted and
skipped, like ``replay`` does.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from client.camera import recorded_camera_models
from client.config import EXIT_FAILED, EXIT_OK, ClientConfig, validation_message
from client.decode import resource_of
from client.inputs import read_lines, read_reply_file
from client.output import RunStats
from client.replay import replay_files
from client.ros.feeds import recorded_drive_model, recorded_stereo_scans
from client.session import gives_up_on, open_bag
from protocol.errors import JsonError, ProtocolError, ReplyError
from protocol.jsondoc import parse_json_object

logger = logging.getLogger(__name__)

RECORD_INDEX = "record.jsonl"
MAX_WALL_TIME_S = 2**31
"""A recorded ``wall_time`` is before 2038-01-19: a ROS 2 stamp's seconds are 32-bit."""


class RecordedArrival(BaseModel):
    """What ``convert`` takes from a ``record.jsonl`` line: which file came when."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    file: str = Field(strict=True)
    wall_time: float | None = Field(None, ge=0, lt=MAX_WALL_TIME_S, strict=True)
    """``time.time()`` when the reply arrived; absent in older recordings."""


class _Converter:
    """One conversion's counters and error budget."""

    def __init__(self, config: ClientConfig) -> None:
        self.config = config
        self.stats = RunStats()

    def gives_up(self, what: Path | str, err: OSError | ProtocolError) -> bool:
        return gives_up_on(self.stats, self.config, "convert", what, err)

    def wall_times(self, folder: Path) -> dict[str, float] | None:
        """File name -> ``time.time()`` of its arrival, from ``record.jsonl`` where it says;
        ``None`` past ``--max-errors``."""
        index = folder / RECORD_INDEX
        times: dict[str, float] = {}
        if not index.exists():
            return times
        try:
            for number, line in read_lines(index, self.config.max_json_bytes):
                what = f"{index} line {number}"
                if line is not None and not line.strip():
                    continue
                try:
                    arrival = _arrival(line, what, self.config.max_json_bytes)
                except ProtocolError as err:
                    if self.gives_up(what, err):
                        return None
                    continue
                if arrival.wall_time is not None:
                    times[arrival.file] = arrival.wall_time
        except OSError as err:
            return None if self.gives_up(index, err) else times
        return times


def _arrival(line: bytes | None, what: str, max_bytes: int) -> RecordedArrival:
    if line is None:
        raise JsonError(f"{what}: longer than {max_bytes} bytes (--max-json-bytes)")
    document = parse_json_object(line, what, max_bytes=max_bytes)
    try:
        return RecordedArrival.model_validate(document)
    except ValidationError as err:
        raise JsonError(f"{what}: {validation_message(err)}") from err


def _arrived(path: Path, walls: dict[str, float]) -> float:
    """When the reply of ``path`` arrived: its ``record.jsonl`` time, else its file's."""
    wall = walls.get(path.name)
    if wall is not None:
        return wall
    modified = path.stat().st_mtime
    if not 0 <= modified < MAX_WALL_TIME_S:
        raise ReplyError(
            f"{path}: modified at {modified:.0f} s, outside what a ROS 2 stamp holds "
            f"(0 to {MAX_WALL_TIME_S} s), and no {RECORD_INDEX} time for it"
        )
    return modified


def run_convert(config: ClientConfig, inputs: Sequence[str], rosbag: Path) -> int:
    """Write the replies of ``inputs`` to a bag at ``rosbag``; returns the exit code.

    The eyes are placed by ``--camera-model FILE``, else by the first folder's ``camera.json``;
    the odometry's covariance comes from its ``drive.json``, ``/stereo_scan`` from its
    ``stereo_scan.jsonl`` (each scan after the replies recorded before it).
    """
    files = replay_files(inputs)
    folder = files[0].parent
    known = recorded_camera_models(files, config.camera_model, config.max_json_bytes)[folder]
    converter = _Converter(config)
    stats = converter.stats
    code = EXIT_OK
    walls: dict[str, float] = {}
    if known.problem is not None and converter.gives_up("camera model", known.problem):
        files, code = [], EXIT_FAILED
    folders = list(dict.fromkeys(path.parent for path in files))
    for each in folders:
        times = converter.wall_times(each)
        if times is None:
            files, code = [], EXIT_FAILED
            break
        walls.update(times)
    scans = sorted(
        (entry for each in folders for entry in recorded_stereo_scans(each, config.max_json_bytes)),
        key=lambda entry: entry[0],
    )
    bag = open_bag(rosbag, known.model, config)
    assert bag is not None
    bag.drive = recorded_drive_model(folder, config.max_json_bytes)
    with bag:
        next_scan = 0
        for path in files:
            try:
                reply = read_reply_file(path)
                received = _arrived(path, walls)
                bag.add_reply(reply, resource_of(reply, path), received_wall_s=received)
            except (OSError, ProtocolError) as err:
                if converter.gives_up(path, err):
                    code = EXIT_FAILED
                    break
                continue
            stats.frames += 1
            while next_scan < len(scans) and scans[next_scan][0] <= received:
                scan = scans[next_scan][1]
                bag.add_stereo_scan(scan.header, scan.scan, scan.etag)
                next_scan += 1
        for _, scan in scans[next_scan:]:
            bag.add_stereo_scan(scan.header, scan.scan, scan.etag)
    print(
        f"morduc-client convert: {stats.frames} replies, {bag.messages} messages "
        f"-> {rosbag} ({stats.malformed} malformed replies skipped)"
    )
    return code if stats.frames else EXIT_FAILED
