"""Camera images as the server and the client both handle them: checks, the stereo split, JPEG.

An image is a ``uint8`` numpy array, BGR ``(H, W, 3)`` or grey ``(H, W)``; a Morduc stereo
frame is the left eye then the right eye side by side, ``(H, 2W, 3)``. Pure functions, no IO.
"""

from __future__ import annotations

import contextlib
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import simplejpeg

from protocol.errors import ReplyError
from protocol.jpeg import jpeg_size

Image = npt.NDArray[np.uint8]

MAX_IMAGE_PIXELS = 4 * 1280 * 960
"""A JPEG declaring more pixels is refused before decoding: four 1280x960 stereo frames
(a decoder allocates what the frame header declares, up to 65535 x 65535 x 3 bytes)."""


class ImageError(ValueError):
    """An array that is not the image asked for; the message names the argument."""


class ImageTypeError(ImageError, TypeError):
    """Not a ``uint8`` numpy array at all (a ``TypeError`` as well as an :class:`ImageError`)."""


class ImageSizeError(ImageError, ReplyError):
    """A JPEG that declares more pixels than allowed, refused before it is decoded (a reply
    to skip: a :class:`~protocol.errors.ReplyError` as well as an :class:`ImageError`)."""

    def __init__(self, width: int, height: int, limit: int) -> None:
        super().__init__(f"JPEG of {width}x{height} pixels is over the limit of {limit}")
        self.width = width
        self.height = height
        self.limit = limit


def check_jpeg_pixels(data: bytes, max_pixels: int = MAX_IMAGE_PIXELS) -> tuple[int, int]:
    """The ``(width, height)`` the JPEG ``data`` declares, read from its frame header.

    Raises :class:`ImageSizeError` when that is more than ``max_pixels``, and
    :class:`~protocol.errors.ReplyError` when ``data`` is not a JPEG with a frame header.

    >>> check_jpeg_pixels(encode_jpeg(np.zeros((8, 16, 3), np.uint8)), max_pixels=100)
    Traceback (most recent call last):
    ...
    protocol.image.ImageSizeError: JPEG of 16x8 pixels is over the limit of 100
    """
    width, height = jpeg_size(data)
    if width * height > max_pixels:
        raise ImageSizeError(width, height, max_pixels)
    return width, height


def check_image(image: object, name: str, channels: int | None = 3) -> Image:
    """``image`` if it is a non-empty ``uint8`` image with ``channels`` (``None``: grey, 2-D).

    >>> check_image(np.zeros((2, 4, 3), np.uint8), "eye").shape
    (2, 4, 3)
    >>> check_image(np.zeros((2, 4)), "eye")
    Traceback (most recent call last):
    ...
    protocol.image.ImageTypeError: eye must be a BGR uint8 array (H, W, 3), got float64 (2, 4)
    """
    if not isinstance(image, np.ndarray):
        raise ImageTypeError(f"{name} must be a numpy array, got {type(image).__name__}")
    if channels is None:
        wanted, fits = "a grey uint8 array (H, W)", image.ndim == 2
    else:
        colour = "BGR " if channels == 3 else ""
        wanted = f"a {colour}uint8 array (H, W, {channels})"
        fits = image.ndim == 3 and image.shape[2] == channels
    if image.dtype != np.uint8:
        raise ImageTypeError(f"{name} must be {wanted}, got {image.dtype} {image.shape}")
    if not fits:
        raise ImageError(f"{name} must be {wanted}, got {image.dtype} {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ImageError(f"{name} is empty: shape {image.shape}")
    return image


def split_stereo(stereo_pair: npt.NDArray[Any], name: str = "stereo_pair") -> tuple[Image, Image]:
    """The left and right eyes of a side-by-side stereo frame ``(H, 2W, 3)``, split at ``W``.

    Both are views into ``stereo_pair`` (no copy): copy before writing into them.

    >>> left, right = split_stereo(np.zeros((2, 6, 3), np.uint8))
    >>> left.shape, right.shape
    ((2, 3, 3), (2, 3, 3))
    """
    pair = check_image(stereo_pair, name)
    width2 = pair.shape[1]
    if width2 % 2:
        raise ImageError(f"{name} width {width2} is odd: expected two eyes of equal width")
    width = width2 // 2
    return pair[:, :width], pair[:, width:]


def decode_jpeg(data: bytes, max_pixels: int = MAX_IMAGE_PIXELS) -> Image:
    """The BGR image ``(H, W, 3)`` of a JPEG (colour, grey or CMYK); :class:`ImageError`
    with libjpeg-turbo's reason if it does not decode, :class:`ImageSizeError` (before any
    decoding) if it declares more than ``max_pixels``.

    libjpeg-turbo through ``simplejpeg``: the same pixels as OpenCV's ``imdecode`` in 0.8 of
    its time here, half where freed buffers are not kept (OpenCV fills a buffer of its own
    besides the image: twice the page faults). Its strict mode also
    refuses damage it could recover from ("Corrupt JPEG data: 145 extraneous bytes"); such a
    frame goes to OpenCV, which decodes it as it always did, and refuses a truncated one.

    >>> decode_jpeg(encode_jpeg(np.zeros((8, 16, 3), np.uint8))).shape
    (8, 16, 3)
    """
    try:
        width, height = check_jpeg_pixels(data, max_pixels)
    except ImageSizeError:
        raise
    except ReplyError as err:
        raise ImageError(f"{len(data)} bytes do not decode as a JPEG: {err}") from err
    try:
        image: Image = simplejpeg.decode_jpeg(data, colorspace="BGR")
    except ValueError as err:
        reason = str(err).strip() or "libjpeg-turbo refused it"
    else:
        return image
    recovered = None  # a JPEG for sure (its frame header was read): OpenCV would take a PNG too
    with contextlib.suppress(cv2.error):
        recovered = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if recovered is None:
        raise ImageError(f"{len(data)} bytes of a {width}x{height} JPEG do not decode: {reason}")
    return np.asarray(recovered, dtype=np.uint8)


def encode_jpeg(image: Image, quality: int = 80) -> bytes:
    """The JPEG bytes of a BGR image ``(H, W, 3)`` at ``quality`` (0..100).

    >>> encode_jpeg(np.zeros((8, 8, 3), np.uint8))[:2]
    b'\\xff\\xd8'
    """
    check_image(image, "image")
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ImageError(f"JPEG encoding failed for an image of shape {image.shape}")
    return bytes(data)
