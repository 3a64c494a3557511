"""A drive as a ROS 2 bag (MCAP), read back as a ROS user would: with rosbags' reader and the
mcap package's own, placing every message through the bag's own ``/tf``, ``/tf_static`` and
``camera_info``."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import shutil
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import pytest

mcap_reader = pytest.importorskip(
    "mcap.reader", reason="mcap not installed: make .venv/.installed (test extras)"
)

from rosbags.highlevel import AnyReader  # noqa: E402

from client.cli import main  # noqa: E402
from client.ros.eyes import EyeCutter  # noqa: E402
from client.rosbag import TOPICS, DriveBag, TickClock  # noqa: E402
from client.teleguide.options import TeleguideConfig  # noqa: E402
from client.teleguide.session import RobotSession  # noqa: E402
from protocol.camera import EyeSide, parse_camera_model  # noqa: E402
from protocol.headers import LASER_SAMPLES, TICK_WRAP  # noqa: E402
from protocol.laserscan import CODE_RANGES, LaserScan  # noqa: E402
from protocol.reply import MorducReply, parse_reply  # noqa: E402
from protocol.resources import Move  # noqa: E402
from server.process import SimulatedServer  # noqa: E402
from server.sim.robot import SimRobot  # noqa: E402
from server.sim.scene import Pose  # noqa: E402

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "replies"
EYES = ("left", "right")
IMAGE_TOPICS = {
    "left": "/camera/left/image_raw/compressed",
    "right": "/camera/right/image_raw/compressed",
    "stereo": "/camera/stereo/image_raw/compressed",
    "augmented": "/augmented/image_raw/compressed",
}
INFO_TOPICS = {key: topic.rsplit("/", 2)[0] + "/camera_info" for key, topic in IMAGE_TOPICS.items()}
STATIC_FRAMES = {
    "laser",
    "camera_left",
    "camera_left_optical_frame",
    "camera_right",
    "camera_right_optical_frame",
    "camera_stereo",
}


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
        summary = reader.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        encodings = {c.message_encoding for c in summary.channels.values()}
        assert encodings == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] += 1
    return counts, schemas


def ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def replies(folder: Path) -> list[MorducReply]:
    return [parse_reply(p.read_bytes()) for p in sorted(folder.glob("*.http"))]


def camera_replies(folder: Path) -> list[MorducReply]:
    return [
        r
        for r in replies(folder)
        if r.image is not None
        and (r.header("x-morduc-resource") or "").startswith(("stereo", "datilaserandimg"))
    ]


@pytest.fixture(scope="module")
def lab_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bags") / "lab"
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(bag)]) == 0
    return bag


# -- what a bag holds -----------------------------------------------------------------------
def test_topics_types_counts_tf_per_odom_and_camera_info_per_image(lab_bag: Path) -> None:
    recorded = replies(FIXTURES / "lab")
    counts, schemas = mcap_topics(lab_bag)
    with_odometry = sum(r.odometry is not None for r in recorded)
    with_laser = sum(r.laser is not None for r in recorded)
    camera = camera_replies(FIXTURES / "lab")
    assert counts["/odom"] == counts["/bumpers"] == counts["/tf"] == with_odometry > 0
    assert counts["/scan"] == with_laser > 0
    for eye in EYES:
        assert counts[IMAGE_TOPICS[eye]] == counts[INFO_TOPICS[eye]] == len(camera) > 0
    assert IMAGE_TOPICS["stereo"] not in counts  # by default only its eyes, cut from it
    assert IMAGE_TOPICS["augmented"] not in counts  # nothing was fused
    assert counts["/tf_static"] == 1
    for topic in TOPICS.values():
        if topic.name in schemas:
            assert schemas[topic.name] == topic.msgtype
    bag = read_bag(lab_bag)
    for eye in EYES:
        images, infos = bag[IMAGE_TOPICS[eye]], bag[INFO_TOPICS[eye]]
        for (stamp, image), (info_stamp, info) in zip(images, infos, strict=True):
            assert stamp == info_stamp == ns(image.header.stamp) == ns(info.header.stamp)
            assert image.header.frame_id == info.header.frame_id == f"camera_{eye}_optical_frame"


def test_scans_keep_rep_117_and_are_the_data_samples_in_metres(lab_bag: Path) -> None:
    lasers = [r.laser for r in replies(FIXTURES / "lab") if r.laser is not None]
    scans = [m for _, m in read_bag(lab_bag)["/scan"]]
    assert len(scans) == len(lasers)
    for laser, scan in zip(lasers, scans, strict=True):
        assert scan.header.frame_id == "laser"
        assert len(scan.ranges) == LASER_SAMPLES and len(scan.intensities) == 0
        assert scan.angle_min == pytest.approx(-math.pi / 2)
        assert scan.angle_increment == pytest.approx(math.radians(1))
        for sample, metres in zip(laser.samples, scan.ranges, strict=True):
            if sample in CODE_RANGES:
                assert metres == math.inf  # REP 117: nothing there
            elif 8183 <= sample <= 8191:
                assert math.isnan(metres)  # unknown: never free
            else:
                assert metres == pytest.approx(sample / 1000.0, abs=1e-6)


def test_odometry_tf_and_stamps_follow_the_server_header(lab_bag: Path) -> None:
    odometries = [r.odometry for r in replies(FIXTURES / "lab") if r.odometry is not None]
    bag = read_bag(lab_bag)
    messages, transforms = bag["/odom"], bag["/tf"]
    assert len(messages) == len(odometries) == len(transforms)
    first_tick = odometries[0].tick_count_ms
    first_stamp = messages[0][0]
    for odometry, (stamp, message), (tf_stamp, tf) in zip(
        odometries, messages, transforms, strict=True
    ):
        pose = message.pose.pose
        assert pose.position.x == pytest.approx((odometry.x_mm or 0) / 1000.0)
        assert pose.position.y == pytest.approx(odometry.y_mm / 1000.0)
        theta = 2 * math.atan2(pose.orientation.z, pose.orientation.w)
        assert math.degrees(theta) == pytest.approx(odometry.theta_deg, abs=1e-6)
        assert message.header.frame_id == "odom" and message.child_frame_id == "base_footprint"
        assert stamp - first_stamp == (odometry.tick_count_ms - first_tick) * 1_000_000
        assert ns(message.header.stamp) == stamp == tf_stamp
        chain = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
        assert chain == [("odom", "base_footprint"), ("base_footprint", "base_link")]
        moving = tf.transforms[0].transform
        assert (moving.translation.x, moving.translation.y) == (pose.position.x, pose.position.y)
        assert moving.rotation.z == pose.orientation.z
        assert all(ns(t.header.stamp) == stamp for t in tf.transforms)
    stamps = [s for s, _ in messages]
    assert stamps == sorted(stamps)
    bumpers = [m.data for _, m in bag["/bumpers"]]
    assert bumpers == [o.collisions for o in odometries]


def test_tf_static_places_the_laser_and_the_eyes_by_rep_103(lab_bag: Path) -> None:
    camera = parse_camera_model((FIXTURES / "lab" / "camera.json").read_bytes())
    ((_, message),) = read_bag(lab_bag)["/tf_static"]
    places = {t.child_frame_id: t for t in message.transforms}
    assert set(places) == STATIC_FRAMES
    assert places["laser"].header.frame_id == "base_link"
    assert places["laser"].transform.translation.z == pytest.approx(camera.laser_height_mm / 1000.0)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        body = places[f"camera_{side}"]
        assert body.header.frame_id == "base_link"
        where = body.transform.translation
        assert where.x == pytest.approx(camera.head_forward_mm / 1000.0)
        assert where.y == pytest.approx(sign * camera.baseline_mm / 2000.0)
        assert where.z == pytest.approx(camera.head_height_mm / 1000.0)
        optical = places[f"camera_{side}_optical_frame"]
        assert optical.header.frame_id == f"camera_{side}"
        rotation = rotation_matrix(optical.transform.rotation)
        # REP 103: the optical z looks ahead (body x), its x right (body -y), its y down
        assert np.allclose(rotation @ [0, 0, 1], [1, 0, 0])
        assert np.allclose(rotation @ [1, 0, 0], [0, -1, 0])
        assert np.allclose(rotation @ [0, 1, 0], [0, 0, -1])
    assert places["camera_stereo"].header.frame_id == "camera_left_optical_frame"


def test_camera_info_is_the_camera_json_with_the_right_eye_s_baseline_in_p(lab_bag: Path) -> None:
    camera = parse_camera_model((FIXTURES / "lab" / "camera.json").read_bytes())
    bag = read_bag(lab_bag)
    for eye, tx in (("left", 0.0), ("right", -camera.right.fx * camera.baseline_mm / 1000.0)):
        model = camera.eye(EyeSide(eye))
        for _, info in bag[INFO_TOPICS[eye]]:
            assert (info.width, info.height) == (model.width, model.height)
            assert info.distortion_model == "plumb_bob" and list(info.d) == [0.0] * 5
            assert list(info.k) == [model.fx, 0, model.cx, 0, model.fy, model.cy, 0, 0, 1]
            assert list(info.r) == [1, 0, 0, 0, 1, 0, 0, 0, 1]
            assert info.p[3] == pytest.approx(tx)  # Tx = -fx * B, B in metres
            assert list(info.p[:3]) == [model.fx, 0, model.cx]


def test_each_eye_is_cut_from_the_served_jpeg_without_re_encoding(lab_bag: Path) -> None:
    if not EyeCutter().can_cut:
        pytest.skip("libturbojpeg is not installed (apt-get install libturbojpeg0)")
    served = [r.image for r in camera_replies(FIXTURES / "lab")]
    bag = read_bag(lab_bag)
    for eye_index, eye in enumerate(EYES):
        messages = [m for _, m in bag[IMAGE_TOPICS[eye]]]
        for jpeg, message in zip(served, messages, strict=True):
            assert jpeg is not None and message.format == "jpeg"
            frame = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
            half = frame.shape[1] // 2
            cut = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_GRAYSCALE)
            assert cut.shape == (frame.shape[0], half)
            # the same coefficients: luma identical, bit for bit (a re-encoding is not)
            assert np.array_equal(cut, frame[:, eye_index * half : (eye_index + 1) * half])
            assert len(message.data) < len(jpeg)


def test_a_folder_named_dot_bag_is_warned_of(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bag = tmp_path / "drive.bag"
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(bag), "--topics", "scan"]) == 0
    assert any("ROS 1" in r.getMessage() for r in caplog.records)
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap"))


def test_rosbag_without_a_folder_names_one_by_date_with_no_bag_suffix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["convert", str(FIXTURES / "lab"), "--topics", "odom", "--rosbag"]) == 0
    (folder,) = tmp_path.iterdir()
    assert folder.name.startswith("morduc_") and folder.suffix == ""
    assert set(mcap_topics(folder)[0]) == {"/odom", "/tf_static"}


# -- choosing and thinning -------------------------------------------------------------------
def test_topics_pick_what_is_written_and_max_rate_thins_it(tmp_path: Path) -> None:
    picked = tmp_path / "picked"
    argv = ["convert", str(FIXTURES / "lab"), "--rosbag", str(picked)]
    assert main([*argv, "--topics", "scan,odom,stereo"]) == 0
    counts, _ = mcap_topics(picked)
    assert set(counts) == {
        "/scan",
        "/odom",
        "/tf_static",
        IMAGE_TOPICS["stereo"],
        INFO_TOPICS["stereo"],
    }
    served = [r.image for r in camera_replies(FIXTURES / "lab")]
    bag = read_bag(picked)
    assert [bytes(m.data) for _, m in bag[IMAGE_TOPICS["stereo"]]] == served  # as served
    for _, info in bag[INFO_TOPICS["stereo"]]:
        assert info.header.frame_id == "camera_stereo" and info.width == 1280
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(tmp_path / "all")]) == 0
    every = mcap_topics(tmp_path / "all")[0]
    thin = tmp_path / "thin"
    assert main(["convert", str(FIXTURES / "lab"), "--rosbag", str(thin), "--max-rate", "2"]) == 0
    thinned = read_bag(thin)
    for topic in ("/odom", "/scan", IMAGE_TOPICS["left"]):
        stamps = [s for s, _ in thinned[topic]]
        assert 0 < len(stamps) < every[topic]
        assert all(b - a >= 500_000_000 for a, b in itertools.pairwise(stamps))
    assert len(thinned["/tf"]) == len(thinned["/odom"])
    assert len(thinned[INFO_TOPICS["left"]]) == len(thinned[IMAGE_TOPICS["left"]])
    assert len(thinned["/motion"]) == every["/motion"]  # verdicts are never thinned


@pytest.mark.parametrize(
    ("flags", "said"),
    [
        (["--topics", "scan,sonar"], "unknown topic 'sonar'"),
        (["--max-rate", "0"], "max_rate"),
        (["--max-rate", "nan"], "max_rate"),
    ],
)
def test_bad_bag_flags_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], said: str
) -> None:
    argv = ["convert", str(FIXTURES / "lab"), "--rosbag", str(tmp_path / "b"), *flags]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and said in err[0], err


# -- old and bad input ------------------------------------------------------------------------
def test_legacy_replies_convert_and_the_5_field_server_has_no_x(tmp_path: Path) -> None:
    bag = tmp_path / "legacy"
    assert main(["convert", str(FIXTURES / "legacy"), "--rosbag", str(bag)]) == 0
    messages = read_bag(bag)
    five_field = parse_reply(
        (FIXTURES / "legacy" / "server_5field_datilaserandimg.jpg.http").read_bytes()
    ).odometry
    assert five_field is not None and five_field.x_mm is None
    matching = [
        m
        for _, m in messages["/odom"]
        if m.pose.pose.position.y == pytest.approx(five_field.y_mm / 1000.0)
        and math.isnan(m.pose.pose.position.x)
    ]
    assert matching, "the 5-field form gives an /odom message with x unknown (NaN)"
    assert matching[0].pose.covariance[0] == math.inf
    unknown = {ns(m.header.stamp) for m in matching}
    # tf2 refuses a NaN translation: no /tf for the unknown x, every other pose has its /tf
    assert all(math.isfinite(t.transforms[0].transform.translation.x) for _, t in messages["/tf"])
    assert not unknown & {s for s, _ in messages["/tf"]}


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


def test_the_scan_is_stamped_when_it_was_measured(tmp_path: Path) -> None:
    raw = next((FIXTURES / "lab").glob("*_datilaserandimg.jpg.http")).read_bytes()
    aged = raw.replace(b"X-Laser-Age-Ms: 0\r\n", b"X-Laser-Age-Ms: 120\r\n")
    assert aged != raw
    with DriveBag(tmp_path / "aged") as bag:
        stamp = bag.add_reply(parse_reply(aged), received_wall_s=1000.0)
    messages = read_bag(tmp_path / "aged")
    ((scan_stamp, scan),) = messages["/scan"]
    assert scan_stamp == ns(scan.header.stamp) == stamp - 120_000_000
    assert messages["/odom"][0][0] == stamp


def test_tick_clock_unwraps_the_32_bit_wrap_and_survives_a_restart() -> None:
    clock = TickClock()
    wall = 5_000_000_000
    ticks = [TICK_WRAP - 20, TICK_WRAP - 1, 3, 40]
    stamps = [clock.stamp_ns(t, wall) for t in ticks]
    assert stamps == [5_000_000_000, 5_019_000_000, 5_023_000_000, 5_060_000_000]
    assert clock.stamp_of(TICK_WRAP - 5) == 5_015_000_000  # a scan from before the wrap
    assert clock.stamp_of(30) == 5_050_000_000
    assert clock.stamp_ns(None, wall + 10**9) == 5_060_000_000  # no TickCount: the last stamp
    restarted = clock.stamp_ns(7, wall + 20 * 10**9)  # a robot restart, not a wrap
    assert restarted == wall + 20 * 10**9 and clock.restarts == 1
    assert clock.stamp_ns(107, wall) == restarted + 100_000_000


# -- a consumer that knows only the REPs ------------------------------------------------------
def rotation_matrix(q: Any) -> npt.NDArray[np.float64]:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def homogeneous(transform: Any) -> npt.NDArray[np.float64]:
    out = np.eye(4)
    out[:3, :3] = rotation_matrix(transform.rotation)
    t = transform.translation
    out[:3, 3] = (t.x, t.y, t.z)
    return out


def frame_in(parents: dict[str, tuple[str, npt.NDArray[np.float64]]], frame: str, root: str) -> Any:
    """The pose of ``frame`` in ``root`` from child -> (parent, T_parent_child) edges."""
    pose = np.eye(4)
    while frame != root:
        parent, edge = parents[frame]
        pose = edge @ pose
        frame = parent
    return pose


def test_scan_points_project_onto_the_obstacles_the_simulator_renders(lab_bag: Path) -> None:
    """Through nothing but the bag (``/tf_static``, ``/tf``, ``camera_info``), each ``/scan``
    point lands in ``/camera/left`` where the simulator's depth truth has its distance."""
    bag = read_bag(lab_bag)
    ((_, static),) = bag["/tf_static"]
    edges = {
        t.child_frame_id: (t.header.frame_id, homogeneous(t.transform)) for t in static.transforms
    }
    moving = dict(bag["/tf"])
    infos = dict(bag[INFO_TOPICS["left"]])
    robot = SimRobot.from_scene("lab")
    checked = on_faces = 0
    framed = {}  # a frame's scan: the first at an image's stamp (a laser.txt reply, with no
    for stamp, scan in bag["/scan"]:  # TickCount, takes the last frame's stamp after it)
        if stamp in infos:
            framed.setdefault(stamp, scan)
    for stamp, scan in framed.items():
        info = infos[stamp]
        frames = {**edges}
        for t in moving[stamp].transforms:
            frames[t.child_frame_id] = (t.header.frame_id, homogeneous(t.transform))
        laser_in_odom = frame_in(frames, "laser", "odom")
        optical_in_odom = frame_in(frames, info.header.frame_id, "odom")
        to_optical = np.linalg.inv(optical_in_odom) @ laser_in_odom
        odom = frames["base_footprint"][1]
        robot.move_to(
            Pose(
                x_mm=odom[0, 3] * 1000,
                y_mm=odom[1, 3] * 1000,
                theta_deg=math.degrees(math.atan2(odom[1, 0], odom[0, 0])),
            )
        )
        depth = robot.depth_left_mm()
        angles = scan.angle_min + np.arange(len(scan.ranges)) * scan.angle_increment
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        finite = np.isfinite(ranges)
        points = np.stack(
            [
                ranges * np.cos(angles),
                ranges * np.sin(angles),
                np.zeros_like(ranges),
                np.ones_like(ranges),
            ]
        )[:, finite]
        x, y, z, _ = to_optical @ points
        p = np.asarray(info.p).reshape(3, 4)
        u = (p[0, 0] * x + p[0, 2] * z + p[0, 3]) / z
        v = (p[1, 1] * y + p[1, 2] * z) / z
        seen = (z > 0.2) & (u >= 0) & (u <= info.width - 1) & (v >= 0) & (v <= info.height - 1)
        truth = depth[np.rint(v[seen]).astype(int), np.rint(u[seen]).astype(int)] / 1000.0
        error = np.abs(truth - z[seen])
        checked += int(seen.sum())
        on_faces += int((error < 0.03 + 0.02 * z[seen]).sum())
    assert checked >= 300, "the lab's walls and boxes stand in both sensors' view"
    assert on_faces >= 0.95 * checked, f"{on_faces} of {checked} points on the obstacles"


# -- while driving a live robot ----------------------------------------------------------------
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
    args = ["--url", simulated_server.url, "--moves", "fow,lft,fow,none", "--rate", "5"]
    assert main(["record", *args, "--out", str(recorded), "--rosbag", str(tmp_path / "a")]) == 0
    counts, _ = mcap_topics(tmp_path / "a")
    assert counts["/scan"] == counts["/odom"] == counts["/tf"] == 4
    assert counts["/motion"] == 3 and counts[IMAGE_TOPICS["left"]] == 4
    assert "/stereo_scan" not in counts  # the simulated LMS200 alone: no stereo scan
    bag = read_bag(tmp_path / "a")
    ((_, tf),) = bag["/tf_static"]  # the server's /camera.json placed them
    assert {t.child_frame_id for t in tf.transforms} == STATIC_FRAMES
    served = [r.odometry for r in replies(recorded)]
    odometry = [m for _, m in bag["/odom"]]
    assert [round(m.pose.pose.position.x * 1000.0, 2) for m in odometry] == [
        o.x_mm for o in served if o is not None
    ]
    # the server's /drive.json: the covariance starts at zero and grows with the distance
    traces = [m.pose.covariance[0] + m.pose.covariance[7] + m.pose.covariance[35] for m in odometry]
    assert 0.0 < traces[0] < traces[1] < traces[2] == traces[3]  # none: no step, no growth
    assert (recorded / "drive.json").is_file()
    # the twist is the pose step over the time between the two reports, in base_footprint
    step_s = (bag["/odom"][2][0] - bag["/odom"][1][0]) / 1e9
    assert odometry[2].twist.twist.linear.x == pytest.approx(0.0999 / step_s, rel=0.02)
    assert odometry[1].twist.twist.angular.z > 0  # lft: counter-clockwise
    assert odometry[3].twist.twist.linear.x == odometry[3].twist.twist.angular.z == 0.0
    run = ["run", *args, "--out", str(tmp_path / "run"), "--rosbag", str(tmp_path / "b")]
    assert main(run) == 0
    bag = read_bag(tmp_path / "b")
    assert len(bag[IMAGE_TOPICS["augmented"]]) == len(bag[INFO_TOPICS["augmented"]]) == 4
    for _, info in bag[INFO_TOPICS["augmented"]]:
        assert info.header.frame_id == "camera_left_optical_frame" and info.k[0] > 0
    assert [m.data for _, m in bag["/motion"]] == ["ok", "ok", "ok"]
    again = tmp_path / "again"  # the recording converts into the same bag
    assert main(["convert", str(recorded), "--rosbag", str(again)]) == 0
    converted = read_bag(again)
    assert [m.pose.covariance[0] for _, m in converted["/odom"]] == [
        m.pose.covariance[0] for m in odometry
    ]


NEAR_SCENE = """
description = "a tall textured box just ahead of the head, a wall behind"
texel_mm = 5.0
[start]
x_mm = 0.0
y_mm = 0.0
theta_deg = 0.0
[floor]
min_mm = [-1000.0, -3000.0]
max_mm = [7000.0, 3000.0]
texel_mm = 10.0
texture = { seed = 1, colour_rgb = [125, 118, 108], contrast = 8.0, feature_mm = 400.0 }
[[walls]]
start_mm = [4000.0, -3000.0]
end_mm = [4000.0, 3000.0]
height_mm = 2600.0
texture = { seed = 4, colour_rgb = [160, 175, 185], contrast = 55.0, feature_mm = 300.0 }
[[boxes]]
centre_mm = [600.0, 250.0]
size_mm = [300.0, 300.0]
height_mm = 1500.0
texture = { seed = 44, colour_rgb = [190, 150, 90], contrast = 60.0, feature_mm = 60.0 }
[backdrop]
texture = { seed = 32, colour_rgb = [160, 180, 205], contrast = 30.0, feature_mm = 600.0 }
"""


@pytest.mark.slow
def test_stereo_scan_is_the_stereo_scan_itself_in_its_window_and_frame(tmp_path: Path) -> None:
    scene = tmp_path / "near.toml"
    scene.write_text(NEAR_SCENE, encoding="utf-8")
    server = SimulatedServer(str(scene), extra_args=["--laser", "both"])
    server.start()
    try:
        recorded = tmp_path / "rec"
        args = ["--url", server.url, "--moves", "none,lft,rgh", "--rate", "5"]
        assert main(["record", *args, "--out", str(recorded), "--rosbag", str(tmp_path / "a")]) == 0
    finally:
        server.stop()
    bag = read_bag(tmp_path / "a")
    scans = bag["/stereo_scan"]
    assert len(scans) >= 3
    lines = (recorded / "stereo_scan.jsonl").read_text().splitlines()
    assert len(lines) >= len(scans)
    served = [LaserScan.from_dict(json.loads(line)["scan"]) for line in lines]
    for stamp, scan in scans:
        assert scan.header.frame_id == "camera_left"  # the left eye, at the head's height
        assert ns(scan.header.stamp) == stamp
        # its own window: the camera's ~80 degrees, not the 181 one-degree bearings
        assert -1.0 < scan.angle_min < -0.5 and 0.3 < scan.angle_max < 0.9
        assert scan.angle_increment == pytest.approx(0.00873)
        assert len(scan.ranges) < LASER_SAMPLES
    first = np.asarray(scans[0][1].ranges, dtype=np.float64)
    truth = np.asarray(served[0].ranges, dtype=np.float32)
    assert np.array_equal(first, truth, equal_nan=True)  # REP 117 values as served
    near = np.isneginf(first)
    assert near.sum() >= 5, "the box 0.35 m from the eye is too near to measure: -inf"
    assert np.isfinite(first).sum() >= 10  # the wall beyond
    ((_, tf),) = bag["/tf_static"]
    head = {t.child_frame_id: t for t in tf.transforms}["camera_left"].transform.translation
    assert head.z == pytest.approx(1.0)  # the head's height, not the laser's 0.3 m
    stamps = [s for s, _ in scans]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # a frame's scan once


@pytest.mark.slow
def test_a_drive_with_the_lms200_answering_dazzle_gives_nan_ranges(tmp_path: Path) -> None:
    from server.lms200.emulator import LMS200Emulator
    from server.lms200.scanner import DAZZLE, Faults, room_scan

    with LMS200Emulator(room_scan, tmp_path / "ttyLMS", faults=Faults(error_rate=0.3)) as lms:
        spec = f"lms200:{lms.link}?baud=9600&target_baud=38400&mode=continuous"
        server = SimulatedServer("empty", extra_args=["--laser", spec])
        server.start()
        try:
            recorded = tmp_path / "rec"
            args = ["--url", server.url, "--moves", "none,lft,none", "--rate", "5"]
            assert (
                main(["record", *args, "--out", str(recorded), "--rosbag", str(tmp_path / "a")])
                == 0
            )
        finally:
            server.stop()
    lasers = [r.laser for r in replies(recorded) if r.laser is not None]
    scans = [m for _, m in read_bag(tmp_path / "a")["/scan"]]
    assert len(scans) == len(lasers) == 3
    dazzled = 0
    for laser, scan in zip(lasers, scans, strict=True):
        for sample, metres in zip(laser.samples, scan.ranges, strict=True):
            if sample == DAZZLE:
                dazzled += 1
                assert math.isnan(metres)
            else:
                assert math.isfinite(metres)  # the room's walls, all in range
    assert dazzled >= 60  # 30% of 3 x 181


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
            seen = session.version
            while session.latest.telemetry.get("move") != "lft":
                seen = await session.wait_change(seen)
    finally:
        await session.stop()
        bag.close()
    assert session.head.model is not None  # the server's /camera.json, at the first frame
    messages = read_bag(tmp_path / "console")
    assert messages[IMAGE_TOPICS["augmented"]] and [m.data for _, m in messages["/motion"]] == [
        "ok"
    ]
    assert len(messages["/tf"]) == len(messages["/odom"])
    tf_static = [t for _, m in messages["/tf_static"] for t in m.transforms]
    assert {t.child_frame_id for t in tf_static} >= STATIC_FRAMES
