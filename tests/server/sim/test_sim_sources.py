"""The simulator behind the source interfaces: one robot, paced camera, laser and drive."""

from __future__ import annotations

import itertools
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from protocol.headers import LaserData
from protocol.resources import Move
from server.errors import DeviceError
from server.sim import SimRig, load_scene, open_sim, sources
from server.sources.base import CameraSource, DriveSource, LaserSource


def test_open_sim_shares_one_robot_between_the_sources() -> None:
    with open_sim(fps=None) as rig:
        assert isinstance(rig.camera, CameraSource)
        assert isinstance(rig.laser, LaserSource)
        assert isinstance(rig.drive, DriveSource)
        assert rig.camera.robot is rig.laser.robot is rig.drive.robot is rig.robot
        assert rig.robot.scene.name == "lab"
        before = rig.laser.read().laser
        rig.drive.step(Move.FORWARD)
        after = rig.laser.read().laser
        ahead_before, ahead_after = before.samples[90], after.samples[90]
        assert ahead_after == pytest.approx(ahead_before - 100, abs=50)


def test_open_sim_overrides_size_baseline_and_steps() -> None:
    with open_sim(
        "corridor",
        seed=3,
        fps=None,
        width=320,
        height=240,
        baseline_mm=80.0,
        step_mm=200.0,
        step_deg=45.0,
    ) as rig:
        model = rig.camera.model
        assert (model.width, model.height, model.baseline_mm) == (320, 240, 80.0)
        frame = rig.camera.read()
        assert frame.image.shape == (240, 640, 3)
        state = rig.drive.step(Move.FORWARD)
        assert state.x_mm == pytest.approx(200.0, abs=2.0)
        state = rig.drive.step(Move.LEFT)
        assert state.theta_deg == pytest.approx(45.0, abs=0.5)
        assert rig.drive.state() == state


def test_open_sim_takes_a_path_or_a_scene(tmp_path: Path) -> None:
    path = tmp_path / "post.toml"
    path.write_text(
        "[[boxes]]\ncentre_mm = [1500, 0]\nsize_mm = [200, 200]\nheight_mm = 1500\n",
        encoding="utf-8",
    )
    with open_sim(path, fps=None) as rig:
        assert rig.robot.scene.name == "post"
        assert rig.laser.read().laser.samples[90] == pytest.approx(1400, abs=50)
    with open_sim(load_scene("empty"), fps=None) as rig:
        assert rig.laser.read().laser.no_return_count == 181


def test_camera_read_is_paced_to_its_frame_rate() -> None:
    with open_sim("empty", fps=40.0, width=160, height=120) as rig:
        first = rig.camera.read().stamp
        stamps = [rig.camera.read().stamp for _ in range(6)]
        # each frame is stamped once its time has come (a standing robot's is not rendered)
        assert stamps[-1] - first >= 6 / 40.0 - 0.005
        assert all(b > a for a, b in itertools.pairwise(stamps))
    with open_sim("empty", fps=4.0, width=160, height=120) as rig:
        rig.camera.read()
        start = time.monotonic()
        for _ in range(3):
            rig.camera.capture()
        # paced, three captures would take 0.75 s; three small renders take milliseconds
        assert time.monotonic() - start < 0.5, "capture does not wait"


def test_unpaced_camera_does_not_wait() -> None:
    with open_sim("empty", fps=None) as rig:
        assert rig.camera.period_s == 0.0
        frame = rig.camera.read()
        assert frame.image.dtype == np.uint8 and frame.stamp <= time.monotonic()


def test_negative_fps_is_refused() -> None:
    with pytest.raises(ValueError, match="fps"):
        open_sim("empty", fps=-1.0)


def test_laser_reading_is_morduc_form() -> None:
    with open_sim(fps=None) as rig:
        reading = rig.laser.read()
        assert isinstance(reading.laser, LaserData)
        assert len(reading.laser.samples) == 181
        assert reading.stamp <= time.monotonic()


def test_closed_sources_raise_device_errors_and_close_twice() -> None:
    rig = open_sim("empty", fps=None)
    rig.close()
    rig.close()
    with pytest.raises(DeviceError, match="camera is closed"):
        rig.camera.read()
    with pytest.raises(DeviceError, match="laser is closed"):
        rig.laser.read()
    with pytest.raises(DeviceError, match="drive is closed"):
        rig.drive.step(Move.LEFT)


def test_steps_and_sensor_reads_from_two_threads() -> None:
    rig: SimRig
    with open_sim(fps=None, width=160, height=120) as rig:
        errors: list[BaseException] = []

        def drive() -> None:
            try:
                for i in range(60):
                    rig.drive.step(Move.FORWARD if i % 2 == 0 else Move.LEFT)
            except BaseException as err:  # pragma: no cover - reported below
                errors.append(err)

        worker = threading.Thread(target=drive)
        worker.start()
        frames = 0
        while worker.is_alive() or frames < 5:
            rig.camera.read()
            rig.laser.read()
            frames += 1
        worker.join()
        assert not errors
        assert rig.robot.true_pose.theta_deg == pytest.approx(300.0)
        state = rig.drive.state()
        assert -180.0 < state.theta_deg <= 180.0
        assert state.theta_deg == pytest.approx(-60.0, abs=0.5)


def test_a_standing_robot_is_not_rendered_again_a_moved_one_is() -> None:
    with open_sim("lab", fps=None, width=160, height=120) as rig:
        first = rig.camera.capture()
        again = rig.camera.capture()
        assert again.image is first.image and again.stamp > first.stamp
        assert rig.camera.stats() == {"renders": 1, "reuses": 1}
        with pytest.raises(ValueError, match="read-only"):
            first.image[0, 0, 0] = 1  # shared by every frame of this pose: never written
        rig.drive.step(Move.LEFT)
        turned = rig.camera.capture()
        assert turned.image is not first.image
        assert not np.array_equal(turned.image, first.image)
        assert rig.camera.stats()["renders"] == 2


def test_a_standing_robot_is_rendered_once_however_long_it_stands(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    with open_sim("lab", fps=None, width=160, height=120) as rig:
        first = rig.camera.capture()
        later = time.monotonic() + 24 * 3600.0
        monkeypatch.setattr(sources.time, "monotonic", lambda: later)
        again = rig.camera.capture()
        assert again.image is first.image and again.stamp == later
        assert rig.camera.stats() == {"renders": 1, "reuses": 1}


def test_a_standing_robot_is_rendered_again_after_refresh_s() -> None:
    with open_sim("lab", fps=None, width=160, height=120) as rig:
        rig.camera.refresh_s = 0.05
        first = rig.camera.capture()
        time.sleep(0.06)
        later = rig.camera.capture()
        assert later.image is not first.image
        np.testing.assert_array_equal(later.image, first.image)  # the world stood still
        rig.camera.refresh_s = 0.0
        assert rig.camera.capture().image is not rig.camera.capture().image


def test_negative_refresh_is_refused() -> None:
    with open_sim("empty", fps=None) as rig, pytest.raises(ValueError, match="refresh_s"):
        type(rig.camera)(rig.robot, refresh_s=-1.0)
