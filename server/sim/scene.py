"""Simulated worlds as data: the scene models and their TOML loader.

A scene is a floor (a rectangle at height 0), an optional ceiling, walls (vertical segments
with a height), boxes (an oriented rectangle standing on the floor, with a height) and a
start pose. Every surface carries a seeded procedural texture spec. Units are millimetres
and degrees; the world frame has x east, y north and headings counter-clockwise from +x.
Built-in scenes live in ``server/sim/scenes/*.toml``; a scene file looks like::

    description = "one crate in front of a wall"
    texel_mm = 5.0                       # wall and box texels
    [start]
    x_mm = 0.0
    y_mm = 0.0
    theta_deg = 0.0
    [floor]                              # optional: bounds default to the geometry + 1 m
    min_mm = [-1000.0, -2000.0]
    max_mm = [4000.0, 2000.0]
    [ceiling]                            # optional
    height_mm = 2500.0
    [[walls]]
    start_mm = [3000.0, -2000.0]
    end_mm = [3000.0, 2000.0]
    height_mm = 2500.0
    texture = { seed = 1, colour_rgb = [180, 170, 150], contrast = 55.0, feature_mm = 300.0 }
    [[boxes]]
    centre_mm = [1500.0, 0.0]
    size_mm = [600.0, 400.0]
    yaw_deg = 20.0
    height_mm = 600.0
    [rig]                                # optional: sensor heights for this scene
    camera_height_mm = 150.0
    laser_height_mm = 150.0
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
import zlib
from importlib import resources
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

SCENE_SUFFIX = ".toml"
MAX_SCENE_BYTES = 1024 * 1024
"""The largest scene file read (the built-in ones are a few KB)."""
DEFAULT_SCENE = "lab"
FLOOR_MARGIN_MM = 1000.0
"""How far the floor reaches past the scene's geometry when the scene gives no bounds."""
EMPTY_FLOOR_HALF_MM = 10000.0
"""Half the side of the floor of a scene with no geometry and no bounds."""

Vec2 = tuple[float, float]
Channel = Annotated[int, Field(ge=0, le=255)]
Length = Annotated[float, Field(gt=0.0)]


class SceneError(ValueError):
    """A scene name, file or content that cannot be used; the message says which and why."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TextureSpec(_Frozen):
    """A procedural texture: multi-scale value noise plus random blobs around a colour.

    ``contrast`` is the grey-level standard deviation (0..255 scale); ``feature_mm`` the size
    of the largest noise cells and blobs; the finest detail is about two texels.
    """

    seed: int = 0
    colour_rgb: tuple[Channel, Channel, Channel] = (128, 128, 128)
    contrast: Annotated[float, Field(gt=0.0, le=127.0)] = 50.0
    feature_mm: Length = 250.0


class Pose(_Frozen):
    """A planar pose: position in mm, heading in degrees counter-clockwise from +x."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    theta_deg: float = 0.0

    @property
    def theta_rad(self) -> float:
        """The heading in radians."""
        return math.radians(self.theta_deg)


class Wall(_Frozen):
    """A vertical wall from ``start_mm`` to ``end_mm``, ``height_mm`` tall, textured both sides."""

    start_mm: Vec2
    end_mm: Vec2
    height_mm: Length
    texture: TextureSpec = TextureSpec(colour_rgb=(170, 165, 150))

    @model_validator(mode="after")
    def _not_degenerate(self) -> Wall:
        if self.length_mm < 1.0:
            raise ValueError(f"wall from {self.start_mm} to {self.end_mm} is shorter than 1 mm")
        return self

    @property
    def length_mm(self) -> float:
        """The wall's length along the floor."""
        return math.dist(self.start_mm, self.end_mm)


class Box(_Frozen):
    """A box standing on the floor: centre, size along its own x and y axes, yaw, height."""

    centre_mm: Vec2
    size_mm: tuple[Length, Length]
    yaw_deg: float = 0.0
    height_mm: Length
    texture: TextureSpec = TextureSpec(colour_rgb=(150, 110, 70))

    def corners_mm(self) -> list[Vec2]:
        """The four footprint corners, counter-clockwise from the box's (-x, -y) corner."""
        yaw = math.radians(self.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        half_x, half_y = self.size_mm[0] / 2.0, self.size_mm[1] / 2.0
        local = [(-half_x, -half_y), (half_x, -half_y), (half_x, half_y), (-half_x, half_y)]
        cx, cy = self.centre_mm
        return [(cx + c * lx - s * ly, cy + s * lx + c * ly) for lx, ly in local]


class Floor(_Frozen):
    """The floor rectangle; ``None`` bounds mean the geometry's bounds plus a margin."""

    min_mm: Vec2 | None = None
    max_mm: Vec2 | None = None
    texel_mm: Length = 10.0
    texture: TextureSpec = TextureSpec(colour_rgb=(120, 120, 115), contrast=40.0, feature_mm=400.0)

    @model_validator(mode="after")
    def _both_or_neither(self) -> Floor:
        if (self.min_mm is None) != (self.max_mm is None):
            raise ValueError("floor needs both min_mm and max_mm, or neither")
        if (
            self.min_mm is not None
            and self.max_mm is not None
            and not (self.min_mm[0] < self.max_mm[0] and self.min_mm[1] < self.max_mm[1])
        ):
            raise ValueError(f"floor min_mm {self.min_mm} is not below max_mm {self.max_mm}")
        return self


class Ceiling(_Frozen):
    """A flat ceiling over the floor rectangle."""

    height_mm: Length
    texel_mm: Length = 10.0
    texture: TextureSpec = TextureSpec(colour_rgb=(200, 200, 195), contrast=25.0, feature_mm=500.0)


class Backdrop(_Frozen):
    """What lies at infinity (beyond the floor, above the walls): a cylinder of texture."""

    texture: TextureSpec = TextureSpec(colour_rgb=(150, 160, 175), contrast=30.0)


class Rig(_Frozen):
    """Sensor mounting heights this scene asks for (e.g. sensors standing on a desk)."""

    camera_height_mm: Length | None = None
    laser_height_mm: Length | None = None


class Scene(_Frozen):
    """One simulated world."""

    name: str
    description: str = ""
    texel_mm: Length = 5.0
    """Texel size of walls and boxes."""
    start: Pose = Pose()
    floor: Floor = Floor()
    ceiling: Ceiling | None = None
    walls: tuple[Wall, ...] = ()
    boxes: tuple[Box, ...] = ()
    backdrop: Backdrop = Backdrop()
    rig: Rig = Rig()

    @model_validator(mode="after")
    def _geometry_on_floor(self) -> Scene:
        x0, y0, x1, y1 = self.floor_bounds_mm()
        for what, (x, y) in self._geometry_points():
            if not (x0 - 1.0 <= x <= x1 + 1.0 and y0 - 1.0 <= y <= y1 + 1.0):
                raise ValueError(
                    f"{what} point ({x:g}, {y:g}) lies outside the floor "
                    f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]"
                )
        if self.ceiling is not None:
            for index, wall in enumerate(self.walls):
                if wall.height_mm > self.ceiling.height_mm + 1.0:
                    raise ValueError(f"wall {index} is taller than the ceiling")
        return self

    def _geometry_points(self) -> list[tuple[str, Vec2]]:
        points: list[tuple[str, Vec2]] = []
        for index, wall in enumerate(self.walls):
            points += [(f"wall {index}", wall.start_mm), (f"wall {index}", wall.end_mm)]
        for index, box in enumerate(self.boxes):
            points += [(f"box {index}", corner) for corner in box.corners_mm()]
        return points

    def floor_bounds_mm(self) -> tuple[float, float, float, float]:
        """The floor rectangle ``(x_min, y_min, x_max, y_max)`` in mm."""
        if self.floor.min_mm is not None and self.floor.max_mm is not None:
            return (*self.floor.min_mm, *self.floor.max_mm)
        points = [p for _, p in self._geometry_points()] + [(self.start.x_mm, self.start.y_mm)]
        if len(points) == 1:
            sx, sy = points[0]
            half = EMPTY_FLOOR_HALF_MM
            return (sx - half, sy - half, sx + half, sy + half)
        xs, ys = [p[0] for p in points], [p[1] for p in points]
        margin = FLOOR_MARGIN_MM
        return (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)

    def surface_seed(self, index: int, spec: TextureSpec) -> int:
        """A seed distinct per scene, surface and spec seed, so no two surfaces look alike."""
        key = f"{self.name}/{index}/{spec.seed}".encode()
        return zlib.crc32(key)


def builtin_scene_names() -> tuple[str, ...]:
    """The names of the scenes shipped in ``server/sim/scenes``, sorted."""
    folder = resources.files("server.sim") / "scenes"
    names = [
        entry.name.removesuffix(SCENE_SUFFIX)
        for entry in folder.iterdir()
        if entry.name.endswith(SCENE_SUFFIX)
    ]
    return tuple(sorted(names))


def parse_scene(text: str, source: str = "<string>") -> Scene:
    """Build a scene from TOML text; ``source`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"scene {source}: not valid TOML: {err}") from err
    if "name" not in data:
        data["name"] = Path(source).stem if source.endswith(SCENE_SUFFIX) else source
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'scene'}: {e['msg']}" for e in err.errors()
        )
        raise SceneError(f"scene {source}: {problems}") from err


def read_scene_file(path: Path) -> str:
    """The text of scene file ``path``: a regular file of at most :data:`MAX_SCENE_BYTES`,
    UTF-8; :class:`SceneError` naming the file and the reason otherwise.

    The file is opened without blocking (a FIFO waits for no writer) and looked at before it
    is read, so a device such as ``/dev/zero`` is refused rather than read for ever.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as err:
        raise SceneError(f"cannot read scene file {path}: {err.strerror or err}") from err
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise SceneError(f"scene file {path} is not a regular file")
        data = os.read(fd, MAX_SCENE_BYTES + 1)  # one read: a regular file gives it whole
    except OSError as err:
        raise SceneError(f"cannot read scene file {path}: {err.strerror or err}") from err
    finally:
        os.close(fd)
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(f"scene file {path} is over {MAX_SCENE_BYTES // 1024} KiB: not a scene")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"scene file {path} is not UTF-8 text (byte {err.start})") from err


def load_scene(name_or_path: str | Path = DEFAULT_SCENE) -> Scene:
    """Load a built-in scene by name (``lab``, ``corridor``, ...) or a ``.toml`` file by path.

    Raises
    ------
    SceneError
        For an unknown name (the message lists the built-in names), a missing or unreadable
        file, bad TOML or content that does not validate.
    """
    text_name = str(name_or_path)
    path = Path(name_or_path)
    builtins = builtin_scene_names()
    if isinstance(name_or_path, str) and text_name in builtins:
        entry = resources.files("server.sim") / "scenes" / f"{text_name}{SCENE_SUFFIX}"
        return parse_scene(entry.read_text(encoding="utf-8"), f"{text_name}{SCENE_SUFFIX}")
    if path.suffix == SCENE_SUFFIX or path.exists():
        return parse_scene(read_scene_file(path), str(path))
    raise SceneError(
        f"unknown scene {text_name!r}: built-in scenes are {', '.join(builtins)}; "
        f"or give the path of a {SCENE_SUFFIX} file"
    )
