"""Seeded procedural textures and the atlas the stereo renderer samples with ``cv2.remap``.

Every surface of a scene (each wall, the four sides and the top of each box, the floor, the
ceiling and the backdrop at infinity) gets its own region of one BGR ``uint8`` atlas. The
texture is multi-scale value noise plus random blobs, rich down to about two texels so block
matching locks on at the distances the robot sees.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from server.sim.scene import Scene, TextureSpec

PAD = 3
"""Texels of padding round each region, so bilinear sampling never bleeds between them."""
MAX_ATLAS_WIDTH = 4096
MAX_REGION_SIDE = 4000
"""Longest region side in texels; longer surfaces get coarser texels."""
BACKDROP_DEG_PER_TEXEL = 0.15
BACKDROP_TAN_RANGE = 1.2
"""The backdrop spans tan(elevation) in [-1.2, 1.2]; beyond that it is clamped."""
MAX_BLOBS = 1500
OCTAVE_GAIN = 0.8

ColourImage = npt.NDArray[np.uint8]


@dataclass(frozen=True, slots=True)
class Region:
    """Where a surface sits in the atlas.

    ``x0``/``y0`` are the atlas coordinates of the surface's texture origin (the padding is
    already skipped); one texel is ``texel`` world units (mm, or degrees for the backdrop's
    width and tan(elevation) units for its height).
    """

    x0: float
    y0: float
    width: int
    height: int
    texel: float
    texel_y: float


@dataclass(frozen=True, slots=True)
class TextureAtlas:
    """All surface textures of a scene in one BGR image, addressed by surface key."""

    image: ColourImage
    regions: dict[str, Region]

    def region(self, key: str) -> Region:
        """The region of surface ``key`` (``floor``, ``wall:0``, ``box:2:top``, ...)."""
        return self.regions[key]


def procedural_texture(
    height: int, width: int, spec: TextureSpec, seed: int, texel_mm: float
) -> ColourImage:
    """One seeded texture of shape (height, width, 3), BGR ``uint8``.

    Parameters
    ----------
    height, width
        Size in texels, each at least 1.
    spec
        Colour, contrast and largest feature size.
    seed
        The random seed; the same arguments always give the same texture.
    texel_mm
        World size of one texel, which turns ``spec.feature_mm`` into texels.
    """
    if height < 1 or width < 1:
        raise ValueError(f"texture size must be positive, got {height}x{width}")
    rng = np.random.default_rng(seed)
    feature_px = max(spec.feature_mm / texel_mm, 4.0)
    noise = np.zeros((height, width), np.float32)
    cell, gain = feature_px, 1.0
    while cell >= 1.5:
        grid_h, grid_w = math.ceil(height / cell) + 3, math.ceil(width / cell) + 3
        grid = rng.standard_normal((grid_h, grid_w)).astype(np.float32)
        size = (math.ceil(grid_w * cell), math.ceil(grid_h * cell))
        upsampled = cv2.resize(grid, size, interpolation=cv2.INTER_CUBIC)
        shift = math.ceil(cell)
        noise += gain * upsampled[shift : shift + height, shift : shift + width]
        cell /= 2.0
        gain *= OCTAVE_GAIN
    blobs = np.zeros_like(noise)
    count = min(MAX_BLOBS, int(4 * height * width / feature_px**2) + 1)
    centres_x = rng.uniform(0, width, count)
    centres_y = rng.uniform(0, height, count)
    radii = rng.uniform(feature_px / 10.0, feature_px / 2.5, count)
    values = rng.choice((-2.0, 2.0), count) * rng.uniform(0.6, 1.0, count)
    for x, y, r, value in zip(centres_x, centres_y, radii, values, strict=True):
        cv2.circle(blobs, (int(x), int(y)), max(1, int(r)), float(value), thickness=-1)
    noise += blobs
    noise -= noise.mean()
    noise /= max(float(noise.std()), 1e-6)
    tint = 1.0 + rng.uniform(-0.15, 0.15, 3).astype(np.float32)
    bgr = np.asarray(spec.colour_rgb[::-1], np.float32)
    colour = bgr + (spec.contrast * noise)[..., None] * tint
    return np.clip(colour, 0, 255).astype(np.uint8)


def _periodic(texture: ColourImage, period: int) -> ColourImage:
    """Cross-fade the columns past ``period`` into the first ones: a horizontally tiling image."""
    blend = texture.shape[1] - period
    out = texture[:, :period].astype(np.float32)
    weight = (np.arange(blend, dtype=np.float32) / blend)[None, :, None]
    tail = texture[:, period:].astype(np.float32)
    out[:, :blend] = tail * (1.0 - weight) + out[:, :blend] * weight
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass(frozen=True, slots=True)
class _Patch:
    key: str
    texture: ColourImage
    texel: float
    texel_y: float
    wrap: bool = False


def _surface_texel(length_mm: float, texel_mm: float) -> float:
    return max(texel_mm, length_mm / MAX_REGION_SIDE)


def _patches(scene: Scene) -> list[_Patch]:
    patches: list[_Patch] = []
    index = 0

    def make(key: str, width_mm: float, height_mm: float, spec: TextureSpec, texel: float) -> None:
        nonlocal index
        texel = _surface_texel(max(width_mm, height_mm), texel)
        width = max(1, math.ceil(width_mm / texel))
        height = max(1, math.ceil(height_mm / texel))
        seed = scene.surface_seed(index, spec)
        index += 1
        texture = procedural_texture(height, width, spec, seed, texel)
        patches.append(_Patch(key, texture, texel, texel))

    x0, y0, x1, y1 = scene.floor_bounds_mm()
    make("floor", x1 - x0, y1 - y0, scene.floor.texture, scene.floor.texel_mm)
    if scene.ceiling is not None:
        make("ceiling", x1 - x0, y1 - y0, scene.ceiling.texture, scene.ceiling.texel_mm)
    for number, wall in enumerate(scene.walls):
        make(f"wall:{number}", wall.length_mm, wall.height_mm, wall.texture, scene.texel_mm)
    for number, box in enumerate(scene.boxes):
        sx, sy = box.size_mm
        make(f"box:{number}:sides", 2 * (sx + sy), box.height_mm, box.texture, scene.texel_mm)
        make(f"box:{number}:top", sx, sy, box.texture, scene.texel_mm)
    period = round(360.0 / BACKDROP_DEG_PER_TEXEL)
    rows = round(2 * BACKDROP_TAN_RANGE / (math.radians(BACKDROP_DEG_PER_TEXEL)))
    spec = scene.backdrop.texture
    wide = procedural_texture(
        rows, period + period // 10, spec, scene.surface_seed(index, spec), texel_mm=10.0
    )
    patches.append(
        _Patch(
            "backdrop",
            _periodic(wide, period),
            BACKDROP_DEG_PER_TEXEL,
            math.radians(BACKDROP_DEG_PER_TEXEL),
            wrap=True,
        )
    )
    return patches


def _pad(patch: _Patch) -> ColourImage:
    mode = cv2.BORDER_WRAP if patch.wrap else cv2.BORDER_REPLICATE
    padded = cv2.copyMakeBorder(patch.texture, PAD, PAD, PAD, PAD, mode)
    if patch.wrap:
        padded[:PAD] = padded[PAD]
        padded[-PAD:] = padded[-PAD - 1]
    return np.ascontiguousarray(padded)


@functools.lru_cache(maxsize=4)
def build_atlas(scene: Scene) -> TextureAtlas:
    """Generate every surface texture of ``scene`` and pack them into one atlas (cached)."""
    patches = sorted(_patches(scene), key=lambda p: -p.texture.shape[0])
    padded = [_pad(p) for p in patches]
    width = min(MAX_ATLAS_WIDTH, max(img.shape[1] for img in padded))
    placements: list[tuple[int, int]] = []
    x = y = shelf = 0
    for img in padded:
        h, w = img.shape[:2]
        if x + w > width:
            x, y, shelf = 0, y + shelf, 0
        placements.append((x, y))
        x += w
        shelf = max(shelf, h)
    atlas = np.zeros((y + shelf, width, 3), np.uint8)
    regions: dict[str, Region] = {}
    for patch, img, (px, py) in zip(patches, padded, placements, strict=True):
        h, w = img.shape[:2]
        atlas[py : py + h, px : px + w] = img
        regions[patch.key] = Region(
            x0=float(px + PAD),
            y0=float(py + PAD),
            width=patch.texture.shape[1],
            height=patch.texture.shape[0],
            texel=patch.texel,
            texel_y=patch.texel_y,
        )
    return TextureAtlas(image=atlas, regions=regions)
