"""Benchmark: simulated stereo frames (640x480 per eye) and LMS200 scans per second, one core.

Every frame and scan is from a new pose along a seeded walk through the scene, so nothing is
cached. Beside the figures, in the same run: the 30 Hz camera loop's need (target: at least
60 stereo frames/s, 2x that need), a per-column Python loop that fills the same sampling
maps band by band (outputs compared), the LMS200's own 75 scans/s, and a per-beam Python
loop ray caster (outputs compared). Last, how the per-frame cost grows with the image:
for 320x240, 640x480 and 1280x960 per eye, the median render (the server's capture), its
stereo JPEG encode, and the client's fusion of that JPEG (decode, Canny and fusion of the
left eye, encode), CPU time of one thread, a new pose each. Every rate is per second of one
thread's CPU time (steady on a shared machine, where the wall clock is not). Writes
``bench/results/bench_sim.json``; exits 1 on a miss.

    .venv/bin/python bench/bench_sim.py [--scene lab] [--seconds 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from _results import write

from client.fusion import FusionOptions, fuse_stereo
from client.pipeline import decode_jpeg
from commandline.runtime import keep_frame_buffers
from server.images import encode_jpeg
from server.sim import PlacementError, Pose, SimRobot
from server.sim.render import CameraSpec, StereoRenderer

CAMERA_LOOP_HZ = 30.0
TARGET_FPS = 60.0
LMS200_HZ = 75.0
SIZES = ((320, 240), (640, 480), (1280, 960))
DEMO = Path(__file__).resolve().parent.parent / "tools" / "demo.toml"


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
    bands = renderer.columns.bands(pose)
    tops, table = bands.tops, bands.coeffs
    model = renderer.model
    rows = model.height
    y = (np.arange(rows, dtype=np.float64) - model.cy) / model.fy
    y_row, w_row = y.astype(np.float32)[:, None], (1.0 / y).astype(np.float32)[:, None]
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
    """Calls per CPU second of ``call(pose)`` over ``items`` (cycled) for about ``seconds``."""
    done = 0
    started = time.thread_time()
    while True:
        call(items[done % len(items)])
        done += 1
        elapsed = time.thread_time() - started
        if elapsed >= seconds and done >= 10:
            return done / elapsed, done


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def median_ms(call: Callable[[int], object], count: int) -> float:
    """The median CPU time of ``call(i)`` for ``i`` in ``range(count)`` (steady on a busy
    machine, where wall time is not)."""
    times = []
    for index in range(count):
        t0 = time.thread_time()
        call(index)
        times.append((time.thread_time() - t0) * 1000.0)
    return statistics.median(times)


def size_costs(
    scene: str, width: int, height: int, frames: int, options: FusionOptions
) -> tuple[float, float, float, float]:
    """Median render, encode and fusion ms and the JPEG's KB for one image size."""
    robot = SimRobot(scene, seed=0, camera=CameraSpec(width=width, height=height))
    poses = walk(robot, frames, seed=2)
    lasers = []
    for pose in poses:
        robot.move_to(pose)
        lasers.append(robot.laser_scan().samples)
    images = [robot.renderer.render(p) for p in poses]
    jpegs = [encode_jpeg(image, 80) for image in images]
    render = median_ms(lambda i: robot.renderer.render(poses[i]), frames)
    encode = median_ms(lambda i: encode_jpeg(images[i], 80), frames)

    def fusion(i: int) -> None:
        fused = fuse_stereo(decode_jpeg(jpegs[i], "bench"), lasers[i], options)
        cv2.imencode(".jpg", fused.image, [cv2.IMWRITE_JPEG_QUALITY, 85])

    size_kb = statistics.median(len(j) for j in jpegs) / 1024.0
    return render, encode, median_ms(fusion, frames), size_kb


def cost_by_size(scene: str, frames: int) -> dict[str, float]:
    """Median render, server encode and client fusion per frame, for each image size."""
    demo = tomllib.loads(DEMO.read_text(encoding="utf-8"))
    options = FusionOptions(**{**demo["fusion"], "eye": "left"})
    print(
        f"per-frame cost by size (median CPU ms over {frames} poses, 1 thread; fusion: decode "
        "the stereo JPEG, Canny and fusion of the left eye, encode at 85)"
    )
    print(f"{'per eye':>9} {'render':>7} {'encode':>7} {'JPEG KB':>7} {'fusion':>7}")
    figures: dict[str, float] = {}
    for width, height in SIZES:
        render, encode, fuse, size_kb = size_costs(scene, width, height, frames, options)
        print(
            f"{f'{width}x{height}':>9} {render:>7.2f} {encode:>7.2f} {size_kb:>7.0f} {fuse:>7.2f}"
        )
        size = f"{width}x{height} per eye"
        figures |= {
            f"{size}: render ms": round(render, 2),
            f"{size}: encode ms": round(encode, 2),
            f"{size}: JPEG KB": round(size_kb),
            f"{size}: fusion ms": round(fuse, 2),
        }
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scene", default="lab", help="built-in scene name or .toml path")
    parser.add_argument("--seconds", type=float, default=3.0, help="time per timed loop")
    parser.add_argument("--reference-frames", type=int, default=3)
    parser.add_argument("--size-frames", type=int, default=20, help="poses per image size")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    keep_frame_buffers()  # as the client's command line does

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
        t0 = time.thread_time()
        renderer.render(pose)
        per_frame.append((time.thread_time() - t0) * 1000.0)

    slow = []
    for pose in poses[: args.reference_frames]:
        t0 = time.thread_time()
        ref_x, ref_y = column_loop_maps(renderer, pose)
        reference_frame = renderer.sample(ref_x, ref_y)
        slow.append(time.thread_time() - t0)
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
        t0 = time.thread_time()
        expected = naive_ranges(robot, pose)
        naive.append(time.thread_time() - t0)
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
    sizes = cost_by_size(args.scene, args.size_frames)
    met = fps >= TARGET_FPS
    write(
        "bench_sim",
        figure=f"{fps:.0f} stereo frames/s ({model.width}x{model.height} per eye, one core), "
        f"{scans_per_s:,.0f} laser scans/s",
        baseline=f"the {CAMERA_LOOP_HZ:g} Hz camera loop ({fps / CAMERA_LOOP_HZ:.1f}x); "
        f"per-column Python loop {slow_fps:.1f} frames/s ({fps / slow_fps:.0f}x); "
        f"per-beam loop {naive_per_s:.0f} scans/s ({scans_per_s / naive_per_s:.0f}x)",
        target=f">= {TARGET_FPS:g} stereo frames/s on one core",
        met=met,
        figures={
            "scene": robot.scene.name,
            "stereo frames/s": round(fps, 1),
            "median ms per frame": round(statistics.median(per_frame), 2),
            "laser scans/s": round(scans_per_s),
            **sizes,
        },
        baselines={
            "camera loop Hz": CAMERA_LOOP_HZ,
            "per-column loop frames/s": round(slow_fps, 2),
            "per-beam loop scans/s": round(naive_per_s, 1),
            "LMS200 scans/s": LMS200_HZ,
        },
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
