"""LMS200 codec: frames from the telegram listing, replies, round trips."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import TelegramError
from protocol.headers import BEYOND_MAX, NO_RETURN, LaserData
from protocol.lms200.replies import (
    MeasuredValues,
    ModeReply,
    ModeResult,
    Refused,
    StatusReply,
    Units,
    VariantReply,
    morduc_sample,
)
from protocol.lms200.telegram import (
    LMS_ADDRESS,
    MAX_LENGTH,
    OperatingMode,
    Telegram,
    Variant,
    baud_request,
    decode_variant_request,
    mode_request,
    status_request,
    values_request,
    variant_request,
)


def test_request_frames_from_the_listing() -> None:
    assert values_request().build() == bytes.fromhex("02 00 02 00 30 01 31 18")
    assert status_request().build() == bytes.fromhex("02 00 01 00 31 15 12")


@pytest.mark.parametrize(
    ("baud", "code"), [(38400, 0x40), (19200, 0x41), (9600, 0x42), (500000, 0x48)]
)
def test_baud_requests(baud: int, code: int) -> None:
    frame = baud_request(baud).build()
    assert frame[:6] == bytes((0x02, 0x00, 0x02, 0x00, 0x20, code))
    assert Telegram.parse(frame) == Telegram(0x20, bytes((code,)))


def test_mode_requests() -> None:
    assert mode_request(OperatingMode.CONTINUOUS).data == b"\x24"
    assert mode_request(OperatingMode.ON_REQUEST).data == b"\x25"
    install = mode_request(OperatingMode.INSTALLATION)
    assert install.data == b"\x00SICK_LMS"
    assert install.length == 10
    with pytest.raises(TelegramError, match="password"):
        mode_request(OperatingMode.INSTALLATION, b"short")
    with pytest.raises(TelegramError, match="115200"):
        baud_request(115200)


def test_variant_request() -> None:
    request = variant_request(Variant(180, 100))
    assert request.build()[4:9] == bytes.fromhex("3b b4 00 64 00")
    assert decode_variant_request(request) == Variant(180, 100)
    assert Variant.parse("100,25") == Variant(100, 25)
    assert Variant(100, 25).count == 401
    with pytest.raises(TelegramError, match=r"variant 180 deg at 0\.25"):
        Variant(180, 25)
    with pytest.raises(TelegramError, match="illegal variant"):
        Variant.parse("180")


@given(
    command=st.integers(0, 255),
    data=st.binary(max_size=MAX_LENGTH - 2),
    status=st.integers(0, 255),
    from_lms=st.booleans(),
)
def test_telegram_round_trip(command: int, data: bytes, status: int, from_lms: bool) -> None:
    telegram = Telegram(command, data, LMS_ADDRESS, status) if from_lms else Telegram(command, data)
    assert Telegram.parse(telegram.build()) == telegram
    assert len(telegram.build()) == telegram.size


def test_parse_rejects_bad_frames() -> None:
    frame = bytearray(values_request().build())
    with pytest.raises(TelegramError, match="CRC"):
        Telegram.parse(frame[:-1] + b"\x00")
    with pytest.raises(TelegramError, match="needs 8 bytes"):
        Telegram.parse(frame + b"\x00")
    with pytest.raises(TelegramError, match="STX"):
        Telegram.parse(b"\x03" + frame[1:])
    too_long = bytes((0x02, 0x80)) + (MAX_LENGTH + 1).to_bytes(2, "little") + b"\x00" * 3
    with pytest.raises(TelegramError, match="LEN 813"):
        Telegram.parse(too_long)
    with pytest.raises(TelegramError, match="exceeds"):
        Telegram(0x30, bytes(MAX_LENGTH))
    with pytest.raises(TelegramError, match="needs a status"):
        Telegram(0xB0, b"", LMS_ADDRESS)
    with pytest.raises(TelegramError, match="no status"):
        Telegram(0x30, b"", 0x00, 0)


def _scan_telegram(words: list[int], count_word: int) -> Telegram:
    data = count_word.to_bytes(2, "little") + b"".join(w.to_bytes(2, "little") for w in words)
    return Telegram(0xB0, data, LMS_ADDRESS, 0x10)


def test_measured_values_in_mm_with_flags_and_codes() -> None:
    words = [1234 | (0b101 << 13)] + [0x1FF7 + i for i in range(9)] + [500] * 171
    telegram = _scan_telegram(words, 181 | 1 << 14)
    values = MeasuredValues.from_telegram(telegram)
    assert values.units is Units.MM
    assert not values.partial
    assert values.flags[0] == 0b101
    assert values.status == 0x10
    laser = values.to_laser_data()
    assert laser.samples[0] == 1234
    assert laser.samples[1:10] == tuple(range(8183, 8192))
    assert laser.no_return_count == 9
    assert values.to_telegram() == telegram


def test_measured_values_in_cm_are_scaled_and_clamped() -> None:
    words = [123, 818, 819, 0x1FFF, 0x1FF7] + [100] * 176
    laser = MeasuredValues.from_telegram(_scan_telegram(words, 181)).to_laser_data()
    assert laser.samples[:5] == (1230, 8180, BEYOND_MAX, NO_RETURN, BEYOND_MAX)
    assert morduc_sample(0x1FFA, Units.CM) == 8186


def test_partial_scan_bit_and_count_mismatch() -> None:
    values = MeasuredValues.from_telegram(_scan_telegram([7] * 181, 181 | 1 << 13 | 1 << 14))
    assert values.partial
    with pytest.raises(TelegramError, match="count word says 180"):
        MeasuredValues.from_telegram(_scan_telegram([7] * 181, 180))
    with pytest.raises(TelegramError, match="unknown units"):
        MeasuredValues.from_telegram(_scan_telegram([7] * 181, 181 | 3 << 14))
    with pytest.raises(TelegramError, match="variant 180,100 needs 181"):
        MeasuredValues.from_telegram(_scan_telegram([7] * 101, 101)).to_laser_data()


def test_narrow_and_fine_variants_land_on_one_degree_bearings() -> None:
    values = MeasuredValues(tuple(range(1000, 1101)))
    laser = values.to_laser_data(Variant(100, 100))
    assert laser.samples[39] == NO_RETURN
    assert laser.samples[40] == 1000
    assert laser.samples[140] == 1100
    assert laser.samples[141] == NO_RETURN
    half = MeasuredValues(tuple(range(1000, 1361)))
    assert half.to_laser_data(Variant(180, 50)).samples[90] == 1180


@given(st.lists(st.integers(0, 8191), min_size=181, max_size=181), st.sampled_from(Units))
def test_laser_data_round_trip_through_b0(samples: list[int], units: Units) -> None:
    laser = LaserData(tuple(samples))
    frame = MeasuredValues.from_laser_data(laser, units=units).to_telegram().build()
    back = MeasuredValues.from_telegram(Telegram.parse(frame)).to_laser_data()
    if units is Units.MM:
        expected = [min(s, BEYOND_MAX) if s < BEYOND_MAX else s for s in samples]
        assert list(back.samples) == expected
    else:
        for sent, got in zip(samples, back.samples, strict=True):
            if BEYOND_MAX <= sent <= NO_RETURN:
                assert got == sent
            else:
                assert abs(got - sent) <= 5 or got == BEYOND_MAX


def test_mode_variant_refused_status_replies() -> None:
    reply = ModeReply(ModeResult.WRONG_PASSWORD, status=0)
    frame = reply.to_telegram().build()
    assert frame[:7] == bytes.fromhex("02 80 03 00 a0 01 00")
    assert ModeReply.from_telegram(Telegram.parse(frame)) == reply
    variant = VariantReply(True, Variant(100, 50))
    assert VariantReply.from_telegram(Telegram.parse(variant.to_telegram().build())) == variant
    refused = Refused(b"\x99")
    assert Refused.from_telegram(refused.to_telegram()) == refused
    status = StatusReply(baud=500000, units=Units.CM, variant=Variant(100, 25), status=0x80)
    telegram = Telegram.parse(status.to_telegram().build())
    assert telegram.length == 154
    decoded = StatusReply.from_telegram(telegram)
    assert decoded == status
    assert decoded.summary()["pollution"] is True
    assert decoded.summary()["baud"] == 500000
    with pytest.raises(TelegramError, match="expected reply 0xB1, got 0xB7"):
        StatusReply.from_telegram(Telegram(0xB7, b"", LMS_ADDRESS, 0))
    with pytest.raises(TelegramError, match="needs 5 data bytes"):
        VariantReply.from_telegram(Telegram(0xBB, b"\x01", LMS_ADDRESS, 0))
