"""The robot's frame loop with scripted sources: failures never stop it, moves wait a frame."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from protocol.headers import LASER_SAMPLES, LaserData
from protocol.resources import Move
from server.errors import DeviceError
from server.laser_rig import LaserRig
from server.robot import Robot, UnavailableError
from server.sources.base import (
    BaseGeometry,
    CameraSource,
    DriveSource,
    DriveState,
    LaserReading,
    LaserSource,
    StereoFrame,
)

FRAME = np.zeros((48, 128, 3), np.uint8)


class ScriptedCamera(CameraSource):
    """Fails while ``failing`` is set (with ``error``), else gives a frame every 10 ms."""

    name = "scripted"

    def __init__(self) -> None:
        self.failing = False
        self.error: Exception = DeviceError("unplugged")
        self.reads = 0

    def read(self) -> StereoFrame:
        self.reads += 1
        time.sleep(0.01)
        if self.failing:
            raise self.error
        return StereoFrame(FRAME, time.monotonic())


class ScriptedLaser(LaserSource):
    name = "scripted-laser"

    def __init__(self) -> None:
        self.error: Exception | None = None

    def read(self) -> LaserReading | None:
        if self.error is not None:
            raise self.error
        return LaserReading(LaserData((1500,) * LASER_SAMPLES), time.monotonic())


class CountingDrive(DriveSource):
    name = "counting"

    def __init__(self) -> None:
        self.steps: list[Move] = []
        self.stepped_at = 0.0

    def step(self, move: Move) -> DriveState:
        time.sleep(0.02)
        self.steps.append(move)
        self.stepped_at = time.monotonic()
        return self.state()

    def state(self) -> DriveState:
        return DriveState(100.0 * len(self.steps), 0.0, 0.0, 0)

    @property
    def geometry(self) -> BaseGeometry:
        return BaseGeometry(radius_mm=250.0, step_mm=100.0, bumper_angles_deg=(0.0, 180.0))


@pytest.fixture
async def rig() -> tuple[Robot, ScriptedCamera, ScriptedLaser, CountingDrive]:
    camera, laser, drive = ScriptedCamera(), ScriptedLaser(), CountingDrive()
    robot = Robot(camera, drive, LaserRig("primary", laser))
    robot.idle_period_s = 0.01
    await robot.start()
    yield robot, camera, laser, drive  # type: ignore[misc]
    await robot.stop()


async def test_a_failing_camera_leaves_laser_snapshots_and_recovers(
    rig: tuple[Robot, ScriptedCamera, ScriptedLaser, CountingDrive],
) -> None:
    robot, camera, _, _ = rig
    for error in (DeviceError("unplugged"), RuntimeError("backend bug"), ValueError("bad")):
        camera.error = error
        camera.failing = True
        first = await robot.wait_snapshot()
        snapshot = await robot.wait_snapshot(after_seq=first.seq + 2)
        assert snapshot.frame is None and snapshot.laser is not None
        assert snapshot.camera_error is not None and str(error) in snapshot.camera_error
        with pytest.raises(UnavailableError, match="camera unavailable"):
            await robot.view_jpeg(snapshot, "stereo")
        assert (await robot.view_jpeg(snapshot, "laser")).startswith(b"\xff\xd8")
        camera.failing = False
        deadline = time.monotonic() + 3.0
        while (await robot.wait_snapshot(after_seq=robot.latest.seq)).frame is None:  # type: ignore[union-attr]
            assert time.monotonic() < deadline, "the camera never came back"
    assert robot.counters["camera_errors"] >= 3


async def test_a_failing_laser_leaves_image_snapshots(
    rig: tuple[Robot, ScriptedCamera, ScriptedLaser, CountingDrive],
) -> None:
    robot, _, laser, _ = rig
    laser.error = RuntimeError("driver bug")
    first = await robot.wait_snapshot()
    snapshot = await robot.wait_snapshot(after_seq=first.seq + 1)
    assert snapshot.laser is None and snapshot.frame is not None
    assert snapshot.laser_error == "laser scripted-laser failed: driver bug"
    laser.error = None
    snapshot = await robot.wait_snapshot(after_seq=snapshot.seq + 1)
    assert snapshot.laser is not None


async def test_moves_are_serialised_and_answered_after_the_step(
    rig: tuple[Robot, ScriptedCamera, ScriptedLaser, CountingDrive],
) -> None:
    robot, _, _, drive = rig
    results = await asyncio.gather(*(robot.step(Move.FORWARD) for _ in range(5)))
    snapshots = [result.snapshot for result in results]
    assert len(drive.steps) == 5
    # the lock is first come, first served: move k's reply shows the robot after it
    for k, snapshot in enumerate(snapshots):
        assert snapshot.drive.x_mm >= 100.0 * (k + 1)
    last = max(snapshots, key=lambda s: s.seq)
    assert last.taken >= drive.stepped_at
    assert last.drive.x_mm == 500.0


def test_counters_from_several_threads_are_exact_and_readable_meanwhile() -> None:
    # The capture thread, the work pool and the event loop all count; /status.json copies
    # the counters on the event loop while a thread may be adding a new name.
    import threading

    robot = Robot(ScriptedCamera(), CountingDrive(), LaserRig("primary", ScriptedLaser()))
    names = [f"n{i}" for i in range(200)]

    def hammer() -> None:
        for _ in range(50):
            for name in names:
                robot.count(name)

    workers = [threading.Thread(target=hammer) for _ in range(4)]
    for worker in workers:
        worker.start()
    while any(worker.is_alive() for worker in workers):
        robot.status()  # must never see the dict change size under it
    for worker in workers:
        worker.join()
    assert robot.counter_values() == dict.fromkeys(names, 200)
