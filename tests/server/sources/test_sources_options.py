"""Backend options in the spec strings: each reaches its source, a bad one is the one-line
start-up error, and the flat flags stay the shortcuts they were."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from server.app import STATE
from server.cli import main
from server.config import load_settings
from server.errors import SourceSpecError
from server.wiring import plan

from ..conftest import MakeClient

Client = TestClient[Any, web.Application]


async def status(client: Client) -> dict[str, Any]:
    response = await client.get("/status.json")
    assert response.status == 200
    body: dict[str, Any] = json.loads(await response.text())
    return body


async def laser_data(client: Client) -> str:
    response = await client.get("/laser.txt")
    assert response.status == 200, await response.text()
    return response.headers["Data"]


async def test_a_sim_camera_spec_serves_its_scene_with_its_seed(make_client: MakeClient) -> None:
    client = await make_client(camera="sim:corridor?seed=5", clock="steps")
    settings = (await status(client))["settings"]
    assert (settings["scene"], settings["seed"], settings["camera"]) == (
        "corridor",
        5,
        "sim:corridor?seed=5",
    )
    by_flags = await make_client(scene="corridor", seed=5, clock="steps")
    other_seed = await make_client(scene="corridor", seed=6, clock="steps")
    lab = await make_client(camera="sim:lab?seed=5", clock="steps")
    served = await laser_data(client)
    assert served == await laser_data(by_flags)
    assert served != await laser_data(other_seed), "the seed reached the laser's noise"
    assert served != await laser_data(lab), "the scene reached the world"


async def test_a_spec_option_overrides_its_flag_and_status_shows_it(
    make_client: MakeClient,
) -> None:
    client = await make_client(
        camera="sim?fps=15&width=320&height=240", scene="lab", fps=30.0, seed=2
    )
    body = await status(client)
    settings = body["settings"]
    assert (settings["fps"], settings["width"], settings["height"]) == (15.0, 320, 240)
    assert settings["seed"] == 2, "a flag no spec overrides keeps its value"
    assert body["camera_model"]["left"]["width"] == 320
    assert client.app[STATE].settings.fps == 15.0


async def test_a_stereo_spec_scans_its_row(make_client: MakeClient) -> None:
    client = await make_client(laser="stereo:?row=200&method=max", scene="lab")
    scanner = client.app[STATE].robot.laser.stereo.scanner
    assert (scanner.scan_row, scanner.config.method) == (200, "max")
    flags = await make_client(laser="stereo", scan_row=200, scan_method="max", scene="lab")
    default_row = await make_client(laser="stereo", scene="lab")
    assert await laser_data(client) == await laser_data(flags)
    assert default_row.app[STATE].robot.laser.stereo.scanner.scan_row != 200


async def test_a_modes_stereo_options_and_its_primarys_stay_apart(
    make_client: MakeClient,
) -> None:
    client = await make_client(laser="fused?row=220:sim:corridor?seed=3")
    rig = client.app[STATE].robot.laser
    assert (rig.mode, rig.stereo.scanner.scan_row) == ("fused", 220)
    settings = (await status(client))["settings"]
    assert (settings["scene"], settings["seed"], settings["scan_row"]) == ("corridor", 3, 220)
    read = plan(load_settings(laser="fused:lms200:/dev/ttyUSB0?baud=38400&target_baud=500000"))
    assert read.laser.primary is not None
    assert read.laser.primary.text == "lms200:/dev/ttyUSB0?baud=38400&target_baud=500000"
    assert read.settings.scan_row is None
    both = plan(load_settings(laser="both:?disparities=64:lms200:/dev/ttyUSB0?baud=9600"))
    assert both.settings.stereo_disparities == 64
    assert both.laser.primary is not None and both.laser.primary.text.endswith("?baud=9600")


def test_a_real_camera_takes_its_frame_rate() -> None:
    assert plan(load_settings(camera="v4l2:0,1?fps=15")).settings.fps == 15.0
    read = plan(load_settings(camera="file:frames/img_??.jpg?fps=5"))
    assert (read.camera.argument, read.settings.fps) == ("frames/img_??.jpg", 5.0)


def test_the_flag_shortcuts_are_unchanged() -> None:
    settings = load_settings(scene="corridor", seed=4, fps=12.0, scan_row=210, laser="stereo")
    assert plan(settings).settings == settings
    default = load_settings()
    assert plan(default).settings == default
    assert (default.scene, default.seed, default.fps, default.scan_row) == ("lab", 0, 30.0, None)


def test_one_world_takes_one_value_per_option() -> None:
    with pytest.raises(SourceSpecError) as refused:
        plan(load_settings(camera="sim:lab", drive="sim:corridor"))
    assert str(refused.value) == (
        "camera 'sim:lab' and drive 'sim:corridor' disagree: scene='lab' against "
        "scene='corridor'; the robot has one scene"
    )
    agreed = plan(load_settings(camera="sim:corridor?seed=1", laser="sim?seed=1"))
    assert (agreed.settings.scene, agreed.settings.seed) == ("corridor", 1)


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (
            ["--camera", "sim?sed=3"],
            "camera 'sim?sed=3': unknown option 'sed'; sim takes seed, fps, width, height, "
            "baseline_mm, step_mm, step_deg",
        ),
        (
            ["--laser", "stereo:?row=abc"],
            "laser 'stereo:?row=abc': row='abc': Input should be a valid integer, unable to "
            "parse string as an integer",
        ),
        (
            ["--laser", "fused?method=fast"],
            "laser 'fused?method=fast': method='fast': Input should be 'max', 'min', 'mean' or "
            "'median'",
        ),
        (
            ["--camera", "sim?fps=0"],
            "camera 'sim?fps=0': fps='0': Input should be greater than 0",
        ),
        (
            ["--laser", "fused?seed=1"],
            "laser 'fused?seed=1': unknown option 'seed'; fused takes row, method, disparities, "
            "calib, offset_mm",
        ),
        (
            ["--camera", "sim:lab?seed=3&fps"],
            "camera 'sim:lab?seed=3&fps': the options after '?' are key=value items joined by "
            "'&', got 'seed=3&fps'",
        ),
        (
            ["--camera", "sim:lab", "--laser", "sim:corridor"],
            "camera 'sim:lab' and laser 'sim:corridor' disagree: scene='lab' against "
            "scene='corridor'; the robot has one scene",
        ),
        (
            ["--laser", "stereo?calib=head.yaml"],
            "laser 'stereo?calib=head.yaml': calib='head.yaml': calibration file head.yaml "
            "does not exist",
        ),
    ],
)
def test_a_bad_option_is_one_line_and_exit_2(
    argv: list[str],
    line: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["--port", "0", *argv]) == 2
    assert capsys.readouterr().err == f"morduc-server: {line}\n"


def test_the_help_of_each_spec_lists_what_its_schemes_take(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    sim = "sim: seed, fps, width, height, baseline_mm, step_mm, step_deg"
    assert f"{sim}; v4l2/file: fps (default: sim)" in text
    assert "stereo/both/fused: row, method, disparities, calib, offset_mm (default: sim)" in text
    assert "lms200: its port URL's query, baud, max_age_ms, mode, target_baud, variant" in text
    assert "fused?row=240:lms200:URL?baud=38400" in text
