"""End to end: the client against the simulated Morduc server on 127.0.0.1."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import pytest

from client.cli import main
from client.fusion import FusionOptions
from client.output import INDEX_NAME
from server.process import SimulatedServer
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]


demo: Any = load_module(REPO / "tools" / "demo.py")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def simulated_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatedServer]:
    log = tmp_path_factory.mktemp("server") / "server.log"
    server = SimulatedServer("lab", log_path=log)
    server.start()
    yield server
    server.stop()


def test_run_fuses_the_simulated_robot_s_frames(
    simulated_server: SimulatedServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "run",
            "--url",
            simulated_server.url,
            "--moves",
            "fow,fow,lft,none,rgh",
            "--rate",
            "5",
            "--out",
            str(out),
            "--eye",
            "both",
        ]
    )
    assert code == 0
    records = [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]
    moved = [
        "datilaserandimg.fow.jpg",
        "datilaserandimg.fow.jpg",
        "datilaserandimg.lft.jpg",
        "datilaserandimg.jpg",
        "datilaserandimg.rgh.jpg",
    ]
    # A move's reply is always a frame captured after it; the still frame is a repeat (and
    # not written) only when a loaded server captured nothing new in the 200 ms since.
    if "1 repeated frames skipped" in capsys.readouterr().out:
        moved.remove("datilaserandimg.jpg")
    assert [r["resource"] for r in records] == moved
    assert all(r["augmented"] and r["laser"]["count"] == 181 for r in records)
    xs = [r["odometry"]["x_mm"] for r in records]
    assert xs[1] > xs[0] > -1  # the robot drove forward
    image = cv2.imread(str(out / "frame_000001.jpg"))
    width, height = records[0]["size"]
    assert image.shape == (height, width, 3)
    # Something in the lab is near enough to be fused.
    assert any(r["obstacles"] for r in records)
    for record in records:
        for obstacle in record["obstacles"]:
            assert obstacle["distance_mm"] == obstacle["laser_min_mm"]  # the laser's, unquantised
            assert obstacle["label"] == f"{obstacle['laser_min_mm']} mm"


@pytest.mark.parametrize(("eye", "width"), [("anaglyph", 640), ("side-by-side", 1280)])
def test_run_shows_the_stereoscopic_choices(
    simulated_server: SimulatedServer,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    eye: str,
    width: int,
) -> None:
    out = tmp_path / eye
    args = ["run", "--url", simulated_server.url, "--moves", "none,lft", "--rate", "5"]
    assert main([*args, "--out", str(out), "--eye", eye]) == 0
    records = [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]
    assert records and all(record["size"] == [width, 480] for record in records)
    for record in records:
        spans = sorted(sorted(o["bearings_deg"]) for o in record["obstacles"])
        assert all(a[1] < b[0] for a, b in itertools.pairwise(spans)), spans
        assert all(set(o["eyes"]) <= {"left", "right"} and o["eyes"] for o in record["obstacles"])
    capsys.readouterr()


def test_record_then_replay_gives_the_same_frames(
    simulated_server: SimulatedServer, tmp_path: Path
) -> None:
    recorded = tmp_path / "rec"
    assert (
        main(
            [
                "record",
                "--url",
                simulated_server.url,
                "--moves",
                "lft,rgh,lft",  # each move's reply is a fresh frame, however loaded the server
                "--out",
                str(recorded),
            ]
        )
        == 0
    )
    files = sorted(recorded.glob("*.http"))
    assert len(files) == 3
    assert all(f.read_bytes().startswith(b"HTTP/1.1 200 OK\r\n") for f in files)
    assert main(["replay", str(recorded), "--out", str(tmp_path / "replay")]) == 0
    records = [
        json.loads(line) for line in (tmp_path / "replay" / INDEX_NAME).read_text().splitlines()
    ]
    assert len(records) == 3 and all(r["augmented"] for r in records)


@pytest.mark.slow
def test_a_scripted_drive_without_a_rate_stays_within_the_server_s_move_rate(
    simulated_server: SimulatedServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    moves = ",".join(["lft", "rgh"] * 12)  # more moves than the server's burst of 10
    code = main(["record", "--url", simulated_server.url, "--moves", moves, "--out", str(tmp_path)])
    assert code == 0
    summary = capsys.readouterr().out
    assert "wrote 24 replies" in summary and "0 429/503 retries" in summary, summary


def test_demo_options_are_valid_and_the_drive_is_about_60_frames() -> None:
    config = tomllib.loads(demo.DEMO_CONFIG.read_text(encoding="utf-8"))
    FusionOptions(**config["fusion"])
    assert 55 <= len(demo.DRIVE) <= 65
    assert demo.drive_moves(3) == "fow,fow,fow"
    assert demo.drive_moves(len(demo.DRIVE) + 2).endswith("none,none")


def test_demo_writes_every_mode_and_says_what_to_try_next(tmp_path: Path) -> None:
    # As make demo runs it: the script by its path, from anywhere.
    done = subprocess.run(
        [sys.executable, str(REPO / "tools" / "demo.py"), "--out", str(tmp_path), "--frames", "3"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=110,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    for mode in ("colors+lines", "lines", "colors"):
        assert len(list((tmp_path / mode).glob("frame_*.jpg"))) == 3
    lines = done.stdout.splitlines()
    assert "demo: the augmented images are in" in lines
    assert lines[-1] == "  .venv/bin/morduc-client teleguide --url http://127.0.0.1:8080"
    assert lines[-2] == "  .venv/bin/morduc-server --scene lab --port 8080 &"
