"""Source faults: a camera that goes away gives 503 on image services, then recovers."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from .conftest import MakeClient


def write_frames(folder: Path, count: int = 3) -> None:
    rng = np.random.default_rng(7)
    for i in range(count):
        frame = rng.integers(0, 255, (120, 320, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"frame_{i:03d}.jpg"), frame)


async def test_camera_gone_is_503_on_images_while_laser_answers(
    make_client: MakeClient, tmp_path: Path
) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    write_frames(frames)
    client = await make_client(camera=f"file:{frames}/*.jpg")
    assert (await client.get("/stereo.jpg")).status == 200
    shutil.rmtree(frames)
    for _ in range(50):
        response = await client.get("/datilaserandimg.jpg")
        if response.status == 503:
            break
        await asyncio.sleep(0.05)
    assert response.status == 503
    assert response.content_type == "text/plain"
    assert "camera unavailable" in await response.text()
    assert (await client.get("/laser.txt")).status == 200
    assert (await client.get("/laser.jpg")).status == 200
    frames.mkdir()
    write_frames(frames)
    for _ in range(60):
        response = await client.get("/stereo.jpg")
        if response.status == 200:
            break
        await asyncio.sleep(0.05)
    assert response.status == 200


def run_server(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.slow
def test_bad_setting_stops_start_up_with_one_line() -> None:
    proc = run_server("--port", "70000")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "morduc-server: bad setting port=70000: Input should be less than or equal to 65535"
    ]


@pytest.mark.slow
def test_unknown_source_stops_start_up_with_one_line() -> None:
    proc = run_server("--camera", "webcam", "--port", "0")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "unknown camera 'webcam'; use sim, v4l2:N, v4l2:N,M or file:PATH" in proc.stderr


@pytest.mark.slow
def test_missing_camera_file_stops_start_up(tmp_path: Path) -> None:
    proc = run_server("--camera", f"file:{tmp_path}/none.mp4", "--port", "0")
    assert proc.returncode == 2
    assert "not found" in proc.stderr and "Traceback" not in proc.stderr


def test_config_file_and_environment(tmp_path: Path) -> None:
    from server.config import load_settings

    config = tmp_path / "robot.toml"
    config.write_text('scene = "corridor"\nport = 9001\nstep_mm = 50\n')
    import os

    os.environ["MORDUC_PORT"] = "9002"
    try:
        settings = load_settings(config, step_mm=None, scene="empty")
    finally:
        del os.environ["MORDUC_PORT"]
    assert (settings.scene, settings.port, settings.step_mm) == ("empty", 9002, 50.0)


@pytest.mark.slow
def test_non_finite_settings_are_refused() -> None:
    proc = run_server("--move-rate", "inf")
    assert proc.returncode == 2
    assert "bad setting move_rate=" in proc.stderr and "finite" in proc.stderr


@pytest.mark.slow
def test_fused_with_stereo_as_its_primary_names_the_forms() -> None:
    proc = run_server("--laser", "fused:stereo", "--port", "0")
    assert proc.returncode == 2
    assert "use fused, fused:sim or fused:lms200:<pyserial URL>" in proc.stderr
