"""Odometry and laser data headers: docs/protocol.md section 3 examples, round trips, errors."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import HeaderError, LaserDataError
from protocol.headers import (
    AHEAD_BEARING,
    BEARING_AHEAD,
    BEARING_LEFT,
    BEYOND_MAX,
    LASER_SAMPLES,
    NO_RETURN,
    LaserData,
    Odometry,
    build_data_header,
    build_server_header,
    is_no_return,
    normalise_degrees,
    parse_data_header,
    parse_server_header,
)


def test_six_field_form() -> None:
    odo = parse_server_header(r"Morduc/123456\1500.5\-20\45.25\3\812")
    assert odo == Odometry(123456, 1500.5, -20.0, 45.25, 3, 812)
    assert odo.bumpers() == [0, 1]


def test_thesis_five_field_form_has_x_unknown() -> None:
    odo = parse_server_header(r"Morduc/1000\250\90\0\700")
    assert odo.x_mm is None
    assert odo.y_mm == 250.0
    assert odo.theta_deg == 90.0
    assert odo.min_laser_mm == 700


@pytest.mark.parametrize(
    "line",
    [
        r"Server:Morduc/1\2\3\4\5\6",
        r"Server: Morduc/1\2\3\4\5\6",
        r"server:   Morduc/1\2\3\4\5\6  ",
        r"Morduc/1\2\3\4\5\6",
    ],
)
def test_whole_line_with_or_without_space(line: str) -> None:
    assert parse_server_header(line) == Odometry(1, 2.0, 3.0, 4.0, 5, 6)


def test_encoder_writes_six_fields_even_when_x_unknown() -> None:
    odo = Odometry(7, None, 10.0, -5.5, 0, 300)
    assert build_server_header(odo) == r"Morduc/7\0\10\-5.5\0\300"


@pytest.mark.parametrize(
    ("value", "named"),
    [
        (r"Morduc/1\2\3", "illegal Server header"),
        (r"Morduc/1\2\3\4\5\6\7", "illegal Server header"),
        (r"Morduc/x\2\3\4\5\6", "illegal Server header"),
        (r"Python/3.11 aiohttp", "illegal Server header"),
        (r"Morduc/1\2\3\4\99999\6", "collisions bitmask 99999 is outside 0..65535"),
        (r"Morduc/4294967296\2\3\4\5\6", "tick count 4294967296 is outside"),
    ],
)
def test_bad_server_headers(value: str, named: str) -> None:
    with pytest.raises(HeaderError, match=named.replace("\\", "\\\\")):
        parse_server_header(value)


def test_theta_is_wrapped_into_half_open_interval() -> None:
    assert Odometry(0, 0, 0, 180.0, 0, 0).theta_deg == 180.0
    assert Odometry(0, 0, 0, -180.0, 0, 0).theta_deg == 180.0
    assert Odometry(0, 0, 0, 370.0, 0, 0).theta_deg == 10.0
    assert Odometry(0, 0, 0, -190.0, 0, 0).theta_deg == 170.0
    assert normalise_degrees(540.0) == 180.0


def test_odometry_rejects_non_finite_and_non_numbers() -> None:
    with pytest.raises(HeaderError, match="finite"):
        Odometry(0, math.nan, 0, 0, 0, 0)
    with pytest.raises(HeaderError, match="must be a number"):
        Odometry(0, 0, "1", 0, 0, 0)  # type: ignore[arg-type]
    with pytest.raises(HeaderError, match="must be an integer"):
        Odometry(True, 0, 0, 0, 0, 0)


poses = st.floats(-1e7, 1e7, allow_nan=False)
odometries = st.builds(
    Odometry,
    tick_count_ms=st.integers(0, 2**32 - 1),
    x_mm=poses | st.none(),
    y_mm=poses,
    theta_deg=st.floats(-1e4, 1e4, allow_nan=False),
    collisions=st.integers(0, 0xFFFF),
    min_laser_mm=st.integers(0, 0xFFFF),
)


@given(odometries)
def test_odometry_round_trip(odo: Odometry) -> None:
    parsed = parse_server_header(build_server_header(odo))
    expected_x = odo.x_mm if odo.x_mm is not None else 0.0
    assert parsed == Odometry(
        odo.tick_count_ms, expected_x, odo.y_mm, odo.theta_deg, odo.collisions, odo.min_laser_mm
    )
    assert -180.0 < parsed.theta_deg <= 180.0


def samples_line(values: list[int] | list[str]) -> str:
    return "Laser/" + "/".join(map(str, values)) + "/"


def test_laser_data_line() -> None:
    values = list(range(1000, 1000 + LASER_SAMPLES))
    laser = parse_data_header("Data: " + samples_line(values))
    assert laser.samples == tuple(values)
    assert build_data_header(laser) == samples_line(values)


def test_laser_data_without_trailing_slash_and_without_space() -> None:
    values = [500] * LASER_SAMPLES
    assert parse_data_header("Data:" + samples_line(values)[:-1]).samples == tuple(values)


def test_no_return_codes_are_not_distances() -> None:
    values = [2000] * LASER_SAMPLES
    values[0] = NO_RETURN
    values[1] = BEYOND_MAX
    values[2] = 8190
    values[90] = 450
    laser = LaserData(tuple(values))
    assert laser.no_return_count == 3
    assert laser.min_mm == 450
    assert math.isnan(laser.ranges_mm()[0])
    assert laser.ranges_mm()[90] == 450.0
    assert all(is_no_return(v) for v in range(8183, 8192))
    assert not is_no_return(8182)
    assert build_data_header(laser).startswith("Laser/8191/8183/8190/")


def test_nothing_returned_has_no_minimum() -> None:
    assert LaserData((NO_RETURN,) * LASER_SAMPLES).min_mm is None


@pytest.mark.parametrize("count", [0, 1, 180, 182])
def test_wrong_count_names_expected_181(count: int) -> None:
    with pytest.raises(LaserDataError, match=f"expected 181 laser samples, got {count}"):
        parse_data_header(samples_line([100] * count) if count else "Laser/")


@pytest.mark.parametrize(
    ("index", "bad"), [(0, "abc"), (17, "-5"), (180, "1.5"), (42, ""), (3, "١٢")]
)
def test_bad_sample_names_index_and_value(index: int, bad: str) -> None:
    values: list[str] = ["100"] * LASER_SAMPLES
    values[index] = bad
    with pytest.raises(LaserDataError) as info:
        parse_data_header(samples_line(values))
    assert f"laser sample {index} is {bad!r}" in str(info.value)
    assert "181" in str(info.value)


def test_model_rejects_negative_and_wrong_count() -> None:
    with pytest.raises(LaserDataError, match="laser sample 5 is -1"):
        LaserData(tuple([10] * 5 + [-1] + [10] * 175))
    with pytest.raises(LaserDataError, match="got 3"):
        LaserData((1, 2, 3))


def test_from_ranges_maps_non_finite_and_far_to_codes() -> None:
    ranges = np.full(LASER_SAMPLES, 1234.4)
    ranges[0] = np.inf
    ranges[1] = np.nan
    ranges[2] = 20000.0
    laser = LaserData.from_ranges_mm(ranges)
    assert laser.samples[:4] == (NO_RETURN, NO_RETURN, BEYOND_MAX, 1234)


def test_a_scan_keeps_one_read_only_array_and_hands_out_copies() -> None:
    source = np.full(LASER_SAMPLES, 1500.0)
    laser = LaserData.from_array(source)
    source[0] = 9.0  # the scan owns its samples: the array it came from may change
    shared = laser.array(copy=False)
    assert shared is laser.array(copy=False)
    assert not shared.flags.writeable
    assert shared[0] == 1500
    mine = laser.array()
    mine[0] = 7  # a copy of one's own: writing it leaves the scan as it was
    assert laser.array()[0] == 1500 == laser.samples[0]
    assert laser.min_mm == 1500
    parsed = LaserData(tuple([1200] * LASER_SAMPLES))  # made on first read when parsed
    assert parsed.array(copy=False) is parsed.array(copy=False)
    assert parsed == LaserData.from_array(np.full(LASER_SAMPLES, 1200))


def test_garbage_header_line() -> None:
    with pytest.raises(LaserDataError, match="illegal laser data"):
        parse_data_header("Sonar/1/2/3/")


@given(st.lists(st.integers(0, 0xFFFF), min_size=LASER_SAMPLES, max_size=LASER_SAMPLES))
def test_laser_round_trip(values: list[int]) -> None:
    laser = LaserData(tuple(values))
    assert parse_data_header(build_data_header(laser)) == laser


@given(
    st.lists(st.integers(0, 99999), min_size=LASER_SAMPLES, max_size=LASER_SAMPLES),
    st.booleans(),
    st.booleans(),
)
def test_a_well_formed_header_split_at_once_is_still_checked(
    values: list[int], named: bool, trailing: bool
) -> None:
    line = ("Data: " if named else "") + samples_line(values)
    line = line if trailing else line.rstrip("/")
    too_far = [i for i, v in enumerate(values) if v > 0xFFFF]
    if too_far:
        with pytest.raises(LaserDataError, match=f"laser sample {too_far[0]} is"):
            parse_data_header(line)
    else:
        assert parse_data_header(line).samples == tuple(values)


def test_bearing_unit_vectors_follow_the_lms200_convention() -> None:
    assert AHEAD_BEARING == 90
    for bearing, (ahead, left) in {0: (0, -1), 90: (1, 0), 180: (0, 1)}.items():
        assert abs(BEARING_AHEAD[bearing] - ahead) < 1e-12, bearing
        assert abs(BEARING_LEFT[bearing] - left) < 1e-12, bearing
    assert not BEARING_AHEAD.flags.writeable and not BEARING_LEFT.flags.writeable
