"""Each eye of a side-by-side JPEG as a JPEG of its own, without re-encoding where it can.

libjpeg-turbo cuts a JPEG along its blocks losslessly (the DCT coefficients are copied, not
decoded and encoded again): a crop must start on a whole MCU, 16 px wide for the usual 4:2:0
camera JPEG, and a 640-px eye is 40 of them. Where the eye's edge does not fall on one, or
libjpeg-turbo (``PyTurboJPEG`` over the system's ``libturbojpeg``) is not there, the eye is
decoded and encoded again at :data:`EYE_JPEG_QUALITY`; :attr:`EyeCutter.lossless` counts
which. Only the last column of an eye can differ after a cut (the decoder's chroma
upsampling looks one block across the edge); its luma is the same bits.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from client.pipeline import MAX_FRAME_PIXELS, decode_jpeg
from protocol.errors import ReplyError
from protocol.image import ImageSizeError, check_jpeg_pixels, encode_jpeg, split_stereo

try:
    from turbojpeg import TurboJPEG
except ImportError:  # pragma: no cover - PyTurboJPEG is a dependency
    TurboJPEG = None

logger = logging.getLogger(__name__)

EYE_JPEG_QUALITY = 95
"""The quality of an eye that had to be re-encoded."""
MCU_WIDTH = {0: 8, 1: 16, 2: 16, 3: 8, 4: 8, 5: 32}
"""MCU width in px by libjpeg-turbo's chroma subsampling (TJSAMP_444, 422, 420, GRAY,
440, 411)."""


@dataclass(frozen=True, slots=True)
class Eyes:
    """The two eyes of one side-by-side frame and each one's size."""

    left: bytes
    right: bytes
    width: int
    height: int
    lossless: bool


def _turbojpeg() -> TurboJPEG | None:
    if TurboJPEG is None:
        return None
    try:
        return TurboJPEG()
    except (OSError, RuntimeError) as err:  # the library itself is missing
        logger.warning("libturbojpeg not found (%s): eyes are re-encoded", err)
        return None


class EyeCutter:
    """Cuts side-by-side JPEGs into their eyes; counts the cuts (``lossless``) and the
    re-encodings (``reencoded``)."""

    def __init__(self, max_pixels: int = MAX_FRAME_PIXELS, *, lossless: bool = True) -> None:
        self.max_pixels = max_pixels
        self._turbo = _turbojpeg() if lossless else None
        self.lossless = 0
        self.reencoded = 0

    @property
    def can_cut(self) -> bool:
        """Whether libjpeg-turbo is there to cut without re-encoding."""
        return self._turbo is not None

    def split(self, jpeg: bytes, what: str = "frame") -> Eyes | None:
        """The eyes of ``jpeg``; ``None`` for a frame of odd width (not a pair).

        Raises :class:`ReplyError` for a body that is not a JPEG, declares more than
        ``max_pixels`` or does not decode.
        """
        try:
            width, height = check_jpeg_pixels(jpeg, self.max_pixels)
        except ImageSizeError as err:
            raise ReplyError(f"{what}: {err} (--max-pixels)") from err
        except ReplyError as err:
            raise ReplyError(f"{what}: {err}") from err
        if width % 2:
            return None
        half = width // 2
        cut = self._cut(jpeg, half, height)
        if cut is not None:
            self.lossless += 1
            return Eyes(cut[0], cut[1], half, height, lossless=True)
        image = decode_jpeg(jpeg, what, self.max_pixels)
        try:
            left, right = (encode_jpeg(eye, EYE_JPEG_QUALITY) for eye in split_stereo(image))
        except ValueError as err:
            raise ReplyError(f"{what}: an eye does not encode as JPEG: {err}") from err
        self.reencoded += 1
        return Eyes(left, right, half, height, lossless=False)

    def _cut(self, jpeg: bytes, half: int, height: int) -> tuple[bytes, bytes] | None:
        turbo = self._turbo
        if turbo is None:
            return None
        try:
            _, _, subsampling, _ = turbo.decode_header(jpeg)
            if half % MCU_WIDTH.get(subsampling, half + 1):
                return None
            left, right = turbo.crop_multiple(jpeg, [(0, 0, half, height), (half, 0, half, height)])
        except OSError as err:  # a JPEG libjpeg-turbo will not transform (progressive, ...)
            logger.debug("lossless cut refused: %s", err)
            return None
        return bytes(left), bytes(right)
