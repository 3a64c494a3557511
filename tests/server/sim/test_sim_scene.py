"""Scenes as data: the built-ins load and keep their promises, bad scenes fail clearly."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from server.sim import Scene, SceneError, builtin_scene_names, load_scene, parse_scene
from server.sim.laser import LaserScanner
from server.sim.textures import build_atlas, procedural_texture

EXPECTED = {"lab", "corridor", "empty", "desk_2m_a", "desk_2m_b", "desk_1m"}


def test_builtin_scenes_ship_as_package_data() -> None:
    folder = resources.files("server.sim") / "scenes"
    shipped = {p.name for p in folder.iterdir() if p.name.endswith(".toml")}
    assert {f"{name}.toml" for name in EXPECTED} <= shipped
    assert EXPECTED <= set(builtin_scene_names())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_builtin_scene_loads_and_is_named(name: str) -> None:
    scene = load_scene(name)
    assert scene.name == name
    assert scene.description


def test_default_scene_is_the_lab_with_several_boxes() -> None:
    scene = load_scene()
    assert scene.name == "lab"
    assert len(scene.boxes) >= 3
    assert len(scene.walls) >= 4


def test_empty_scene_has_no_obstacles() -> None:
    scene = load_scene("empty")
    assert scene.walls == () and scene.boxes == ()


@pytest.mark.parametrize(
    ("name", "low_mm", "high_mm"),
    [("desk_2m_a", 1500.0, 2330.0), ("desk_2m_b", 1500.0, 2330.0), ("desk_1m", 600.0, 1350.0)],
)
def test_paper_scenes_keep_obstacles_within_the_papers_range(
    name: str, low_mm: float, high_mm: float
) -> None:
    scene = load_scene(name)
    ranges = LaserScanner(scene).true_ranges_mm(scene.start)
    hits = ranges[np.isfinite(ranges)]
    assert len(hits) >= 20, "the scanner should see the objects on the desk"
    assert hits.max() <= high_mm
    assert hits.min() >= low_mm


def test_unknown_name_lists_the_builtins() -> None:
    with pytest.raises(SceneError) as info:
        load_scene("moon_base")
    message = str(info.value)
    assert "moon_base" in message
    for name in EXPECTED:
        assert name in message


def test_missing_file_is_a_scene_error(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(tmp_path / "nowhere.toml")


def test_bad_toml_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("walls = [[[", encoding="utf-8")
    with pytest.raises(SceneError, match=r"broken\.toml: not valid TOML"):
        load_scene(path)


def test_scene_file_loads_by_path_and_takes_its_name_from_the_file(tmp_path: Path) -> None:
    path = tmp_path / "closet.toml"
    path.write_text(
        """
        [[walls]]
        start_mm = [1000, -500]
        end_mm = [1000, 500]
        height_mm = 2000
        [[boxes]]
        centre_mm = [600, 0]
        size_mm = [100, 200]
        yaw_deg = 30
        height_mm = 400
        """,
        encoding="utf-8",
    )
    scene = load_scene(path)
    assert scene.name == "closet"
    assert scene.walls[0].end_mm == (1000.0, 500.0)
    assert scene.boxes[0].yaw_deg == 30.0
    x0, y0, x1, y1 = scene.floor_bounds_mm()
    assert (x0, y0, x1, y1) == pytest.approx((-1000.0, -1500.0, 2000.0, 1500.0)), (
        "the floor reaches 1 m past the geometry and the start"
    )


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("[[walls]]\nstart_mm = [0, 0]\nend_mm = [0, 0]\nheight_mm = 100", "shorter than 1 mm"),
        ("[[walls]]\nstart_mm = [0, 0]\nend_mm = [1000, 0]\nheight_mm = -5", "height_mm"),
        ("[[boxes]]\ncentre_mm = [0, 0]\nsize_mm = [0, 10]\nheight_mm = 5", "size_mm"),
        ("colour = 3", "colour"),
        (
            "[floor]\nmin_mm = [0, 0]\nmax_mm = [100, 100]\n"
            "[[walls]]\nstart_mm = [0, 0]\nend_mm = [5000, 0]\nheight_mm = 100",
            "outside the floor",
        ),
        ("[floor]\nmin_mm = [0, 0]", "both min_mm and max_mm"),
        (
            "[[walls]]\nstart_mm = [0, 0]\nend_mm = [1000, 0]\nheight_mm = 100\n"
            "texture = { colour_rgb = [0, 0, 300] }",
            "colour_rgb",
        ),
    ],
)
def test_invalid_scene_content_says_what_is_wrong(body: str, needle: str) -> None:
    with pytest.raises(SceneError) as info:
        parse_scene(body, "bad.toml")
    assert needle in str(info.value)
    assert "bad.toml" in str(info.value)


def test_scene_models_are_frozen() -> None:
    scene = load_scene("corridor")
    with pytest.raises(ValueError, match="frozen"):
        scene.texel_mm = 1.0  # type: ignore[misc]


def test_textures_are_seeded_and_distinct_per_surface() -> None:
    scene = load_scene("lab")
    spec = scene.walls[0].texture
    first = procedural_texture(64, 96, spec, seed=5, texel_mm=5.0)
    again = procedural_texture(64, 96, spec, seed=5, texel_mm=5.0)
    other = procedural_texture(64, 96, spec, seed=6, texel_mm=5.0)
    assert first.shape == (64, 96, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(first, again)
    assert np.mean(np.abs(first.astype(int) - other.astype(int))) > 10
    atlas = build_atlas(scene)
    walls = [atlas.region(f"wall:{i}") for i in range(len(scene.walls))]
    patches = [
        atlas.image[int(r.y0) : int(r.y0) + 40, int(r.x0) : int(r.x0) + 40].astype(int)
        for r in walls
    ]
    assert np.mean(np.abs(patches[0] - patches[1])) > 10


def test_texture_has_contrast_at_every_scale_for_block_matching() -> None:
    scene: Scene = load_scene("lab")
    texture = procedural_texture(400, 400, scene.walls[0].texture, seed=1, texel_mm=5.0)
    grey = texture.mean(axis=2)
    assert grey.std() > 30
    fine = np.abs(np.diff(grey, axis=1)).mean()
    assert fine > 2.0, "needs pixel-scale detail"
