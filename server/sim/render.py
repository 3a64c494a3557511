"""The simulated stereo head: a rectified pinhole pair rendered by a column ray caster.

Both eyes are rendered in one pass as one image of width 2W (left eye's columns, then the
right eye's). Per column, a horizontal ray finds the nearest walls and boxes (vectorised over
columns and objects); the objects then split the column into vertical bands, bottom to top
and near to far: floor, a side face, a box top, floor again, ... the last floor, the
backdrop at infinity and the ceiling. In each band the texture coordinate is an affine
function of a per-row term (``1/y`` for horizontal planes, ``y`` for vertical faces), so a
per-pixel band index (one integral image) and a few gathers give the sampling maps, and one
``cv2.remap`` of the texture atlas gives the side-by-side frame.

The floor is drawn out to where each ray leaves the floor rectangle; past it (and above
the walls where there is no ceiling) lies the backdrop, at infinity in both eyes.

The focal length follows the thesis's HFOV = 2 atan(3.33 / f) with f in mm: tan(HFOV/2) =
3.33 / f, fx = (W/2) / tan(HFOV/2), square pixels (fy = fx; the thesis's VFOV = 2 atan(2.5/f)
agrees within 0.1 % at 640x480), principal point at the image centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from server.sim.geometry import (
    Array,
    WorldGeometry,
    floor_exit,
    ray_box_hits,
    ray_segment_hits,
)
from server.sim.scene import Pose, Scene
from server.sim.textures import BACKDROP_TAN_RANGE, TextureAtlas, build_atlas
from server.sources.base import CameraModel

DEFAULT_CAMERA_HEIGHT_MM = 1000.0
BASELINE_RANGE_MM = (50.0, 200.0)
"""The head's adjustable baseline, 5-20 cm (thesis 1.1)."""
MIN_FLOOR_REACH_MM = 1.0

COEFFS = 5
"""Per band and column: X = a + b/y, Y = c + d/y + e*y (see module docstring)."""


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """The stereo head's optics and mounting.

    ``height_mm`` ``None`` means the scene's rig height, else 1000 mm; ``forward_mm`` is how
    far ahead of the robot's centre the head sits; the eyes are ``baseline_mm`` apart
    across the heading. ``max_layers`` is how many objects one column can see through.
    """

    width: int = 640
    height: int = 480
    focal_mm: float = 4.0
    half_sensor_width_mm: float = 3.33
    baseline_mm: float = 120.0
    height_mm: float | None = None
    forward_mm: float = 100.0
    max_layers: int = 6

    def __post_init__(self) -> None:
        low, high = BASELINE_RANGE_MM
        if not low <= self.baseline_mm <= high:
            raise ValueError(
                f"baseline_mm {self.baseline_mm:g} is outside the head's {low:g}-{high:g} mm"
            )
        if self.width < 16 or self.height < 16:
            raise ValueError(f"image size {self.width}x{self.height} is too small")
        if self.focal_mm <= 0 or self.half_sensor_width_mm <= 0:
            raise ValueError("focal_mm and half_sensor_width_mm must be positive")
        if self.max_layers < 1:
            raise ValueError("max_layers must be at least 1")

    def model(self) -> CameraModel:
        """The intrinsics of one eye and the baseline."""
        fx = (self.width / 2) / (self.half_sensor_width_mm / self.focal_mm)
        return CameraModel(
            width=self.width,
            height=self.height,
            fx=fx,
            fy=fx,
            cx=(self.width - 1) / 2,
            cy=(self.height - 1) / 2,
            baseline_mm=self.baseline_mm,
        )


@dataclass(frozen=True, slots=True)
class _Objects:
    """Per-column ray hits of all walls and boxes, shape (columns, objects) unless noted."""

    t_in: Array
    t_out: Array
    height: Array
    side_a: Array
    side_c: Array
    side_scale: Array
    top_a: Array
    top_b: Array
    top_c: Array
    top_d: Array


@dataclass(frozen=True, slots=True)
class ColumnBands:
    """What the per-column stage gives for one pose: band s of column c covers the rows
    ``tops[s-1, c] > v >= tops[s, c]``; there the atlas is sampled at X = a + b/y,
    Y = c + d/y + e*y with y = (v - cy) / fy, and the depth is Z = p + q / y.
    """

    tops: Array
    """(S, C): upper row of each band's visible span (non-increasing along S)."""
    coeffs: npt.NDArray[np.float32]
    """(5, S, C): texture-coordinate coefficients (a, b, c, d, e)."""
    depth: npt.NDArray[np.float32] | None
    """(2, S, C): depth coefficients (p, q), where asked for."""


class ColumnCaster:
    """The per-column stage: one horizontal ray per column of both eyes, cut into bands.

    Keeps no state between calls: any thread may cast any pose.
    """

    def __init__(
        self,
        scene: Scene,
        spec: CameraSpec,
        height_mm: float,
        atlas: TextureAtlas,
        geometry: WorldGeometry,
    ) -> None:
        self.scene = scene
        self.spec = spec
        self.model = spec.model()
        self.height_mm = height_mm
        self.atlas = atlas
        self.geometry = geometry
        width = self.model.width
        x_norm = (np.arange(width, dtype=np.float64) - self.model.cx) / self.model.fx
        self._x_norm = np.concatenate((x_norm, x_norm))
        half_b = spec.baseline_mm / 2
        self._lateral = np.concatenate((np.full(width, half_b), np.full(width, -half_b)))
        self._prepare_objects()

    def _prepare_objects(self) -> None:
        scene, atlas, g = self.scene, self.atlas, self.geometry
        walls = [atlas.region(f"wall:{i}") for i in range(len(scene.walls))]
        sides = [atlas.region(f"box:{i}:sides") for i in range(len(scene.boxes))]
        tops = [atlas.region(f"box:{i}:top") for i in range(len(scene.boxes))]
        nw = g.wall_count
        self._wall_start = g.seg_start[:nw]
        self._wall_end = g.seg_end[:nw]
        self._wall_length = np.hypot(*(self._wall_end - self._wall_start).T)
        self._wall_x0 = np.asarray([r.x0 for r in walls])
        self._wall_y0 = np.asarray([r.y0 for r in walls])
        self._wall_texel = np.asarray([r.texel for r in walls])
        self._side_x0 = np.asarray([r.x0 for r in sides])
        self._side_y0 = np.asarray([r.y0 for r in sides])
        self._side_texel = np.asarray([r.texel for r in sides])
        self._top_x0 = np.asarray([r.x0 for r in tops])
        self._top_y0 = np.asarray([r.y0 for r in tops])
        self._top_texel = np.asarray([r.texel for r in tops])
        self._heights = np.concatenate((g.seg_height[:nw], g.box_height))
        self._object_count = nw + len(scene.boxes)

    def rays(self, pose: Pose) -> tuple[Array, Array]:
        """Origins and directions (2W, 2) of the columns' rays: the left eye's, then the right's."""
        theta = pose.theta_rad
        forward = np.array([math.cos(theta), math.sin(theta)])
        left = np.array([-forward[1], forward[0]])
        centre = np.array([pose.x_mm, pose.y_mm]) + self.spec.forward_mm * forward
        origins = centre[None, :] + self._lateral[:, None] * left[None, :]
        directions = forward[None, :] - self._x_norm[:, None] * left[None, :]
        return origins, directions

    def _hit_objects(self, origins: Array, directions: Array) -> _Objects:
        cam_h = self.height_mm
        t_wall, s_wall = ray_segment_hits(origins, directions, self._wall_start, self._wall_end)
        wall_h = self._heights[: self.geometry.wall_count]
        wall_a = self._wall_x0 + s_wall * (self._wall_length / self._wall_texel)
        wall_c = np.broadcast_to(self._wall_y0 + (wall_h - cam_h) / self._wall_texel, t_wall.shape)
        zeros_w = np.zeros_like(t_wall)
        t_in, t_out, perimeter, local_o, local_d = ray_box_hits(origins, directions, self.geometry)
        box_h = self.geometry.box_height
        half = self.geometry.box_half
        box_a = self._side_x0 + perimeter / self._side_texel
        box_c = np.broadcast_to(self._side_y0 + (box_h - cam_h) / self._side_texel, t_in.shape)
        drop = (cam_h - box_h) / self._top_texel
        top_a = self._top_x0 + (local_o[..., 0] + half[:, 0]) / self._top_texel
        top_b = local_d[..., 0] * drop
        top_c = self._top_y0 + (local_o[..., 1] + half[:, 1]) / self._top_texel
        top_d = local_d[..., 1] * drop
        texel = np.concatenate((self._wall_texel, self._side_texel))
        return _Objects(
            t_in=np.concatenate((t_wall, t_in), axis=1),
            t_out=np.concatenate((t_wall, t_out), axis=1),
            height=np.broadcast_to(self._heights, (len(origins), self._object_count)),
            side_a=np.concatenate((wall_a, box_a), axis=1),
            side_c=np.concatenate((wall_c, box_c), axis=1),
            side_scale=np.broadcast_to(1.0 / texel, (len(origins), self._object_count)),
            top_a=np.concatenate((zeros_w, top_a), axis=1),
            top_b=np.concatenate((zeros_w, top_b), axis=1),
            top_c=np.concatenate((zeros_w, top_c), axis=1),
            top_d=np.concatenate((zeros_w, top_d), axis=1),
        )

    def _nearest(self, objects: _Objects) -> tuple[_Objects, int]:
        """The ``max_layers`` nearest objects per column, nearest first."""
        count = self._object_count
        layers = min(self.spec.max_layers, count)
        if count > layers:
            part = np.argpartition(objects.t_in, layers - 1, axis=1)[:, :layers]
            order = np.take_along_axis(
                part, np.argsort(np.take_along_axis(objects.t_in, part, axis=1), axis=1), axis=1
            )
        else:
            order = np.argsort(objects.t_in, axis=1)

        def pick(values: Array) -> Array:
            result: Array = np.take_along_axis(values, order, axis=1)
            return result

        nearest = _Objects(*(pick(getattr(objects, f)) for f in _Objects.__dataclass_fields__))
        return nearest, layers

    def bands(self, pose: Pose, with_depth: bool = False) -> ColumnBands:
        """Band boundaries and coefficients of every column seen from ``pose``."""
        m = self.model
        cam_h = self.height_mm
        origins, directions = self.rays(pose)
        columns = len(origins)
        bounds = self.scene.floor_bounds_mm()
        reach = np.maximum(floor_exit(origins, directions, bounds), MIN_FLOOR_REACH_MM)
        zeros = np.zeros(columns)
        infs = np.full(columns, np.inf)

        floor = self.atlas.region("floor")
        floor_coeffs = (
            floor.x0 + (origins[:, 0] - bounds[0]) / floor.texel,
            directions[:, 0] * (cam_h / floor.texel),
            floor.y0 + (origins[:, 1] - bounds[1]) / floor.texel,
            directions[:, 1] * (cam_h / floor.texel),
            zeros,
        )
        backdrop = self.atlas.region("backdrop")
        azimuth = np.degrees(np.arctan2(directions[:, 1], directions[:, 0])) % 360.0
        norm = np.hypot(directions[:, 0], directions[:, 1])
        backdrop_coeffs = (
            backdrop.x0 + azimuth / backdrop.texel,
            zeros,
            np.full(columns, backdrop.y0 + BACKDROP_TAN_RANGE / backdrop.texel_y),
            zeros,
            1.0 / (norm * backdrop.texel_y),
        )
        ceiling_reach = infs
        ceiling_coeffs = backdrop_coeffs
        ceiling_depth = (infs, zeros)
        if self.scene.ceiling is not None:
            ceiling = self.atlas.region("ceiling")
            rise = cam_h - self.scene.ceiling.height_mm
            ceiling_coeffs = (
                ceiling.x0 + (origins[:, 0] - bounds[0]) / ceiling.texel,
                directions[:, 0] * (rise / ceiling.texel),
                ceiling.y0 + (origins[:, 1] - bounds[1]) / ceiling.texel,
                directions[:, 1] * (rise / ceiling.texel),
                zeros,
            )
            ceiling_reach = m.cy + m.fy * rise / reach
            ceiling_depth = (zeros, np.full(columns, rise))

        tops: list[Array] = []
        coeffs: list[tuple[Array, ...]] = []
        depth: list[tuple[Array, Array]] = []
        running = np.full(columns, np.inf)

        def band(upper: Array, texture: tuple[Array, ...], z: tuple[Array, Array]) -> None:
            nonlocal running
            running = np.minimum(running, upper)
            tops.append(running)
            coeffs.append(texture)
            depth.append(z)

        if self._object_count:
            near, layers = self._nearest(self._hit_objects(origins, directions))
            missing = ~np.isfinite(near.t_in)
            t_in = np.where(missing, reach[:, None], near.t_in)
            t_out = np.where(missing, reach[:, None], near.t_out)
            height = np.where(missing, 0.0, near.height)
            foot = m.cy + m.fy * cam_h / t_in
            side_top = m.cy + m.fy * (cam_h - height) / t_in
            top_far = np.where(height < cam_h, m.cy + m.fy * (cam_h - height) / t_out, side_top)
            floor_depth = (zeros, np.full(columns, cam_h))
            for k in range(layers):
                band(foot[:, k], floor_coeffs, floor_depth)
                band(
                    side_top[:, k],
                    (
                        near.side_a[:, k],
                        zeros,
                        near.side_c[:, k],
                        zeros,
                        t_in[:, k] * near.side_scale[:, k],
                    ),
                    (t_in[:, k], zeros),
                )
                band(
                    top_far[:, k],
                    (near.top_a[:, k], near.top_b[:, k], near.top_c[:, k], near.top_d[:, k], zeros),
                    (zeros, cam_h - height[:, k]),
                )
        band(m.cy + m.fy * cam_h / reach, floor_coeffs, (zeros, np.full(columns, cam_h)))
        band(ceiling_reach, backdrop_coeffs, (infs, zeros))
        band(np.full(columns, -np.inf), ceiling_coeffs, ceiling_depth)
        table = np.asarray(coeffs, np.float32).transpose(1, 0, 2)
        depth_table = np.asarray(depth, np.float32).transpose(1, 0, 2) if with_depth else None
        return ColumnBands(np.asarray(tops), table, depth_table)


class StereoRenderer:
    """Renders the left|right frame and the left eye's depth for a robot pose.

    The per-column stage is :class:`ColumnCaster`'s; the renderer turns its bands into
    per-pixel sampling maps and samples the texture atlas.

    Parameters
    ----------
    scene
        The world.
    spec
        Optics and mounting.
    camera_height_mm
        Overrides ``spec.height_mm`` and the scene's rig.

    Notes
    -----
    Rendering keeps no state between calls: any thread may render any pose.
    """

    def __init__(
        self, scene: Scene, spec: CameraSpec | None = None, camera_height_mm: float | None = None
    ) -> None:
        spec = spec or CameraSpec()
        self.scene = scene
        self.spec = spec
        self.model = spec.model()
        self.height_mm = float(
            camera_height_mm
            or spec.height_mm
            or scene.rig.camera_height_mm
            or DEFAULT_CAMERA_HEIGHT_MM
        )
        self.atlas: TextureAtlas = build_atlas(scene)
        self.geometry = WorldGeometry.from_scene(scene)
        self.columns = ColumnCaster(scene, spec, self.height_mm, self.atlas, self.geometry)
        m = self.model
        y_row = (np.arange(m.height, dtype=np.float64) - m.cy) / m.fy
        self._y_row = y_row.astype(np.float32)[:, None]
        self._w_row = (1.0 / y_row).astype(np.float32)[:, None]
        self._col_index = np.arange(2 * m.width)

    def _band_index(self, tops: Array) -> npt.NDArray[np.intp]:
        """Flat index ``band * C + column`` of every pixel, shape (H, C).

        A pixel of row v is in band s when tops[s] <= v < tops[s-1]; so its band is the count
        of bands whose top lies below it. The count is a column-wise cumulative sum of
        markers at the tops, done as one ``cv2.integral`` of column differences.
        """
        bands, columns = tops.shape
        rows = self.model.height
        top_rows = np.clip(np.ceil(tops), 0, rows).astype(np.intp)
        flat = top_rows * columns + self._col_index[None, :]
        inside = top_rows < rows
        right = inside & (self._col_index < columns - 1)[None, :]
        markers = np.concatenate((flat[inside], flat[right] + 1))
        weights = np.concatenate(
            (
                np.full(int(inside.sum()), -float(columns)),
                np.full(int(right.sum()), float(columns)),
            )
        )
        diff = np.bincount(markers, weights=weights, minlength=rows * columns).astype(np.float32)
        diff[0] += bands * columns
        diff[1:columns] += 1.0
        summed = cv2.integral(diff.reshape(rows, columns), sdepth=cv2.CV_32F)
        index: npt.NDArray[np.intp] = summed[1:, 1:].astype(np.intp)
        return index

    def sampling_maps(self, pose: Pose) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """The atlas coordinates of every pixel of the frame, two (H, 2W) float32 maps."""
        bands = self.columns.bands(pose)
        index = self._band_index(bands.tops)
        flat = bands.coeffs.reshape(COEFFS, -1)
        map_x = np.take(flat[1], index)
        map_x *= self._w_row
        map_x += np.take(flat[0], index)
        map_y = np.take(flat[3], index)
        map_y *= self._w_row
        map_y += np.take(flat[2], index)
        rise = np.take(flat[4], index)
        rise *= self._y_row
        map_y += rise
        return map_x, map_y

    def sample(
        self, map_x: npt.NDArray[np.float32], map_y: npt.NDArray[np.float32]
    ) -> npt.NDArray[np.uint8]:
        """Bilinear samples of the atlas at (H, 2W) maps: the (H, 2W, 3) BGR frame."""
        fixed_xy, fixed_frac = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        image = cv2.remap(
            self.atlas.image,
            fixed_xy,
            fixed_frac,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return np.asarray(image, np.uint8)

    def render(self, pose: Pose) -> npt.NDArray[np.uint8]:
        """The stereo frame seen from robot pose ``pose``.

        Returns
        -------
        (H, 2W, 3) uint8
            Left eye in columns ``0..W-1``, right eye in ``W..2W-1``, BGR.
        """
        return self.sample(*self.sampling_maps(pose))

    def depth_left(self, pose: Pose) -> npt.NDArray[np.float32]:
        """Truth: depth along the left eye's optical axis in mm, shape (H, W), ``inf`` at
        the backdrop."""
        bands = self.columns.bands(pose, with_depth=True)
        if bands.depth is None:
            raise RuntimeError("the band stage returned no depth table")
        index = self._band_index(bands.tops)
        flat = bands.depth.reshape(2, -1)
        z = np.take(flat[1], index) * self._w_row
        z += np.take(flat[0], index)
        left: npt.NDArray[np.float32] = np.ascontiguousarray(z[:, : self.model.width])
        return left

    def eye_origins(self, pose: Pose) -> Array:
        """World positions (2, 2) of the left and right eyes' optical centres, in mm."""
        origins, _ = self.columns.rays(pose)
        result: Array = origins[[0, self.model.width]]
        return result
