"""The scene as numpy arrays, and the vectorised geometry the sensors and the drive need.

Walls and box sides become vertical segments with a height (for the laser and the bumpers);
boxes stay oriented rectangles (for the camera, which needs where a ray enters and leaves a
box). All functions take many rays or segments at once; none loops over rays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.sim.scene import Scene

Array = npt.NDArray[np.float64]
EPS = 1e-9


@dataclass(frozen=True, slots=True)
class WorldGeometry:
    """Vertical obstacle faces and boxes of a scene, in mm.

    Attributes
    ----------
    seg_start, seg_end : (N, 2)
        Every vertical face: the walls first, then each box's four sides.
    seg_height : (N,)
        The height of each face.
    wall_count : int
        How many of the segments are walls.
    box_centre : (B, 2)
    box_half : (B, 2)
        Half the box size along its own x and y axes.
    box_cos, box_sin, box_height : (B,)
    """

    seg_start: Array
    seg_end: Array
    seg_height: Array
    wall_count: int
    box_centre: Array
    box_half: Array
    box_cos: Array
    box_sin: Array
    box_height: Array

    @classmethod
    def from_scene(cls, scene: Scene) -> WorldGeometry:
        """Compile the walls and boxes of ``scene``."""
        starts: list[tuple[float, float]] = [w.start_mm for w in scene.walls]
        ends: list[tuple[float, float]] = [w.end_mm for w in scene.walls]
        heights: list[float] = [w.height_mm for w in scene.walls]
        for box in scene.boxes:
            corners = box.corners_mm()
            for i in range(4):
                starts.append(corners[i])
                ends.append(corners[(i + 1) % 4])
                heights.append(box.height_mm)
        yaw = np.radians([b.yaw_deg for b in scene.boxes])
        return cls(
            seg_start=np.asarray(starts, np.float64).reshape(-1, 2),
            seg_end=np.asarray(ends, np.float64).reshape(-1, 2),
            seg_height=np.asarray(heights, np.float64),
            wall_count=len(scene.walls),
            box_centre=np.asarray([b.centre_mm for b in scene.boxes], np.float64).reshape(-1, 2),
            box_half=np.asarray([b.size_mm for b in scene.boxes], np.float64).reshape(-1, 2) / 2,
            box_cos=np.cos(yaw),
            box_sin=np.sin(yaw),
            box_height=np.asarray([b.height_mm for b in scene.boxes], np.float64),
        )


def cross2(a: Array, b: Array) -> Array:
    """The z component of the cross product of 2-vectors along the last axis."""
    result: Array = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return result


def ray_segment_hits(
    origins: Array, directions: Array, seg_start: Array, seg_end: Array
) -> tuple[Array, Array]:
    """Where rays cross segments.

    Parameters
    ----------
    origins : (R, 2) or (2,)
    directions : (R, 2)
        Not necessarily unit: ``t`` is in multiples of the direction.
    seg_start, seg_end : (N, 2)

    Returns
    -------
    t : (R, N)
        Ray parameter of the crossing, ``inf`` where the ray misses or runs parallel.
    s : (R, N)
        Position of the crossing along the segment, 0 at its start and 1 at its end.
    """
    edge = (seg_end - seg_start)[None, :, :]
    rel = seg_start[None, :, :] - np.broadcast_to(origins, directions.shape)[:, None, :]
    d = directions[:, None, :]
    denom = cross2(d, edge)
    safe = np.where(np.abs(denom) < EPS, np.nan, denom)
    t = cross2(rel, edge) / safe
    s = cross2(rel, d) / safe
    hit = (t > EPS) & (s >= 0.0) & (s <= 1.0)
    return np.where(hit, t, np.inf), s


def ray_box_hits(
    origins: Array, directions: Array, geometry: WorldGeometry
) -> tuple[Array, Array, Array, Array, Array]:
    """Where rays enter and leave each box (the 2-D slab method in box coordinates).

    Parameters
    ----------
    origins, directions : (R, 2)

    Returns
    -------
    t_in, t_out : (R, B)
        Ray parameters of entry and exit, ``inf`` where the ray misses the box.
    perimeter : (R, B)
        Entry point as mm along the box's side perimeter, counter-clockwise from its (-x, -y)
        corner (the side texture's horizontal coordinate).
    local_origin, local_direction : (R, B, 2)
        The ray in box coordinates (for texturing the top).
    """
    rel = origins[:, None, :] - geometry.box_centre[None, :, :]
    cos, sin = geometry.box_cos[None, :], geometry.box_sin[None, :]
    local_o = np.stack(
        (cos * rel[..., 0] + sin * rel[..., 1], -sin * rel[..., 0] + cos * rel[..., 1]), axis=-1
    )
    dx, dy = directions[:, None, 0], directions[:, None, 1]
    local_d = np.stack((cos * dx + sin * dy, -sin * dx + cos * dy), axis=-1)
    safe_d = np.where(np.abs(local_d) < EPS, EPS, local_d)
    half = geometry.box_half[None, :, :]
    t1 = (-half - local_o) / safe_d
    t2 = (half - local_o) / safe_d
    near = np.minimum(t1, t2)
    far = np.maximum(t1, t2)
    t_in = np.max(near, axis=-1)
    t_out = np.min(far, axis=-1)
    hit = (t_in <= t_out) & (t_in > EPS)
    entry = local_o + t_in[..., None] * local_d
    hx, hy = half[..., 0], half[..., 1]
    via_x = near[..., 0] >= near[..., 1]
    perimeter = np.where(
        via_x,
        np.where(
            local_d[..., 0] < 0,
            2 * hx + (entry[..., 1] + hy),
            4 * hx + 2 * hy + (hy - entry[..., 1]),
        ),
        np.where(
            local_d[..., 1] > 0,
            entry[..., 0] + hx,
            2 * hx + 2 * hy + (hx - entry[..., 0]),
        ),
    )
    return np.where(hit, t_in, np.inf), np.where(hit, t_out, np.inf), perimeter, local_o, local_d


def floor_exit(
    origins: Array, directions: Array, bounds: tuple[float, float, float, float]
) -> Array:
    """Ray parameter (R,) where each ray leaves the floor rectangle; 0 if it never is on it."""
    lo = np.asarray(bounds[:2])[None, :]
    hi = np.asarray(bounds[2:])[None, :]
    safe_d = np.where(np.abs(directions) < EPS, EPS, directions)
    t1 = (lo - origins) / safe_d
    t2 = (hi - origins) / safe_d
    t_exit = np.min(np.maximum(t1, t2), axis=-1)
    result: Array = np.maximum(t_exit, 0.0)
    return result


def point_segment_distance(points: Array, seg_start: Array, seg_end: Array) -> Array:
    """Distance from each point to each segment.

    Parameters
    ----------
    points : (P, 2)
    seg_start, seg_end : (N, 2)

    Returns
    -------
    (P, N)
    """
    edge = seg_end - seg_start
    length2 = np.maximum(np.einsum("ij,ij->i", edge, edge), EPS)
    rel = points[:, None, :] - seg_start[None, :, :]
    along = np.clip(np.einsum("pnk,nk->pn", rel, edge) / length2, 0.0, 1.0)
    closest = seg_start[None, :, :] + along[..., None] * edge[None, :, :]
    result: Array = np.linalg.norm(points[:, None, :] - closest, axis=-1)
    return result


def disc_sweep(
    centre: Array, motion: Array, radius: float, seg_start: Array, seg_end: Array
) -> float:
    """How far along ``motion`` a disc can go before it touches any segment.

    Parameters
    ----------
    centre : (2,)
        Start of the disc's centre, not overlapping any segment (touching is allowed).
    motion : (2,)
        The whole displacement wanted.
    radius : float
    seg_start, seg_end : (N, 2)

    Returns
    -------
    float
        The fraction in [0, 1] of ``motion`` that is free; 1 when nothing is in the way. A
        segment the disc already touches blocks only a motion towards it.
    """
    length = float(np.hypot(*motion))
    if length < EPS or len(seg_start) == 0:
        return 1.0
    edge = seg_end - seg_start
    seg_len = np.maximum(np.hypot(edge[:, 0], edge[:, 1]), EPS)
    tangent = edge / seg_len[:, None]
    normal = np.stack((-tangent[:, 1], tangent[:, 0]), axis=-1)
    # Touching now and moving closer: blocked at once.
    rel = centre[None, :] - seg_start
    along0 = np.clip(np.einsum("nk,nk->n", rel, tangent), 0.0, seg_len)
    closest = seg_start + along0[:, None] * tangent
    away = centre[None, :] - closest
    dist0 = np.hypot(away[:, 0], away[:, 1])
    touching = dist0 <= radius + 1e-6
    if np.any(touching & (np.einsum("nk,k->n", away, motion) < -EPS * length)):
        return 0.0
    candidates = [np.ones(1)]
    # The disc's rim meets a segment's interior: |signed distance| falls to radius.
    side0 = np.einsum("nk,nk->n", rel, normal)
    rate = normal @ motion
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (np.sign(side0) * radius - side0) / rate
        along = np.einsum("nk,nk->n", rel + lam[:, None] * motion[None, :], tangent)
        ok = (~touching) & (side0 * rate < 0) & (lam >= 0) & (along >= 0) & (along <= seg_len)
    candidates.append(lam[ok])
    # The rim meets an end point: |centre + lam * motion - end| = radius.
    for ends in (seg_start, seg_end):
        rel_end = centre[None, :] - ends
        b = rel_end @ motion
        c = np.einsum("nk,nk->n", rel_end, rel_end) - radius**2
        disc = b * b - length**2 * c
        with np.errstate(invalid="ignore"):
            lam_end = (-b - np.sqrt(disc)) / length**2
        ok = (disc >= 0) & (lam_end >= 0) & (b < 0) & (c > 1e-6)
        candidates.append(lam_end[ok])
    return float(min(1.0, np.min(np.concatenate(candidates))))


def unit_directions(angles_rad: Array) -> Array:
    """Unit vectors (R, 2) for headings in radians."""
    return np.stack((np.cos(angles_rad), np.sin(angles_rad)), axis=-1)
