"""Benchmark: accuracy of the stereo-derived scan, beside the paper's figures.

1. The simulator's three paper scenes (objects on a desk at about 2 m, twice, and 1 m), a
   few poses each: median absolute range error relative to the true range, for obstacles
   up to 2.33 m (target <= 2 %; the paper: "fluctuates around 5 %") and up to 1.35 m
   (target <= 1.5 %; the paper: around 3 %), for each of the four reducers, with our
   settings and with the paper's. Truth: the renderer's depth at the scan row.
2. Like the paper's figure 6: the distribution of stereo-minus-LMS200 differences per
   scene (the simulator's noisy LMS200, the stereo scan re-projected into its frame).
3. The real Middlebury pairs (aloe, cones): the scan row's disparity within 1 px of the
   truth for >= 90 % of the bearings with known truth and a range.

Beside our settings, the paper's settings in the same run are the baseline. Writes
``bench/results/bench_stereo_accuracy.json``; exits 1 on a miss.

    .venv/bin/python bench/bench_stereo_accuracy.py
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from _results import write

from server.sim.robot import SimRobot
from server.sim.scene import Pose
from server.sources.base import CameraModel, StereoFrame
from server.stereo.evaluate import evaluate_disparity, read_disparity
from server.stereo.scan import REDUCERS, ScanConfig, StereoScanner, column_yaw
from server.stereo.source import reframe

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("MORDUC_DATA", ROOT.parent / "shared" / "data"))
# scene -> (obstacle range limit m, target, the paper's figure)
SCENES = {
    "desk_2m_a": (2.33, 0.02, 0.05),
    "desk_2m_b": (2.33, 0.02, 0.05),
    "desk_1m": (1.35, 0.015, 0.03),
}
POSES = [(0.0, 0.0, 0.0), (0.0, 0.0, 8.0), (0.0, 0.0, -8.0), (-150.0, 100.0, 3.0)]
NUM_DISPARITIES = 96  # the sim head (f B = 46 px m) then matches down to 0.48 m
TARGET_WITHIN = 0.90
REAL = {
    "aloe": ("opencv_aloe_middlebury2006", "aloeL.jpg", "aloeR.jpg", "aloeGT.png", 256),
    "cones": ("pandora_cones_middlebury2003", "left.png", "right.png", "disp_left.tif", 64),
}


def settings() -> dict[str, ScanConfig]:
    return {
        "ours": ScanConfig(num_disparities=NUM_DISPARITIES),
        "paper": ScanConfig.paper(num_disparities=NUM_DISPARITIES),
        "ours, whole px": ScanConfig(num_disparities=NUM_DISPARITIES, subpixel=False),
    }


def sim_views(scene: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]]:
    """Per pose: the stereo frame, the true depth (mm), the LMS200 scan, the eye's offset."""
    robot = SimRobot(scene, seed=7)
    views = []
    for x, y, theta in POSES:
        pose = Pose(x_mm=x, y_mm=y, theta_deg=theta)
        robot.set_pose(pose)
        eye = robot.renderer.eye_origins(pose)[0] - np.array([x, y])
        c, s = math.cos(-pose.theta_rad), math.sin(-pose.theta_rad)
        offset = (c * eye[0] - s * eye[1], s * eye[0] + c * eye[1])
        views.append(
            (robot.render_stereo(), robot.depth_left_mm(), robot.laser_scan().array(), offset)
        )
    return views


def sim_accuracy(failures: list[str], found: dict[str, dict[str, float]]) -> None:
    camera: CameraModel = SimRobot("desk_1m").camera_model
    print(
        f"1. range error on the simulator's paper scenes ({len(POSES)} poses each), "
        f"median |error| / range, [bearings]"
    )
    header = f"{'scene':10} {'limit':>6} {'settings':15}" + "".join(f"{m:>14}" for m in REDUCERS)
    print(header + f"{'target':>8} {'paper':>7}")
    figure6: dict[str, dict[str, np.ndarray]] = {}
    for scene, (limit, target, paper) in SCENES.items():
        views = sim_views(scene)
        for label, base in settings().items():
            cells = []
            for method in REDUCERS:
                scanner = StereoScanner.from_camera_model(camera, replace(base, method=method))
                yaw = column_yaw(scanner.columns, camera.fx, camera.cx)
                errors, seen, total = [], 0, 0
                differences = []
                for image, depth, lms, offset in views:
                    scan = scanner.scan(StereoFrame(image=image, stamp=0.0))
                    truth = depth[scanner.scan_row, scanner.columns] / np.cos(yaw) / 1000.0
                    ranges = scan.array()
                    near = truth <= limit
                    measured = near & np.isfinite(ranges)
                    total += int(near.sum())
                    seen += int(measured.sum())
                    errors.append(np.abs(ranges[measured] - truth[measured]) / truth[measured])
                    stereo = reframe(scan, offset).array()
                    both = (stereo < 8183) & (lms < 8183) & (lms <= limit * 1000)
                    differences.append((stereo - lms)[both])
                error = float(np.median(np.concatenate(errors)))
                cells.append(f"{error:7.2%} [{seen:3d}/{total:3d}]")
                if label in ("ours", "paper"):
                    found[label][f"{scene} {method}: median |error| / range, %"] = round(
                        100 * error, 3
                    )
                if label == "ours":
                    figure6.setdefault(scene, {})[method] = np.concatenate(differences)
                    if error > target:
                        failures.append(f"{scene} {method}: {error:.2%} > {target:.1%}")
            print(
                f"{scene:10} {limit:5.2f}m {label:15}"
                + "".join(f"{c:>14}" for c in cells)
                + f"{target:8.1%} {paper:6.0%}"
            )
    print()
    print(
        "2. stereo minus LMS200 (mm, sim LMS200 with noise; ours; the paper's figure 6 "
        "centres near 100 mm at 2 m, 60 mm at 1 m)"
    )
    print(
        f"{'scene':10} {'reducer':8} {'n':>4} {'p5':>7} {'p25':>7} {'median':>7} "
        f"{'p75':>7} {'p95':>7} {'median |d|':>10}"
    )
    for scene, by_method in figure6.items():
        for reducer, diff in by_method.items():
            p5, p25, p50, p75, p95 = np.percentile(diff, [5, 25, 50, 75, 95])
            print(
                f"{scene:10} {reducer:8} {diff.size:4d} {p5:7.0f} {p25:7.0f} {p50:7.0f} "
                f"{p75:7.0f} {p95:7.0f} {np.median(np.abs(diff)):10.0f}"
            )


def real_accuracy(failures: list[str], found: dict[str, dict[str, float]]) -> None:
    print()
    print(
        "3. real pairs: scan-row disparity within 1 px of the truth (bearings with known "
        "truth and a range; coverage in brackets), rows every 20 px"
    )
    print(f"{'pair':6} {'settings':8}" + "".join(f"{m:>16}" for m in REDUCERS) + f"{'target':>8}")
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    for name, (folder, left_name, right_name, truth_name, disparities) in REAL.items():
        base = DATA / "stereo" / folder
        if not base.is_dir():
            print(f"{name:6} (no data under {base})")
            continue
        left = np.asarray(cv2.imread(str(base / left_name), cv2.IMREAD_GRAYSCALE), np.uint8)
        right = np.asarray(cv2.imread(str(base / right_name), cv2.IMREAD_GRAYSCALE), np.uint8)
        truth = read_disparity(base / truth_name)
        height, width = left.shape
        focal = width / 2 / math.tan(0.84)  # uncalibrated: spread the window over the image
        camera = CameraModel(width, height, focal, focal, (width - 1) / 2, (height - 1) / 2, 100.0)
        for label, config in (("ours", ScanConfig()), ("paper", ScanConfig.paper())):
            cells = []
            for method in REDUCERS:
                good = reported = known = 0
                for row in range(30, height - 30, 20):
                    scanner = StereoScanner.from_camera_model(
                        camera,
                        replace(
                            config,
                            method=method,
                            scan_row=row,
                            num_disparities=disparities,
                            range_min=0.0,
                            range_max=1e6,
                        ),
                    )
                    summary = evaluate_disparity(scanner, left, right, truth).summary()
                    known += summary["known"]
                    reported += summary["reported"]
                    good += round(summary["within"] * summary["reported"])
                within = good / reported
                cells.append(f"{within:6.1%} [{reported / known:5.1%}]")
                found[label][f"{name} {method}: within 1 px, %"] = round(100 * within, 1)
                if label == "ours" and within < TARGET_WITHIN:
                    failures.append(f"{name} {method}: {within:.1%} < {TARGET_WITHIN:.0%}")
            print(
                f"{name:6} {label:8}" + "".join(f"{c:>16}" for c in cells) + f"{TARGET_WITHIN:8.0%}"
            )


def main() -> None:
    cv2.setNumThreads(1)
    failures: list[str] = []
    found: dict[str, dict[str, float]] = {"ours": {}, "paper": {}}
    sim_accuracy(failures, found)
    real_accuracy(failures, found)
    print()
    print("targets met" if not failures else "MISSED: " + "; ".join(failures))
    ours, paper = found["ours"], found["paper"]
    errors = [v for k, v in ours.items() if "error" in k]
    within = [v for k, v in ours.items() if "within" in k]
    real = f"; real pairs {min(within):.1f}-{max(within):.1f}% within 1 px" if within else ""
    write(
        "bench_stereo_accuracy",
        figure=f"simulator: median range error {min(errors):.2f}-{max(errors):.2f}% of range "
        f"over the scenes and reducers{real}",
        baseline="the paper's settings in the same run: "
        f"{min(v for k, v in paper.items() if 'error' in k):.2f}-"
        f"{max(v for k, v in paper.items() if 'error' in k):.2f}% "
        "(the paper itself: ~5% at 2 m, ~3% at 1 m)",
        target=f"<= 2% (2 m scenes), <= 1.5% (1 m), real pairs >= {TARGET_WITHIN:.0%} within 1 px",
        met=not failures,
        figures=ours,
        baselines=paper,
        notes="; ".join(failures) if within else "the real pairs were not found (MORDUC_DATA)",
    )
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
