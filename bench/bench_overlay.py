"""Benchmark: how truthfully each fusion method colours the obstacles, against the simulator.

Both methods side by side, ``thesis`` (equal strips, lowest edges) and ``camera`` (the camera
model), with the demo's options (``tools/demo.toml``) in ``colors`` mode, on the built-in
scenes ``lab``, ``desk_2m_a`` and ``corridor``, each over a drive of ``--poses`` poses. The
frames go through JPEG as the server sends them. The truth is the renderer's depth of the
left eye, turned into 3D points by the camera intrinsics and the head's offset:

- precision: the share of coloured pixels whose true point lies at a horizontal range from
  the robot's centre within 15 % (at least 150 mm) of the distance its colour stands for;
- floor share: coloured pixels whose true point is under 30 mm above the floor;
- recall: the share of obstacle pixels (true point 30 to 500 mm above the floor, range under
  ``max_laser_dist_mm``, at or below ``map_top_px``) that are coloured.

The per-frame cost is the fusion of one eye (colors+lines), thesis beside camera, on the same
frames, in CPU time of one thread. Targets for camera: precision >= 95 %, floor share <= 2 %,
recall >= 80 %, cost <= the thesis's. Writes ``bench/results/bench_overlay.json``; exits 1 on
a miss.

    .venv/bin/python bench/bench_overlay.py [--poses N] [--scene NAME ...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from _results import write

from client.fusion import FusionOptions, Mode, laser_colour_map, red_to_distance
from client.fusion.edges import fusion_edges
from client.fusion.frame import fuse_frame
from client.fusion.options import Registration
from client.fusion.overlay import _colour_mask, obstacle_bases
from client.fusion.registered import EyeGeometry, bearing_view, obstacle_bands, stereo_trim
from protocol.camera import EyeSide, StereoHeadModel
from protocol.resources import Move
from server.config import load_settings
from server.head import published_camera_model
from server.sim.sources import open_sim

ROOT = Path(__file__).resolve().parent.parent
SCENES = ("lab", "desk_2m_a", "corridor")
DRIVE = (
    Move.FORWARD,
    Move.FORWARD,
    Move.LEFT,
    Move.FORWARD,
    Move.FORWARD,
    Move.RIGHT,
    Move.RIGHT,
    Move.FORWARD,
    Move.FORWARD,
    Move.LEFT,
    Move.FORWARD,
    Move.FORWARD,
    Move.RIGHT,
    Move.FORWARD,
)
SERVER_JPEG_QUALITY = 80
REPEATS = 7
FLOOR_MM = 30.0
OBSTACLE_TOP_MM = 500.0
RANGE_SHARE = 0.15
RANGE_MIN_MM = 150.0
TARGETS = {"precision": 0.95, "floor": 0.02, "recall": 0.80}
METHODS = (Registration.THESIS, Registration.CAMERA)
Mask = npt.NDArray[np.bool_]
Floats = npt.NDArray[np.float64]


@dataclass
class Tally:
    """Pixel counts of one method, summed over frames."""

    coloured: int = 0
    precise: int = 0
    floor: int = 0
    obstacle: int = 0
    found: int = 0
    costs_ms: list[float] = field(default_factory=list)

    def add(self, other: Tally) -> None:
        self.coloured += other.coloured
        self.precise += other.precise
        self.floor += other.floor
        self.obstacle += other.obstacle
        self.found += other.found
        self.costs_ms += other.costs_ms

    def figures(self) -> dict[str, float]:
        return {
            "precision": self.precise / max(self.coloured, 1),
            "floor": self.floor / max(self.coloured, 1),
            "recall": self.found / max(self.obstacle, 1),
        }


def truth(depth: npt.NDArray[np.float32], model: StereoHeadModel) -> tuple[Floats, Floats]:
    """Per pixel of the left eye: the true point's horizontal range from the robot's centre
    and its height above the floor (``inf``/``nan`` at the backdrop)."""
    eye = model.left
    height, width = depth.shape
    z = depth.astype(np.float64)
    right = (np.arange(width)[None, :] - eye.cx) / eye.fx * z
    down = (np.arange(height)[:, None] - eye.cy) / eye.fy * z
    ahead = model.head_forward_mm + z
    left = model.eye_left_mm(EyeSide.LEFT) - right
    with np.errstate(invalid="ignore"):
        ranges = np.hypot(ahead, left)
        up = model.head_height_mm - down
    return ranges, up


def thesis_colours(
    eye: npt.NDArray[np.uint8], samples: npt.NDArray[np.int64], options: FusionOptions
) -> tuple[Mask, Floats]:
    """The pixels the thesis's method colours and the distance each colour stands for."""
    edges = fusion_edges(eye, options)
    colour_map = laser_colour_map(samples, eye.shape[1], options)
    base_row, _ = obstacle_bases(edges, options.map_top_px)
    mask = _colour_mask(edges, base_row, colour_map, options)
    distance = red_to_distance(colour_map.red, options.min_laser_dist_mm, options.max_laser_dist_mm)
    return mask, np.broadcast_to(distance, mask.shape)


def camera_colours(
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    samples: npt.NDArray[np.int64],
    options: FusionOptions,
    model: StereoHeadModel,
) -> tuple[Mask, Floats]:
    """The pixels the registered method colours and the distance each colour stands for."""
    eye = EyeGeometry.of(model, EyeSide.LEFT)
    bands = obstacle_bands(bearing_view(samples, eye), eye, options)
    bands = stereo_trim(
        bands, left, right, eye, other_cx=model.right.cx, baseline_mm=model.baseline_mm
    )
    mask = bands.mask(left.shape[0]) & bands.coloured[None, :]
    distance = red_to_distance(bands.red, options.min_laser_dist_mm, options.max_laser_dist_mm)
    return mask, np.broadcast_to(distance, mask.shape)


def measure(
    mask: Mask, distance: Floats, ranges: Floats, up: Floats, options: FusionOptions
) -> Tally:
    with np.errstate(invalid="ignore"):
        allowed = np.maximum(RANGE_SHARE * distance, RANGE_MIN_MM)
        precise = np.abs(ranges - distance) <= allowed
        floor = up < FLOOR_MM
        obstacle = (up >= FLOOR_MM) & (up <= OBSTACLE_TOP_MM) & (ranges < options.max_laser_dist_mm)
    obstacle[: options.map_top_px] = False
    return Tally(
        coloured=int(mask.sum()),
        precise=int((mask & precise).sum()),
        floor=int((mask & floor).sum()),
        obstacle=int(obstacle.sum()),
        found=int((obstacle & mask).sum()),
    )


def jpeg_round_trip(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, SERVER_JPEG_QUALITY])
    if not ok:
        raise SystemExit("bench_overlay: a frame did not encode")
    return np.asarray(cv2.imdecode(data, cv2.IMREAD_COLOR), dtype=np.uint8)


def fusion_ms(
    stereo: npt.NDArray[np.uint8],
    samples: npt.NDArray[np.int64],
    options: FusionOptions,
    model: StereoHeadModel,
    repeats: int = 3,
) -> float:
    """The least CPU time of one fusion on this thread over ``repeats`` (OpenCV on one thread:
    steady on a shared machine, where the wall clock is not)."""
    best = float("inf")
    for _ in range(repeats):
        started = time.thread_time()
        fuse_frame(stereo, samples, options, model)
        best = min(best, time.thread_time() - started)
    return best * 1000.0


def run_scene(scene: str, poses: int, base: FusionOptions) -> dict[Registration, Tally]:
    rig = open_sim(scene, seed=0, fps=None)
    model = published_camera_model(load_settings(), rig.camera)
    if model is None:
        raise SystemExit("bench_overlay: the simulator published no camera model")
    colors = {m: base.model_copy(update={"registration": m, "mode": Mode.COLORS}) for m in METHODS}
    full = {m: base.model_copy(update={"registration": m}) for m in METHODS}
    tallies = {m: Tally() for m in METHODS}
    moves = (None, *DRIVE)
    for move in moves[:poses]:
        if move is not None:
            rig.robot.step(move)
        stereo = jpeg_round_trip(rig.robot.render_stereo())
        samples = np.asarray(rig.robot.laser_scan().samples, dtype=np.int64)
        ranges, up = truth(rig.robot.depth_left_mm(), model)
        left, right = stereo[:, : model.left.width], stereo[:, model.left.width :]
        found = {
            Registration.THESIS: thesis_colours(left, samples, colors[Registration.THESIS]),
            Registration.CAMERA: camera_colours(
                left, right, samples, colors[Registration.CAMERA], model
            ),
        }
        for method in METHODS:
            tally = measure(*found[method], ranges, up, colors[method])
            tally.costs_ms.append(fusion_ms(stereo, samples, full[method], model, REPEATS))
            tallies[method].add(tally)
    rig.close()
    return tallies


def row(name: str, tallies: dict[Registration, Tally]) -> str:
    cells = []
    for method in METHODS:
        f = tallies[method].figures()
        cells.append(f"{f['precision']:6.1%} {f['floor']:6.1%} {f['recall']:6.1%}")
    return f"{name:10s} | " + " | ".join(cells)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_overlay.py", description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=12, help="poses per scene (>= 10)")
    parser.add_argument("--scene", action="append", choices=SCENES, help="scenes (default all)")
    parser.add_argument("--config", type=Path, default=ROOT / "tools" / "demo.toml")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    fusion = tomllib.loads(args.config.read_text(encoding="utf-8")).get("fusion", {})
    base = FusionOptions(**fusion)
    scenes = args.scene or list(SCENES)
    print(
        f"bench_overlay: {len(scenes)} scenes x {args.poses} poses, options {args.config.name}, "
        "colors mode, one core"
    )
    print(f"{'':10s} | {'thesis (baseline)':^20s} | {'camera':^20s}")
    print(f"{'scene':10s} | " + " | ".join([f"{'prec':>6s} {'floor':>6s} {'recall':>6s}"] * 2))
    total = {m: Tally() for m in METHODS}
    for scene in scenes:
        tallies = run_scene(scene, args.poses, base)
        print(row(scene, tallies), flush=True)
        for method in METHODS:
            total[method].add(tallies[method])
    print(row("all", total))
    costs = {m: statistics.median(total[m].costs_ms) for m in METHODS}
    ratio = costs[Registration.CAMERA] / costs[Registration.THESIS]
    thesis_ms, camera_ms = costs[Registration.THESIS], costs[Registration.CAMERA]
    print(
        f"per-frame fusion (one eye, colors+lines, median): thesis {thesis_ms:.2f} ms "
        f"(baseline), camera {camera_ms:.2f} ms, ratio {ratio:.2f}"
    )
    figures = total[Registration.CAMERA].figures()
    met = (
        figures["precision"] >= TARGETS["precision"]
        and figures["floor"] <= TARGETS["floor"]
        and figures["recall"] >= TARGETS["recall"]
        and ratio <= 1.0
    )
    print(
        f"targets for camera: precision >= {TARGETS['precision']:.0%}, floor share <= "
        f"{TARGETS['floor']:.0%}, recall >= {TARGETS['recall']:.0%}, cost <= thesis: "
        f"{'met' if met else 'NOT met'}"
    )
    thesis = total[Registration.THESIS].figures()
    write(
        "bench_overlay",
        figure=f"camera: precision {figures['precision']:.1%}, floor share {figures['floor']:.1%}, "
        f"recall {figures['recall']:.1%}; {camera_ms:.2f} ms per eye",
        baseline=f"thesis: precision {thesis['precision']:.1%}, floor share {thesis['floor']:.1%}, "
        f"recall {thesis['recall']:.1%}; {thesis_ms:.2f} ms per eye (cost ratio {ratio:.2f})",
        target=f"camera precision >= {TARGETS['precision']:.0%}, floor share <= "
        f"{TARGETS['floor']:.0%}, recall >= {TARGETS['recall']:.0%}, cost <= thesis",
        met=met,
        figures={
            "scenes": ", ".join(scenes),
            "poses per scene": args.poses,
            **{f"camera {name}": round(value, 4) for name, value in figures.items()},
            "camera ms per eye": round(camera_ms, 3),
            "cost ratio camera / thesis": round(ratio, 3),
        },
        baselines={
            **{f"thesis {name}": round(value, 4) for name, value in thesis.items()},
            "thesis ms per eye": round(thesis_ms, 3),
        },
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
