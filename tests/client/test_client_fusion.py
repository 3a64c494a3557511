"""The fusion on synthetic frames with known edges and laser data, and against the reference."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from client.fusion import (
    Eye,
    FusionOptions,
    Mode,
    anaglyph,
    detect_edges,
    distance_to_red,
    fuse_eye,
    fuse_stereo,
    laser_colour_map,
    red_to_distance,
    red_to_green,
    render_colour_map,
    split_stereo,
)
from client.fusion.colormap import kept_bearings
from client.fusion.edges import edges_in_rows
from client.fusion.overlay import (
    ObstacleLine,
    distance_label,
    line_pixels,
    lowest_rows,
    obstacle_bases,
    robot_centre,
    rows_between,
)
from tests.conftest import load_module

reference = load_module(Path(__file__).with_name("fusion_reference.py"))

HEIGHT, WIDTH = 120, 160
FAR = 6000


def quantisation_mm(options: FusionOptions) -> float:
    """The largest error of a distance recovered from the colour: half a colour step."""
    return options.distance_step_mm / 2.0


def scene(seed: int, height: int = HEIGHT, width: int = WIDTH) -> np.ndarray:
    """A dark floor with a few blurred boxes of random colours."""
    rng = np.random.default_rng(seed)
    image = np.full((height, width, 3), 40, dtype=np.uint8)
    for _ in range(6):
        x, y = int(rng.integers(0, width - 10)), int(rng.integers(5, height - 10))
        w, h = int(rng.integers(5, width // 3)), int(rng.integers(5, height // 3))
        colour = tuple(int(c) for c in rng.integers(60, 255, 3))
        cv2.rectangle(image, (x, y), (x + w, y + h), colour, -1)
    return cv2.GaussianBlur(image, (3, 3), 0)


def scan(seed: int) -> list[int]:
    """181 laser samples with blocks of similar distances and a few no-return codes."""
    rng = np.random.default_rng(seed + 1000)
    samples = []
    while len(samples) < 181:
        value = int(rng.integers(100, 5000))
        samples += [value + int(rng.integers(-40, 40)) for _ in range(int(rng.integers(3, 15)))]
    samples = samples[:181]
    for index in rng.integers(0, 181, 8):
        samples[int(index)] = int(rng.choice([8183, 8186, 8187, 8189, 8190, 8191]))
    return samples


def box_frame(top: int, bottom: int, left: int, right: int, grey: int = 100) -> np.ndarray:
    """A black eye with one grey box: known edges on its border."""
    image = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    image[top : bottom + 1, left : right + 1] = grey
    return image


def outline(top: int, bottom: int, left: int, right: int) -> np.ndarray:
    """The edge image of a box: its one-pixel border."""
    edges = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    edges[top, left : right + 1] = 255
    edges[bottom, left : right + 1] = 255
    edges[top : bottom + 1, left] = 255
    edges[top : bottom + 1, right] = 255
    return edges


def column_of_bearing(bearing: int, options: FusionOptions, width: int = WIDTH) -> range:
    """The image columns of a bearing's strip."""
    k = options.leftmost_bearing - bearing
    strips = options.kept_bearings
    columns = [x for x in range(width) if x * strips // width == k]
    return range(columns[0], columns[-1] + 1)


# The colour formula (figure 4.7) and its inverse.


def test_red_is_full_near_and_none_far() -> None:
    red = distance_to_red([0, 200, 2100, 4000, 8000], 200, 4000)
    assert red.tolist() == [255, 255, 128, 0, 0]
    assert red_to_green(red, 1.0).tolist() == [0, 0, 127, 255, 255]


def test_green_follows_the_disparity() -> None:
    assert red_to_green([255, 100, 0], 2.0).tolist() == [128, 205, 255]
    assert red_to_green([255, 100, 0], 0.5).tolist() == [0, 55, 255]


@given(
    low=st.integers(0, 2000),
    span=st.integers(1, 10000),
    distance=st.integers(0, 13000),
)
def test_inverse_formula_recovers_the_distance_within_quantisation(
    low: int, span: int, distance: int
) -> None:
    high = low + span
    red = distance_to_red(distance, low, high)
    recovered = float(red_to_distance(red, low, high))
    clipped = min(max(distance, low), high)
    assert abs(recovered - clipped) <= span / 510 + 1e-9


def test_the_label_is_the_laser_distance_and_the_colour_within_quantisation() -> None:
    options = FusionOptions(max_line_dist_mm=4000)
    for distance in range(options.min_laser_dist_mm, options.max_laser_dist_mm + 1, 7):
        red = distance_to_red(distance, options.min_laser_dist_mm, options.max_laser_dist_mm)
        recovered = float(
            red_to_distance(red, options.min_laser_dist_mm, options.max_laser_dist_mm)
        )
        assert abs(recovered - distance) <= quantisation_mm(options) + 1e-9
        assert distance_label(distance) == f"{distance} mm"


@pytest.mark.parametrize("distance", [1499, 1500, 1501, 2180, 3999])
def test_an_obstacle_beyond_the_colour_scale_is_labelled_with_its_laser_distance(
    distance: int,
) -> None:
    """``max_laser_dist_mm`` caps the colour (pure green beyond it), never the label."""
    image, edges, samples, capped = box_case(
        distance=distance, max_line_dist_mm=4000, max_laser_dist_mm=1500
    )
    fused = fuse_eye(image, samples, capped, edges=edges)
    assert [group.label for group in fused.groups] == [f"{distance} mm"]
    assert fused.groups[0].distance_mm == distance
    assert fused.groups[0].to_dict()["laser_min_mm"] == distance
    if distance >= 1500:
        assert {line.red for line in fused.groups[0].lines} == {0}  # the scale's far end


def test_far_objects_beyond_the_scale_stay_apart_by_their_laser_distances() -> None:
    image, edges, samples, capped = box_case(
        object_threshold_mm=300, max_line_dist_mm=5000, max_laser_dist_mm=1500
    )
    for bearing in range(0, 91):
        samples[bearing] = 3000
    for bearing in range(91, 181):
        samples[bearing] = 2000
    fused = fuse_eye(image, samples, capped, edges=edges)
    assert [group.label for group in fused.groups] == ["2000 mm", "3000 mm"]


# The colour map: bearings, strips, no-return codes.


def test_image_left_edge_is_the_highest_kept_bearing() -> None:
    options = FusionOptions(laser_left_deg=20, laser_right_deg=10)
    samples = [FAR] * 181
    samples[110] = 300  # far left of the view
    samples[80] = 4000  # far right of the view
    colour_map = laser_colour_map(samples, WIDTH, options)
    assert list(kept_bearings(options)) == list(range(110, 79, -1))
    assert colour_map.bearing[0] == 110
    assert colour_map.bearing[-1] == 80
    assert colour_map.red[0] == distance_to_red(300, 200, 4000)
    assert colour_map.red[-1] == 0 and colour_map.green[-1] == 255
    # 31 strips over 160 columns: each strip 5 or 6 columns wide, in order.
    widths = np.bincount(colour_map.strip)
    assert widths.size == 31 and set(widths.tolist()) <= {5, 6}
    assert np.all(np.diff(colour_map.strip) >= 0)


def test_no_return_codes_are_not_coloured() -> None:
    options = FusionOptions()
    samples = [1000] * 181
    for code in (8183, 8186, 8187, 8189, 8190, 8191):
        samples[90] = code
        colour_map = laser_colour_map(samples, WIDTH, options)
        columns = column_of_bearing(90, options)
        assert not colour_map.valid[columns].any()
        assert colour_map.red[columns].max() == 0 and colour_map.green[columns].max() == 0
        assert colour_map.valid[: columns.start].all()


def test_render_colour_map_paints_the_strips() -> None:
    options = FusionOptions()
    colour_map = laser_colour_map(scan(3), WIDTH, options)
    picture = render_colour_map(colour_map, 10)
    assert picture.shape == (10, WIDTH, 3)
    assert np.array_equal(picture[7, :, 2], colour_map.red)
    assert np.array_equal(picture[0, :, 1], colour_map.green)
    assert not picture[:, :, 0].any()


# The fusion on a known box.

BOX = {"top": 40, "bottom": 90, "left": 50, "right": 110}


def box_case(
    distance: int = 1000, **overrides: object
) -> tuple[np.ndarray, np.ndarray, list[int], FusionOptions]:
    image = box_frame(**BOX)
    edges = outline(**BOX)
    options = FusionOptions(**{"surface_height_px": 20, "edge_dilation": 0, **overrides})
    samples = [distance] * 181
    return image, edges, samples, options


def test_edge_pixels_get_the_map_colour_added() -> None:
    image, edges, samples, options = box_case(mode=Mode.COLORS)
    fused = fuse_eye(image, samples, options, edges=edges)
    red = int(distance_to_red(1000, 200, 4000))
    green = int(red_to_green(red, 1.0))
    # The box's top edge, far above its surface: grey 100 plus red and green, blue kept.
    assert fused.image[40, 80].tolist() == [100, min(255, 100 + green), min(255, 100 + red)]
    # Inside the box away from edge and surface: unchanged.
    assert fused.image[60, 80].tolist() == [100, 100, 100]
    # Black floor under the box: no edge, unchanged.
    assert fused.image[100, 80].tolist() == [0, 0, 0]


def test_surface_is_filled_from_the_base_up_to_the_set_height() -> None:
    image, edges, samples, options = box_case(mode=Mode.COLORS, surface_height_px=20)
    fused = fuse_eye(image, samples, options, edges=edges)
    red = int(distance_to_red(1000, 200, 4000))
    green = int(red_to_green(red, 1.0))
    coloured = [100, 100 + green, min(255, 100 + red)]
    for row in (90, 80, 71):
        assert fused.image[row, 80].tolist() == coloured, row
    assert fused.image[70, 80].tolist() == [100, 100, 100]


def test_alpha_scales_the_added_colour() -> None:
    image, edges, samples, options = box_case(distance=200, mode=Mode.COLORS, alpha=0.5)
    fused = fuse_eye(image, samples, options, edges=edges)
    assert fused.image[90, 80].tolist() == [100, 100, 100 + 128]


def test_additions_saturate_instead_of_wrapping() -> None:
    image, edges, samples, options = box_case(distance=200, mode=Mode.COLORS)
    image[:] = 250
    fused = fuse_eye(image, samples, options, edges=edges)
    assert fused.image[90, 80].tolist() == [250, 250, 255]


def test_map_top_leaves_the_rows_above_it_alone() -> None:
    image, edges, samples, options = box_case(mode=Mode.COLORS, map_top_px=50)
    fused = fuse_eye(image, samples, options, edges=edges)
    assert fused.image[40, 80].tolist() == [100, 100, 100]
    assert fused.image[90, 80].tolist() != [100, 100, 100]


def test_no_return_strips_stay_uncoloured() -> None:
    image, edges, samples, options = box_case(mode=Mode.COLORS)
    samples[90] = 8191
    fused = fuse_eye(image, samples, options, edges=edges)
    for column in column_of_bearing(90, options):
        assert fused.image[90, column].tolist() == [100, 100, 100]
    assert fused.image[90, 55].tolist() != [100, 100, 100]


def test_scan_from_the_bottom_finds_each_columns_base() -> None:
    edges = outline(**BOX)
    base_row, found = obstacle_bases(edges)
    assert found[50:111].all() and not found[:50].any() and not found[111:].any()
    assert (base_row[50:111] == 90).all()
    assert (base_row[:50] == -1).all()
    base_row, found = obstacle_bases(edges, map_top_px=95)
    assert not found.any()


def test_lines_run_from_the_robot_centre_to_each_strip_base() -> None:
    image, edges, samples, options = box_case(mode=Mode.LINES)
    fused = fuse_eye(image, samples, options, edges=edges)
    (group,) = fused.groups
    red = int(distance_to_red(1000, 200, 4000))
    green = int(red_to_green(red, 1.0))
    assert all(line.row == 90 for line in group.lines)
    assert all(50 <= line.column <= 110 for line in group.lines)
    # Each line pixel is opaque in the surface's colour, the robot's centre included.
    x0, y0 = robot_centre(HEIGHT, WIDTH)
    assert (x0, y0) == (80, 119)
    assert fused.image[y0, x0].tolist() == [0, green, red]
    rows, cols, _ = line_pixels(list(group.lines), HEIGHT, WIDTH)
    drawn = {(int(r), int(c)) for r, c in zip(rows, cols, strict=True)}
    ends = {(line.row, line.column) for line in group.lines}
    assert drawn >= {(119, 80), *ends}
    for row, column in drawn:
        assert fused.image[row, column].tolist() == [0, green, red]
    # Lines mode adds no colour to the box's top edge.
    assert fused.image[40, 80].tolist() == [100, 100, 100]


def test_far_obstacles_get_no_lines() -> None:
    image, edges, samples, options = box_case(distance=3000, max_line_dist_mm=2500)
    fused = fuse_eye(image, samples, options, edges=edges)
    assert fused.groups == ()
    assert fused.image[119, 80].tolist() == [0, 0, 0]


def two_boxes() -> tuple[np.ndarray, np.ndarray]:
    image = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    edges = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    for top, bottom, left, right in ((30, 80, 10, 60), (50, 100, 100, 150)):
        image[top : bottom + 1, left : right + 1] = 90
        edges |= outline(top, bottom, left, right)
    return image, edges


def test_groups_split_objects_by_the_distance_threshold_and_label_them() -> None:
    image, edges = two_boxes()
    options = FusionOptions(edge_dilation=0, object_threshold_mm=300)
    samples = [FAR] * 181
    # Left box (columns 10..60) is near, the right one (100..150) farther.
    for bearing in range(options.leftmost_bearing - 60, options.leftmost_bearing + 1):
        samples[bearing] = 800
    for bearing in range(options.leftmost_bearing - 60, 59, -1):
        samples[bearing] = 1700
    for column in range(100, 151):
        samples[int(laser_colour_map(samples, WIDTH, options).bearing[column])] = 1710
    fused = fuse_eye(image, samples, options, edges=edges)
    labels = [group.label for group in fused.groups]
    assert len(fused.groups) == 2, labels
    near, far = fused.groups
    assert (near.distance_mm, far.distance_mm) == (800, 1710)  # the right box's own returns
    assert (near.label, far.label) == ("800 mm", "1710 mm")
    assert all(line.row == 80 for line in near.lines)
    assert all(line.row == 100 for line in far.lines)
    assert near.bearings[0] > near.bearings[1] > far.bearings[0] > far.bearings[1]
    # The label is drawn: the pixels around its origin changed.
    x, y = far.label_origin
    assert not np.array_equal(fused.image[y - 8 : y, x : x + 30], image[y - 8 : y, x : x + 30])


def test_a_gap_in_distance_within_one_box_makes_two_objects() -> None:
    image, edges, samples, options = box_case(object_threshold_mm=300)
    for bearing in range(0, 91):
        samples[bearing] = 1500
    fused = fuse_eye(image, samples, options, edges=edges)
    assert [group.label for group in fused.groups] == ["1000 mm", "1500 mm"]


# The whole algorithm against the per-pixel reference.


def reference_case(
    seed: int, options: FusionOptions
) -> tuple[np.ndarray, list[int], np.ndarray, list[object]]:
    image = scene(seed)
    samples = scan(seed)
    expected, groups = reference.reference_fuse(image, samples, options)
    return image, samples, expected, groups


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(Mode))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_the_per_pixel_reference_in_each_mode(mode: Mode, seed: int) -> None:
    options = FusionOptions(mode=mode, max_line_dist_mm=4000, surface_height_px=15)
    image, samples, expected, groups = reference_case(seed, options)
    fused = fuse_eye(image, samples, options)
    assert np.array_equal(fused.image, expected), np.argwhere(fused.image != expected)[:5]
    assert [g.label for g in fused.groups] == [g.label for g in groups]
    assert [g.label_origin for g in fused.groups] == [g.origin for g in groups]
    assert [[line.column for line in g.lines] for g in fused.groups] == [
        [line.column for line in g.lines] for g in groups
    ]


@pytest.mark.slow
@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    left=st.integers(0, 60),
    right=st.integers(0, 60),
    alpha=st.floats(0, 1),
    disparity=st.floats(0.3, 4),
    top=st.integers(0, 60),
    height=st.integers(0, 60),
    threshold=st.integers(1, 1500),
    dilation=st.integers(0, 2),
    blur=st.sampled_from([0, 1, 3, 5, 9]),
    mode=st.sampled_from(list(Mode)),
)
def test_matches_the_reference_for_any_options(
    *,
    seed: int,
    left: int,
    right: int,
    alpha: float,
    disparity: float,
    top: int,
    height: int,
    threshold: int,
    dilation: int,
    blur: int,
    mode: Mode,
) -> None:
    options = FusionOptions(
        laser_left_deg=left,
        laser_right_deg=right,
        alpha=alpha,
        laser_disparity=disparity,
        map_top_px=top,
        surface_height_px=height,
        object_threshold_mm=threshold,
        edge_dilation=dilation,
        canny_blur_px=blur,
        max_line_dist_mm=3000,
        mode=mode,
    )
    image, samples, expected, groups = reference_case(seed, options)
    fused = fuse_eye(image, samples, options)
    assert np.array_equal(fused.image, expected)
    assert [g.label for g in fused.groups] == [g.label for g in groups]


def test_edges_are_cannys_dilated() -> None:
    image = scene(7)
    options = FusionOptions(edge_dilation=2, canny_aperture=5, canny_low_threshold=30)
    edges = detect_edges(image, 30, 150, 5, 2, blur=5)
    assert np.array_equal(edges, reference.reference_edges(image, options))
    thin = detect_edges(image, 30, 150, 5, 0, blur=5)
    assert edges.sum() > thin.sum() and set(np.unique(edges).tolist()) <= {0, 255}
    assert np.array_equal(
        detect_edges(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), 30, 150, 5, 2, blur=5), edges
    )
    # Smoothing first (thesis 2.2.2) keeps fewer texture edges than OpenCV's bare Canny.
    noisy = np.random.default_rng(3).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    assert detect_edges(noisy, blur=9).sum() < detect_edges(noisy, blur=0).sum()
    with pytest.raises(ValueError, match="blur"):
        detect_edges(image, blur=4)


# Eyes, purity and bad input.


def test_split_stereo_at_w() -> None:
    pair = np.zeros((4, 10, 3), dtype=np.uint8)
    pair[:, 5:] = 7
    left, right = split_stereo(pair)
    assert left.shape == right.shape == (4, 5, 3)
    assert not left.any() and (right == 7).all()


@pytest.mark.parametrize("eye", list(Eye))
def test_eye_selects_the_augmented_camera(eye: Eye) -> None:
    left_image, right_image = scene(11), scene(12)
    pair = np.hstack([left_image, right_image])
    samples = scan(11)
    options = FusionOptions(eye=eye)
    frame = fuse_stereo(pair, samples, options)
    expected_left = fuse_eye(left_image, samples, options).image
    expected_right = fuse_eye(right_image, samples, options).image
    expected = {
        Eye.LEFT: expected_left,
        Eye.RIGHT: expected_right,
        Eye.BOTH: np.hstack([expected_left, expected_right]),
        Eye.ANAGLYPH: anaglyph(expected_left, expected_right),
        Eye.SIDE_BY_SIDE: np.hstack([expected_left, expected_right]),
    }
    assert np.array_equal(frame.image, expected[eye])
    assert len(frame.eyes) == (1 if eye in (Eye.LEFT, Eye.RIGHT) else 2)


def test_inputs_are_never_modified() -> None:
    pair = np.hstack([scene(5), scene(6)])
    before = pair.copy()
    samples = np.array(scan(5))
    samples_before = samples.copy()
    for mode in Mode:
        for eye in Eye:
            fuse_stereo(pair, samples, FusionOptions(mode=mode, eye=eye))
    assert np.array_equal(pair, before)
    assert np.array_equal(samples, samples_before)


def test_bad_input_names_the_argument() -> None:
    options = FusionOptions()
    with pytest.raises(ValueError, match="eye"):
        fuse_eye(np.zeros((10, 10), np.uint8), [0] * 181, options)
    with pytest.raises(TypeError, match="eye"):
        fuse_eye(np.zeros((10, 10, 3), np.float32), [0] * 181, options)
    with pytest.raises(ValueError, match="laser_scan"):
        fuse_eye(scene(1), [0] * 180, options)
    with pytest.raises(ValueError, match="edges"):
        fuse_eye(scene(1), [0] * 181, options, edges=np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="stereo_pair"):
        split_stereo(np.zeros((4, 9, 3), np.uint8))
    with pytest.raises(ValueError, match="strips"):
        fuse_eye(np.zeros((10, 20, 3), np.uint8), [0] * 181, options)


def test_options_keep_the_thesis_constraints() -> None:
    with pytest.raises(ValidationError, match="canny_aperture"):
        FusionOptions(canny_aperture=4)
    with pytest.raises(ValidationError, match="canny_blur_px"):
        FusionOptions(canny_blur_px=6)
    with pytest.raises(ValidationError, match="min_laser_dist_mm"):
        FusionOptions(min_laser_dist_mm=5000, max_laser_dist_mm=4000)
    with pytest.raises(ValidationError, match="laser_disparity"):
        FusionOptions(laser_disparity=0)
    with pytest.raises(ValidationError, match="laser_left_deg"):
        FusionOptions(laser_left_deg=91)
    with pytest.raises(ValidationError):
        FusionOptions(unknown_option=1)  # type: ignore[call-arg]
    options = FusionOptions(mode="lines", eye="both")  # type: ignore[arg-type]
    assert options.mode is Mode.LINES and options.eye is Eye.BOTH
    assert options.kept_bearings == 81 and options.leftmost_bearing == 130


# The row helpers and the edges of some rows, against their obvious forms.


@settings(max_examples=60)
@given(
    st.integers(0, 40),
    st.integers(1, 40),
    st.lists(st.tuples(st.integers(-50, 90), st.integers(-50, 90)), min_size=1, max_size=12),
)
def test_rows_between_is_top_to_bottom_inclusive(
    start: int, count: int, runs: list[tuple[int, int]]
) -> None:
    top = np.array([t for t, _ in runs], dtype=np.int64)
    bottom = np.array([b for _, b in runs], dtype=np.int64)
    rows = np.arange(start, start + count)[:, None]
    expected = (rows >= top) & (rows <= bottom)
    assert np.array_equal(rows_between(slice(start, start + count), top, bottom), expected)


@settings(max_examples=60)
@given(st.integers(0, 500), st.integers(1, 30), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_lowest_rows_is_the_last_true_row_of_each_column(
    first_row: int, height: int, width: int, seed: int
) -> None:
    found = np.random.default_rng(seed).random((height, width)) < 0.2
    expected = [
        first_row + int(np.flatnonzero(found[:, c])[-1]) if found[:, c].any() else -1
        for c in range(width)
    ]
    assert lowest_rows(found, first_row).tolist() == expected


def test_edges_of_some_rows_are_the_whole_image_s_there_and_nothing_elsewhere() -> None:
    options = FusionOptions(canny_blur_px=5, edge_dilation=1)
    image = np.full((HEIGHT, WIDTH, 3), 40, dtype=np.uint8)
    rows = slice(30, 85)
    for x, y in ((10, 40), (60, 50), (120, 42)):  # inside the rows, clear of their ends
        cv2.rectangle(image, (x, y), (x + 25, y + 25), (200, 180, 90), -1)
    cv2.rectangle(image, (40, 3), (80, 15), (90, 220, 90), -1)  # far above them
    whole = detect_edges(
        image,
        options.canny_low_threshold,
        options.canny_high_threshold,
        options.canny_aperture,
        options.edge_dilation,
        blur=options.canny_blur_px,
    )
    some = edges_in_rows(image, rows, options)
    assert whole[rows].any() and whole[: rows.start].any()
    assert np.array_equal(some[rows], whole[rows])
    assert not some[: rows.start].any() and not some[rows.stop :].any()


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    height=st.integers(1, 2000),
    width=st.integers(1, 2000),
    ends=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=12),
)
def test_line_points_are_rounded_half_up_exactly(
    height: int, width: int, ends: list[tuple[float, float]]
) -> None:
    """The float division of line_pixels gives the whole-number rounding, ties (a point
    exactly half way between two pixels) included."""
    lines = [
        ObstacleLine(
            0, 0, min(int(u * width), width - 1), min(int(v * height), height - 1), 0, 0, 0, 0.0
        )
        for u, v in ends
    ]
    rows, cols, which = line_pixels(lines, height, width)
    x0, y0 = robot_centre(height, width)
    expected_rows, expected_cols, expected_which = [], [], []
    for index, line in enumerate(lines):
        dx, dy = line.column - x0, line.row - y0
        n = max(abs(dx), abs(dy))
        for t in range(n + 1):
            step = max(n, 1)
            expected_cols.append(x0 + (2 * dx * t + step) // (2 * step))
            expected_rows.append(y0 + (2 * dy * t + step) // (2 * step))
            expected_which.append(index)
    assert rows.tolist() == expected_rows
    assert cols.tolist() == expected_cols
    assert which.tolist() == expected_which
