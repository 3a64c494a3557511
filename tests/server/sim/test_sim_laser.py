"""The simulated LMS200: ranges, codes, mounting height, noise and orientation."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from protocol.headers import BEYOND_MAX, NO_RETURN
from protocol.resources import Move
from server.sim import Box, LaserSpec, Pose, Scene, SimRobot, Wall, load_scene
from server.sim.laser import LaserScanner

SceneFactory = Callable[..., Scene]


def test_wall_at_two_metres_ahead_reads_2000_at_sample_90(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(2000.0), seed=1)
    samples = [robot.laser_scan().samples[90] for _ in range(20)]
    sigma = 10.0
    assert all(abs(s - 2000) <= 4 * sigma + 5 for s in samples)
    assert abs(np.mean(samples) - 2000) < 3 * sigma / math.sqrt(20) + 5
    assert robot.true_ranges_mm()[90] == pytest.approx(2000.0)


def test_flat_wall_ranges_follow_the_bearing(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(2000.0, half_width_mm=50000.0))
    truth = robot.true_ranges_mm()
    bearings = np.radians(np.arange(181) - 90.0)
    front = np.abs(bearings) < math.radians(80)
    np.testing.assert_allclose(truth[front], 2000.0 / np.cos(bearings[front]), rtol=1e-9)


def test_beams_that_miss_read_8191(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(2000.0, half_width_mm=1000.0))
    scan = robot.laser_scan()
    samples = np.array(scan.samples)
    # The wall spans +-1000 mm at x = 2000: bearings within atan(1000/2000) of ahead hit.
    half = math.degrees(math.atan2(1000.0, 2000.0))
    hit = np.abs(np.arange(181) - 90) < half - 1
    miss = np.abs(np.arange(181) - 90) > half + 1
    assert np.all(samples[miss] == NO_RETURN)
    assert np.all(samples[hit] < BEYOND_MAX)
    assert scan.no_return_count == int((samples == NO_RETURN).sum()) >= 120


def test_empty_scene_misses_everywhere() -> None:
    robot = SimRobot("empty")
    assert set(robot.laser_scan().samples) == {NO_RETURN}


def test_hits_past_8183_mm_read_beyond_max(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(9000.0, half_width_mm=2000.0))
    assert robot.laser_scan().samples[90] == BEYOND_MAX


def test_obstacles_lower_than_the_mount_are_not_seen() -> None:
    low = Box(centre_mm=(1000.0, 0.0), size_mm=(200.0, 400.0), height_mm=200.0)
    tall = Box(centre_mm=(1000.0, 0.0), size_mm=(200.0, 400.0), height_mm=400.0)
    for box, seen in ((low, False), (tall, True)):
        scanner = LaserScanner(Scene(name="box", boxes=(box,)), LaserSpec(height_mm=300.0))
        ahead = scanner.true_ranges_mm(Pose())[90]
        assert (ahead == pytest.approx(900.0)) if seen else math.isinf(ahead)


def test_samples_are_whole_multiples_of_the_resolution(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(1234.0))
    samples = np.array(robot.laser_scan().samples)
    valid = samples < BEYOND_MAX
    assert valid.sum() > 100
    assert np.all(samples[valid] % 10 == 0)


def test_noise_is_seeded_and_about_sigma(wall_ahead: SceneFactory) -> None:
    scene = wall_ahead(3000.0, half_width_mm=50000.0)
    first = SimRobot(scene, seed=7).laser_scan()
    again = SimRobot(scene, seed=7).laser_scan()
    other = SimRobot(scene, seed=8).laser_scan()
    assert first == again
    assert first != other
    robot = SimRobot(scene, seed=3, laser=LaserSpec(sigma_mm=30.0, resolution_mm=1.0))
    errors = np.concatenate(
        [robot.laser_scan().ranges_mm()[60:121] - robot.true_ranges_mm()[60:121] for _ in range(30)]
    )
    assert 25.0 < errors.std() < 35.0
    assert abs(errors.mean()) < 3.0


def test_index_0_is_right_and_180_is_left() -> None:
    walls = (
        Wall(start_mm=(-3000.0, 1500.0), end_mm=(3000.0, 1500.0), height_mm=2000.0),  # left
        Wall(start_mm=(-3000.0, -800.0), end_mm=(3000.0, -800.0), height_mm=2000.0),  # right
    )
    robot = SimRobot(Scene(name="lanes", walls=walls))
    truth = robot.true_ranges_mm()
    assert truth[180] == pytest.approx(1500.0)
    assert truth[0] == pytest.approx(800.0)
    robot.move_to(Pose(theta_deg=90.0))  # now facing the left wall
    assert robot.true_ranges_mm()[90] == pytest.approx(1500.0)
    turned = robot.true_ranges_mm()
    assert math.isinf(turned[0]) and math.isinf(turned[180]), "east and west are open"


def test_laser_forward_offset_moves_the_origin(wall_ahead: SceneFactory) -> None:
    scanner = LaserScanner(wall_ahead(2000.0), LaserSpec(forward_mm=150.0))
    assert scanner.true_ranges_mm(Pose())[90] == pytest.approx(1850.0)


def test_lab_start_sees_its_walls_everywhere() -> None:
    robot = SimRobot(load_scene("lab"))
    samples = np.array(robot.laser_scan().samples)
    assert np.all(samples < BEYOND_MAX)
    assert robot.laser_scan().min_mm is not None


def test_a_standing_robot_is_cast_once_and_its_scans_redraw_only_noise(
    wall_ahead: SceneFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    import server.sim.laser as laser_module
    from server.sim import geometry

    casts = []
    cast = geometry.ray_segment_hits

    def counted(*args: object, **kwargs: object) -> object:
        casts.append(1)
        return cast(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(laser_module, "ray_segment_hits", counted)
    robot = SimRobot(wall_ahead(2000.0), seed=3)
    scans = [robot.laser_scan().samples for _ in range(10)]
    assert len(casts) == 1
    assert len(set(scans)) > 1, "each scan draws its own noise"
    truth = robot.true_ranges_mm()
    assert not truth.flags.writeable, "the shared truth is read-only"
    with pytest.raises(ValueError):
        truth[90] = 0.0
    robot.step(Move.FORWARD)
    moved = robot.true_ranges_mm()
    assert len(casts) == 2
    assert moved[90] < truth[90]
