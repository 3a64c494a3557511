"""The stereo scan on the simulator's paper scenes, against the renderer's true depth."""

from __future__ import annotations

import numpy as np
import pytest

from server.sim import robot as sim_robot
from server.sources.base import StereoFrame
from server.stereo.scan import ScanConfig, StereoScanner, column_yaw
from server.stereo.source import StereoLaser


@pytest.mark.parametrize(
    ("scene", "limit_m", "target"), [("desk_2m_a", 2.33, 0.02), ("desk_1m", 1.35, 0.015)]
)
def test_paper_scene_range_error(scene: str, limit_m: float, target: float) -> None:
    robot = sim_robot.SimRobot(scene)
    camera = robot.camera_model
    scanner = StereoScanner.from_camera_model(camera, ScanConfig(num_disparities=96))
    scan = scanner.scan(StereoFrame(image=robot.render_stereo(), stamp=0.0))
    yaw = column_yaw(scanner.columns, camera.fx, camera.cx)
    truth = robot.depth_left_mm()[scanner.scan_row, scanner.columns] / np.cos(yaw) / 1000.0
    ranges = scan.array()
    near = truth <= limit_m
    measured = near & np.isfinite(ranges)
    assert measured.sum() >= 0.85 * near.sum() > 30
    error = np.abs(ranges[measured] - truth[measured]) / truth[measured]
    assert np.median(error) <= target


def test_stereo_laser_agrees_with_the_sim_lms200() -> None:
    robot = sim_robot.SimRobot("desk_2m_a", seed=3)
    eye = robot.renderer.eye_origins(robot.true_pose)[0]  # start pose is the origin, heading +x
    laser = StereoLaser.from_camera_model(
        robot.camera_model, ScanConfig(num_disparities=96), offset_mm=(eye[0], eye[1])
    )
    stereo = laser.update(StereoFrame(image=robot.render_stereo(), stamp=0.0)).laser.array()
    lms = robot.laser_scan().array()
    both = (stereo < 8183) & (lms < 2330)
    assert both.sum() > 20
    assert np.median(np.abs(stereo[both] - lms[both])) < 40  # mm
