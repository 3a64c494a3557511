"""A drive as a ROS 2 bag (MCAP), read back with two independent readers: mcap's and rosbags'."""

from __future__ import annotations

import asyncio
import math
import shutil
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbags is not installed (pip install 'morduc[ros]')")
mcap_reader = pytest.importorskip("mcap.reader", reason="mcap is not installed")

from rosbags.highlevel import AnyReader  # noqa: E402

from client.cli import main  # noqa: E402
from client.rosbag import (  # noqa: E402
    TOPICS,
    DriveBag,
    TickClock,
)
from client.teleguide.options import TeleguideConfig  # noqa: E402
from client.teleguide.session import RobotSession  # noqa: E402
from protocol.camera import parse_camera_model  # noqa: E402
from protocol.headers import LASER_SAMPLES, TICK_WRAP, is_no_return  # noqa: E402
from protocol.reply import MorducReply, parse_reply  # noqa: E402
from protocol.resources import Move  # noqa: E402
from server.process import SimulatedServer  # noqa: E402

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "replies"


def read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Topic -> [(log time ns, message)] through rosbags' reader."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with AnyReader([path]) as reader:
        for connection, stamp, raw in reader.messages():
            out[connection.topic].append((stamp, reader.deserialize(raw, connection.msgtype)))
    return out


def mcap_topics(path: Path) -> tuple[Counter[str], dict[str, str]]:
    """Message counts and schema names per topic through the mcap package's own reader."""
    (file,) = path.glob("*.mcap")
    counts: Counter[str] = Counter()
    with file.open("rb") as stream:
        reader = mcap_reader.make_reader(stream)
        schemas = {
            c.topic: reader.get_summary().schemas[c.schema_id].name
            for c in reader.get_summary().channels.values()
        }
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] += 1
    return counts, schemas


def replies(folder: Path) -> list[MorducReply]:
    return [parse_reply(p.read_bytes()) for p in sorted(folder.glob("*.http"))]


@pytest.fixture(scope="module")
def lab_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bags") / "lab"
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(bag)]) == 0
    return bag


def test_the_recording_s_topics_types_and_counts(lab_bag: Path) -> None:
    recorded = replies(FIXTURES / "lab")
    counts, schemas = mcap_topics(lab_bag)
    with_odometry = sum(r.odometry is not None for r in recorded)
    with_laser = sum(r.laser is not None for r in recorded)
    camera = [
        r
        for r in recorded
        if r.image is not None
        and not (r.header("x-morduc-resource") or "").startswith(("laser.", "laserimg."))
    ]
    assert counts["/odom"] == counts["/bumpers"] == with_odometry > 0
    assert counts["/scan"] == with_laser > 0
    assert counts["/camera/stereo/image_raw/compressed"] == len(camera) > 0
    assert counts["/camera/left/image_raw/compressed"] == len(camera)
    assert counts["/camera/right/image_raw/compressed"] == len(camera)
    assert counts["/tf_static"] == 1
    assert "/augmented/compressed" not in counts  # nothing was fused
    for topic in TOPICS.values():
        if topic.name in schemas:
            assert schemas[topic.name] == topic.msgtype


def test_scans_are_the_data_samples_in_metres(lab_bag: Path) -> None:
    lasers = [r.laser for r in replies(FIXTURES / "lab") if r.laser is not None]
    scans = [m for _, m in read_bag(lab_bag)["/scan"]]
    assert len(scans) == len(lasers)
    for laser, scan in zip(lasers, scans, strict=True):
        assert scan.header.frame_id == "laser"
        assert len(scan.ranges) == LASER_SAMPLES and len(scan.intensities) == 0
        assert scan.angle_min == pytest.approx(-math.pi / 2)
        assert scan.angle_increment == pytest.approx(math.radians(1))
        for sample, metres in zip(laser.samples, scan.ranges, strict=True):
            if is_no_return(sample):
                assert metres == math.inf  # REP 117: no return
            else:
                assert metres == pytest.approx(sample / 1000.0, abs=1e-6)


def test_odometry_equals_the_server_header_and_stamps_follow_tickcount(lab_bag: Path) -> None:
    odometries = [r.odometry for r in replies(FIXTURES / "lab") if r.odometry is not None]
    messages = read_bag(lab_bag)["/odom"]
    assert len(messages) == len(odometries)
    first_tick = odometries[0].tick_count_ms
    first_stamp = messages[0][0]
    for odometry, (stamp, message) in zip(odometries, messages, strict=True):
        pose = message.pose.pose
        assert pose.position.x == pytest.approx((odometry.x_mm or 0) / 1000.0)
        assert pose.position.y == pytest.approx(odometry.y_mm / 1000.0)
        theta = 2 * math.atan2(pose.orientation.z, pose.orientation.w)
        assert math.degrees(theta) == pytest.approx(odometry.theta_deg, abs=1e-6)
        assert message.header.frame_id == "odom" and message.child_frame_id == "base_link"
        assert stamp - first_stamp == (odometry.tick_count_ms - first_tick) * 1_000_000
        header_ns = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        assert header_ns == stamp
    stamps = [s for s, _ in messages]
    assert stamps == sorted(stamps)
    bumpers = [m.data for _, m in read_bag(lab_bag)["/bumpers"]]
    assert bumpers == [o.collisions for o in odometries]


def test_images_are_the_served_jpeg_and_its_eyes(lab_bag: Path) -> None:
    served = [
        r.image
        for r in replies(FIXTURES / "lab")
        if r.image is not None
        and (r.header("x-morduc-resource") or "").startswith(("stereo", "datilaserandimg"))
    ]
    bag = read_bag(lab_bag)
    stereo = [bytes(m.data) for _, m in bag["/camera/stereo/image_raw/compressed"]]
    assert stereo == served  # the bytes as served, unchanged
    lefts = [m for _, m in bag["/camera/left/image_raw/compressed"]]
    rights = [m for _, m in bag["/camera/right/image_raw/compressed"]]
    for jpeg, left, right in zip(served, lefts, rights, strict=True):
        frame = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        half = frame.shape[1] // 2
        for eye, message in ((frame[:, :half], left), (frame[:, half:], right)):
            assert message.format == "jpeg"
            decoded = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_COLOR)
            assert decoded.shape == eye.shape
            difference = np.abs(decoded.astype(np.int16) - eye.astype(np.int16))
            assert float(difference.mean()) < 2.0  # re-encoded at quality 95


def test_legacy_replies_convert_and_the_5_field_server_has_no_x(tmp_path: Path) -> None:
    bag = tmp_path / "legacy"
    assert main(["convert", str(FIXTURES / "legacy"), "--rosbag", str(bag)]) == 0
    odometry = read_bag(bag)["/odom"]
    five_field = parse_reply(
        (FIXTURES / "legacy" / "server_5field_datilaserandimg.jpg.http").read_bytes()
    ).odometry
    assert five_field is not None and five_field.x_mm is None
    matching = [
        m
        for _, m in odometry
        if m.pose.pose.position.y == pytest.approx(five_field.y_mm / 1000.0)
        and math.isnan(m.pose.pose.position.x)
    ]
    assert matching, "the 5-field form gives an /odom message with x unknown (NaN)"
    assert matching[0].pose.covariance[0] == math.inf


def test_malformed_replies_are_skipped_and_counted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    for index, resource in enumerate(("datilaserandimg.jpg", "laser.txt"), start=1):
        source = next((FIXTURES / "lab").glob(f"*_{resource}.http"))
        shutil.copy(source, folder / f"{index:06d}_{resource}.http")
    (folder / "000003_stereo.jpg.http").write_bytes(b"HTTP/1.1 200 OK\r\nData: Laser/1/2/\r\n\r\n")
    assert main(["convert", str(folder), "--rosbag", str(tmp_path / "bag")]) == 0
    out = capsys.readouterr().out
    assert "2 replies" in out and "1 malformed replies skipped" in out


def test_an_existing_bag_folder_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "bag").mkdir()
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists already" in err[0]


def test_tick_clock_unwraps_the_32_bit_wrap_and_survives_a_restart() -> None:
    clock = TickClock()
    wall = 5_000_000_000
    ticks = [TICK_WRAP - 20, TICK_WRAP - 1, 3, 40]
    stamps = [clock.stamp_ns(t, wall) for t in ticks]
    assert stamps == [5_000_000_000, 5_019_000_000, 5_023_000_000, 5_060_000_000]
    assert clock.stamp_ns(None, wall + 10**9) == 5_060_000_000  # no TickCount: the last stamp
    restarted = clock.stamp_ns(7, wall + 20 * 10**9)  # a robot restart, not a wrap
    assert restarted == wall + 20 * 10**9
    assert clock.stamp_ns(107, wall) == restarted + 100_000_000


@pytest.fixture(scope="module")
def simulated_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatedServer]:
    server = SimulatedServer("lab", log_path=tmp_path_factory.mktemp("server") / "server.log")
    server.start()
    yield server
    server.stop()


@pytest.mark.slow
def test_record_and_run_write_a_bag_while_driving(
    simulated_server: SimulatedServer, tmp_path: Path
) -> None:
    recorded = tmp_path / "rec"
    args = ["--url", simulated_server.url, "--moves", "fow,lft,none", "--rate", "5"]
    assert main(["record", *args, "--out", str(recorded), "--rosbag", str(tmp_path / "a")]) == 0
    counts, _ = mcap_topics(tmp_path / "a")
    assert counts["/scan"] == counts["/odom"] == 3
    assert counts["/motion"] == 2 and counts["/camera/left/image_raw/compressed"] == 3
    ((_, tf),) = read_bag(tmp_path / "a")["/tf_static"]  # the server's /camera.json placed them
    assert {t.child_frame_id for t in tf.transforms} == {"laser", "camera_left", "camera_right"}
    served = [r.odometry for r in replies(recorded)]
    odometry = [m for _, m in read_bag(tmp_path / "a")["/odom"]]
    assert [round(m.pose.pose.position.x * 1000.0, 2) for m in odometry] == [
        o.x_mm for o in served if o is not None
    ]
    run = ["run", *args, "--out", str(tmp_path / "run"), "--rosbag", str(tmp_path / "b")]
    assert main(run) == 0
    bag = read_bag(tmp_path / "b")
    assert len(bag["/augmented/compressed"]) == 3
    assert [m.data for _, m in bag["/motion"]] == ["ok", "ok"]


def test_tf_static_places_the_laser_and_the_eyes_from_camera_json(lab_bag: Path) -> None:
    camera = parse_camera_model((FIXTURES / "lab" / "camera.json").read_bytes())
    ((_, message),) = read_bag(lab_bag)["/tf_static"]
    places = {t.child_frame_id: t for t in message.transforms}
    assert set(places) == {"laser", "camera_left", "camera_right"}
    assert all(t.header.frame_id == "base_link" for t in places.values())
    assert places["laser"].transform.translation.z == pytest.approx(camera.laser_height_mm / 1000.0)
    for side, sign in (("camera_left", 1.0), ("camera_right", -1.0)):
        where = places[side].transform.translation
        assert where.x == pytest.approx(camera.head_forward_mm / 1000.0)
        assert where.y == pytest.approx(sign * camera.baseline_mm / 2000.0)
        assert where.z == pytest.approx(camera.head_height_mm / 1000.0)


@pytest.mark.slow
async def test_the_teleguide_console_drives_with_the_camera_model_into_a_bag(
    simulated_server: SimulatedServer, tmp_path: Path
) -> None:
    said: list[str] = []
    bag = DriveBag(tmp_path / "console")
    session = RobotSession(TeleguideConfig(url=simulated_server.url), notice=said.append, bag=bag)
    await session.start()
    try:
        async with asyncio.timeout(20):
            while session.latest is None:
                await asyncio.sleep(0.02)
            result = await session.move(Move.LEFT, "key ArrowLeft")
            assert result.status == 200
            # every published frame, as a page sees them: the move's is newest only until the
            # next camera frame is fused, a few milliseconds later
            seen = session.version
            while session.latest.telemetry.get("move") != "lft":
                seen = await session.wait_change(seen)
    finally:
        await session.stop()
        bag.close()
    assert session.camera is not None  # the server's /camera.json, fetched once reachable
    assert session.registration.startswith("registration camera"), session.registration
    assert session.status()["registration"] == session.registration
    messages = read_bag(tmp_path / "console")
    assert messages["/augmented/compressed"] and [m.data for _, m in messages["/motion"]] == ["ok"]
    ((_, tf),) = messages["/tf_static"]
    assert {t.child_frame_id for t in tf.transforms} == {"laser", "camera_left", "camera_right"}
