"""Benchmark: simulated stereo frames (640x480 per eye) and LMS200 scans per second, one core.

Every frame and scan is from a new pose along a seeded walk through the scene, so nothing is
cached. Beside the figures, in the same run: the 30 Hz camera loop's need (target: at least
60 stereo frames/s, 2x that need), a per-column Python loop that fills the same sampling
maps band by band (outputs compared), the LMS200's own 75 scans/s, and a per-beam Python
loop ray caster (outputs compared).

    .venv/bin/python bench/bench_sim.py [--scene lab] [--seconds 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt

from server.sim import PlacementError, Pose, SimRobot
from server.sim.render import StereoRenderer

CAMERA_LOOP_HZ = 30.0
TARGET_FPS = 60.0
LMS200_HZ = 75.0


def walk(robot: SimRobot, count: int, seed: int) -> list[Pose]:
    """``count`` free poses on a seeded random walk from the scene's start."""
    rng = np.random.default_rng(seed)
    pose = robot.scene.start
    poses: list[Pose] = []
    while len(poses) < count:
        heading = pose.theta_deg + float(rng.normal(0.0, 25.0))
        step = float(rng.uniform(50.0, 250.0))
        candidate = Pose(
            x_mm=pose.x_mm + step * math.cos(math.radians(heading)),
            y_mm=pose.y_mm + step * math.sin(math.radians(heading)),
            theta_deg=heading,
        )
        try:
            robot.move_to(candidate)
        except PlacementError:
            pose = Pose(x_mm=pose.x_mm, y_mm=pose.y_mm, theta_deg=pose.theta_deg + 150.0)
            continue
        pose = candidate
        poses.append(pose)
    robot.move_to(robot.scene.start)
    return poses


def column_loop_maps(
    renderer: StereoRenderer, pose: Pose
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Reference: the sampling maps filled by a Python loop over columns and their bands."""
    tops, table = renderer.column_bands(pose)
    y_row, w_row = renderer.row_terms()
    rows = renderer.model.height
    map_x = np.empty((rows, tops.shape[1]), np.float32)
    map_y = np.empty_like(map_x)
    edges = np.clip(np.ceil(tops), 0, rows).astype(int)
    for column in range(tops.shape[1]):
        below = rows
        for band in range(tops.shape[0]):
            top = int(edges[band, column])
            if top < below:
                a, b, c, d, e = table[:, band, column]
                span = slice(top, below)
                map_x[span, column] = b * w_row[span, 0] + a
                map_y[span, column] = d * w_row[span, 0] + c + e * y_row[span, 0]
            below = min(below, top)
    return map_x, map_y


def naive_ranges(robot: SimRobot, pose: Pose) -> npt.NDArray[np.float64]:
    """Reference: each of the 181 beams against each face, in Python loops."""
    scanner = robot.scanner
    origin = scanner.origin(pose)
    geometry = robot.renderer.geometry
    out = np.full(181, np.inf)
    for index in range(181):
        angle = pose.theta_rad + math.radians(index - 90)
        dx, dy = math.cos(angle), math.sin(angle)
        for a, b, h in zip(geometry.seg_start, geometry.seg_end, geometry.seg_height, strict=True):
            if h <= scanner.height_mm:
                continue
            ex, ey = b[0] - a[0], b[1] - a[1]
            denom = dx * ey - dy * ex
            if abs(denom) < 1e-9:
                continue
            rx, ry = a[0] - origin[0], a[1] - origin[1]
            t = (rx * ey - ry * ex) / denom
            s = (rx * dy - ry * dx) / denom
            if t > 1e-9 and 0.0 <= s <= 1.0:
                out[index] = min(out[index], t)
    return out


def rate(seconds: float, call: Callable[[Pose], object], items: list[Pose]) -> tuple[float, int]:
    """Calls per second of ``call(pose)`` over ``items`` (cycled) for about ``seconds``."""
    done = 0
    started = time.perf_counter()
    while True:
        call(items[done % len(items)])
        done += 1
        elapsed = time.perf_counter() - started
        if elapsed >= seconds and done >= 10:
            return done / elapsed, done


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scene", default="lab", help="built-in scene name or .toml path")
    parser.add_argument("--seconds", type=float, default=3.0, help="time per timed loop")
    parser.add_argument("--reference-frames", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)

    setup = time.perf_counter()
    robot = SimRobot(args.scene, seed=0)
    setup_s = time.perf_counter() - setup
    renderer = robot.renderer
    poses = walk(robot, 500, seed=1)
    model = renderer.model
    for pose in poses[:5]:
        renderer.render(pose)

    fps, frames = rate(args.seconds, renderer.render, poses)
    per_frame = []
    for pose in poses[:60]:
        t0 = time.perf_counter()
        renderer.render(pose)
        per_frame.append((time.perf_counter() - t0) * 1000.0)

    slow = []
    for pose in poses[: args.reference_frames]:
        t0 = time.perf_counter()
        ref_x, ref_y = column_loop_maps(renderer, pose)
        reference_frame = renderer.sample(ref_x, ref_y)
        slow.append(time.perf_counter() - t0)
        fast_x, fast_y = renderer.sampling_maps(pose)
        if not (np.allclose(ref_x, fast_x, atol=1e-3) and np.allclose(ref_y, fast_y, atol=1e-3)):
            print("bench_sim: the vectorised maps differ from the column loop's", file=sys.stderr)
            return 1
        difference = np.abs(reference_frame.astype(int) - renderer.render(pose).astype(int))
        if difference.max() > 1:
            print("bench_sim: the frames differ from the column loop's", file=sys.stderr)
            return 1
    slow_fps = 1.0 / statistics.median(slow)

    def scan(pose: Pose) -> None:
        robot.scanner.scan(pose, np.random.default_rng(0))

    scans_per_s, scans = rate(min(args.seconds, 1.5), scan, poses)
    naive = []
    for pose in poses[:10]:
        t0 = time.perf_counter()
        expected = naive_ranges(robot, pose)
        naive.append(time.perf_counter() - t0)
        if not np.allclose(expected, robot.scanner.true_ranges_mm(pose), rtol=1e-9):
            print("bench_sim: the vectorised ranges differ from the beam loop's", file=sys.stderr)
            return 1
    naive_per_s = 1.0 / statistics.median(naive)

    print(
        f"scene {robot.scene.name}: {len(robot.scene.walls)} walls, {len(robot.scene.boxes)} "
        f"boxes; atlas {renderer.atlas.image.shape[1]}x{renderer.atlas.image.shape[0]}, "
        f"set-up {setup_s:.2f} s"
    )
    print(
        f"stereo frames ({model.width}x{model.height} per eye, 1 thread, a new pose each): "
        f"{fps:.0f} frames/s over {frames} frames (median {statistics.median(per_frame):.2f} ms,"
        f" p90 {statistics.quantiles(per_frame, n=10)[-1]:.2f} ms); "
        f"{fps / CAMERA_LOOP_HZ:.1f}x the {CAMERA_LOOP_HZ:g} Hz camera loop's need, target >= "
        f"{TARGET_FPS:g} frames/s {verdict(fps >= TARGET_FPS)}"
    )
    print(
        f"per-column Python loop filling the same maps: {slow_fps:.1f} frames/s over "
        f"{len(slow)} frames (same maps and frames); vectorised {fps / slow_fps:.0f}x faster"
    )
    print(
        f"laser scans (181 beams, noise and codes): {scans_per_s:.0f} scans/s over {scans}; "
        f"{scans_per_s / LMS200_HZ:.0f}x the LMS200's {LMS200_HZ:g} Hz; per-beam Python loop "
        f"{naive_per_s:.0f} scans/s (same ranges), vectorised {scans_per_s / naive_per_s:.0f}x"
    )
    return 0 if fps >= TARGET_FPS else 1


if __name__ == "__main__":
    sys.exit(main())
