"""Benchmark: one stereo scan of a 640x480 pair, rectification included, on one core.

Beside it, in the same run, the whole frame the ordinary way: both eyes rectified in full,
then block-matched in full with the same matcher. Pairs: the real chessboard pair
``left01``/``right01`` with the calibration of its set (distortion, so a real remap), when
the data is there, and a synthetic textured pair on the simulator's ideal head. Targets:
scan median <= 3 ms, >= 10x faster than the full frame (StereoBM; SGBM is shown beside it
without a target). Writes ``bench/results/bench_stereo_speed.json``; exits 1 on a miss.

    .venv/bin/python bench/bench_stereo_speed.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from _results import write

from server.sources.base import CameraModel, StereoFrame
from server.stereo.calibration import calibrate_chessboard, expand_images
from server.stereo.scan import ScanConfig, StereoScanner

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("MORDUC_DATA", ROOT.parent / "shared" / "data"))
TARGET_MS = 3.0
TARGET_RATIO = 10.0
SIM_CAMERA = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, 120.0)


def _ms(work: Callable[[], object]) -> float:
    """The CPU time of ``work`` on this thread (OpenCV on one thread): what a scan costs a
    core, steady on a machine whose other load stretches the wall clock."""
    start = time.thread_time()
    work()
    return (time.thread_time() - start) * 1000.0


def interleaved_ms(
    scan: Callable[[], object], full: Callable[[], object], repeats: int
) -> tuple[float, float]:
    """Median times of ``scan`` and ``full``, timed in alternation so load swings hit both."""
    scan(), full()  # warm up (allocations, first-call dispatch)
    scan_times: list[float] = []
    full_times: list[float] = []
    for index in range(repeats):
        scan_times.append(_ms(scan))
        if index % 10 == 0:
            full_times.append(_ms(full))
    return statistics.median(scan_times), statistics.median(full_times)


def synthetic_pair() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    texture = cv2.GaussianBlur((rng.random((480, 720, 3)) * 255).astype(np.uint8), (0, 0), 1.0)
    return texture[:, 40:680].copy(), texture[:, 60:700].copy()  # 20 px disparity


def pairs() -> list[tuple[str, StereoScanner, np.ndarray, np.ndarray]]:
    out = []
    board = DATA / "stereo" / "opencv_chessboard_stereo_calib"
    if board.is_dir():
        result = calibrate_chessboard(
            expand_images(str(board / "left*.jpg")), expand_images(str(board / "right*.jpg"))
        )
        left = np.asarray(cv2.imread(str(board / "left01.jpg")), np.uint8)
        right = np.asarray(cv2.imread(str(board / "right01.jpg")), np.uint8)
        scanner = StereoScanner(result.calibration.rectify(), ScanConfig())
        out.append(("chessboard (real calibration, remap)", scanner, left, right))
    else:
        print(f"(no chessboard set under {board}: real pair skipped)")
    left, right = synthetic_pair()
    out.append(("synthetic (ideal head)", StereoScanner.from_camera_model(SIM_CAMERA), left, right))
    return out


def full_frame_work(
    scanner: StereoScanner, left: np.ndarray, right: np.ndarray
) -> Callable[[], object]:
    """Both eyes rectified in full, then the same matcher over the whole frame."""
    rect, cfg = scanner.rectification, scanner.config
    matcher: cv2.StereoBM | cv2.StereoSGBM
    if cfg.matcher == "bm":
        matcher = cv2.StereoBM.create(cfg.num_disparities, cfg.block_size)
    else:
        area = cfg.block_size**2
        matcher = cv2.StereoSGBM.create(
            0, cfg.num_disparities, cfg.block_size, P1=8 * area, P2=32 * area
        )

    def work() -> object:
        grey = [
            cv2.cvtColor(rect.rectify(image, eye), cv2.COLOR_BGR2GRAY)
            for eye, image in enumerate((left, right))
        ]
        return matcher.compute(grey[0], grey[1])

    return work


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--repeats", type=int, default=200, help="timed scans per pair")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"OpenCV {cv2.__version__}, threads {cv2.getNumThreads()}, 640x480 per eye")
    print(f"{'pair':38} {'matcher':>7} {'scan ms':>8} {'full ms':>8} {'ratio':>6}  targets")
    failures = 0
    figures: dict[str, float] = {}
    baselines: dict[str, float] = {}
    for name, base, left, right in pairs():
        frame = StereoFrame(image=np.hstack([left, right]), stamp=0.0)
        for matcher in ("bm", "sgbm"):
            scanner = StereoScanner(base.rectification, replace(base.config, matcher=matcher))
            scan_ms, full_ms = interleaved_ms(
                partial(scanner.scan, frame), full_frame_work(scanner, left, right), args.repeats
            )
            ratio = full_ms / scan_ms
            if matcher == "bm":
                ok = scan_ms <= TARGET_MS and ratio >= TARGET_RATIO
                failures += not ok
                verdict = f"<= {TARGET_MS:g} ms, >= {TARGET_RATIO:g}x: {'ok' if ok else 'MISSED'}"
            else:
                verdict = "(SGBM option, no target)"
            print(f"{name:38} {matcher:>7} {scan_ms:8.3f} {full_ms:8.2f} {ratio:6.1f}  {verdict}")
            figures[f"{name} {matcher}: scan ms"] = round(scan_ms, 3)
            figures[f"{name} {matcher}: ratio"] = round(ratio, 1)
            baselines[f"{name} {matcher}: full frame ms"] = round(full_ms, 2)
    bm_ms = [v for k, v in figures.items() if k.endswith("bm: scan ms") and "sgbm" not in k]
    bm_ratio = [v for k, v in figures.items() if k.endswith(" bm: ratio")]
    bm_full = [v for k, v in baselines.items() if k.endswith(" bm: full frame ms")]
    write(
        "bench_stereo_speed",
        figure=f"StereoBM scan {max(bm_ms):.2f} ms at worst over {len(bm_ms)} pairs, "
        f"{min(bm_ratio):.1f}x the full frame at least",
        baseline=f"the whole frame rectified and matched: {min(bm_full):.1f}-{max(bm_full):.1f} ms",
        target=f"scan median <= {TARGET_MS:g} ms and >= {TARGET_RATIO:g}x the full frame",
        met=not failures,
        figures=figures,
        baselines=baselines,
        notes="" if len(bm_ms) > 1 else "the real chessboard pair was not found (MORDUC_DATA)",
    )
    raise SystemExit(1 if failures else 0)


if __name__ == "__main__":
    main()
