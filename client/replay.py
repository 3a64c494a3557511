"""``morduc-client replay``: the same fusion over recorded ``.http`` replies, offline."""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from client.camera import choose_registration, recorded_camera_models
from client.config import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    ClientConfig,
    UsageError,
)
from client.decode import resource_of
from client.inputs import read_reply_file
from client.output import Progress, RunStats
from client.pipeline import process_reply
from client.session import frame_writer, gives_up_on, require_out
from protocol.errors import ProtocolError
from protocol.names import DATA_HEADER
from protocol.reply import MorducReply
from protocol.resources import Extension, Resource, Service

logger = logging.getLogger(__name__)


def replay_files(inputs: Sequence[str]) -> list[Path]:
    """The ``.http`` files named, directories expanded with their subdirectories (sorted).

    Anything named that exists is listed, whatever it is: reading it
    (:func:`client.inputs.read_reply_file`) refuses what is not a regular file, named and
    counted. Raises :class:`UsageError` if there are none.
    """
    files: list[Path] = []
    for name in inputs:
        path = Path(name)
        if path.is_dir():
            files += sorted(path.rglob("*.http"))
        elif path.exists():
            files.append(path)
        else:
            raise UsageError(f"no such file or directory: {name}")
    if not files:
        raise UsageError(f"no .http replies in {', '.join(inputs)}")
    return files


def _replayed_resource(reply: MorducReply, path: Path, override: Resource | None) -> Resource:
    if override is not None:
        return override
    resource = resource_of(reply, path)
    if resource is not None:
        return resource
    if reply.header(DATA_HEADER) is not None:
        return Resource(Service.DATILASERANDIMG, None, Extension.JPG)
    return Resource(Service.STEREO, None, Extension.JPG)


def run_replay(config: ClientConfig, inputs: Sequence[str], override: Resource | None) -> int:
    """``morduc-client replay``: the same fusion over recorded replies."""
    out = require_out(config)
    files = replay_files(inputs)
    cameras = recorded_camera_models(files, config.camera_model, config.max_json_bytes)
    chosen = {
        folder: choose_registration(config.fusion, known, "replay")
        for folder, known in cameras.items()
    }
    stats = RunStats()
    progress = Progress(len(files), "morduc-client replay")
    code = EXIT_OK
    with frame_writer(out) as writer:
        for said in dict.fromkeys(line for _, line in chosen.values()):
            print(said, file=sys.stderr)
        for known in cameras.values():
            if known.problem is not None and gives_up_on(
                stats, config, "replay", "camera model", known.problem
            ):
                code, files = EXIT_FAILED, []
                break
        try:
            for path in files:
                try:
                    reply = read_reply_file(path)
                    resource = _replayed_resource(reply, path, override)
                    if resource.extension is Extension.TXT:
                        # laser.txt has nothing to fuse: checked, counted, not written.
                        reply.check(resource)
                        stats.without_image += 1
                        logger.info("%s: %s has no image to fuse", path, resource.name)
                        continue
                    fusion = chosen[path.parent][0]
                    frame = process_reply(
                        reply,
                        resource,
                        fusion,
                        config.jpeg_quality,
                        max_pixels=config.max_pixels,
                        camera=cameras[path.parent].model,
                    )
                except (OSError, ProtocolError) as err:
                    if gives_up_on(stats, config, "replay", path, err):
                        code = EXIT_FAILED
                        break
                    continue
                writer.write(frame.jpeg, {"source": str(path), **frame.record})
                stats.frames += 1
                progress.update(stats)
        except KeyboardInterrupt:
            stats.interrupted = True
        finally:
            progress.close()
    print(stats.summary(out))
    if stats.interrupted:
        return EXIT_INTERRUPTED
    return code if stats.frames else EXIT_FAILED
