"""The simulated stereo head: intrinsics, block matching disparity, depth truth, silhouettes."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
import pytest

from server.sim import Box, CameraSpec, Pose, Scene, SimRobot, TextureSpec, Wall, load_scene
from server.sim.render import StereoRenderer
from server.sources.base import CameraModel

SceneFactory = Callable[..., Scene]


def hfov_deg(model: CameraModel) -> float:
    """The horizontal field of view of one eye of ``model``."""
    return math.degrees(2 * math.atan(model.width / 2 / model.fx))


def test_intrinsics_follow_the_thesis_hfov_formula() -> None:
    spec = CameraSpec()
    model = spec.model()
    tan_half = 3.33 / 4.0
    assert hfov_deg(model) == pytest.approx(math.degrees(2 * math.atan(tan_half)))
    assert model.fx == pytest.approx(320.0 / tan_half)
    assert model.fy == model.fx
    assert (model.cx, model.cy) == (319.5, 239.5)
    assert (model.width, model.height, model.baseline_mm) == (640, 480, 120.0)
    wide = hfov_deg(CameraSpec(focal_mm=3.5).model())
    assert wide == pytest.approx(87.0, abs=0.5), "the thesis: a 3.5 mm lens sees 87 degrees"


@pytest.mark.parametrize("baseline_mm", [49.0, 201.0])
def test_baseline_outside_the_heads_range_is_refused(baseline_mm: float) -> None:
    with pytest.raises(ValueError, match="baseline_mm"):
        CameraSpec(baseline_mm=baseline_mm)


def test_frame_is_left_and_right_side_by_side(wall_ahead: SceneFactory) -> None:
    robot = SimRobot(wall_ahead(2000.0), camera=CameraSpec(width=320, height=240))
    frame = robot.render_stereo()
    assert frame.shape == (240, 640, 3) and frame.dtype == np.uint8
    left, right = frame[:, :320], frame[:, 320:]
    assert np.mean(np.abs(left.astype(int) - right.astype(int))) > 5
    np.testing.assert_array_equal(frame, robot.render_stereo())


@pytest.mark.parametrize(
    ("depth_mm", "baseline_mm"), [(1000.0, 120.0), (2000.0, 120.0), (2000.0, 50.0), (3000.0, 200.0)]
)
def test_block_matching_a_fronto_parallel_wall_gives_fb_over_z(
    wall_ahead: SceneFactory, depth_mm: float, baseline_mm: float
) -> None:
    spec = CameraSpec(baseline_mm=baseline_mm)
    scene = wall_ahead(depth_mm + spec.forward_mm, half_width_mm=6000.0)
    robot = SimRobot(scene, camera=spec)
    frame = robot.render_stereo()
    model = robot.camera_model
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    left, right = grey[:, : model.width], grey[:, model.width :]
    matcher = cv2.StereoBM.create(numDisparities=128, blockSize=21)
    disparity = matcher.compute(left, right).astype(np.float32) / 16.0
    on_wall = np.abs(robot.depth_left_mm() - depth_mm) < 0.5
    region = on_wall & (disparity > 0)
    region[:, :140] = False  # the matcher's search band on the left
    assert region.sum() > 0.5 * on_wall[:, 140:].sum(), "block matching should lock on"
    expected = model.fx * baseline_mm / depth_mm
    assert abs(float(np.median(disparity[region])) - expected) < 0.5


def _naive_horizon_depth(renderer: StereoRenderer, pose: Pose) -> np.ndarray:
    """Reference: a Python loop over the left eye's columns and every face taller than the
    camera, the nearest crossing of the horizontal ray through each column."""
    model, g = renderer.model, renderer.geometry
    theta = pose.theta_rad
    forward = np.array([math.cos(theta), math.sin(theta)])
    left = np.array([-forward[1], forward[0]])
    eye = (
        np.array([pose.x_mm, pose.y_mm])
        + renderer.spec.forward_mm * forward
        + renderer.spec.baseline_mm / 2 * left
    )
    out = np.full(model.width, np.inf)
    for column in range(model.width):
        ray = forward - (column - model.cx) / model.fx * left
        for a, b, h in zip(g.seg_start, g.seg_end, g.seg_height, strict=True):
            if h <= renderer.height_mm:
                continue
            edge = b - a
            denom = ray[0] * edge[1] - ray[1] * edge[0]
            if abs(denom) < 1e-12:
                continue
            rel = a - eye
            t = (rel[0] * edge[1] - rel[1] * edge[0]) / denom
            s = (rel[0] * ray[1] - rel[1] * ray[0]) / denom
            if t > 0 and 0 <= s <= 1:
                out[column] = min(out[column], t)
    return out


@pytest.mark.parametrize(
    "pose",
    [Pose(), Pose(x_mm=1500.0, y_mm=-300.0, theta_deg=-35.0), Pose(x_mm=800.0, theta_deg=140.0)],
)
def test_truth_depth_matches_ray_cast_ranges(pose: Pose) -> None:
    robot = SimRobot(load_scene("lab"))
    robot.move_to(pose)
    depth = robot.depth_left_mm()
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    row = 239  # half a pixel above the horizon: sees what stands taller than the camera
    expected = _naive_horizon_depth(robot.renderer, pose)
    assert np.all(np.isfinite(expected)), "the lab is closed"
    np.testing.assert_allclose(depth[row], expected, rtol=1e-4)


def test_depth_of_the_floor_and_the_backdrop() -> None:
    robot = SimRobot(load_scene("empty"))
    depth = robot.depth_left_mm()
    model = robot.camera_model
    rows = np.arange(300, 480)
    expected = model.fy * robot.camera_height_mm / (rows - model.cy)
    np.testing.assert_allclose(depth[rows, 320], expected, rtol=1e-4)
    assert np.all(np.isinf(depth[:239]))


def test_ceiling_depth_above_the_walls(room: SceneFactory) -> None:
    scene = room(3000.0).model_copy(update={"ceiling": load_scene("lab").ceiling})
    robot = SimRobot(scene)
    assert scene.ceiling is not None
    depth = robot.depth_left_mm()
    model = robot.camera_model
    rise = scene.ceiling.height_mm - robot.camera_height_mm
    v = 10
    assert depth[v, 320] == pytest.approx(model.fy * rise / (model.cy - v), rel=1e-4)


def test_a_box_lower_than_the_camera_shows_its_top_and_what_is_behind() -> None:
    red = TextureSpec(colour_rgb=(230, 20, 20), contrast=10.0)
    blue = TextureSpec(colour_rgb=(20, 20, 230), contrast=10.0)
    box = Box(centre_mm=(2000.0, 0.0), size_mm=(400.0, 400.0), height_mm=600.0, texture=red)
    wall = Wall(start_mm=(4000.0, -4000.0), end_mm=(4000.0, 4000.0), height_mm=2500.0, texture=blue)
    robot = SimRobot(Scene(name="crate", walls=(wall,), boxes=(box,)))
    model, cam_h = robot.camera_model, robot.camera_height_mm
    column = 320  # the left eye's ray here runs 60 mm left of the axis, through the box
    z_near, z_far, z_wall = 1700.0, 2100.0, 3900.0  # the camera sits 100 mm ahead of the centre
    foot = model.cy + model.fy * cam_h / z_near
    side_top = model.cy + model.fy * (cam_h - 600.0) / z_near
    top_far = model.cy + model.fy * (cam_h - 600.0) / z_far
    depth = robot.depth_left_mm()[:, column]
    side_rows = np.arange(math.ceil(side_top), math.ceil(foot))
    top_rows = np.arange(math.ceil(top_far), math.ceil(side_top))
    assert len(side_rows) > 100 and len(top_rows) > 10
    np.testing.assert_allclose(depth[side_rows], z_near, rtol=1e-5)
    top_depth = model.fy * (cam_h - 600.0) / (top_rows - model.cy)
    np.testing.assert_allclose(depth[top_rows], top_depth, rtol=1e-4)
    assert np.all((depth[top_rows] >= z_near) & (depth[top_rows] <= z_far))
    above = np.arange(math.ceil(top_far) - 40, math.ceil(top_far))
    np.testing.assert_allclose(depth[above], z_wall, rtol=1e-5)
    # The colour image agrees: red exactly over the box's rows, blue wall right above.
    eye = robot.render_stereo()[:, column].astype(int)
    is_red = eye[:, 2] > eye[:, 0] + 100
    box_rows = np.arange(math.ceil(top_far), math.ceil(foot))
    assert np.all(is_red[box_rows[1:-1]])
    assert not np.any(is_red[above])
    assert eye[above][:, 0].mean() > eye[above][:, 2].mean() + 100


def test_a_pole_appears_at_its_bearing(wall_ahead: SceneFactory) -> None:
    bearing = math.radians(20.0)
    distance = 2500.0
    spec = CameraSpec(forward_mm=0.0)
    eye_y = spec.baseline_mm / 2  # the left eye's lateral offset
    x, y = distance * math.cos(bearing), distance * math.sin(bearing) + eye_y
    pole = Box(centre_mm=(x, y), size_mm=(20.0, 20.0), height_mm=2000.0)
    scene = wall_ahead(5000.0, half_width_mm=6000.0).model_copy(update={"boxes": (pole,)})
    robot = SimRobot(scene, camera=spec)
    model = robot.camera_model
    row = robot.depth_left_mm()[200]
    near = np.flatnonzero(row < 4000.0)
    expected_column = model.cx - model.fx * math.tan(bearing)  # left of centre
    assert len(near) >= 2
    assert abs(near.mean() - expected_column) < 1.0


def test_moving_changes_the_view_and_disparity_grows_when_closer(
    wall_ahead: SceneFactory,
) -> None:
    robot = SimRobot(wall_ahead(2000.0))
    before = robot.render_stereo()
    far = float(np.median(robot.depth_left_mm()))
    robot.move_to(Pose(x_mm=500.0))
    after = robot.render_stereo()
    near = float(np.median(robot.depth_left_mm()))
    assert np.mean(np.abs(before.astype(int) - after.astype(int))) > 10
    assert near == pytest.approx(far - 500.0)


def test_scene_rig_sets_the_heads_height() -> None:
    robot = SimRobot(load_scene("desk_1m"))
    assert robot.camera_height_mm == 150.0
    assert robot.laser_height_mm == 150.0
    assert SimRobot(load_scene("lab")).camera_height_mm == 1000.0
