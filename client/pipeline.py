"""One frame's work after the fetch: check the reply, decode, fuse, encode.

Shared by the live ``run`` and the offline ``replay`` so both produce the same images.
Blocking (OpenCV) work: call it from a worker thread when an event loop is running.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from client.fusion import FusionOptions
from client.fusion.frame import fuse_frame
from client.fusion.stereo import show_eyes
from protocol.camera import EyeSide, StereoHeadModel
from protocol.errors import ProtocolError, ReplyError
from protocol.image import MAX_IMAGE_PIXELS, ImageError, ImageSizeError, encode_jpeg, split_stereo
from protocol.image import decode_jpeg as decode_image
from protocol.reply import MorducReply
from protocol.resources import Resource, Service

DEFAULT_JPEG_QUALITY = 85
MAX_FRAME_PIXELS = MAX_IMAGE_PIXELS
"""Frames declaring more pixels are refused before decoding: four 1280x960 stereo frames."""


@dataclass(frozen=True, slots=True)
class AugmentedFrame:
    """An encoded output frame and its frames.jsonl record (without the index)."""

    jpeg: bytes
    record: dict[str, Any]


def _ms(seconds: float) -> float:
    return round(seconds * 1000.0, 2)


def decode_jpeg(
    body: bytes, what: str, max_pixels: int = MAX_FRAME_PIXELS
) -> np.ndarray[Any, np.dtype[np.uint8]]:
    """Decode a JPEG body to BGR; :class:`ReplyError` if it does not decode or declares
    more than ``max_pixels`` (read from its frame header, before decoding)."""
    try:
        return decode_image(body, max_pixels)
    except ImageSizeError as err:
        raise ReplyError(f"{what}: {err} (--max-pixels)") from err
    except ImageError as err:
        raise ReplyError(f"{what}: {err}") from err


def process_reply(
    reply: MorducReply,
    resource: Resource,
    options: FusionOptions,
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    fetch_s: float | None = None,
    *,
    max_pixels: int = MAX_FRAME_PIXELS,
    camera: StereoHeadModel | None = None,
) -> AugmentedFrame:
    """Fuse one reply into an augmented JPEG.

    A ``datilaserandimg`` reply is fused; a ``stereo`` reply (no laser) gives the chosen
    eyes as they are, composed as ``options.eye`` says; other image services are passed on
    as decoded. ``camera`` is the head's camera model for ``camera`` registration (without
    one, the thesis's method). Raises
    :class:`ProtocolError` (a :class:`ReplyError`) for a reply to count and skip.
    """
    name = resource.name
    reply.check(resource)
    if reply.image is None:
        raise ReplyError(f"{name}: not an image resource; the client fuses image replies")
    try:
        odometry = reply.odometry
        laser = reply.laser
    except ProtocolError as err:
        raise ReplyError(f"{name}: {err}") from err
    started = time.perf_counter()
    image = decode_jpeg(reply.image, name, max_pixels)
    decoded = time.perf_counter()
    groups: list[dict[str, Any]] = []
    hidden: list[dict[str, Any]] = []
    try:
        if laser is not None:
            fused = fuse_frame(image, laser.samples, options, camera)
            output = fused.image
            groups = [obstacle.to_dict() for obstacle in fused.obstacles]
            hidden = [arrow.to_dict() for arrow in fused.out_of_view]
        elif resource.service is Service.STEREO:
            left, right = split_stereo(image)
            output = show_eyes(options.eye, {EyeSide.LEFT: left, EyeSide.RIGHT: right})
        else:
            output = image
    except ValueError as err:
        raise ReplyError(f"{name}: {err}") from err
    fused_at = time.perf_counter()
    try:
        encoded = encode_jpeg(output, jpeg_quality)
    except ValueError as err:
        raise ReplyError(f"{name}: the augmented image did not encode: {err}") from err
    done = time.perf_counter()
    timings = {
        "decode_ms": _ms(decoded - started),
        "fusion_ms": _ms(fused_at - decoded),
        "encode_ms": _ms(done - fused_at),
    }
    if fetch_s is not None:
        timings = {"fetch_ms": _ms(fetch_s), **timings}
    record: dict[str, Any] = {
        "resource": name,
        "odometry": odometry.to_dict() if odometry is not None else None,
        "laser": laser.summary() if laser is not None else None,
        "augmented": laser is not None,
        "size": [int(output.shape[1]), int(output.shape[0])],
        "obstacles": groups,
        "out_of_view": hidden,
        "timings": timings,
    }
    return AugmentedFrame(encoded, record)
