"""The camera model through the client: fetched by run, saved by record, read by replay, and
the registration each one chooses (said once)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from client.cli import main
from client.output import INDEX_NAME
from protocol.camera import EyeIntrinsics, StereoHeadModel, build_camera_model, parse_camera_model
from tests.conftest import load_module

fakes = load_module(Path(__file__).with_name("client_fakes.py"))
FAST = ["--retries", "2", "--backoff", "0.01", "--timeout", "5"]
EYE = EyeIntrinsics(width=fakes.EYE_W, height=fakes.EYE_H, fx=96.0, fy=96.0, cx=79.5, cy=59.5)
MODEL = StereoHeadModel(
    left=EYE,
    right=EYE,
    baseline_mm=120.0,
    head_forward_mm=100.0,
    head_height_mm=1000.0,
    laser_height_mm=300.0,
)
MODEL_JSON = build_camera_model(MODEL)


def records(out: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]


def said(err: str, command: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith(f"morduc-client {command}: reg")]


def test_run_fetches_the_model_and_says_camera_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with fakes.ScriptedServer([], camera_json=MODEL_JSON) as server:
        code = main(["run", "--url", server.url, "--frames", "3", "--out", str(tmp_path), *FAST])
        asked = server.camera_requests
    assert code == 0 and asked == 1
    assert said(capsys.readouterr().err, "run") == [
        f"morduc-client run: registration camera (camera model from {server.url}/camera.json)"
    ]
    written = records(tmp_path)
    assert len(written) == 3 and all("out_of_view" in r for r in written)


def test_a_server_without_a_model_gives_the_thesis_and_asking_camera_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with fakes.ScriptedServer([]) as server:
        assert (
            main(["run", "--url", server.url, "--frames", "1", "--out", str(tmp_path), *FAST]) == 0
        )
        lines = said(capsys.readouterr().err, "run")
        assert lines == [
            "morduc-client run: registration thesis (the server has no /camera.json (status 404))"
        ]
        code = main(
            [
                "run",
                "--url",
                server.url,
                "--frames",
                "1",
                "--registration",
                "camera",
                "--out",
                str(tmp_path / "asked"),
                *FAST,
            ]
        )
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert "--registration camera needs a camera model" in err and "--camera-model" in err
    with fakes.ScriptedServer([], camera_json=MODEL_JSON) as server:
        code = main(
            [
                "run",
                "--url",
                server.url,
                "--frames",
                "1",
                "--registration",
                "thesis",
                "--out",
                str(tmp_path / "thesis"),
                *FAST,
            ]
        )
        assert server.camera_requests == 0  # nothing to fetch for the thesis's method
    assert code == 0
    assert said(capsys.readouterr().err, "run") == [
        "morduc-client run: registration thesis (asked for)"
    ]


def test_record_saves_the_model_and_replay_fuses_with_it_like_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recorded, live, replayed = tmp_path / "rec", tmp_path / "live", tmp_path / "replayed"
    with fakes.ScriptedServer([], camera_json=MODEL_JSON) as server:
        assert (
            main(["record", "--url", server.url, "--frames", "3", "--out", str(recorded), *FAST])
            == 0
        )
    with fakes.ScriptedServer([], camera_json=MODEL_JSON) as server:
        assert main(["run", "--url", server.url, "--frames", "3", "--out", str(live), *FAST]) == 0
    assert parse_camera_model((recorded / "camera.json").read_text()) == MODEL
    capsys.readouterr()
    assert main(["replay", str(recorded), "--out", str(replayed)]) == 0
    assert said(capsys.readouterr().err, "replay") == [
        f"morduc-client replay: registration camera (camera model from {recorded}/camera.json)"
    ]
    for number in (1, 2, 3):
        name = f"frame_{number:06d}.jpg"
        assert (live / name).read_bytes() == (replayed / name).read_bytes(), name
    # A recording from a server without a model has no camera.json: thesis, or --camera-model.
    (recorded / "camera.json").unlink()
    assert main(["replay", str(recorded), "--out", str(tmp_path / "thesis")]) == 0
    assert "registration thesis (no camera.json beside the replies)" in capsys.readouterr().err
    model_file = tmp_path / "head.json"
    model_file.write_text(MODEL_JSON)
    again = tmp_path / "again"
    assert (
        main(["replay", str(recorded), "--camera-model", str(model_file), "--out", str(again)]) == 0
    )
    assert (again / "frame_000001.jpg").read_bytes() == (live / "frame_000001.jpg").read_bytes()


def test_a_bad_camera_model_file_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    reply = tmp_path / "one.http"
    reply.write_bytes(fakes.morduc_reply("/datilaserandimg.jpg"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(MODEL_JSON), "baseline_mm": -5}))
    for model_file, named in ((bad, "baseline_mm"), (tmp_path / "missing.json", "cannot read")):
        code = main(
            [
                "replay",
                str(reply),
                "--camera-model",
                str(model_file),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        assert str(model_file) in err and named in err
