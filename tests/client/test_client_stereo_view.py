"""The eye choices: one eye, both, the red/cyan anaglyph and the full-width side by side, on the
simulator's frames with its camera model, and the pure compositions on their own."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from client.cli import main
from client.fusion import Eye, FusionOptions, anaglyph, show_eyes, side_by_side
from client.fusion.frame import FusedFrame, fuse_frame
from client.fusion.options import Mode, Registration
from client.fusion.overlay import ObstacleGroup
from client.fusion.registered import (
    LABEL_PAD_PX,
    EyeGeometry,
    _label_box,
    bearing_view,
    obstacle_bands,
    stereo_trim,
)
from client.fusion.stereo import EYE_VIEWS
from client.output import INDEX_NAME
from protocol.camera import EyeIntrinsics, EyeSide, StereoHeadModel
from protocol.headers import LASER_SAMPLES, NO_RETURN
from protocol.image import ImageError, split_stereo
from server.config import load_settings
from server.head import published_camera_model
from server.sim.sources import open_sim

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "fixtures" / "replies" / "lab"
SimFrame = tuple[np.ndarray, np.ndarray, StereoHeadModel, np.ndarray]


@pytest.fixture(scope="module")
def sim_frame() -> SimFrame:
    """The simulated lab from its start pose: the stereo frame, a noiseless scan, the camera
    model the server publishes and the left eye's true depth (mm)."""
    rig = open_sim("lab", seed=0, fps=None)
    try:
        model = published_camera_model(load_settings(), rig.camera)
        assert model is not None
        true = rig.robot.true_ranges_mm()
        samples = np.where(np.isfinite(true), np.round(true), 8191).astype(np.int64)
        return rig.robot.render_stereo(), samples, model, rig.robot.depth_left_mm()
    finally:
        rig.close()


def colours_only(eye: Eye) -> FusionOptions:
    return FusionOptions(
        eye=eye, mode=Mode.COLORS, registration=Registration.CAMERA, max_laser_dist_mm=6000
    )


def test_each_choice_fuses_its_eyes_and_composes_them(sim_frame: SimFrame) -> None:
    stereo, samples, model, _ = sim_frame
    height, width2 = stereo.shape[:2]
    shapes = {
        Eye.LEFT: (height, width2 // 2, 3),
        Eye.RIGHT: (height, width2 // 2, 3),
        Eye.BOTH: (height, width2, 3),
        Eye.ANAGLYPH: (height, width2 // 2, 3),
        Eye.SIDE_BY_SIDE: (height, width2, 3),
    }
    assert set(shapes) == set(Eye) == set(EYE_VIEWS)
    single = {
        side: fuse_frame(stereo, samples, FusionOptions(eye=Eye(side.value)), model).image
        for side in EyeSide
    }
    for eye, shape in shapes.items():
        frame = fuse_frame(stereo, samples, FusionOptions(eye=eye), model)
        assert frame.image.shape == shape, eye
        assert len(frame.eyes) == len(EYE_VIEWS[eye].sides)
        for side, fused in zip(EYE_VIEWS[eye].sides, frame.eyes, strict=True):
            if not EYE_VIEWS[eye].stereoscopic:
                assert np.array_equal(fused.image, single[side]), (eye, side)
    both = fuse_frame(stereo, samples, FusionOptions(eye=Eye.SIDE_BY_SIDE), model)
    left, right = split_stereo(both.image)
    assert np.array_equal(left, both.eyes[0].image) and np.array_equal(right, both.eyes[1].image)


def test_the_anaglyphs_red_is_the_left_eye_and_its_cyan_the_right(sim_frame: SimFrame) -> None:
    stereo, samples, model, _ = sim_frame
    frame = fuse_frame(stereo, samples, FusionOptions(eye=Eye.ANAGLYPH), model)
    left, right = (eye.image for eye in frame.eyes)
    assert np.array_equal(frame.image[..., 2], left[..., 2])
    assert np.array_equal(frame.image[..., :2], right[..., :2])
    raw_left, raw_right = split_stereo(stereo)
    # Each channel carries its own eye's overlay, not the raw camera.
    assert (frame.image[..., 2] != raw_left[..., 2]).sum() > 1000
    assert (frame.image[..., 1] != raw_right[..., 1]).sum() > 1000


def _changed(fused: np.ndarray, raw: np.ndarray) -> np.ndarray:
    return np.any(fused != raw, axis=2)


def test_the_overlay_sits_on_the_obstacle_in_each_eye(sim_frame: SimFrame) -> None:
    """In colours mode each eye is coloured only inside its own bands (through its own pinhole
    model), the right eye's shifted left by the disparity; the left eye's coloured pixels lie
    on the obstacle (the renderer's depth), and so do the right eye's, seen from the left eye
    at the pixel the disparity of their band points to."""
    stereo, samples, model, depth_left = sim_frame
    options = colours_only(Eye.ANAGLYPH)
    frame = fuse_frame(stereo, samples, options, model)
    raws = dict(zip(EyeSide, split_stereo(stereo), strict=True))
    masks = {}
    for side, fused in zip(EYE_VIEWS[Eye.ANAGLYPH].sides, frame.eyes, strict=True):
        eye = EyeGeometry.of(model, side)
        other = EyeSide.RIGHT if side is EyeSide.LEFT else EyeSide.LEFT
        bands = stereo_trim(
            obstacle_bands(bearing_view(samples, eye), eye, options),
            raws[side],
            raws[other],
            eye,
            other_cx=model.eye(other).cx,
            baseline_mm=model.baseline_mm,
        )
        inside = bands.mask(eye.height) & bands.coloured[None, :]
        changed = _changed(fused.image, raws[side])
        assert changed.sum() > 1000, side
        assert not (changed & ~inside).any(), side
        masks[side] = (changed, bands)
    changed_left, bands_left = masks[EyeSide.LEFT]
    rows, columns = np.nonzero(changed_left)
    depth = bands_left.depth_mm[columns]
    on_obstacle = np.abs(depth_left[rows, columns] - depth) <= 0.1 * depth
    assert on_obstacle.mean() > 0.9
    changed_right, bands_right = masks[EyeSide.RIGHT]
    rows, columns = np.nonzero(changed_right)
    depth = bands_right.depth_mm[columns]
    eye = model.eye(EyeSide.RIGHT)
    in_left = np.rint(columns + model.left.cx - eye.cx + eye.fx * model.baseline_mm / depth)
    seen = (in_left >= 0) & (in_left < model.left.width)
    left_depth = depth_left[rows[seen], in_left[seen].astype(np.int64)]
    assert (np.abs(left_depth - depth[seen]) <= 0.1 * depth[seen]).mean() > 0.9
    # Bearing by bearing, the right eye shows the return further left, by its disparity.
    shifts = []
    for bearing in np.intersect1d(bands_left.bearing[bands_left.coloured], bands_right.bearing):
        at_left = np.flatnonzero((bands_left.bearing == bearing) & bands_left.coloured)
        at_right = np.flatnonzero((bands_right.bearing == bearing) & bands_right.coloured)
        if at_left.size and at_right.size:
            disparity = eye.fx * model.baseline_mm / bands_left.depth_mm[at_left].mean()
            shifts.append((at_left.mean() - at_right.mean(), disparity))
    assert len(shifts) > 20
    measured, expected = np.array(shifts).T
    error = np.abs(measured - expected)  # a bearing's columns, averaged: within half a pixel
    assert np.median(error) < 0.5 and (error < 1.5).mean() > 0.9 and expected.min() > 5


def test_compositions_are_pure_and_check_their_inputs() -> None:
    rng = np.random.default_rng(4)
    left = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    before = left.copy(), right.copy()
    red_cyan = anaglyph(left, right)
    assert red_cyan[..., 2].tolist() == left[..., 2].tolist()
    assert red_cyan[..., :2].tolist() == right[..., :2].tolist()
    pair = side_by_side(left, right)
    assert pair.shape == (6, 16, 3) and np.array_equal(pair[:, 8:], right)
    assert np.array_equal(left, before[0]) and np.array_equal(right, before[1])
    assert not np.shares_memory(red_cyan, left) and not np.shares_memory(pair, right)
    eyes = {EyeSide.LEFT: left, EyeSide.RIGHT: right}
    assert show_eyes(Eye.RIGHT, eyes) is right
    assert np.array_equal(show_eyes(Eye.BOTH, eyes), pair)
    with pytest.raises(ImageError, match="same shape"):
        anaglyph(left, right[:, :7])
    with pytest.raises(ImageError, match="same shape"):
        side_by_side(left, right[:5])
    with pytest.raises(TypeError, match="right"):
        anaglyph(left, right.astype(np.float32))
    with pytest.raises(ImageError, match="left"):
        side_by_side(left[..., 0], right)


@pytest.mark.parametrize(
    ("eye", "size"), [(Eye.ANAGLYPH, [640, 480]), (Eye.SIDE_BY_SIDE, [1280, 480])]
)
def test_replay_shows_the_new_choices(
    tmp_path: Path, eye: Eye, size: list[int], capsys: pytest.CaptureFixture[str]
) -> None:
    recorded = tmp_path / "recorded"
    recorded.mkdir()
    for name in ("camera.json", "000019_datilaserandimg.jpg.http", "000008_stereo.jpg.http"):
        shutil.copy(LAB / name, recorded)
    out = tmp_path / "out"
    assert main(["replay", str(recorded), "--out", str(out), "--eye", eye.value]) == 0
    records = [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]
    assert [record["size"] for record in records] == [size, size]
    capsys.readouterr()


def _spans(frame: FusedFrame) -> list[tuple[int, int]]:
    return [(min(o.bearings), max(o.bearings)) for o in frame.obstacles]


@pytest.mark.parametrize("eye", [Eye.BOTH, Eye.ANAGLYPH, Eye.SIDE_BY_SIDE])
@pytest.mark.parametrize("registration", list(Registration))
def test_two_eyes_list_each_obstacle_once(
    sim_frame: SimFrame, eye: Eye, registration: Registration
) -> None:
    stereo, samples, model, _ = sim_frame
    options = FusionOptions(eye=eye, registration=registration, max_line_dist_mm=4000)
    frame = fuse_frame(stereo, samples, options, model)
    per_eye = [group for fused in frame.eyes for group in fused.groups]
    assert len(frame.obstacles) < len(per_eye)  # both eyes see the lab's obstacles
    spans = sorted(_spans(frame))
    assert all(a[1] < b[0] for a, b in itertools.pairwise(spans)), spans
    for side, fused in zip(frame.sides, frame.eyes, strict=True):
        for group in fused.groups:
            bearings = {line.bearing for line in group.lines}
            holding = [
                o
                for o, (low, high) in zip(frame.obstacles, _spans(frame), strict=True)
                if all(low <= b <= high for b in bearings)
            ]
            assert len(holding) == 1 and side in holding[0].eyes, (side, group.bearings)
    for obstacle in frame.obstacles:
        low, high = min(obstacle.bearings), max(obstacle.bearings)
        assert obstacle.lines == high - low + 1  # a group's bearings have lines, side by side
        assert obstacle.label == f"{int(samples[low : high + 1].min())} mm"
    single = fuse_frame(stereo, samples, options.model_copy(update={"eye": Eye.LEFT}), model)
    assert [o.to_dict() for o in single.obstacles] == [
        {"eyes": ["left"], **group.to_dict()} for group in single.eyes[0].groups
    ]


FX = 384.384
HEAD = StereoHeadModel(
    left=EyeIntrinsics(width=640, height=480, fx=FX, fy=FX, cx=319.5, cy=239.5),
    right=EyeIntrinsics(width=640, height=480, fx=FX, fy=FX, cx=319.5, cy=239.5),
    baseline_mm=120.0,
    head_forward_mm=100.0,
    head_height_mm=1000.0,
    laser_height_mm=300.0,
)


def test_a_return_one_eye_sees_is_not_out_of_view_of_the_frame() -> None:
    """Bearing 55 at 600 mm lies right of the left eye's view but inside the right eye's."""
    samples = np.full(LASER_SAMPLES, NO_RETURN, dtype=np.int64)
    samples[55] = 600
    samples[100:104] = 1500
    grey = np.full((480, 640, 3), 90, dtype=np.uint8)
    stereo = np.hstack([grey, grey])
    options = FusionOptions(registration=Registration.CAMERA)
    left = fuse_frame(stereo, samples, options, HEAD)
    assert [arrow.hidden.bearing for arrow in left.out_of_view] == [55]
    assert [arrow.eyes for arrow in left.out_of_view] == [(EyeSide.LEFT,)]
    both = fuse_frame(stereo, samples, options.model_copy(update={"eye": Eye.BOTH}), HEAD)
    assert both.eyes[0].out_of_view is not None and both.eyes[0].out_of_view.bearing == 55
    assert both.out_of_view == ()
    assert [(o.label, o.eyes) for o in both.obstacles] == [
        ("1500 mm", (EyeSide.LEFT, EyeSide.RIGHT)),
        ("600 mm", (EyeSide.RIGHT,)),
    ]


def _matched_labels(frame: FusedFrame) -> list[tuple[ObstacleGroup, ObstacleGroup]]:
    left, right = frame.eyes
    pairs = []
    for group in right.groups:
        bearings = {line.bearing for line in group.lines}
        shared = [(len(bearings & {ln.bearing for ln in g.lines}), g) for g in left.groups]
        count, lead = max(shared, key=lambda pair: pair[0], default=(0, None))
        if lead is not None and count:
            pairs.append((lead, group))
    return pairs


@pytest.mark.parametrize("eye", [Eye.ANAGLYPH, Eye.SIDE_BY_SIDE])
def test_stereoscopic_labels_stand_on_the_same_rows_shifted_by_the_disparity(
    sim_frame: SimFrame, eye: Eye
) -> None:
    """So that the two eyes' labels fuse at the obstacle's depth: a label one row off between
    the eyes cannot be fused."""
    stereo, samples, model, _ = sim_frame
    options = FusionOptions(eye=eye, registration=Registration.CAMERA, max_line_dist_mm=4000)
    frame = fuse_frame(stereo, samples, options, model)
    pairs = _matched_labels(frame)
    assert len(pairs) >= 2
    lead_eye = EyeGeometry.of(model, EyeSide.LEFT)
    own_eye = EyeGeometry.of(model, EyeSide.RIGHT)
    lead_columns = bearing_view(samples, lead_eye).column
    own_columns = bearing_view(samples, own_eye).column
    for lead, group in pairs:
        assert group.label_origin[1] == lead.label_origin[1], (lead, group)
        anchor = lead.lines[len(lead.lines) // 2].bearing
        disparity = round(lead_columns[anchor] - own_columns[anchor])
        assert disparity > 0
        x = group.label_origin[0]
        if 3 < x < 600:  # not held inside the frame's edge
            assert lead.label_origin[0] - x == disparity
    # Drawn there: each label's box (black, white text) stands at its origin in both eyes.
    for fused in frame.eyes:
        for group in fused.groups:
            box_w, box_h, baseline = _label_box(group.label)
            x = group.label_origin[0] - LABEL_PAD_PX
            y = group.label_origin[1] + baseline + LABEL_PAD_PX - box_h
            inside = fused.image[y + 1 : y + box_h - 1, x + 1 : x + box_w - 1].astype(int)
            ink = (inside.max(axis=2) < 50) | (inside.min(axis=2) > 150)  # the box and text
            assert ink.mean() > 0.85, group


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(300, 6000), min_size=LASER_SAMPLES, max_size=LASER_SAMPLES))
def test_followed_labels_stay_inside_the_frame_on_the_lead_rows(ranges: list[int]) -> None:
    samples = np.array(ranges, dtype=np.int64)
    grey = np.full((480, 640, 3), 90, dtype=np.uint8)
    options = FusionOptions(
        eye=Eye.SIDE_BY_SIDE, registration=Registration.CAMERA, object_threshold_mm=150
    )
    frame = fuse_frame(np.hstack([grey, grey]), samples, options, HEAD)
    for group in frame.eyes[1].groups:
        (text_w, text_h), baseline = cv2.getTextSize(group.label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        x, y = group.label_origin
        assert 0 <= x and x + text_w <= 640, group
        assert 0 <= y - text_h and y + baseline <= 480, group
    for lead, group in _matched_labels(frame):
        assert group.label_origin[1] == lead.label_origin[1]


def test_a_stereoscopic_view_points_both_eyes_at_the_return_neither_sees() -> None:
    """Bearing 55 at 600 mm only the right eye sees; bearing 20 at 800 mm neither does."""
    samples = np.full(LASER_SAMPLES, NO_RETURN, dtype=np.int64)
    samples[55], samples[20] = 600, 800
    grey = np.full((480, 640, 3), 90, dtype=np.uint8)
    stereo = np.hstack([grey, grey])
    for eye in (Eye.ANAGLYPH, Eye.SIDE_BY_SIDE):
        options = FusionOptions(registration=Registration.CAMERA, eye=eye)
        frame = fuse_frame(stereo, samples, options, HEAD)
        arrows = [fused.out_of_view for fused in frame.eyes]
        assert [(a.bearing, a.tip[1]) for a in arrows if a] == [(20, arrows[0].tip[1])] * 2
        assert [(r.hidden.bearing, r.eyes) for r in frame.out_of_view] == [
            (20, (EyeSide.LEFT, EyeSide.RIGHT))
        ]
    both = fuse_frame(stereo, samples, options.model_copy(update={"eye": Eye.BOTH}), HEAD)
    assert [fused.out_of_view.bearing for fused in both.eyes if fused.out_of_view] == [55, 20]


def test_the_console_form_offers_every_choice() -> None:
    """The console's options panel is built from the same field: it offers the new choices and
    takes them (the page itself is the console's)."""
    from client.teleguide.options import TeleguideConfig, apply_changes, form_fields

    config = TeleguideConfig()
    field = next(f for f in form_fields(config) if f["name"] == "fusion.eye")
    assert field["choices"] == [eye.value for eye in Eye]
    for eye in (Eye.ANAGLYPH, Eye.SIDE_BY_SIDE):
        assert apply_changes(config, {"fusion.eye": eye.value}).fusion.eye is eye
