"""The ROS layer's pure parts: the odometry's covariance and twist, topic choice and
thinning, the eye cut, the stereo scan's stamp."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from client.ros.drive import DriveMessages
from client.ros.eyes import EyeCutter
from client.ros.odometry import UNKNOWN_VARIANCE, OdometryTracker
from client.ros.topics import DEFAULT_PICKS, PICKS, TOPICS, Thinning, TopicError, parse_topics
from protocol.drive import DriveModel
from protocol.image import encode_jpeg
from protocol.laserscan import LaserScan, ScanHeader

MODEL = DriveModel(
    radius_mm=250, wheelbase_mm=400, mm_per_pulse=0.942, slip_sigma=0.02, step_mm=100, step_deg=10
)
steps = st.lists(
    st.sampled_from([(100.0, 0.0), (-100.0, 0.0), (0.0, 10.0), (0.0, -10.0), (0.0, 0.0)]),
    min_size=1,
    max_size=40,
)


def drive(moves: list[tuple[float, float]], model: DriveModel | None = MODEL) -> list[object]:
    tracker = OdometryTracker(model)
    x = y = theta = 0.0
    out = [tracker.update(x, y, theta, 0)]
    for index, (ahead, turn) in enumerate(moves, start=1):
        theta += turn
        x += ahead * math.cos(math.radians(theta))
        y += ahead * math.sin(math.radians(theta))
        out.append(tracker.update(x, y, theta, index * 100_000_000))
    return out


@given(steps)
def test_the_pose_covariance_is_a_covariance_and_only_grows_with_driving(
    moves: list[tuple[float, float]],
) -> None:
    estimates = drive(moves)
    traces = []
    for estimate in estimates:
        matrix = np.asarray(estimate.pose_covariance).reshape(6, 6)  # type: ignore[attr-defined]
        assert np.allclose(matrix, matrix.T)
        assert np.linalg.eigvalsh(matrix).min() > -1e-12  # positive semi-definite
        traces.append(matrix[0, 0] + matrix[1, 1] + matrix[5, 5])
    assert traces[0] == 0.0  # at the start pose the odometry frame's origin is exact
    for (ahead, turn), before, after in zip(moves, traces, traces[1:], strict=False):
        if ahead or turn:
            assert after > before
        else:
            assert after == before  # standing still: nothing more is uncertain


def test_a_longer_drive_is_less_certain_and_turning_grows_the_heading_s_variance() -> None:
    short, long = drive([(100.0, 0.0)] * 5)[-1], drive([(100.0, 0.0)] * 50)[-1]
    assert long.pose_covariance[0] > 5 * short.pose_covariance[0]
    turned = drive([(0.0, 10.0)] * 9)[-1]
    assert turned.pose_covariance[35] > 0
    assert turned.pose_covariance[0] < short.pose_covariance[0]  # turning in place
    unknown = drive([(100.0, 0.0)], model=None)[-1]
    assert unknown.pose_covariance[0] == unknown.pose_covariance[35] == UNKNOWN_VARIANCE


def test_the_twist_is_the_pose_step_over_its_time_in_the_robot_s_frame() -> None:
    estimates = drive([(100.0, 0.0), (0.0, 10.0), (-100.0, 0.0), (0.0, 0.0)])
    forward, left, back, still = estimates[1:]
    assert forward.linear_x == pytest.approx(1.0) and forward.angular_z == pytest.approx(0.0)  # type: ignore[attr-defined]
    assert left.angular_z == pytest.approx(math.radians(10) / 0.1)  # type: ignore[attr-defined]
    assert back.linear_x == pytest.approx(-1.0)  # type: ignore[attr-defined]
    assert still.linear_x == still.angular_z == 0.0  # type: ignore[attr-defined]
    assert forward.twist_covariance[0] > 0  # type: ignore[attr-defined]
    tracker = OdometryTracker(MODEL)
    assert math.isinf(tracker.update(None, 0.0, 0.0, 0).pose_covariance[0])  # 5-field: x unknown


def test_topics_are_picked_by_key_or_name_and_bad_ones_named() -> None:
    assert parse_topics("scan,/odom, left") == {"scan", "odom", "left"}
    assert parse_topics("all") == set(PICKS)
    assert "stereo" not in DEFAULT_PICKS and "tf_static" not in PICKS
    with pytest.raises(TopicError, match="unknown topic 'sonar'"):
        parse_topics("scan,sonar")
    with pytest.raises(TopicError, match="no topic"):
        parse_topics(" , ")
    with pytest.raises(TopicError, match="unknown topic '/tf_static'"):
        parse_topics("/tf_static")


@given(st.lists(st.integers(0, 10**9), min_size=1, max_size=50), st.floats(0.5, 100.0))
def test_thinning_keeps_at_most_the_rate_and_never_thins_verdicts(
    offsets: list[int], rate: float
) -> None:
    thin = Thinning(rate)
    stamps = sorted(offsets)
    kept = [s for s in stamps if thin.keep(TOPICS["scan"], s)]
    assert kept[0] == stamps[0]
    assert all(b - a >= round(1e9 / rate) for a, b in itertools.pairwise(kept))
    assert all(thin.keep(TOPICS["motion"], s) for s in stamps)
    with pytest.raises(ValueError, match="positive finite"):
        Thinning(math.inf)


def test_an_eye_edge_off_the_mcu_grid_is_re_encoded_and_an_odd_frame_is_no_pair() -> None:
    rng = np.random.default_rng(1)
    cutter = EyeCutter()
    if not cutter.can_cut:
        pytest.skip("libturbojpeg is not installed (apt-get install libturbojpeg0)")
    aligned = encode_jpeg(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), 90)
    assert cutter.split(aligned) is not None and cutter.lossless == 1
    off_grid = encode_jpeg(rng.integers(0, 255, (48, 40, 3), dtype=np.uint8), 90)  # 20-px eyes
    eyes = cutter.split(off_grid)
    assert eyes is not None and not eyes.lossless and cutter.reencoded == 1
    assert (eyes.width, eyes.height) == (20, 48)
    odd = encode_jpeg(rng.integers(0, 255, (48, 41, 3), dtype=np.uint8), 90)
    assert cutter.split(odd) is None


def test_a_frame_s_stereo_scan_is_stamped_on_the_replies_timeline_once() -> None:
    from protocol.reply import parse_reply
    from tests.conftest import FIXTURES

    drive = DriveMessages()
    scan = LaserScan.from_ranges([1.0, -math.inf, math.nan], angle_min=-0.1, angle_increment=0.1)
    header = ScanHeader(1, "camera_left")
    assert drive.stereo_scan(header, scan, '"100"') == []  # no reply anchored the clock yet
    reply = parse_reply(
        next((FIXTURES / "replies" / "lab").glob("*datilaserandimg.jpg.http")).read_bytes()
    )
    stamp = drive.reply(reply, received_wall_s=50.0)[0].stamp_ns
    tick = reply.odometry.tick_count_ms  # type: ignore[union-attr]
    (out,) = drive.stereo_scan(header, scan, f'"{tick - 40}"')
    assert out.stamp_ns == stamp - 40_000_000 and out.topic.name == "/stereo_scan"
    assert drive.stereo_scan(header, scan, f'"{tick - 40}"') == []  # that frame's, sent already
    assert drive.stereo_scan(header, scan, "not-a-tick") == []
    ranges = out.message.ranges  # type: ignore[attr-defined]
    assert ranges[0] == 1.0 and np.isneginf(ranges[1]) and np.isnan(ranges[2])
