"""The simulated base: steps, encoder odometry, collisions and the bumper belt."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from protocol.resources import Move
from server.sim import Box, PlacementError, Pose, RobotSpec, Scene, SimRobot, Wall

SceneFactory = Callable[..., Scene]

F, B, L, R = Move.FORWARD, Move.BACKWARD, Move.LEFT, Move.RIGHT


def bits(mask: int) -> set[int]:
    return {i for i in range(16) if mask >> i & 1}


def commanded(moves: list[Move], step_mm: float = 100.0, step_deg: float = 10.0) -> Pose:
    """Dead reckoning of the moves, as the protocol defines them."""
    x = y = theta = 0.0
    for move in moves:
        if move in (F, B):
            sign = 1.0 if move is F else -1.0
            x += sign * step_mm * math.cos(math.radians(theta))
            y += sign * step_mm * math.sin(math.radians(theta))
        else:
            theta += step_deg if move is L else -step_deg
    return Pose(x_mm=x, y_mm=y, theta_deg=theta)


SEQUENCE = [F] * 5 + [L] * 9 + [F] * 3 + [R] * 2 + [B] * 2 + [L] * 4 + [F]


def test_odometry_after_a_sequence_matches_the_commanded_motion(room: SceneFactory) -> None:
    robot = SimRobot(room(5000.0))
    for move in SEQUENCE:
        state = robot.step(move)
    want = commanded(SEQUENCE)
    assert state.collisions == 0
    assert state.x_mm == pytest.approx(want.x_mm, abs=3.0)
    assert state.y_mm == pytest.approx(want.y_mm, abs=3.0)
    assert state.theta_deg == pytest.approx(want.theta_deg, abs=0.5)
    truth = robot.true_pose
    assert (truth.x_mm, truth.y_mm, truth.theta_deg) == pytest.approx(
        (want.x_mm, want.y_mm, want.theta_deg), abs=1e-6
    )
    assert state == robot.state()


def test_odometry_counts_whole_encoder_pulses(room: SceneFactory) -> None:
    spec = RobotSpec()
    robot = SimRobot(room(5000.0), spec=spec)
    robot.step(F)
    pulses = round(100.0 / spec.wheel_radius_mm * spec.pulses_per_turn / (2 * math.pi))
    assert robot.encoders.left == robot.encoders.right == pulses == 106
    assert robot.state().x_mm == pytest.approx(pulses * spec.mm_per_pulse)
    assert robot.state().x_mm != 100.0, "odometry is quantised to pulses, not the command"
    robot.step(L)
    arc_pulses = round(math.radians(10.0) * spec.wheelbase_mm / 2 / spec.mm_per_pulse)
    assert robot.encoders.right - robot.encoders.left == 2 * arc_pulses
    for _ in range(10):
        robot.step(F)
    # Quantisation does not accumulate: the counts follow the total wheel turn.
    total = 100.0 / spec.wheel_radius_mm * 11 * spec.pulses_per_turn / (2 * math.pi)
    assert abs((robot.encoders.left + robot.encoders.right) / 2 - total) <= 1.0


def test_heading_wraps_into_the_protocols_range(room: SceneFactory) -> None:
    robot = SimRobot(room(5000.0))
    for _ in range(19):
        state = robot.step(L)
    assert state.theta_deg == pytest.approx(-170.0, abs=0.5)
    assert -180.0 < state.theta_deg <= 180.0


def test_slip_makes_odometry_drift_reproducibly(room: SceneFactory) -> None:
    scene = room(5000.0)
    spec = RobotSpec(slip_sigma=0.05)
    runs = []
    for _ in range(2):
        robot = SimRobot(scene, seed=11, spec=spec)
        for move in SEQUENCE:
            robot.step(move)
        runs.append((robot.state(), robot.true_pose))
    (state, truth), (state_again, _) = runs
    want = commanded(SEQUENCE)
    assert (truth.x_mm, truth.y_mm) == pytest.approx((want.x_mm, want.y_mm), abs=1e-6)
    assert state == state_again
    drift = math.hypot(state.x_mm - want.x_mm, state.y_mm - want.y_mm)
    heading_drift = abs(state.theta_deg - want.theta_deg)
    assert drift > 3.0 or heading_drift > 0.5


def test_head_on_collision_stops_at_contact_and_presses_the_front(
    wall_ahead: SceneFactory,
) -> None:
    robot = SimRobot(wall_ahead(1000.0))
    for _ in range(7):
        assert robot.step(F).collisions == 0
    state = robot.step(F)  # 50 mm free of the 100 asked
    assert robot.true_pose.x_mm == pytest.approx(750.0, abs=1e-6)
    assert state.x_mm == pytest.approx(750.0, abs=2.0)
    assert bits(state.collisions) == {15, 0, 1}
    again = robot.step(F)
    assert robot.true_pose.x_mm == pytest.approx(750.0, abs=1e-6)
    assert bits(again.collisions) == {15, 0, 1}
    assert robot.step(B).collisions == 0
    assert robot.true_pose.x_mm == pytest.approx(650.0, abs=1e-6)


def test_backing_into_a_wall_presses_the_rear(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(-600.0))
    for _ in range(3):
        robot.step(B)
    state = robot.step(B)
    assert robot.true_pose.x_mm == pytest.approx(-350.0, abs=1e-6)
    assert bits(state.collisions) == {7, 8, 9}


def test_turning_against_a_wall_moves_the_pressed_switches() -> None:
    wall = Wall(start_mm=(-3000.0, 600.0), end_mm=(3000.0, 600.0), height_mm=2000.0)
    robot = SimRobot(Scene(name="north_wall", walls=(wall,), start=Pose(theta_deg=90.0)))
    for _ in range(4):
        state = robot.step(F)
    assert robot.true_pose.y_mm == pytest.approx(350.0, abs=1e-6)
    assert bits(state.collisions) == {15, 0, 1}
    for _ in range(9):
        state = robot.step(R)  # now the wall is on the left
    assert bits(state.collisions) == {3, 4, 5}
    assert bits(robot.step(L).collisions) == {3, 4}  # wall at 80 degrees
    assert bits(robot.step(R).collisions) == {3, 4, 5}
    assert bits(robot.step(R).collisions) == {4, 5}  # wall at 100 degrees
    truth = robot.true_pose
    assert (truth.x_mm, truth.y_mm) == pytest.approx((0.0, 350.0), abs=1e-6)


def test_glancing_collision_presses_the_switches_facing_the_wall(
    wall_ahead: SceneFactory,
) -> None:
    robot = SimRobot(wall_ahead(1000.0))
    robot.set_pose(Pose(theta_deg=45.0))
    for _ in range(12):
        state = robot.step(F)
    assert robot.true_pose.x_mm == pytest.approx(750.0, abs=1e-6)
    assert robot.true_pose.y_mm == pytest.approx(750.0, abs=1e-6)
    assert bits(state.collisions) == {13, 14, 15}
    # Sliding along the wall is free: head north, the wall on the right.
    robot.move_to(Pose(x_mm=750.0, y_mm=750.0, theta_deg=90.0))
    state = robot.step(F)
    assert robot.true_pose.y_mm == pytest.approx(850.0, abs=1e-6)
    assert bits(state.collisions) == {11, 12, 13}


def test_a_box_corner_presses_one_switch() -> None:
    half_diagonal = 100.0 * math.sqrt(2)
    box = Box(
        centre_mm=(1000.0 + half_diagonal, 0.0),
        size_mm=(200.0, 200.0),
        yaw_deg=45.0,
        height_mm=500.0,
    )
    robot = SimRobot(Scene(name="corner", boxes=(box,)))
    for _ in range(8):
        state = robot.step(F)
    assert robot.true_pose.x_mm == pytest.approx(750.0, abs=1e-6)
    assert bits(state.collisions) == {0}


def test_step_sizes_come_from_the_spec(room: SceneFactory) -> None:
    robot = SimRobot(room(5000.0), spec=RobotSpec(step_mm=250.0, step_deg=30.0))
    robot.step(F)
    robot.step(L)
    truth = robot.true_pose
    assert (truth.x_mm, truth.theta_deg) == pytest.approx((250.0, 30.0))


def test_placing_on_an_obstacle_is_refused(room: SceneFactory) -> None:
    box = Box(centre_mm=(1000.0, 0.0), size_mm=(1000.0, 1000.0), height_mm=500.0)
    robot = SimRobot(room(3000.0, boxes=(box,)))
    with pytest.raises(PlacementError, match="overlap"):
        robot.set_pose(Pose(x_mm=1000.0))  # inside the box
    with pytest.raises(PlacementError):
        robot.move_to(Pose(x_mm=300.0))  # rim inside the box's face at x = 500
    with pytest.raises(PlacementError):
        SimRobot(room(3000.0, boxes=(box,)).model_copy(update={"start": Pose(x_mm=2900.0)}))
    robot.move_to(Pose(x_mm=250.0))  # touching is fine
    assert robot.true_pose.x_mm == 250.0


def test_set_pose_restarts_odometry_and_move_to_keeps_its_frame(room: SceneFactory) -> None:
    robot = SimRobot(room(5000.0))
    robot.step(F)
    robot.set_pose(Pose(x_mm=1000.0, y_mm=500.0, theta_deg=90.0))
    state = robot.state()
    assert (state.x_mm, state.y_mm, state.theta_deg) == (0.0, 0.0, 0.0)
    assert robot.encoders.left == robot.encoders.right == 0
    robot.move_to(Pose(x_mm=1000.0, y_mm=1500.0, theta_deg=135.0))
    state = robot.state()
    assert (state.x_mm, state.y_mm, state.theta_deg) == pytest.approx((1000.0, 0.0, 45.0))
    robot.step(F)
    state = robot.state()
    expect = 1000.0 + 100.0 * math.cos(math.radians(45.0))
    assert state.x_mm == pytest.approx(expect, abs=2.0)
    assert np.hypot(robot.true_pose.x_mm - 1000.0 + 70.71, robot.true_pose.y_mm - 1570.71) < 0.1


def test_a_standing_robot_finds_its_bumpers_once(
    wall_ahead: SceneFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    import server.sim.robot as robot_module
    from server.sim import geometry

    calls = []
    distance = geometry.point_segment_distance

    def counted(*args: object) -> object:
        calls.append(1)
        return distance(*args)  # type: ignore[arg-type]

    robot = SimRobot(wall_ahead(1000.0))
    for _ in range(8):
        robot.step(F)  # pressed against the wall
    monkeypatch.setattr(robot_module, "point_segment_distance", counted)
    assert all(bits(robot.state().collisions) == {15, 0, 1} for _ in range(5))
    assert calls == [], "the pose did not change since the last step found its bumpers"
    robot.step(B)
    calls.clear()
    assert robot.state().collisions == 0
    assert robot.state().collisions == 0
    assert calls == [], "the step found the new pose's bumpers; a state asks no more"
