"""The robot live in Foxglove: ``morduc-client foxglove`` against a simulated robot, watched
and driven by a real client of the Foxglove WebSocket protocol (``@foxglove/ws-protocol``
on Node); and its parts: the Twist decoding, ``/diagnostics``, the same messages as a bag."""

from __future__ import annotations

import base64
import json
import math
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader
from yarl import URL

from client.foxglove.command import refusal
from client.foxglove.diagnostics import ERROR, OK, STALE, WARN, statuses
from client.foxglove.live import LivePublisher
from client.foxglove.teleop import TeleopError, move_of, twist_from_cdr, twist_from_json
from client.ros import messages
from client.ros.drive import DriveMessages, Outgoing
from client.ros.feeds import RobotDocuments
from client.ros.topics import LIVE_PICKS, TOPICS, TWIST
from client.rosbag import DriveBag
from protocol.camera import parse_camera_model
from protocol.reply import MorducReply, parse_reply
from protocol.resources import Move, parse_resource
from server.process import SimulatedServer, free_port
from tests.conftest import REPO, wait_until

CLIENT = REPO / "tests" / "foxglove_client"
FIXTURES = REPO / "fixtures" / "replies"
WATCHED = ("/scan", "/odom", "/tf", "/camera/left/image_raw/compressed")
TOKEN = "s3cret"


# -- the parts ---------------------------------------------------------------------------------
def test_a_twist_in_json_or_cdr_is_one_step() -> None:
    assert twist_from_json(b'{"linear": {"x": 0.3, "y": 0}, "angular": {"z": 0.0}}') == (0.3, 0.0)
    assert twist_from_json(b'{"angular": {"z": -1}}') == (0.0, -1.0)
    twist = messages.Twist(messages.Vector3(-0.2, 0, 0), messages.Vector3(0, 0, 0.4))
    assert twist_from_cdr(messages.serialize(twist, TWIST)) == (-0.2, 0.4)
    for bad, said in (
        (b"{", "not JSON"),
        (b"[]", "JSON object"),
        (b'{"linear": {"x": "fast"}}', "linear.x"),
        (b'{"linear": 3}', "not an object"),
    ):
        with pytest.raises(TeleopError, match=said):
            twist_from_json(bad)
    with pytest.raises(TeleopError, match="not a CDR Twist"):
        twist_from_cdr(b"\x00\x01\x00\x00\x01")


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(finite, finite)
def test_the_step_of_a_twist_follows_linear_x_then_angular_z(linear: float, angular: float) -> None:
    move = move_of(linear, angular)
    if linear > 0:
        assert move is Move.FORWARD
    elif linear < 0:
        assert move is Move.BACKWARD
    elif angular != 0:
        assert move is (Move.LEFT if angular > 0 else Move.RIGHT)
    else:
        assert move is None  # zero is no step
    assert move_of(math.nan, math.nan) is None


def test_diagnostics_say_what_is_wrong_from_status_json() -> None:
    healthy = {
        "robot": {
            "frame_rate_hz": 30.0,
            "sources": {"camera": "sim", "laser": "lms200:/dev/ttyUSB0", "laser_mode": "primary"},
            "camera_error": None,
            "laser": {
                "age_ms": 40.0,
                "stale": False,
                "error": None,
                "min_mm": 900,
                "device": {"scans": 12, "crc_errors": 1, "last_error": None},
            },
        }
    }
    laser, camera, lms200 = statuses(healthy, "robot")
    assert (laser.name, laser.level, camera.level, lms200.level) == ("morduc laser", OK, OK, OK)
    assert {kv.key: kv.value for kv in lms200.values}["crc_errors"] == "1"
    assert {kv.key: kv.value for kv in laser.values}["age_ms"] == "40"
    stale = json.loads(json.dumps(healthy))
    stale["robot"]["laser"].update(stale=True, age_ms=900.0)
    stale["robot"]["camera_error"] = "camera sim failed: gone"
    stale["robot"]["laser"]["device"]["last_error"] = "timed out"
    laser, camera, lms200 = statuses(stale, "robot")
    assert (laser.level, camera.level, lms200.level) == (WARN, ERROR, WARN)
    assert "900" in laser.message and "gone" in camera.message and "timed out" in lms200.message
    failed = json.loads(json.dumps(healthy))
    failed["robot"]["laser"].update(error="no laser scan yet", age_ms=None)
    assert statuses(failed, "robot")[0].level == ERROR
    assert [s.level for s in statuses(None, "robot")] == [STALE, STALE]


def test_a_move_refused_before_the_move_path_says_its_status() -> None:
    reply = MorducReply(403, "Forbidden", (), b"moving needs the token\nmore\n")
    assert refusal(reply) == "refused 403 Forbidden: moving needs the token"


class Recorder:
    """A bridge that keeps what it is given."""

    def __init__(self) -> None:
        self.sent: list[Outgoing] = []

    def publish(self, outgoing: Outgoing) -> None:
        self.sent.append(outgoing)


async def test_the_live_bridge_publishes_the_bag_s_messages(tmp_path: Path) -> None:
    """Same topics, stamps and CDR bytes as a bag of the same replies."""
    camera = parse_camera_model((FIXTURES / "lab" / "camera.json").read_bytes())
    files = sorted((FIXTURES / "lab").glob("*datilaserandimg*.http"))
    recorded = [
        (
            parse_reply(path.read_bytes()),
            parse_resource(path.name.split("_", 1)[1][: -len(".http")]),
        )
        for path in files
    ]
    bridge = Recorder()
    picks = LIVE_PICKS - {"diagnostics", "stereo_scan"}
    async with RobotDocuments(URL("http://127.0.0.1:9")) as documents:
        publisher = LivePublisher(bridge, DriveMessages(picks=picks), documents)  # type: ignore[arg-type]
        publisher.drive.camera = camera
        publisher.stereo.enabled = False
        for index, (reply, resource) in enumerate(recorded):
            await publisher.reply(reply, resource, received_wall_s=1000.0 + index)
    with DriveBag(tmp_path / "bag", camera, picks=picks) as bag:
        for index, (reply, resource) in enumerate(recorded):
            bag.add_reply(reply, resource, received_wall_s=1000.0 + index)
    with AnyReader([tmp_path / "bag"]) as reader:
        written = [(c.topic, stamp, bytes(raw)) for c, stamp, raw in reader.messages()]
    live = [(o.topic.name, o.stamp_ns, o.cdr()) for o in bridge.sent]
    assert sorted(live) == sorted(written)
    assert {topic for topic, _, _ in live} >= {"/scan", "/odom", "/tf", "/tf_static"}


# -- live, with a real Foxglove client ---------------------------------------------------------
@pytest.fixture(scope="module")
def node_client() -> Path:
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node is not installed: the Foxglove WebSocket client runs on it")
    if not (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        npm = shutil.which("npm")
        if npm is None:
            pytest.skip("npm is not installed: `npm ci` in tests/foxglove_client is needed")
        done = subprocess.run(
            [npm, "ci", "--no-audit", "--no-fund"],
            cwd=CLIENT,
            capture_output=True,
            timeout=300,
            check=False,
        )
        if done.returncode != 0:
            pytest.skip(f"`npm ci` in tests/foxglove_client failed: {done.stderr[-200:]!r}")
    return CLIENT


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatedServer]:
    log = tmp_path_factory.mktemp("robot") / "server.log"
    server = SimulatedServer("lab", log_path=log, extra_args=["--move-token", TOKEN])
    server.start()
    yield server
    server.stop()


class Bridge:
    """``morduc-client foxglove`` in a child process on a free port."""

    def __init__(self, robot_url: str, *extra: str) -> None:
        self.port = free_port("127.0.0.1")
        self.log = tempfile.TemporaryFile()
        command = [sys.executable, "-m", "client.cli", "foxglove", "--url", robot_url]
        self.process = subprocess.Popen(
            [*command, "--port", str(self.port), *extra], stderr=self.log, cwd=REPO
        )

    def __enter__(self) -> Bridge:
        if not wait_until(self._listens, 30.0):
            self.process.kill()
            self.log.seek(0)
            raise AssertionError(f"the bridge did not listen: {self.log.read()[-2000:]!r}")
        return self

    def _listens(self) -> bool:
        with socket.socket() as probe:
            return probe.connect_ex(("127.0.0.1", self.port)) == 0

    def __exit__(self, *exc: object) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.close()

    def watch(self, seconds: float, topics: tuple[str, ...], steps: str = "") -> dict[str, Any]:
        done = subprocess.run(
            [
                "node",
                "client.js",
                f"ws://127.0.0.1:{self.port}",
                str(seconds),
                ",".join(topics),
                steps,
            ],
            cwd=CLIENT,
            capture_output=True,
            text=True,
            timeout=seconds + 30,
            check=True,
        )
        report: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
        return report


def status_of(robot: SimulatedServer) -> dict[str, Any]:
    with urllib.request.urlopen(f"{robot.url}/status.json", timeout=10) as response:
        status: dict[str, Any] = json.load(response)
    return status


def decoded(data: str, msgtype: str) -> Any:
    return messages.deserialize(base64.b64decode(data), msgtype)


def motions(report: dict[str, Any]) -> list[str]:
    return [decoded(m, "std_msgs/msg/String").data for m in report["motion"]]


@pytest.mark.slow
def test_a_foxglove_client_watches_the_robot_at_its_rate_and_drives_it(
    node_client: Path, robot: SimulatedServer
) -> None:
    before = status_of(robot)["robot"]["odometry"]
    with Bridge(robot.url, "--token", TOKEN) as bridge:
        report = bridge.watch(6.0, WATCHED, "json:0.2:0,cdr:0:0.5")
    assert not report["errors"], report["errors"]
    info = report["serverInfo"]
    assert "clientPublish" in info["capabilities"]
    assert {"json", "cdr"} <= set(info["supportedEncodings"])
    channels = {c["topic"]: c for c in report["channels"]}
    for key in LIVE_PICKS - {"augmented"}:
        topic = TOPICS[key]
        if topic.name == "/stereo_scan":
            continue  # advertised; this robot has no stereo scan to send
        assert channels[topic.name]["schemaName"] == topic.msgtype
        assert channels[topic.name]["schemaEncoding"] == "ros2msg"
        assert channels[topic.name]["encoding"] == "cdr"
    assert "/diagnostics" in channels and "/camera/left/camera_info" in channels
    # at the robot's rate: each new frame once, as fast as this machine lets the bridge go (a
    # loaded 2-core machine gave 8-15 Hz of the simulator's 30; a 1 Hz poller would fail)
    rate_hz = status_of(robot)["robot"]["frame_rate_hz"]
    for topic in WATCHED:
        seen = report["topics"][topic]
        span_s = (seen["last_ms"] - seen["first_ms"]) / 1000.0
        assert span_s > 3.0, seen
        received_hz = (seen["count"] - 1) / span_s
        assert received_hz >= min(rate_hz / 3.0, 4.0), f"{topic}: {received_hz:.1f} Hz"
        assert seen["count"] <= rate_hz * (span_s + 1.0)  # never a frame twice
    odom = decoded(report["topics"]["/odom"]["last"], TOPICS["odom"].msgtype)
    tf = decoded(report["topics"]["/tf"]["last"], TOPICS["tf"].msgtype)
    scan = decoded(report["topics"]["/scan"]["last"], TOPICS["scan"].msgtype)
    image = decoded(report["topics"][WATCHED[3]]["first"], TOPICS["left"].msgtype)
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_footprint")
    assert [t.child_frame_id for t in tf.transforms] == ["base_footprint", "base_link"]
    assert scan.header.frame_id == "laser" and len(scan.ranges) == 181
    assert image.format == "jpeg" and image.header.frame_id == "camera_left_optical_frame"
    stamp_s = odom.header.stamp.sec + odom.header.stamp.nanosec / 1e9
    assert abs(stamp_s - time.time()) < 60.0  # wall-clock stamps, as in the bag
    # each Twist was one step through the robot's move path, its verdict on /motion
    assert motions(report) == ["ok", "ok"]
    after = status_of(robot)["robot"]["odometry"]
    assert after["x_mm"] - before["x_mm"] == pytest.approx(99.9, abs=1.0)
    assert after["theta_deg"] - before["theta_deg"] == pytest.approx(10.0, abs=0.5)
    assert odom.pose.pose.position.x == pytest.approx(after["x_mm"] / 1000.0, abs=1e-3)


@pytest.mark.slow
def test_without_the_token_or_past_the_queue_a_step_is_refused_on_motion(
    node_client: Path, robot: SimulatedServer
) -> None:
    before = status_of(robot)["robot"]["odometry"]
    with Bridge(robot.url) as bridge:  # no --token: the robot's move path refuses
        report = bridge.watch(3.0, ("/odom",), "json:0.2:0")
    (verdict,) = motions(report)
    assert verdict.startswith("refused 403"), verdict
    assert status_of(robot)["robot"]["odometry"]["x_mm"] == before["x_mm"]
    with Bridge(robot.url, "--token", TOKEN) as bridge:
        report = bridge.watch(5.0, ("/odom",), "cdr:0:-0.5*6")
    said = motions(report)
    assert len(said) == 6
    made = [v for v in said if v == "ok"]
    busy = [v for v in said if v.startswith("refused busy")]
    assert len(busy) >= 1 and len(made) + len(busy) == 6, said
    after = status_of(robot)["robot"]["odometry"]["theta_deg"]
    turned = round((before["theta_deg"] - after) % 360.0 / 10.0)
    assert turned == len(made)  # one step per accepted Twist, none for a refused one
