"""The registered fusion: bearings through the pinhole model, floor contacts, bands, labels, the
out-of-view arrow, checked against an independent projection and the simulator's renderer."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from client.fusion import FusionOptions
from client.fusion.frame import effective_registration, fuse_frame
from client.fusion.options import Mode, Registration
from client.fusion.registered import (
    EyeGeometry,
    bearing_view,
    fuse_registered_eye,
    obstacle_bands,
)
from client.pipeline import process_reply
from protocol.camera import EyeIntrinsics, EyeSide, StereoHeadModel
from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData, Odometry
from protocol.reply import build_morduc_reply, parse_reply
from protocol.resources import Extension, Resource, Service
from server.sim.robot import SimRobot
from server.sim.scene import Pose

FX = 384.384
MODEL = StereoHeadModel(
    left=EyeIntrinsics(width=640, height=480, fx=FX, fy=FX, cx=319.5, cy=239.5),
    right=EyeIntrinsics(width=640, height=480, fx=FX, fy=FX, cx=319.5, cy=239.5),
    baseline_mm=120.0,
    head_forward_mm=100.0,
    head_height_mm=1000.0,
    laser_height_mm=300.0,
)
LEFT = EyeGeometry.of(MODEL, EyeSide.LEFT)
OPTIONS = FusionOptions(registration=Registration.CAMERA)


def scan_with(ranges: dict[int, int], default: int = NO_RETURN) -> np.ndarray:
    samples = np.full(LASER_SAMPLES, default, dtype=np.int64)
    for bearing, mm in ranges.items():
        samples[bearing] = mm
    return samples


def grey_eye(level: int = 90) -> np.ndarray:
    return np.full((480, 640, 3), level, dtype=np.uint8)


@pytest.mark.parametrize("side", list(EyeSide))
def test_bearing_to_column_matches_an_independent_projection(side: EyeSide) -> None:
    eye = EyeGeometry.of(MODEL, side)
    bearings = np.arange(55, 126)
    ranges = np.linspace(700, 6000, bearings.size).astype(np.int64)
    view = bearing_view(scan_with(dict(zip(bearings.tolist(), ranges.tolist(), strict=True))), eye)
    angle = np.radians(bearings - 90.0)
    # The points in the camera frame of OpenCV (x right, y down, z ahead) by a rigid motion.
    robot_points = np.stack(
        [ranges * np.cos(angle), ranges * np.sin(angle), np.full(bearings.size, 300.0)], axis=1
    )
    to_camera = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    origin = np.array([MODEL.head_forward_mm, MODEL.eye_left_mm(side), MODEL.head_height_mm])
    rvec, _ = cv2.Rodrigues(to_camera)
    tvec = -to_camera @ origin
    intrinsics = MODEL.eye(side)
    matrix = np.array(
        [[intrinsics.fx, 0, intrinsics.cx], [0, intrinsics.fy, intrinsics.cy], [0, 0, 1.0]]
    )
    pixels, _ = cv2.projectPoints(robot_points, rvec, tvec, matrix, None)
    assert view.column[bearings] == pytest.approx(pixels[:, 0, 0], abs=1e-6)
    inside = (pixels[:, 0, 0] >= -0.5) & (pixels[:, 0, 0] < 639.5)
    assert np.array_equal(view.in_view[bearings], inside)


def test_the_field_of_view_gives_the_kept_bearings() -> None:
    view = bearing_view(scan_with({}, default=3000), LEFT)
    kept = np.flatnonzero(view.in_view)
    half_fov = math.degrees(math.atan(320 / FX))
    assert kept.min() == pytest.approx(90 - half_fov, abs=3)
    assert kept.max() == pytest.approx(90 + half_fov, abs=3)
    assert np.array_equal(kept, np.arange(kept.min(), kept.max() + 1))  # no gap


def test_contact_rows_and_bands_agree_with_the_renderer() -> None:
    robot = SimRobot.from_scene("lab")
    pose = Pose(x_mm=0.0, y_mm=0.0, theta_deg=0.0)
    robot.set_pose(pose)
    renderer = robot.renderer
    true = robot.true_ranges_mm()
    samples = np.where(np.isfinite(true), np.round(true), NO_RETURN).astype(np.int64)
    model = MODEL.model_copy(update={"head_height_mm": robot.camera_height_mm})
    eye = EyeGeometry.of(model, EyeSide.LEFT)
    options = FusionOptions(max_laser_dist_mm=8000, floor_margin_mm=0, band_height_mm=250)
    bands = obstacle_bands(bearing_view(samples, eye), eye, options)
    depth = renderer.depth_left(pose)
    checked = 0
    for column in range(3, 637, 2):
        bearing = int(bands.bearing[column])
        if not bands.coloured[column] or bands.bottom[column] >= 470:
            continue
        if np.ptp(samples[bearing - 2 : bearing + 3]) > 100:  # near a silhouette
            continue
        contact = int(bands.bottom[column])
        column_depth = depth[:, column]
        face = column_depth[contact - 4]
        on_face = np.flatnonzero(np.abs(column_depth - face) < 0.01 * face)
        # The renderer's own contact, the lowest row still on the obstacle's face, within
        # 2 % of the depth (the laser's point and the eye's may lie apart on a slanted face).
        allowed = 1 + 0.02 * (contact - eye.cy)
        assert abs(int(on_face.max()) - contact) <= allowed, (column, on_face.max(), contact)
        checked += 1
    assert checked > 20


def test_colours_only_inside_the_bands_nearer_stronger() -> None:
    samples = scan_with(dict.fromkeys(range(95, 101), 900) | dict.fromkeys(range(80, 86), 3500))
    options = OPTIONS.model_copy(update={"mode": Mode.COLORS, "canny_blur_px": 0})
    rng = np.random.default_rng(0)
    image = rng.integers(60, 200, size=(480, 640, 3), dtype=np.uint8)
    fused = fuse_registered_eye(image, samples, options, LEFT)
    bands = obstacle_bands(bearing_view(samples, LEFT), LEFT, options)
    changed = np.any(fused.image != image, axis=2)
    inside = bands.mask(480) & bands.coloured
    assert changed.any()
    assert not (changed & ~inside).any()
    change = np.abs(fused.image.astype(int) - image.astype(int)).sum(axis=2)
    near = bands.distance_mm == 900
    far = bands.distance_mm == 3500
    assert change[:, near][inside[:, near]].mean() > change[:, far][inside[:, far]].mean()


def test_one_label_per_group_and_lines_end_at_the_floor_contact() -> None:
    samples = scan_with(dict.fromkeys(range(96, 104), 1000) | dict.fromkeys(range(78, 85), 2000))
    fused = fuse_registered_eye(grey_eye(), samples, OPTIONS, LEFT)
    assert [group.label for group in fused.groups] == ["1000 mm", "2000 mm"]
    origins = {group.label_origin for group in fused.groups}
    assert len(origins) == 2
    for group in fused.groups:
        for line in group.lines:
            _, row, depth = LEFT.project(
                line.laser_mm * math.cos(math.radians(line.bearing - 90)),
                line.laser_mm * math.sin(math.radians(line.bearing - 90)),
                0.0,
            )
            assert line.row == round(float(row))
            assert line.row == round(LEFT.cy + LEFT.fy * LEFT.height_mm / float(depth))


@pytest.mark.parametrize("distance", [1501, 2180, 3999])
def test_an_obstacle_beyond_the_colour_scale_is_labelled_with_its_laser_distance(
    distance: int,
) -> None:
    """``max_laser_dist_mm`` caps the colour scale (no band beyond it), never the label."""
    samples = scan_with(dict.fromkeys(range(84, 97), distance) | dict.fromkeys(range(60, 70), 900))
    options = OPTIONS.model_copy(update={"max_laser_dist_mm": 1500, "max_line_dist_mm": 4000})
    fused = fuse_registered_eye(grey_eye(), samples, options, LEFT)
    assert [group.label for group in fused.groups] == [f"{distance} mm", "900 mm"]
    assert [group.distance_mm for group in fused.groups] == [distance, 900]


@pytest.mark.parametrize("registration", list(Registration))
def test_the_frame_record_labels_the_laser_distance_beyond_the_scale(
    registration: Registration,
) -> None:
    """The record ``run``, ``replay`` and the console share, for a drawn box 2180 mm away."""
    image = grey_eye(40)
    image[200:330, 260:380] = 200
    stereo = np.hstack([image, image])
    samples = scan_with(dict.fromkeys(range(80, 101), 2180), default=8000)
    body = cv2.imencode(".jpg", stereo, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    resource = Resource(Service.DATILASERANDIMG, None, Extension.JPG)
    odometry = Odometry(1, 0.0, 0.0, 0.0, 0, 2180)
    reply = build_morduc_reply(resource, body, odometry, LaserData(tuple(samples.tolist())))
    options = FusionOptions(
        registration=registration, max_laser_dist_mm=1500, max_line_dist_mm=4000, canny_blur_px=0
    )
    record = process_reply(parse_reply(reply), resource, options, camera=MODEL).record
    assert record["obstacles"], record
    assert {obstacle["label"] for obstacle in record["obstacles"]} == {"2180 mm"}
    assert {obstacle["laser_min_mm"] for obstacle in record["obstacles"]} == {2180}


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(150, 9000), min_size=LASER_SAMPLES, max_size=LASER_SAMPLES),
    st.sampled_from(list(EyeSide)),
)
def test_labels_are_always_inside_the_frame(ranges: list[int], side: EyeSide) -> None:
    eye = EyeGeometry.of(MODEL, side)
    samples = np.array(ranges, dtype=np.int64)
    options = OPTIONS.model_copy(update={"object_threshold_mm": 100})
    fused = fuse_registered_eye(grey_eye(), samples, options, eye)
    for group in fused.groups:
        (text_w, text_h), baseline = cv2.getTextSize(group.label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        x, y = group.label_origin
        assert 0 <= x and x + text_w <= 640, group
        assert 0 <= y - text_h and y + baseline <= 480, group


def test_the_nearest_return_out_of_view_is_an_arrow_at_the_edge() -> None:
    samples = scan_with({10: 330, 20: 800, 90: 2500, 170: 1200})
    fused = fuse_registered_eye(grey_eye(), samples, OPTIONS, LEFT)
    hidden = fused.out_of_view
    assert hidden is not None
    assert (hidden.bearing, hidden.laser_mm, hidden.left) == (10, 330, False)
    assert hidden.label == "330 mm"
    x, y = hidden.tip
    assert x >= 630
    red_near_tip = fused.image[y - 2 : y + 3, 600:640, 2]
    assert red_near_tip.max() > 200  # the arrow is near red
    left = fuse_registered_eye(grey_eye(), scan_with({170: 1200, 90: 2500}), OPTIONS, LEFT)
    assert left.out_of_view is not None and left.out_of_view.left
    assert left.out_of_view.tip[0] <= 10
    none = fuse_registered_eye(grey_eye(), scan_with({90: 2500}), OPTIONS, LEFT)
    assert none.out_of_view is None


def test_without_a_model_the_thesis_method_is_used() -> None:
    assert effective_registration(OPTIONS, None) is Registration.THESIS
    assert effective_registration(OPTIONS, MODEL) is Registration.CAMERA
    thesis = OPTIONS.model_copy(update={"registration": Registration.THESIS})
    assert effective_registration(thesis, MODEL) is Registration.THESIS
    stereo = np.hstack([grey_eye(), grey_eye(120)])
    samples = scan_with({90: 2500})
    with_model = fuse_frame(stereo, samples, OPTIONS, MODEL)
    without = fuse_frame(stereo, samples, OPTIONS, None)
    assert with_model.eyes[0].out_of_view is None and not np.array_equal(
        with_model.image, without.image
    )


def test_an_image_of_another_size_than_the_model_is_refused() -> None:
    with pytest.raises(ValueError, match="320x240 but the camera model's eye is 640x480"):
        fuse_registered_eye(np.zeros((240, 320, 3), np.uint8), scan_with({}), OPTIONS, LEFT)


def test_band_pixels_are_the_band_mask_column_by_column() -> None:
    samples = scan_with({b: 900 + 40 * abs(b - 90) for b in range(40, 141)})
    bands = obstacle_bands(bearing_view(samples, LEFT), LEFT, OPTIONS)
    rows, columns = bands.pixels()
    expected_columns, expected_rows = np.nonzero(bands.mask(LEFT.height).T)
    assert rows.size > 0
    assert np.array_equal(rows, expected_rows) and np.array_equal(columns, expected_columns)
