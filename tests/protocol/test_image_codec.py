"""The JPEG decoder both sides share: simplejpeg's decode gives OpenCV's pixels, damage
OpenCV recovers from is recovered, and what does not decode is an error naming why."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import simplejpeg

from protocol.errors import ProtocolError, ReplyError
from protocol.image import (
    MAX_IMAGE_PIXELS,
    ImageError,
    ImageSizeError,
    check_jpeg_pixels,
    decode_jpeg,
    encode_jpeg,
)
from protocol.reply import parse_reply

REPLIES = Path(__file__).resolve().parents[2] / "fixtures" / "replies"


def recorded_jpegs() -> list[bytes]:
    bodies = []
    for path in sorted(REPLIES.glob("*/*.http")):
        try:
            reply = parse_reply(path.read_bytes())
        except ProtocolError:
            continue  # the recordings of malformed replies
        if reply.image is not None and reply.image.startswith(b"\xff\xd8"):
            bodies.append(reply.image)
    return bodies


def test_every_recorded_frame_decodes_to_opencvs_pixels() -> None:
    bodies = recorded_jpegs()
    assert len(bodies) >= 20
    for body in bodies:
        expected = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        image = decode_jpeg(body)
        assert image.dtype == np.uint8 and image.flags.c_contiguous
        np.testing.assert_array_equal(image, expected)


@pytest.mark.parametrize(
    "params",
    [[], [cv2.IMWRITE_JPEG_PROGRESSIVE, 1], [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, 0x111111]],
    ids=["baseline-420", "progressive", "444"],
)
def test_colour_and_grey_jpegs_decode_to_bgr_like_opencv(params: list[int]) -> None:
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (5, 5), 0)
    for source in (image, image[:, :, 1]):
        ok, data = cv2.imencode(".jpg", source, params)
        assert ok
        expected = cv2.imdecode(data, cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(decode_jpeg(data.tobytes()), expected)


def test_a_cmyk_jpeg_decodes_to_opencvs_bgr() -> None:
    cmyk = np.zeros((16, 16, 4), np.uint8)
    cmyk[:, :8] = (10, 200, 30, 0)
    cmyk[:, 8:] = (250, 250, 250, 250)
    data = simplejpeg.encode_jpeg(cmyk, 90, "CMYK")
    expected = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(decode_jpeg(data), expected)


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        (b"\xff\xd8" + bytes(300), "bytes do not decode as a JPEG"),
        (b"not a jpeg at all", "17 bytes do not decode"),
    ],
)
def test_what_does_not_decode_is_a_named_error(body: bytes, reason: str) -> None:
    with pytest.raises(ImageError, match=reason):
        decode_jpeg(body)


def test_a_png_body_is_not_a_jpeg() -> None:
    reply = parse_reply((REPLIES / "malformed" / "not_jpeg_stereo.jpg.http").read_bytes())
    assert reply.image is not None and reply.image.startswith(b"\x89PNG")
    with pytest.raises(ImageError, match="do not decode as a JPEG"):
        decode_jpeg(reply.image)


def test_recoverable_damage_is_decoded_as_opencv_does() -> None:
    rng = np.random.default_rng(0)
    scene = cv2.GaussianBlur(rng.integers(0, 255, (96, 128, 3), np.uint8), (5, 5), 0)
    ok, encoded = cv2.imencode(".jpg", scene)
    assert ok
    data = bytearray(encoded.tobytes())
    middle = len(data) // 2
    data[middle : middle + 20] = bytes(20)
    with pytest.raises(ValueError, match="Corrupt JPEG data"):
        simplejpeg.decode_jpeg(bytes(data), colorspace="BGR")  # its strict mode refuses it
    expected = cv2.imdecode(np.frombuffer(bytes(data), np.uint8), cv2.IMREAD_COLOR)
    assert expected is not None
    np.testing.assert_array_equal(decode_jpeg(bytes(data)), expected)


def test_a_truncated_frame_says_why() -> None:
    data = encode_jpeg(np.random.default_rng(1).integers(0, 256, (64, 64, 3), dtype=np.uint8))
    with pytest.raises(ImageError, match="Premature end of JPEG file"):
        decode_jpeg(data[: len(data) // 2])


def declaring(width: int, height: int) -> bytes:
    """A small JPEG whose frame header claims ``width`` x ``height``: a decompression bomb."""
    data = encode_jpeg(np.full((8, 16, 3), 90, np.uint8))
    at = data.find(b"\xff\xc0")
    return data[: at + 5] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + data[at + 9 :]


def test_a_jpeg_declaring_more_than_the_limit_is_refused_before_decoding(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("decoded")

    monkeypatch.setattr(simplejpeg, "decode_jpeg", never)
    with pytest.raises(
        ImageSizeError, match="JPEG of 32000x32000 pixels is over the limit of 4915200"
    ):
        decode_jpeg(declaring(32000, 32000))
    with pytest.raises(ImageSizeError, match="16x8 pixels is over the limit of 127") as info:
        decode_jpeg(declaring(16, 8), max_pixels=127)
    assert (info.value.width, info.value.height, info.value.limit) == (16, 8, 127)
    assert MAX_IMAGE_PIXELS == 4 * 1280 * 960


def test_the_size_refusal_is_both_an_image_error_and_a_reply_to_skip() -> None:
    assert issubclass(ImageSizeError, ImageError) and issubclass(ImageSizeError, ReplyError)
    assert check_jpeg_pixels(declaring(16, 8), max_pixels=128) == (16, 8)
    with pytest.raises(ReplyError, match="not a JPEG"):
        check_jpeg_pixels(b"\x89PNG")


def test_encode_jpeg_checks_its_input_and_names_it() -> None:
    eye = np.zeros((8, 8, 3), np.uint8)
    assert encode_jpeg(eye).startswith(b"\xff\xd8")
    with pytest.raises(ValueError, match=r"image must be a BGR uint8 array .* float64"):
        encode_jpeg(np.zeros((8, 8, 3)))
    with pytest.raises(ValueError, match=r"image must be .* \(8, 8\)"):
        encode_jpeg(np.zeros((8, 8), np.uint8))
