"""A JPEG's dimensions read from its frame header, before anything decodes it.

A reply's JPEG may declare any size up to 65535 x 65535 in a few hundred bytes; a decoder
allocates what it declares. :func:`jpeg_size` walks the marker segments up to the first
start-of-frame (SOF) header and returns the declared width and height, so that a caller
can refuse a frame too large to decode (ITU-T T.81, annex B).
"""

from __future__ import annotations

from protocol.errors import ReplyError

_SOI = b"\xff\xd8"
# Start-of-frame markers: C0..CF except C4 (DHT), C8 (JPG, reserved) and CC (DAC).
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
# Markers without a length field: TEM, RST0..RST7 (SOI and EOI cannot come before a SOF).
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})
_EOI = 0xD9
_SOS = 0xDA


def jpeg_size(data: bytes) -> tuple[int, int]:
    """The ``(width, height)`` the JPEG ``data`` declares in its SOF header.

    Raises :class:`ReplyError` when ``data`` is not a JPEG, ends before its frame header,
    or declares a zero size (the DNL form, where the height follows the first scan, is
    refused too: no camera writes it).
    """
    if not data.startswith(_SOI):
        raise ReplyError(f"not a JPEG: starts {data[:4].hex(' ') or 'empty'}")
    position = len(_SOI)
    end = len(data)
    while position + 4 <= end:
        if data[position] != 0xFF:
            raise ReplyError(f"JPEG marker expected at byte {position}")
        marker = data[position + 1]
        if marker == 0xFF:  # fill byte before a marker
            position += 1
            continue
        if marker in _STANDALONE:
            position += 2
            continue
        if marker in (_EOI, _SOS):
            break
        length = int.from_bytes(data[position + 2 : position + 4], "big")
        if length < 2:
            raise ReplyError(f"JPEG segment at byte {position} has length {length}")
        if marker in _SOF_MARKERS:
            if position + 9 > end:
                break
            height = int.from_bytes(data[position + 5 : position + 7], "big")
            width = int.from_bytes(data[position + 7 : position + 9], "big")
            if not width or not height:
                raise ReplyError(f"JPEG frame header declares {width}x{height} pixels")
            return width, height
        position += 2 + length
    raise ReplyError("JPEG without a frame header (SOF) before its image data")
