"""LaserScan: validation, the Morduc bridge both ways, strict JSON, hypothesis round trips."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import ProtocolError
from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData
from protocol.laserscan import (
    PAPER_ANGLE_INCREMENT,
    PAPER_ANGLE_MAX,
    PAPER_ANGLE_MIN,
    READ_ERROR,
    LaserScan,
    from_json,
    ray_count,
    to_json,
    to_laser_data,
)

samples = st.one_of(
    st.integers(min_value=0, max_value=8182), st.sampled_from([8183, 8186, 8190, 8191])
)
laser_data = st.lists(samples, min_size=LASER_SAMPLES, max_size=LASER_SAMPLES).map(
    lambda values: LaserData(tuple(values))
)
range_values = st.one_of(
    st.floats(min_value=0.0, max_value=100.0, allow_nan=False),
    st.sampled_from([math.inf, -math.inf, math.nan]),
)


@st.composite
def scans(draw: st.DrawFn) -> LaserScan:
    increment = draw(st.floats(min_value=1e-3, max_value=0.2))
    angle_min = draw(st.floats(min_value=-3.0, max_value=3.0))
    ranges = draw(st.lists(range_values, min_size=1, max_size=200))
    range_min = draw(st.floats(min_value=0.0, max_value=1.0))
    return LaserScan.from_ranges(
        ranges,
        angle_min=angle_min,
        angle_increment=increment,
        time_increment=draw(st.floats(min_value=0.0, max_value=1e-3)),
        scan_time=draw(st.floats(min_value=0.0, max_value=1.0)),
        range_min=range_min,
        range_max=range_min + draw(st.floats(min_value=0.0, max_value=50.0)),
    )


def paper_scan(ranges: list[float]) -> LaserScan:
    return LaserScan(
        angle_min=PAPER_ANGLE_MIN,
        angle_max=PAPER_ANGLE_MAX,
        angle_increment=PAPER_ANGLE_INCREMENT,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.2,
        range_max=10.0,
        ranges=tuple(ranges),
    )


def test_paper_window_has_187_rays() -> None:
    assert ray_count(PAPER_ANGLE_MIN, PAPER_ANGLE_MAX, PAPER_ANGLE_INCREMENT) == 187
    scan = paper_scan([1.0] * 187)
    assert scan.angles()[-1] == pytest.approx(0.78602)
    # angle_max as the window's edge (188 rays reach past it by less than an increment)
    assert len(paper_scan([1.0] * 188).ranges) == 188


@pytest.mark.parametrize("count", [0, 185, 190])
def test_ray_count_must_match_window(count: int) -> None:
    with pytest.raises(ProtocolError, match="ranges"):
        paper_scan([1.0] * count)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("angle_increment", 0.0, "positive"),
        ("angle_increment", math.nan, "finite"),
        ("angle_max", -2.0, "below angle_min"),
        ("range_min", -0.1, "range_min"),
        ("scan_time", -1.0, "non-negative"),
        ("range_max", True, "number"),
    ],
)
def test_bad_fields_are_named(field: str, value: object, message: str) -> None:
    fields = paper_scan([1.0] * 187).to_dict()
    fields[field] = value
    with pytest.raises(ProtocolError, match=message):
        LaserScan.from_dict(fields)


def test_bad_ranges_are_named() -> None:
    with pytest.raises(ProtocolError, match=r"range 3 is -1\.0: negative"):
        paper_scan([1.0, 1.0, 1.0, -1.0] + [1.0] * 183)
    with pytest.raises(ProtocolError, match="range 0 is 'x'"):
        LaserScan.from_dict({**paper_scan([1.0] * 187).to_dict(), "ranges": ["x"] * 187})


def test_from_laser_data_geometry_and_no_return() -> None:
    values = [1000] * LASER_SAMPLES
    values[0], values[90], values[180] = 8191, 2500, 8183
    values[10], values[11], values[12] = 8190, 8186, 8185  # dazzle, read error, reserved
    values[20] = 9000  # above 8191: a distance
    scan = LaserScan.from_laser_data(LaserData(tuple(values)))
    assert len(scan.ranges) == LASER_SAMPLES
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_max == pytest.approx(math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.radians(1))
    assert scan.ranges[0] == math.inf  # bearing 0 = the robot's right = angle -90 deg
    assert scan.ranges[90] == 2.5  # straight ahead = angle 0
    assert scan.ranges[180] == math.inf
    assert scan.ranges[1] == 1.0
    assert all(math.isnan(scan.ranges[i]) for i in (10, 11, 12))  # unknown, not free
    assert scan.ranges[20] == 9.0


def test_to_laser_data_paper_window_codes() -> None:
    ranges = [1.234] * 187
    ranges[0] = math.inf
    ranges[96] = math.nan  # angle -0.83776 + 96 * 0.00873 = 0.00032 rad: bearing 90
    ranges[186] = -math.inf
    laser = to_laser_data(paper_scan(ranges))
    raw = laser.samples
    # the paper's window covers -48.0 .. +45.0 deg: bearings 42..135
    assert raw[41] == NO_RETURN
    assert raw[42] == NO_RETURN  # the +inf ray at -48.0 deg
    assert raw[43] == 1234
    assert raw[90] == READ_ERROR
    assert raw[135] == 200  # -inf -> range_min
    assert raw[136] == NO_RETURN
    assert all(v == NO_RETURN for v in raw[:42] + raw[136:])


def test_to_laser_data_nearest_within_half_increment() -> None:
    # two rays 3 degrees apart: only bearings within 1.5 degrees of a ray get it
    scan = LaserScan.from_ranges(
        [1.0, 2.0], angle_min=math.radians(-3), angle_increment=math.radians(3)
    )
    raw = to_laser_data(scan).samples
    assert raw[85] == NO_RETURN
    assert raw[86:89] == (1000, 1000, 1000)
    assert raw[89:92] == (2000, 2000, 2000)
    assert raw[92] == NO_RETURN


def test_to_laser_data_clips_far_ranges() -> None:
    scan = LaserScan.from_ranges([9.5], angle_min=0.0, angle_increment=0.01)
    assert to_laser_data(scan).samples[90] == 8183


def test_strict_json() -> None:
    scan = paper_scan([math.inf, -math.inf, math.nan] + [1.5] * 184)
    text = to_json(scan)
    data = json.loads(text, parse_constant=lambda token: pytest.fail(f"bare {token}"))
    assert data["ranges"][:4] == ["Infinity", "-Infinity", "NaN", 1.5]
    assert from_json(text) == scan
    # Python's own tokens are accepted
    assert from_json(json.dumps(scan.to_dict() | {"ranges": list(scan.ranges)})) == scan


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "not JSON"),
        ("[]", "JSON object"),
        ('{"angle_min": 0}', "lacks"),
        (b"\xff", "not UTF-8"),
    ],
)
def test_bad_json(text: str | bytes, message: str) -> None:
    with pytest.raises(ProtocolError, match=message):
        from_json(text)


@given(laser_data)
def test_laser_data_round_trip(laser: LaserData) -> None:
    scan = LaserScan.from_laser_data(laser)
    back = to_laser_data(scan).samples
    for original, result in zip(laser.samples, back, strict=True):
        if original in (8183, 8191):
            assert result == NO_RETURN  # REP 117 +inf: nothing there
        elif 8183 < original < 8191:
            assert result == READ_ERROR  # NaN: unknown, never free
        else:
            assert result == original


@given(scans())
def test_json_round_trip(scan: LaserScan) -> None:
    assert from_json(to_json(scan)) == scan
    assert hash(from_json(to_json(scan))) == hash(scan)


@given(scans())
def test_resampled_values_are_codes_or_millimetres(scan: LaserScan) -> None:
    raw = to_laser_data(scan).array()
    bearings = [math.radians(i - 90) for i in range(LASER_SAMPLES)]
    first, last = scan.angles()[0], scan.angles()[-1]
    half = scan.angle_increment / 2
    for bearing, value in zip(bearings, raw, strict=True):
        if bearing < first - half - 1e-6 or bearing > last + half + 1e-6:
            assert value == NO_RETURN
        assert 0 <= value <= NO_RETURN
