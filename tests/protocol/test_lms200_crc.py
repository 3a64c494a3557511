"""The LMS200 CRC-16: the listing's check values and a bit-by-bit oracle written from its rule."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.lms200.crc import LONGEST_INPUT, crc16
from protocol.lms200.telegram import HEADER_SIZE, MAX_LENGTH


def _crc_by_the_rule(data: bytes) -> int:
    """The scanner's rule one bit at a time: shift, XOR 0x8005 on carry, XOR in the word."""
    register = previous = 0
    for byte in data:
        register <<= 1
        if register & 0x10000:
            register ^= 0x8005
        register = (register & 0xFFFF) ^ (previous << 8 | byte)
        previous = byte
    return register


def test_check_values_from_the_listing() -> None:
    assert crc16(bytes.fromhex("020002003001")).to_bytes(2, "little") == bytes.fromhex("3118")
    assert crc16(bytes.fromhex("0200010031")).to_bytes(2, "little") == bytes.fromhex("1512")
    assert crc16(b"") == 0


def test_covers_the_longest_telegram_and_no_more() -> None:
    assert LONGEST_INPUT == HEADER_SIZE + MAX_LENGTH
    longest = bytes(range(256)) * 3 + bytes(LONGEST_INPUT - 768)
    assert crc16(longest) == _crc_by_the_rule(longest)
    with pytest.raises(ValueError, match=f"at most {LONGEST_INPUT} bytes, got {LONGEST_INPUT + 1}"):
        crc16(longest + b"\x00")


@given(st.binary(max_size=LONGEST_INPUT))
def test_agrees_with_the_rule_for_every_length(data: bytes) -> None:
    expected = _crc_by_the_rule(data)
    assert crc16(data) == expected
    assert crc16(bytearray(data)) == expected
    assert crc16(memoryview(data)) == expected
