"""Fixtures for the simulator tests: small scenes built in code, with known geometry."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from server.sim import Box, Scene, TextureSpec, Wall

SceneFactory = Callable[..., Scene]


def _wall_ahead(
    distance_mm: float = 2000.0, height_mm: float = 2500.0, half_width_mm: float = 4000.0
) -> Scene:
    """One wall across the +x axis at ``distance_mm`` from the origin, the robot at the origin."""
    wall = Wall(
        start_mm=(distance_mm, -half_width_mm),
        end_mm=(distance_mm, half_width_mm),
        height_mm=height_mm,
        texture=TextureSpec(seed=3, contrast=55.0, feature_mm=300.0),
    )
    return Scene(name=f"wall_{distance_mm:g}", walls=(wall,))


def _room(half_mm: float = 2000.0, boxes: tuple[Box, ...] = ()) -> Scene:
    """A square room of side 2 * half_mm centred on the origin."""
    h = half_mm
    corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
    walls = tuple(
        Wall(start_mm=corners[i], end_mm=corners[(i + 1) % 4], height_mm=2500.0) for i in range(4)
    )
    return Scene(name=f"room_{half_mm:g}", walls=walls, boxes=boxes)


@pytest.fixture
def wall_ahead() -> SceneFactory:
    """Factory: a scene with one wall straight ahead of the start pose."""
    return _wall_ahead


@pytest.fixture
def room() -> SceneFactory:
    """Factory: a closed square room round the start pose, optionally with boxes."""
    return _room
