"""Benchmark: one 640x480 augmented frame, decode + Canny + fusion + encode, on one core.

The input is stereo JPEGs of two 640x480 eyes fetched from the simulated server driving
through the lab, with its camera model (``--synthetic``: drawn boxes instead, thesis only);
the left eye is augmented in colors+lines mode and encoded, by each registration: ``thesis``
(split per stage: decode, edges = grey, blur, Canny, dilation of the whole eye, fusion =
colour map, colours, lines, labels, encode; the edges timed again call by call, with Canny's
cost before it marks any edge) and ``camera`` (decode, fusion = bands, edges of the band
rows, blend, lines, labels, encode). Times are the thread's CPU time (steady on a
busy machine). The process decodes and keeps its buffers as the client does (simplejpeg,
``keep_frame_buffers``); OpenCV's ``imdecode`` of the same frames is timed beside it. Beside
them, in the same run and alternated frame by frame, a bare decode + encode of the same frames
with the same codec (target: the whole frame <= 1.5x of it), and the slow per-pixel
reference of the tests (which builds the thesis's full-size colour map and scans the edge
image one pixel at a time) on a few frames (targets: median <= 10 ms, >= 50x faster). Last,
whole processes as a user runs them (bytecode compiled once, in a first unmeasured round),
alternated: ``morduc-client replay`` of 150 recorded frames with the recording's
``camera.json`` (camera registration, the default) and with
``--registration thesis``, against two bare processes that decode, encode and write the same
files (CPU s): with OpenCV and the C library's defaults, as the issue measured it, and with
the client's decoder and buffers.

    .venv/bin/python bench/bench_fusion.py [--frames N] [--reference-frames N]
"""

from __future__ import annotations

import argparse
import itertools
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
import urllib.request
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
from _load import load_file
from _results import write

from client.fusion import Eye, FusionOptions, fuse_eye, split_stereo
from client.fusion.edges import fusion_edges
from client.fusion.frame import fuse_frame
from client.fusion.options import Registration
from commandline.runtime import keep_frame_buffers
from protocol.camera import CAMERA_MODEL_PATH, StereoHeadModel, parse_camera_model
from protocol.image import decode_jpeg

ROOT = Path(__file__).resolve().parent.parent
EYE_W, EYE_H = 640, 480
TARGET_MS = 10.0
TARGET_RATIO = 50.0
TARGET_OF_BARE = 1.5
REPLAYED_FRAMES = 150
UNREACHED = 1e9
"""A Canny threshold above any gradient of a uint8 image (inside OpenCV's int)."""
BARE_REPLAY = """
import sys
if sys.argv[3] == "client-codec":
    from commandline.runtime import keep_frame_buffers, one_blas_thread
    one_blas_thread()
    keep_frame_buffers()
    from protocol.image import decode_jpeg
    import cv2
else:
    import cv2, numpy as np
    def decode_jpeg(data):
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
from pathlib import Path
out = Path(sys.argv[2])
for i, path in enumerate(sorted(Path(sys.argv[1]).glob("*.http"))):
    raw = path.read_bytes()
    image = decode_jpeg(raw[raw.index(b"\\r\\n\\r\\n") + 4:])
    ok, jpeg = cv2.imencode(".jpg", image[:, : image.shape[1] // 2], [cv2.IMWRITE_JPEG_QUALITY, 85])
    (out / f"frame_{i:06d}.jpg").write_bytes(jpeg.tobytes())
"""


def synthetic_stereo_jpeg(seed: int) -> tuple[bytes, list[int]]:
    """A textured floor with boxes in both eyes, and a laser scan with near and far objects."""
    rng = np.random.default_rng(seed)
    eyes = []
    for shift in (0, 12):
        eye = rng.integers(40, 70, (EYE_H, EYE_W, 3), dtype=np.uint8)
        for box in range(8):
            x = int((box * 83 + seed * 17) % (EYE_W - 90)) - shift
            y = int(150 + (box * 37) % 220)
            colour = tuple(int(c) for c in rng.integers(90, 230, 3))
            cv2.rectangle(eye, (x, y), (x + 70, y + 90), colour, -1)
        eyes.append(cv2.GaussianBlur(eye, (5, 5), 0))
    ok, data = cv2.imencode(".jpg", np.hstack(eyes), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise SystemExit("bench_fusion: JPEG encode failed")
    samples = [int(v) for v in np.repeat(rng.integers(300, 4500, 19), 10)[:181]]
    samples += [8191] * (181 - len(samples))
    samples[70:75] = [8183] * 5
    return data.tobytes(), samples


def vectorised_frame(
    jpeg: bytes, laser: list[int], options: FusionOptions, stages: dict[str, list[float]]
) -> bytes:
    t0 = time.thread_time()
    stereo = decode_jpeg(jpeg)
    t1 = time.thread_time()
    left, _ = split_stereo(stereo)
    edges = fusion_edges(left, options)
    t2 = time.thread_time()
    fused = fuse_eye(left, laser, options, edges)
    t3 = time.thread_time()
    ok, out = cv2.imencode(".jpg", fused.image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    t4 = time.thread_time()
    assert ok
    record(stages, ("decode", "edges", "fusion", "encode"), (t0, t1, t2, t3, t4))
    return bytes(out.tobytes())


def edge_split(jpeg: bytes, options: FusionOptions, stages: dict[str, list[float]]) -> None:
    """The edges stage of the same frame split into its OpenCV calls (grey, blur, Canny,
    dilation), checked to give :func:`fusion_edges`'s image, and Canny again with thresholds
    no gradient reaches: what it costs before it marks any edge."""
    left, _ = split_stereo(decode_jpeg(jpeg))
    blur, dilation = options.canny_blur_px, options.edge_dilation
    t0 = time.thread_time()
    grey = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
    t1 = time.thread_time()
    smooth = cv2.GaussianBlur(grey, (blur, blur), 0) if blur > 1 else grey
    t2 = time.thread_time()
    low, high, aperture = (
        options.canny_low_threshold,
        options.canny_high_threshold,
        options.canny_aperture,
    )
    edges = cv2.Canny(smooth, low, high, apertureSize=aperture)
    t3 = time.thread_time()
    if dilation:
        edges = cv2.dilate(edges, np.ones((3, 3), np.uint8), iterations=dilation)
    t4 = time.thread_time()
    cv2.Canny(smooth, UNREACHED, UNREACHED, apertureSize=aperture)
    t5 = time.thread_time()
    if not np.array_equal(edges, fusion_edges(left, options)):
        raise SystemExit("bench_fusion: the split edges differ from fusion_edges")
    record(stages, ("grey", "blur", "Canny", "dilation"), (t0, t1, t2, t3, t4))
    stages.setdefault("Canny without edges", []).append((t5 - t4) * 1000.0)


def record(
    stages: dict[str, list[float]], names: tuple[str, ...], marks: tuple[float, ...]
) -> None:
    """Add each stage's ms (between neighbouring ``marks``) and the whole frame's."""
    for name, (start, end) in zip(names, itertools.pairwise(marks), strict=True):
        stages.setdefault(name, []).append((end - start) * 1000.0)
    stages.setdefault("frame", []).append((marks[-1] - marks[0]) * 1000.0)


def camera_frame(
    jpeg: bytes,
    laser: list[int],
    options: FusionOptions,
    model: StereoHeadModel,
    stages: dict[str, list[float]],
) -> None:
    """The same frame fused through the camera model (edges searched inside the fusion)."""
    t0 = time.thread_time()
    stereo = decode_jpeg(jpeg)
    t1 = time.thread_time()
    fused = fuse_frame(stereo, laser, options, model)
    t2 = time.thread_time()
    ok, _ = cv2.imencode(".jpg", fused.image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    t3 = time.thread_time()
    assert ok
    record(stages, ("decode", "fusion", "encode"), (t0, t1, t2, t3))


def bare_frame(jpeg: bytes, times: list[float]) -> None:
    """The same frame's decode and the encode of one eye, nothing between."""
    t0 = time.thread_time()
    stereo = decode_jpeg(jpeg)
    ok, _ = cv2.imencode(".jpg", stereo[:, : stereo.shape[1] // 2], [cv2.IMWRITE_JPEG_QUALITY, 85])
    times.append((time.thread_time() - t0) * 1000.0)
    assert ok


def opencv_decode(jpeg: bytes, times: list[float]) -> None:
    """OpenCV's decode of the same frame: the client's decoder before simplejpeg."""
    t0 = time.thread_time()
    stereo = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    times.append((time.thread_time() - t0) * 1000.0)
    assert stereo is not None


def child_cpu_s(args: list[str], bytecode: Path) -> float:
    """User + system CPU seconds of one child process run to its end, its modules' bytecode
    cached in ``bytecode`` (as an installed client's is, even where this shell writes none)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONPYCACHEPREFIX": str(bytecode)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    subprocess.run(
        args, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def replay_args(frames: Path, out: Path, *extra: str) -> list[str]:
    config = str(ROOT / "tools" / "demo.toml")
    replay = [sys.executable, "-m", "client.cli", "replay", str(frames), "--out", str(out)]
    return [*replay, "--config", config, *extra]


def whole_processes(rounds: int = 3) -> dict[str, float]:
    """Median CPU s of replaying 150 recorded frames (camera, thesis) and of the bare processes,
    alternated; ``<name>-1`` the same process over the first frame alone (its start-up and
    one frame)."""
    sources = sorted(
        p
        for scene in ("lab", "desk_2m_a")
        for p in (ROOT / "fixtures" / "replies" / scene).glob("*_datilaserandimg*.http")
    )
    runs: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="morduc-bench-fusion-") as tmp:
        folders = {"": Path(tmp) / "recorded", "-1": Path(tmp) / "one"}
        for count, frames in zip((REPLAYED_FRAMES, 1), folders.values(), strict=True):
            frames.mkdir()
            shutil.copy(ROOT / "fixtures" / "replies" / "lab" / "camera.json", frames)
            for index in range(count):
                name = f"{index + 1:06d}_datilaserandimg.jpg.http"
                shutil.copy(sources[index % len(sources)], frames / name)
        bytecode = Path(tmp) / "bytecode"
        for turn in range(-1, rounds):  # turn -1 compiles every module once, unmeasured
            for suffix, frames in folders.items():
                out = Path(tmp) / f"out{turn}{suffix}"
                out.mkdir()
                bare = [sys.executable, "-c", BARE_REPLAY, str(frames), str(out)]
                cpu = {
                    "camera": child_cpu_s(replay_args(frames, out / "camera"), bytecode),
                    "thesis": child_cpu_s(
                        replay_args(frames, out / "thesis", "--registration", "thesis"), bytecode
                    ),
                    "bare": child_cpu_s([*bare, "opencv"], bytecode),
                    "bare-codec": child_cpu_s([*bare, "client-codec"], bytecode),
                }
                if turn >= 0:
                    for name, seconds in cpu.items():
                        runs.setdefault(name + suffix, []).append(seconds)
    return {name: statistics.median(values) for name, values in runs.items()}


def per_frame_and_start(cpu: dict[str, float], name: str) -> tuple[float, float]:
    """A process's CPU ms per frame and its start-up s, from its 150-frame and 1-frame runs."""
    per_frame = (cpu[name] - cpu[name + "-1"]) / (REPLAYED_FRAMES - 1)
    return per_frame * 1000.0, cpu[name + "-1"] - per_frame


def eye_frame(
    jpeg: bytes,
    laser: list[int],
    options: FusionOptions,
    model: StereoHeadModel | None,
    times: list[float],
) -> None:
    """Decode, fusion and encode of one frame as one eye choice shows it."""
    t0 = time.thread_time()
    fused = fuse_frame(decode_jpeg(jpeg), laser, options, model)
    ok, _ = cv2.imencode(".jpg", fused.image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    times.append((time.thread_time() - t0) * 1000.0)
    assert ok


def reference_frame(
    reference: ModuleType,
    jpeg: bytes,
    laser: list[int],
    options: FusionOptions,
    stages: dict[str, list[float]],
) -> bytes:
    stereo = decode_jpeg(jpeg)
    left = np.ascontiguousarray(stereo[:, :EYE_W])
    t1 = time.thread_time()
    image, _ = reference.reference_fuse(left, laser, options)
    stages.setdefault("edges+fusion", []).append((time.thread_time() - t1) * 1000.0)
    ok, out = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return bytes(out.tobytes())


def timed_ms(func: Callable[..., bytes], *args: object) -> tuple[float, bytes]:
    started = time.thread_time()
    result = func(*args)
    return (time.thread_time() - started) * 1000.0, result


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def simulated_inputs(count: int) -> tuple[list[tuple[bytes, list[int]]], StereoHeadModel]:
    """Frames of the simulated robot driving through the lab and its camera model (server
    started and stopped)."""
    from protocol.reply import parse_reply
    from server.process import SimulatedServer

    inputs = []
    with SimulatedServer("lab") as server:
        with urllib.request.urlopen(server.url + CAMERA_MODEL_PATH, timeout=10) as response:
            model = parse_camera_model(response.read())
        for index in range(count):
            path = "/datilaserandimg.fow.jpg" if index % 2 else "/datilaserandimg.lft.jpg"
            with urllib.request.urlopen(server.url + path, timeout=10) as response:
                head = f"HTTP/1.1 {response.status} {response.reason}\r\n"
                head += "".join(f"{k}: {v}\r\n" for k, v in response.getheaders())
                reply = parse_reply(head.encode("latin-1") + b"\r\n" + response.read())
            laser = reply.laser
            if reply.image is None or laser is None:
                raise SystemExit(f"bench_fusion: {path}: no image or laser in the reply")
            inputs.append((reply.image, list(laser.samples)))
            time.sleep(0.15)  # under the server's move rate limit
    return inputs, model


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="vectorised frames timed")
    parser.add_argument("--reference-frames", type=int, default=2, help="reference frames")
    parser.add_argument(
        "--synthetic", action="store_true", help="synthetic boxes instead of the simulated lab"
    )
    parser.add_argument(
        "--no-processes",
        dest="processes",
        action="store_false",
        help="skip the whole-process replay comparison",
    )
    args = parser.parse_args()
    cv2.setNumThreads(1)
    keep_frame_buffers()
    reference = load_file(ROOT / "tests" / "client" / "fusion_reference.py")
    if args.synthetic:
        source = "synthetic boxes, default options"
        options = FusionOptions(max_line_dist_mm=4000)
        inputs = [synthetic_stereo_jpeg(seed) for seed in range(8)]
        model = None
    else:
        source = "the simulated lab, the demo's options"
        demo = tomllib.loads((ROOT / "tools" / "demo.toml").read_text(encoding="utf-8"))
        options = FusionOptions(**demo["fusion"])
        inputs, model = simulated_inputs(8)

    camera_options = options.model_copy(update={"registration": Registration.CAMERA})
    warm: dict[str, list[float]] = {}
    for jpeg, laser in inputs[:2]:
        vectorised_frame(jpeg, laser, options, warm)
        if model is not None:
            camera_frame(jpeg, laser, camera_options, model, warm)
    fast_stages: dict[str, list[float]] = {}
    camera_stages: dict[str, list[float]] = {}
    bare: list[float] = []
    opencv: list[float] = []
    edge_stages: dict[str, list[float]] = {}
    for i in range(args.frames):
        jpeg, laser = inputs[i % len(inputs)]
        vectorised_frame(jpeg, laser, options, fast_stages)
        bare_frame(jpeg, bare)
        edge_split(jpeg, options, edge_stages)
        opencv_decode(jpeg, opencv)
        if model is not None:
            camera_frame(jpeg, laser, camera_options, model, camera_stages)
    fast = fast_stages["frame"]
    slow_stages: dict[str, list[float]] = {}
    slow = []
    for i in range(args.reference_frames):
        jpeg, laser = inputs[i % len(inputs)]
        slow_ms, slow_jpeg = timed_ms(reference_frame, reference, jpeg, laser, options, slow_stages)
        if slow_jpeg != vectorised_frame(jpeg, laser, options, warm):
            print("bench_fusion: the vectorised frame differs from the reference", file=sys.stderr)
            return 1
        slow.append(slow_ms)

    fast_median = statistics.median(fast)
    slow_median = statistics.median(slow)
    bare_median = statistics.median(bare)
    ratio = slow_median / fast_median
    work = statistics.median(fast_stages["edges"]) + statistics.median(fast_stages["fusion"])
    stage_ratio = statistics.median(slow_stages["edges+fusion"]) / work
    print(f"input: 8 stereo frames of two 640x480 eyes from {source}")
    decode_median = statistics.median(fast_stages["decode"])
    opencv_median = statistics.median(opencv)
    print(
        f"bare decode + encode of the same frames (alternated, the baseline): median "
        f"{bare_median:.2f} ms; the decode alone {decode_median:.2f} ms (simplejpeg) against "
        f"OpenCV's imdecode {opencv_median:.2f} ms = {decode_median / opencv_median:.2f}x"
    )
    print(
        "fused 640x480 frame (decode the 1280x480 stereo JPEG + fusion + encode, 1 thread, CPU "
        f"time), target <= {TARGET_OF_BARE:g}x of the bare frame:"
    )
    print(
        f"  thesis: median {fast_median:.2f} ms, p90 {statistics.quantiles(fast, n=10)[-1]:.2f} "
        f"ms over {len(fast)} frames (target <= {TARGET_MS:g} ms "
        f"{verdict(fast_median <= TARGET_MS)}); {stage_line(fast_stages, bare_median)}"
    )
    smoothing = statistics.median(edge_stages["blur"]) + statistics.median(edge_stages["Canny"])
    print(
        "  the thesis's edges, call by call (ms): "
        + ", ".join(
            f"{name} {statistics.median(values):.2f}"
            for name, values in edge_stages.items()
            if name != "frame"
        )
        + f"; blur + Canny of the whole eye alone {smoothing / bare_median:.2f}x the bare frame"
    )
    if camera_stages:
        camera_median = statistics.median(camera_stages["frame"])
        print(
            f"  camera: median {camera_median:.2f} ms, p90 "
            f"{statistics.quantiles(camera_stages['frame'], n=10)[-1]:.2f} ms; "
            f"{stage_line(camera_stages, bare_median)}; "
            f"{camera_median / fast_median:.2f}x the thesis's frame"
        )
    print(
        f"per-pixel reference: median {slow_median:.0f} ms a frame over {len(slow)} frames "
        f"(outputs identical); vectorised {ratio:.0f}x faster per frame, target >= "
        f"{TARGET_RATIO:g}x {verdict(ratio >= TARGET_RATIO)}; {stage_ratio:.0f}x on the "
        "edges+fusion stages alone (the JPEG codec is common to both)"
    )
    eye_ms = eye_choices(inputs, camera_options if model is not None else options, model)
    left_ms = eye_ms[Eye.LEFT]
    print(
        f"eye choices ({'camera' if model is not None else 'thesis'}; decode + fusion + "
        "encode, ms): "
        + ", ".join(f"{eye.value} {ms:.2f} ({ms / left_ms:.2f}x)" for eye, ms in eye_ms.items())
    )
    figures: dict[str, object] = {
        "thesis_frame_ms": round(fast_median, 2),
        "camera_frame_ms": round(statistics.median(camera_stages["frame"]), 2)
        if camera_stages
        else None,
        "decode_ms": round(decode_median, 2),
        "opencv_decode_ms": round(opencv_median, 2),
        "reference_speedup": round(ratio, 1),
        **{f"eye_{eye.value}_frame_ms": round(ms, 2) for eye, ms in eye_ms.items()},
    }
    baselines: dict[str, object] = {"bare_frame_ms": round(bare_median, 2)}
    met = fast_median <= TARGET_MS and ratio >= TARGET_RATIO
    figure = f"thesis {fast_median:.2f} ms a frame, {ratio:.0f}x the per-pixel reference"
    baseline = f"bare decode + encode {bare_median:.2f} ms a frame"
    notes = "Whole processes skipped (--no-processes): the replay target is not judged."
    judged: bool | None = None
    if args.processes:
        cpu = whole_processes()
        print(
            "whole processes (CPU s, median of 3, alternated, start-up included, bytecode "
            "cached): "
            f"morduc-client replay of {REPLAYED_FRAMES} recorded frames with their camera.json "
            f"{cpu['camera']:.2f} s, --registration thesis {cpu['thesis']:.2f} s; against a "
            "bare decode + encode + write of the same files"
        )
        ratios = {}
        for name, what in (
            ("bare", "with OpenCV and the C library's defaults (as the issue measured)"),
            ("bare-codec", "with the client's decoder, kept buffers and one BLAS thread"),
        ):
            bare_s = cpu[name]
            camera_x, thesis_x = cpu["camera"] / bare_s, cpu["thesis"] / bare_s
            ratios[name] = (camera_x, thesis_x)
            print(
                f"  {what}: {bare_s:.2f} s; camera {camera_x:.2f}x "
                f"{verdict(camera_x <= TARGET_OF_BARE)}, thesis {thesis_x:.2f}x "
                f"{verdict(thesis_x <= TARGET_OF_BARE)}"
            )
        split = {name: per_frame_and_start(cpu, name) for name in cpu if not name.endswith("-1")}
        print(
            "  per frame (ms) and start-up (s), from the 150-frame and 1-frame runs: "
            + ", ".join(
                f"{name} {ms:.2f} ms + {start:.2f} s" for name, (ms, start) in split.items()
            )
        )
        camera_x, thesis_x = ratios["bare"]
        judged = camera_x <= TARGET_OF_BARE and thesis_x <= TARGET_OF_BARE
        met = met and judged
        figure = (
            f"replay of {REPLAYED_FRAMES} recorded frames {cpu['camera']:.2f} s CPU (camera), "
            f"{cpu['thesis']:.2f} s (thesis): {camera_x:.2f}x / {thesis_x:.2f}x the bare process; "
            + figure
        )
        codec_camera, codec_thesis = ratios["bare-codec"]
        baseline = (
            f"bare decode + encode + write of the same files {cpu['bare']:.2f} s (OpenCV's "
            f"defaults); with the client's codec and settings {cpu['bare-codec']:.2f} s "
            f"({codec_camera:.2f}x / {codec_thesis:.2f}x); " + baseline
        )
        figures |= {f"replay_{name}_cpu_s": round(cpu[name], 3) for name in ("camera", "thesis")}
        figures |= {
            f"replay_{name}_x": round(x, 3)
            for name, x in zip(("camera", "thesis"), ratios["bare"], strict=True)
        }
        figures |= {
            f"replay_{name}_x_same_codec": round(x, 3)
            for name, x in zip(("camera", "thesis"), ratios["bare-codec"], strict=True)
        }
        figures |= {f"{name}_ms_per_frame": round(ms, 2) for name, (ms, _) in split.items()} | {
            f"{name}_start_s": round(start, 3) for name, (_, start) in split.items()
        }
        baselines |= {
            "bare_cpu_s": round(cpu["bare"], 3),
            "bare_codec_cpu_s": round(cpu["bare-codec"], 3),
        }
        notes = (
            "The replay target is judged against the bare process with OpenCV's and the C "
            "library's defaults, as the issue measured it; against the bare process with the "
            "client's own codec and settings the ratio is higher (the _same_codec figures). "
            "docs/fusion.md says where the difference goes."
        )
    figures["load_average_1min"] = round(os.getloadavg()[0], 1)  # the machine is shared
    write(
        "bench_fusion",
        figure=figure,
        baseline=baseline,
        target=f"replay <= {TARGET_OF_BARE:g}x the bare process; a thesis frame <= "
        f"{TARGET_MS:g} ms; >= {TARGET_RATIO:g}x the per-pixel reference",
        met=met if judged is not None else None,
        figures=figures,
        baselines=baselines,
        notes=notes,
    )
    return 0


def eye_choices(
    inputs: list[tuple[bytes, list[int]]], options: FusionOptions, model: StereoHeadModel | None
) -> dict[Eye, float]:
    """Median ms of a frame's decode, fusion and encode as each eye choice shows it,
    alternated frame by frame."""
    chosen = (Eye.LEFT, Eye.BOTH, Eye.ANAGLYPH, Eye.SIDE_BY_SIDE)
    times: dict[Eye, list[float]] = {eye: [] for eye in chosen}
    for round_ in range(6):
        for jpeg, laser in inputs:
            for eye in chosen:
                eye_frame(jpeg, laser, options.model_copy(update={"eye": eye}), model, times[eye])
        if round_ == 0:
            times = {eye: [] for eye in chosen}  # the first round warms up
    return {eye: statistics.median(values) for eye, values in times.items()}


def stage_line(stages: dict[str, list[float]], bare_ms: float) -> str:
    """The frame's ratio to the bare frame, with its stages' medians (ms)."""
    frame = statistics.median(stages["frame"]) / bare_ms
    split = ", ".join(
        f"{name} {statistics.median(values):.2f}"
        for name, values in stages.items()
        if name != "frame"
    )
    return f"{frame:.2f}x the bare frame {verdict(frame <= TARGET_OF_BARE)} ({split})"


if __name__ == "__main__":
    sys.exit(main())
