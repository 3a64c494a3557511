"""The safety stop as a property over the simulator: no allowed forward step ends in a
collision or brings the hull nearer than the stop to anything the sensors see.

Driven in-process (the sim, its sensors and :func:`server.safety.check_step`, as
:meth:`server.robot.Robot.step` calls it), over random built-in scenes, start poses and move
sequences, with every laser mode: ``sim``, ``stereo``, ``both`` and ``fused`` (which give the
stop the same two scans), the simulated LMS200 with error codes injected, and the LMS200
emulator (pty, pyserial driver) with dazzle. A scan is sometimes reused for several moves,
so the check must carry it by odometry from the pose at which it was measured.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from protocol.headers import LASER_SAMPLES, NO_RETURN_CODES, LaserData
from protocol.resources import Move
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import DAZZLE, Faults
from server.safety import FREE_CODES, PosedScan, RangeScan, SafetyLimits, check_step
from server.sim.geometry import WorldGeometry
from server.sim.render import CameraSpec
from server.sim.robot import PlacementError, SimRobot
from server.sim.scene import Pose, builtin_scene_names, load_scene
from server.sim.sources import SimRig, open_sim
from server.sources.base import LaserReading
from server.stereo.scan import ScanConfig
from server.stereo.source import StereoLaser

LIMITS = SafetyLimits(stop_mm=300.0, margin_mm=100.0, max_age_ms=500.0)
TOLERANCE_MM = 40.0
"""The laser's noise: three sigmas of 10 mm and its 10 mm resolution."""
STEREO_TOLERANCE_MM = 60.0
"""The stereo scan's: block matching a slanted face at 0.5..1 m, a 1/16 pixel disparity."""
REASONS = {
    "ok",
    "blocked",
    "refused bumper",
    "refused laser unknown",
    "refused laser too near",
    "refused laser missing",
    "refused laser stale",
}
UNKNOWN_CODES = [code for code in NO_RETURN_CODES if code not in FREE_CODES]
FORWARD_HEAVY = st.sampled_from([Move.FORWARD] * 5 + [Move.BACKWARD, Move.LEFT, Move.RIGHT])
SMALL_CAMERA = CameraSpec(width=320, height=240)
"""Half the default size (fx halves): with 48 disparities the same 486 mm minimum range."""


@dataclass
class Faces:
    """Every obstacle face of a scene as points 5 mm apart, with its height."""

    points: npt.NDArray[np.float64]
    heights: npt.NDArray[np.float64]

    @classmethod
    def of(cls, geometry: WorldGeometry) -> Faces:
        points, heights = [], []
        for start, end, height in zip(
            geometry.seg_start, geometry.seg_end, geometry.seg_height, strict=True
        ):
            count = max(2, int(np.hypot(*(end - start)) / 5.0) + 1)
            t = np.linspace(0.0, 1.0, count)[:, None]
            points.append(start + t * (end - start))
            heights.append(np.full(count, height))
        if not points:
            return cls(np.zeros((0, 2)), np.zeros(0))
        return cls(np.concatenate(points), np.concatenate(heights))


@dataclass
class Sensors:
    """What one laser mode gives the stop, and what of the world it can see."""

    laser: bool
    stereo: bool
    error_rate: float = 0.0
    """At most this share of the LMS200's samples become error codes, in half the scans."""


MODES = {
    "sim": Sensors(laser=True, stereo=False),
    "stereo": Sensors(laser=False, stereo=True),
    "both": Sensors(laser=True, stereo=True),
    "fused": Sensors(laser=True, stereo=True),
    "coded": Sensors(laser=True, stereo=False, error_rate=1.0),
}


class MeasuredScans:
    """The simulator's LMS200 scans as the emulator measures them, remembered with the time
    (so that a scan a loaded machine delivered late is still known as measured before a
    step)."""

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot
        self._lock = threading.Lock()
        self._log: deque[tuple[float, npt.NDArray[np.int64]]] = deque(maxlen=64)

    def __call__(self) -> LaserData:
        laser = self.robot.laser_scan()
        with self._lock:
            self._log.append((time.monotonic(), laser.array()))
        return laser

    def when(self, laser: LaserData) -> float | None:
        """When ``laser`` was measured (its dazzled samples aside), ``None`` if unknown."""
        got = laser.array()
        kept = got != DAZZLE
        with self._lock:
            log = list(self._log)
        for measured, samples in reversed(log):
            if np.array_equal(samples[kept], got[kept]):
                return measured
        return None


class World:
    """One simulated robot, its sensors as the server builds them, and the truth."""

    def __init__(self, scene: str, sensors: Sensors, seed: int) -> None:
        self.rig: SimRig = open_sim(scene, seed=seed, fps=None, camera=SMALL_CAMERA)
        self.robot: SimRobot = self.rig.robot
        self.sensors = sensors
        self.rng = np.random.default_rng(seed)
        self.faces = Faces.of(WorldGeometry.from_scene(self.robot.scene))
        self.stereo: StereoLaser | None = None
        if sensors.stereo:
            camera = self.robot.renderer.spec
            offset = (camera.forward_mm, camera.baseline_mm / 2.0)
            config = ScanConfig(num_disparities=48)
            self.stereo = StereoLaser.from_camera_model(self.robot.camera_model, config, offset)
        self.lms200: LMS200Driver | None = None
        self.measured = MeasuredScans(self.robot)
        """The emulator's scan provider: each scan the simulator measured, and when."""

    def scans(self) -> list[RangeScan]:
        """A scan of each sensor now, stamped now."""
        out = []
        if self.lms200 is not None:
            reading = self._fresh_lms200()
            out.append(RangeScan.from_laser_data(reading.laser, reading.stamp, "lms200"))
        elif self.sensors.laser:
            out.append(RangeScan.from_laser_data(self._coded(), time.monotonic(), "sim"))
        if self.stereo is not None:
            self.stereo.update(self.rig.camera.capture())
            scan = self.stereo.range_scan()
            assert scan is not None
            out.append(scan)
        return out

    def _coded(self) -> LaserData:
        laser = self.robot.laser_scan()
        if not self.sensors.error_rate or self.rng.random() < 0.5:
            return laser
        samples = laser.array()
        rate = self.rng.uniform(0.0, self.sensors.error_rate) ** 2  # mostly a few
        hit = self.rng.random(LASER_SAMPLES) < rate
        samples[hit] = self.rng.choice(UNKNOWN_CODES, int(hit.sum()))
        return LaserData(tuple(int(v) for v in samples))

    def _fresh_lms200(self) -> LaserReading:
        """The first scan the driver stamps as measured after now (the robot stands)."""
        assert self.lms200 is not None
        after = time.monotonic()
        deadline = after + 10.0  # a loaded machine can starve the driver thread
        while time.monotonic() < deadline:
            reading = self.lms200.latest()
            measured = None if reading is None else self.measured.when(reading.laser)
            if reading is not None and measured is not None and measured > after:
                return reading
            time.sleep(0.002)
        raise AssertionError("no LMS200 scan within 10 s")

    def sees_everything(self) -> bool:
        """Whether every face crosses the laser plane (the 16 bumpers then stay free)."""
        return self.sensors.laser and bool(np.all(self.faces.heights > self.robot.laser_height_mm))

    def visible(self, pose: Pose) -> npt.NDArray[np.float64]:
        """Truth: the face points the sensors can see from ``pose`` (world mm, (K, 2))."""
        keep = np.zeros(len(self.faces.heights), bool)
        if self.sensors.laser:
            keep |= self.faces.heights > self.robot.laser_height_mm
        if self.stereo is not None:
            camera = self.robot.renderer.spec
            theta = pose.theta_rad
            eye = np.array(
                [
                    pose.x_mm
                    + camera.forward_mm * math.cos(theta)
                    - camera.baseline_mm / 2.0 * math.sin(theta),
                    pose.y_mm
                    + camera.forward_mm * math.sin(theta)
                    + camera.baseline_mm / 2.0 * math.cos(theta),
                ]
            )
            rel = self.faces.points - eye
            bearing = np.arctan2(rel[:, 1], rel[:, 0]) - theta
            bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
            low, high = self.stereo.scanner.field_of_view
            tall = self.faces.heights > self.robot.camera_height_mm
            keep |= tall & (bearing >= low) & (bearing <= high)
        return self.faces.points[keep]

    def close(self) -> None:
        self.rig.close()


def swept_clearance(points: npt.NDArray[np.float64], before: Pose, after: Pose) -> float:
    """Truth: the nearest of ``points`` in the path (ahead of the centre before the step,
    within the path's half width) to the hull swept from ``before`` to ``after``."""
    if len(points) == 0:
        return math.inf
    theta = before.theta_rad
    rel = points - np.array([before.x_mm, before.y_mm])
    ahead = rel[:, 0] * math.cos(theta) + rel[:, 1] * math.sin(theta)
    left = -rel[:, 0] * math.sin(theta) + rel[:, 1] * math.cos(theta)
    travel = math.hypot(after.x_mm - before.x_mm, after.y_mm - before.y_mm)
    in_path = (ahead > 0) & (np.abs(left) <= 350.0)
    if not np.any(in_path):
        return math.inf
    along = np.clip(ahead[in_path], 0.0, travel)
    return float(np.min(np.hypot(ahead[in_path] - along, left[in_path]))) - 250.0


def drive(world: World, start: Pose, moves: list[Move], reuse: list[bool]) -> int:
    """Make ``moves`` through the stop; check each allowed forward step. Forward steps."""
    robot = world.robot
    try:
        robot.set_pose(start)
    except PlacementError:
        assume(False)
    tolerance = STEREO_TOLERANCE_MM if world.stereo is not None else TOLERANCE_MM
    base = world.rig.drive.geometry
    front = base.bumpers_toward(0.0, 90.0)
    held: list[PosedScan] = []
    forward = 0
    for move, keep in zip(moves, reuse, strict=True):
        now = robot.state()
        if not (keep and held):  # else the scans of a few moves ago, carried by odometry
            held = [PosedScan(scan, now) for scan in world.scans()]
        verdict = check_step(move, held, now, base, LIMITS, sensors=len(held))
        header = verdict.header()
        assert header in REASONS or header.startswith("refused obstacle "), header
        if not verdict.allowed:
            assert robot.state() == now
            continue
        before = robot.true_pose
        seen = world.visible(before)
        robot.step(move)
        if move is not Move.FORWARD:
            continue
        forward += 1
        after = robot.true_pose
        clearance = swept_clearance(seen, before, after)
        assert clearance >= LIMITS.stop_mm - tolerance, (header, before, after, clearance)
        if world.sees_everything():
            assert robot.bumpers() & front == 0, (before, after)
    return forward


def start_poses(scene: str) -> st.SearchStrategy[Pose]:
    x0, y0, x1, y1 = load_scene(scene).floor_bounds_mm()
    return st.builds(
        Pose,
        x_mm=st.floats(x0 + 260.0, x1 - 260.0),
        y_mm=st.floats(y0 + 260.0, y1 - 260.0),
        theta_deg=st.floats(-180.0, 180.0),
    )


@st.composite
def runs(draw: st.DrawFn) -> tuple[str, Pose, list[Move], list[bool]]:
    scene = draw(st.sampled_from(builtin_scene_names()))
    start = draw(start_poses(scene))
    count = draw(st.integers(70, 90))
    moves = draw(st.lists(FORWARD_HEAVY, min_size=count, max_size=count))
    reuse = draw(st.lists(st.booleans(), min_size=count, max_size=count))
    return scene, start, moves, reuse


@pytest.mark.slow
@pytest.mark.parametrize("mode", sorted(MODES))
@settings(max_examples=6, deadline=None, derandomize=True, database=None)
@given(run=runs())
def test_no_allowed_forward_step_collides(
    mode: str, run: tuple[str, Pose, list[Move], list[bool]]
) -> None:
    # 5 modes x 6 runs x at least 70 moves: 2,100 moves, and 240 over the emulator
    scene, start, moves, reuse = run
    world = World(scene, MODES[mode], seed=len(moves))
    try:
        drive(world, start, moves, reuse)
    finally:
        world.close()


@pytest.fixture(scope="module")
def dazzled_lms200(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    """The lab through the LMS200 emulator at 500 kbaud, a few samples of each scan dazzled."""
    link: Path = tmp_path_factory.mktemp("lms200") / "ttyLMS"
    world = World("lab", Sensors(laser=True, stereo=False), seed=1)
    faults = Faults(error_rate=0.004, error_code=DAZZLE, seed=3)
    try:
        with LMS200Emulator(world.measured, link, baud=500000, faults=faults):
            with LMS200Driver(f"{link}?baud=500000&mode=continuous") as driver:
                world.lms200 = driver
                yield world
    finally:
        world.close()


@pytest.mark.slow
@settings(
    max_examples=4,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    start=start_poses("lab"),
    moves=st.lists(FORWARD_HEAVY, min_size=60, max_size=80),
    data=st.data(),
)
def test_no_allowed_forward_step_collides_over_the_lms200_emulator(
    dazzled_lms200: World, start: Pose, moves: list[Move], data: st.DataObject
) -> None:
    reuse = data.draw(st.lists(st.booleans(), min_size=len(moves), max_size=len(moves)))
    drive(dazzled_lms200, start, moves, reuse)
