"""``morduc-client convert``: an existing ``.http`` recording as a ROS 2 bag (MCAP).

The replies are taken in their recorded order (the file names' numbers); a ``camera.json``
beside them places the eyes in ``/tf_static``. Each reply is anchored in wall-clock time by
``record.jsonl``'s ``wall_time`` where the recording has it, else by its file's modification
time. A malformed reply is named, counted and skipped, like ``replay`` does.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

from client.camera import recorded_camera_models
from client.config import EXIT_FAILED, EXIT_OK, ClientConfig
from client.decode import resource_of
from client.output import RunStats
from client.replay import replay_files
from client.session import gives_up_on, open_bag
from protocol.errors import ProtocolError
from protocol.reply import parse_reply

logger = logging.getLogger(__name__)

RECORD_INDEX = "record.jsonl"


def recorded_wall_times(folder: Path) -> dict[str, float]:
    """File name -> ``time.time()`` of its arrival, from ``record.jsonl`` where it says."""
    index = folder / RECORD_INDEX
    times: dict[str, float] = {}
    if not index.is_file():
        return times
    for line in index.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(entry, dict) and isinstance(entry.get("wall_time"), int | float):
            times[str(entry.get("file"))] = float(entry["wall_time"])
    return times


def run_convert(config: ClientConfig, inputs: Sequence[str], rosbag: Path) -> int:
    """Write the replies of ``inputs`` to a bag at ``rosbag``; returns the exit code.

    The eyes are placed by ``--camera-model FILE``, else by the first folder's ``camera.json``.
    """
    files = replay_files(inputs)
    folder = files[0].parent
    camera = recorded_camera_models(files, config.camera_model)[folder].model
    walls: dict[str, float] = {}
    for each in dict.fromkeys(path.parent for path in files):
        walls.update(recorded_wall_times(each))
    stats = RunStats()
    code = EXIT_OK
    bag = open_bag(rosbag, camera)
    assert bag is not None
    with bag:
        for path in files:
            try:
                reply = parse_reply(path.read_bytes())
                wall = walls.get(path.name)
                bag.add_reply(
                    reply,
                    resource_of(reply, path),
                    received_wall_s=wall if wall is not None else path.stat().st_mtime,
                )
            except (OSError, ProtocolError) as err:
                if gives_up_on(stats, config, "convert", path, err):
                    code = EXIT_FAILED
                    break
                continue
            stats.frames += 1
    print(
        f"morduc-client convert: {stats.frames} replies, {bag.messages} messages "
        f"-> {rosbag} ({stats.malformed} malformed replies skipped)"
    )
    return code if stats.frames else EXIT_FAILED
