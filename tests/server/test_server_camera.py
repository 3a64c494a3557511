"""``/camera.json``: the simulator's model, a real head's from --calib and the mounting flags."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocol.camera import (
    CameraModelError,
    StereoHeadModel,
    build_camera_model,
    parse_camera_model,
)
from server.sim.render import CameraSpec
from server.sources.base import CameraModel
from server.stereo.calibration import StereoCalibration, save_calibration

from .conftest import MakeClient


async def test_the_simulator_publishes_its_head(make_client: MakeClient) -> None:
    client = await make_client(scene="lab")
    response = await client.get("/camera.json")
    assert response.status == 200
    assert response.content_type == "application/json"
    model = parse_camera_model(await response.read())
    expected = CameraSpec().model()
    assert (model.left.width, model.left.height) == (640, 480)
    assert model.left.fx == pytest.approx(expected.fx)
    assert model.left.fy == pytest.approx(expected.fy)
    assert (model.left.cx, model.left.cy) == (expected.cx, expected.cy)
    assert model.right == model.left
    assert model.baseline_mm == 120.0
    assert model.head_forward_mm == 100.0
    assert model.head_height_mm == 1000.0
    assert model.laser_height_mm == 300.0
    status = await (await client.get("/status.json")).json()
    assert StereoHeadModel.model_validate(status["camera_model"]) == model
    page = await (await client.get("/")).text()
    assert 'href="/camera.json"' in page


async def test_the_mounting_flags_move_the_simulated_head(make_client: MakeClient) -> None:
    client = await make_client(
        scene="empty", head_forward_mm=150.0, head_height_mm=800.0, laser_height_mm=250.0
    )
    model = parse_camera_model(await (await client.get("/camera.json")).read())
    assert (model.head_forward_mm, model.head_height_mm, model.laser_height_mm) == (
        150.0,
        800.0,
        250.0,
    )


def _calibration(tmp_path: Path) -> Path:
    path = tmp_path / "head.yaml"
    model = CameraModel(
        width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0, baseline_mm=90.0
    )
    save_calibration(StereoCalibration.from_camera_model(model), path)
    return path


async def test_a_real_head_from_calib_and_the_mounting(
    make_client: MakeClient, tmp_path: Path
) -> None:
    client = await make_client(
        scene="empty",
        calib=_calibration(tmp_path),
        head_forward_mm=80.0,
        head_height_mm=650.0,
        laser_height_mm=200.0,
    )
    model = parse_camera_model(await (await client.get("/camera.json")).read())
    assert (model.left.width, model.left.height, model.left.fx) == (320, 240, 300.0)
    assert (model.left.cx, model.left.cy) == (160.0, 120.0)
    assert model.baseline_mm == pytest.approx(90.0)
    assert (model.head_forward_mm, model.head_height_mm, model.laser_height_mm) == (
        80.0,
        650.0,
        200.0,
    )


async def test_calib_without_the_mounting_is_a_404_naming_the_flags(
    make_client: MakeClient, tmp_path: Path
) -> None:
    client = await make_client(scene="empty", calib=_calibration(tmp_path), head_height_mm=650.0)
    response = await client.get("/camera.json")
    assert response.status == 404
    body = await response.text()
    assert "--head-forward-mm" in body and "--laser-height-mm" in body
    assert "--head-height-mm" not in body
    status = await (await client.get("/status.json")).json()
    assert status["camera_model"] is None


def test_the_schema_refuses_what_is_wrong() -> None:
    good = {
        "left": {"width": 640, "height": 480, "fx": 384.0, "fy": 384.0, "cx": 319.5, "cy": 239.5},
        "right": {"width": 640, "height": 480, "fx": 384.0, "fy": 384.0, "cx": 319.5, "cy": 239.5},
        "baseline_mm": 120.0,
        "head_forward_mm": 100.0,
        "head_height_mm": 1000.0,
        "laser_height_mm": 300.0,
    }
    model = parse_camera_model(json.dumps(good))
    assert model.left.fx == 384.0
    assert parse_camera_model(build_camera_model(model)) == model
    left_fx = {**good, "left": {**good["left"], "fx": -1.0}}  # type: ignore[dict-item]
    bad_cases = [
        ("{", "not JSON"),
        ("[1, 2]", "must be a JSON object"),
        (json.dumps(left_fx), "left.fx"),
        (json.dumps({**good, "head_height_mm": 0}), "head_height_mm"),
        (json.dumps({k: v for k, v in good.items() if k != "baseline_mm"}), "baseline_mm"),
        (json.dumps({**good, "baseline_mm": "Infinity"}), "baseline_mm"),
    ]
    for text, named in bad_cases:
        with pytest.raises(CameraModelError, match=named):
            parse_camera_model(text)
