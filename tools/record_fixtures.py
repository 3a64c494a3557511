"""Re-record the recorded-reply fixtures and the golden augmented frames (``make fixtures``).

For each scene it starts the simulated ``morduc-server`` on a free port of 127.0.0.1, drives
it with ``morduc-client record --resources ...`` (every service with no move and with each
move) and writes the raw replies to ``fixtures/replies/<scene>/``. Each recorded reply's
expected figures go to ``fixtures/replies/manifest.json``; they are read back with
``http.client`` and plain string splitting, not with the project's decoder, so the tests
compare the decoder against an independent reading. The hand-written ``legacy/`` and
``malformed/`` fixtures and their manifest entries are kept as they are.

``record`` also saves the server's ``camera.json`` beside the replies. Then the goldens:
``morduc-client replay`` of the replies in ``GOLDEN_SOURCES`` in each fusion mode, with the
demo's fusion options, into ``fixtures/golden/<mode>/`` for the thesis's registration and
``fixtures/golden/camera/<mode>/`` for the camera model's.

    .venv/bin/python tools/record_fixtures.py                 # everything
    .venv/bin/python tools/record_fixtures.py --goldens-only  # the goldens, from the replies
"""

from __future__ import annotations

import argparse
import http.client
import io
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from client import cli  # noqa: E402
from client.fusion import Mode  # noqa: E402
from client.fusion.options import Registration  # noqa: E402
from client.output import INDEX_NAME  # noqa: E402
from protocol.reply import parse_reply  # noqa: E402
from server.process import SimulatedServer  # noqa: E402

DEMO_CONFIG = REPO / "tools" / "demo.toml"
"""The demo's fusion options, which the goldens use too."""

FIXTURES = REPO / "fixtures"
REPLIES = FIXTURES / "replies"
GOLDEN = FIXTURES / "golden"
MANIFEST = REPLIES / "manifest.json"
GOLDEN_INDEX = GOLDEN / "goldens.json"

SCENES = ("lab", "desk_2m_a")
SERVER_ARGS = ("--jpeg-quality", "40", "--seed", "0", "--clock", "steps")
"""640x480 eyes (the fusion options are tuned for them), JPEG quality 40 to keep the size down,
and the step clock: TickCount, Date and each scan follow the drive, so an unchanged project
re-records the same bytes."""
SERVICES = ("stereo.jpg", "laser.jpg", "laserimg.jpg", "laser.txt", "datilaserandimg.jpg")
MOVES = ("fow", None, "lft", "rgh", "bak")
"""The moves of one round of the drive (``None``: no move)."""
ADVANCE_STEPS = 2
"""Forward steps between rounds, as ``laser.fow.txt`` (small), so the rounds see nearer views."""
GOLDEN_SOURCES = (
    "lab/000019_datilaserandimg.jpg.http",
    "lab/000026_datilaserandimg.lft.jpg.http",
    "desk_2m_a/000033_datilaserandimg.rgh.jpg.http",
)
GOLDEN_JPEG_QUALITY = 85
NO_RETURN_CODES = range(8183, 8192)
LASER_BEARINGS = (0, 45, 90, 135, 180)


def drive() -> list[str]:
    """The resources requested in each scene, in order: five rounds of the five services.

    In round ``r`` service ``i`` gets move ``MOVES[(i + r) % 5]`` (a Latin square), so
    every service is recorded with no move and with each move once; between rounds the
    robot drives ``ADVANCE_STEPS`` steps ahead.
    """
    resources: list[str] = []
    for round_ in range(len(MOVES)):
        if round_:
            resources += ["laser.fow.txt"] * ADVANCE_STEPS
        for index, name in enumerate(SERVICES):
            move = MOVES[(index + round_) % len(MOVES)]
            service, ext = name.rsplit(".", 1)
            resources.append(f"{service}.{move}.{ext}" if move else name)
    return resources


class _BytesSocket:
    """Just enough of a socket for :class:`http.client.HTTPResponse`."""

    def __init__(self, data: bytes) -> None:
        self._data = data

    def makefile(self, mode: str) -> io.BufferedReader:
        return io.BufferedReader(io.BytesIO(self._data))


def independent_reading(data: bytes, resource: str) -> dict[str, Any]:
    """What a recorded reply carries, read with ``http.client`` and ``str.split`` only."""
    response = http.client.HTTPResponse(_BytesSocket(data))  # type: ignore[arg-type]
    response.begin()
    body = response.read()
    entry: dict[str, Any] = {
        "file": "",
        "kind": "recorded",
        "resource": resource,
        "status": response.status,
        "content_type": response.getheader("Content-Type"),
        "body_bytes": len(body),
        "motion": response.getheader("X-Morduc-Motion"),
        "odometry": None,
        "laser": None,
        "image_size": None,
        "error": None,
    }
    server = response.getheader("Server") or ""
    if server.startswith("Morduc/"):
        tick, x, y, theta, collisions, minlas = server.split("/", 1)[1].split("\\")
        entry["odometry"] = {
            "tick_count_ms": int(tick),
            "x_mm": float(x),
            "y_mm": float(y),
            "theta_deg": float(theta),
            "collisions": int(collisions),
            "min_laser_mm": int(minlas),
        }
    data_line = response.getheader("Data")
    if data_line is None and entry["content_type"] == "text/plain":
        data_line = body.decode("ascii")
    if data_line is not None:
        samples = [int(word) for word in data_line.strip().split("/")[1:-1]]
        valid = [s for s in samples if s not in NO_RETURN_CODES]
        entry["laser"] = {
            "count": len(samples),
            "min_mm": min(valid) if valid else None,
            "no_return": len(samples) - len(valid),
            "sum_mm": sum(samples),
            "at": {str(b): samples[b] for b in LASER_BEARINGS},
        }
    if entry["content_type"] == "image/jpeg":
        image = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise SystemExit(f"a recorded {resource} body does not decode as a JPEG")
        entry["image_size"] = [int(image.shape[1]), int(image.shape[0])]
    return entry


def _cross_check(path: Path, entry: dict[str, Any]) -> None:
    """Fail loudly if the project's decoder reads a fresh recording differently."""
    reply = parse_reply(path.read_bytes())
    odometry = reply.odometry
    laser = reply.laser
    ours_odometry = odometry.to_dict() if odometry is not None else None
    if ours_odometry is not None:
        del ours_odometry["bumpers"]
    ours_laser = laser.summary() if laser is not None else None
    theirs_laser = entry["laser"]
    if theirs_laser is not None:
        theirs_laser = {k: theirs_laser[k] for k in ("count", "min_mm", "no_return")}
    if ours_odometry != entry["odometry"] or ours_laser != theirs_laser:
        raise SystemExit(f"{path}: the decoder and http.client disagree; not writing fixtures")


def record_scene(scene: str) -> list[dict[str, Any]]:
    """Record the drive in ``scene`` into ``fixtures/replies/<scene>/``; its manifest entries."""
    out = REPLIES / scene
    if out.exists():
        shutil.rmtree(out)
    with (
        tempfile.TemporaryDirectory() as tmp,
        SimulatedServer(scene, log_path=Path(tmp) / "server.log", extra_args=SERVER_ARGS) as server,
    ):
        code = cli.main(
            [
                "record",
                "--url",
                server.url,
                "--resources",
                ",".join(drive()),
                "--out",
                str(out),
                "--max-errors",
                "0",
            ]
        )
    if code != 0:
        raise SystemExit(f"morduc-client record failed in scene {scene} (exit {code})")
    index = [json.loads(line) for line in (out / "record.jsonl").read_text().splitlines()]
    (out / "record.jsonl").unlink()
    if len(index) != len(drive()):
        raise SystemExit(
            f"scene {scene}: {len(index)} replies recorded of {len(drive())} asked for"
        )
    entries = []
    for line in index:
        path = out / line["file"]
        entry = independent_reading(path.read_bytes(), line["resource"])
        entry["file"] = f"{scene}/{line['file']}"
        _cross_check(path, entry)
        entries.append(entry)
    return entries


def write_manifest(recorded: list[dict[str, Any]]) -> None:
    """Replace the recorded entries of the manifest, keep the hand-written ones."""
    kept: list[dict[str, Any]] = []
    about = "Every fixture under fixtures/replies with its resource and expected outcome."
    if MANIFEST.exists():
        old = json.loads(MANIFEST.read_text(encoding="utf-8"))
        about = old.get("about", about)
        kept = [e for e in old["fixtures"] if e.get("kind") != "recorded"]
    manifest = {"about": about, "fixtures": recorded + kept}
    MANIFEST.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")


GOLDEN_FOLDERS = {Registration.THESIS: "", Registration.CAMERA: "camera/"}
"""Where each registration's goldens go under ``fixtures/golden/``: the thesis's at the top."""


def record_goldens() -> None:
    """The client's augmented frames of ``GOLDEN_SOURCES`` in each registration and mode, as
    replay writes them (``camera`` with the ``camera.json`` recorded beside the replies)."""
    if GOLDEN.exists():
        shutil.rmtree(GOLDEN)
    goldens: list[dict[str, Any]] = []
    for registration, folder in GOLDEN_FOLDERS.items():
        for mode in Mode:
            with tempfile.TemporaryDirectory() as tmp:
                code = cli.main(
                    [
                        "replay",
                        *(str(REPLIES / source) for source in GOLDEN_SOURCES),
                        "--out",
                        tmp,
                        "--config",
                        str(DEMO_CONFIG),
                        "--registration",
                        registration.value,
                        "--mode",
                        mode.value,
                        "--jpeg-quality",
                        str(GOLDEN_JPEG_QUALITY),
                        "--max-errors",
                        "0",
                    ]
                )
                if code != 0:
                    raise SystemExit(
                        f"morduc-client replay failed in {registration.value} {mode.value} "
                        f"(exit {code})"
                    )
                (GOLDEN / f"{folder}{mode.value}").mkdir(parents=True, exist_ok=True)
                records = (Path(tmp) / INDEX_NAME).read_text(encoding="utf-8").splitlines()
                for source, line in zip(GOLDEN_SOURCES, records, strict=True):
                    record = json.loads(line)
                    name = source.replace("/", "_").removesuffix(".http")
                    golden = f"{folder}{mode.value}/{name}"
                    shutil.copyfile(Path(tmp) / record["file"], GOLDEN / golden)
                    goldens.append(
                        {
                            "source": source,
                            "registration": registration.value,
                            "mode": mode.value,
                            "golden": golden,
                            "size": record["size"],
                            "obstacles": record["obstacles"],
                            "out_of_view": record["out_of_view"],
                        }
                    )
    index = {
        "about": "Augmented frames of morduc-client replay, one per source reply, "
        "registration and mode, with the obstacles its frames.jsonl record lists.",
        "config": DEMO_CONFIG.relative_to(REPO).as_posix(),
        "jpeg_quality": GOLDEN_JPEG_QUALITY,
        "goldens": goldens,
    }
    GOLDEN_INDEX.write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(prog="tools/record_fixtures.py", description=__doc__)
    parser.add_argument(
        "--goldens-only", action="store_true", help="only remake the goldens from the replies"
    )
    args = parser.parse_args(argv)
    if not args.goldens_only:
        recorded: list[dict[str, Any]] = []
        for scene in SCENES:
            print(f"record_fixtures: recording scene {scene}", flush=True)
            recorded += record_scene(scene)
        write_manifest(recorded)
    print("record_fixtures: writing the goldens", flush=True)
    record_goldens()
    total = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    print(f"record_fixtures: fixtures/ holds {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
