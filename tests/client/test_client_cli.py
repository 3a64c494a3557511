"""``morduc-client run | replay | record`` against a scripted server, and bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from client.cli import main
from client.fusion import FusionOptions
from client.output import INDEX_NAME
from client.pipeline import process_reply
from protocol.reply import parse_reply
from protocol.resources import parse_resource
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]
fakes = load_module(Path(__file__).with_name("client_fakes.py"))

FAST = ["--retries", "2", "--backoff", "0.01", "--timeout", "5"]


def frames_of(out: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]


def test_run_writes_augmented_frames_and_their_records(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    with fakes.ScriptedServer([]) as server:
        code = main(
            [
                "run",
                "--url",
                server.url,
                "--moves",
                "fow,fow,lft",
                "--out",
                str(out),
                *FAST,
                "--mode",
                "lines",
            ]
        )
        paths = [r.split(b" ")[1].decode() for r in server.requests]
    assert code == 0
    assert paths == [
        "/datilaserandimg.fow.jpg",
        "/datilaserandimg.fow.jpg",
        "/datilaserandimg.lft.jpg",
    ]
    records = frames_of(out)
    assert [r["index"] for r in records] == [1, 2, 3]
    assert [r["file"] for r in records] == [f"frame_00000{i}.jpg" for i in (1, 2, 3)]
    first = records[0]
    assert first["resource"] == "datilaserandimg.fow.jpg"
    assert first["odometry"]["x_mm"] == 0.0  # type: ignore[index]
    assert first["laser"] == {"count": 181, "min_mm": fakes.laser(0).min_mm, "no_return": 1}
    assert set(first["timings"]) == {"fetch_ms", "decode_ms", "fusion_ms", "encode_ms"}  # type: ignore[arg-type]
    image = cv2.imread(str(out / "frame_000002.jpg"))
    assert image.shape == (fakes.EYE_H, fakes.EYE_W, 3)
    summary = capsys.readouterr().out
    assert "wrote 3 frames to" in summary and "0 malformed" in summary


def test_eye_both_writes_both_eyes_side_by_side(tmp_path: Path) -> None:
    with fakes.ScriptedServer([]) as server:
        assert (
            main(
                [
                    "run",
                    "--url",
                    server.url,
                    "--frames",
                    "1",
                    "--out",
                    str(tmp_path),
                    "--eye",
                    "both",
                    *FAST,
                ]
            )
            == 0
        )
    image = cv2.imread(str(tmp_path / "frame_000001.jpg"))
    assert image.shape == (fakes.EYE_H, 2 * fakes.EYE_W, 3)


def test_malformed_replies_are_counted_and_skipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    no_laser = fakes.morduc_reply("/stereo.jpg")  # lacks the Data header
    not_jpeg = fakes.morduc_reply("/datilaserandimg.jpg").replace(b"\xff\xd8", b"\x00\x00", 1)
    script = [fakes.morduc_reply("/datilaserandimg.jpg"), no_laser, not_jpeg]
    with fakes.ScriptedServer(script) as server:
        code = main(["run", "--url", server.url, "--frames", "5", "--out", str(tmp_path), *FAST])
    assert code == 0
    assert [r["index"] for r in frames_of(tmp_path)] == [1, 2, 3]
    assert "2 malformed replies skipped" in capsys.readouterr().out
    reasons = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("Data: Laser" in reason for reason in reasons), reasons
    assert any("not a JPEG" in reason for reason in reasons), reasons


def test_max_errors_gives_up_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = b"HTTP/1.1 200 OK\r\nServer: Morduc/oops\r\nContent-Length: 0\r\n\r\n"
    with fakes.ScriptedServer([garbage, garbage]) as server:
        code = main(
            [
                "run",
                "--url",
                server.url,
                "--frames",
                "5",
                "--out",
                str(tmp_path),
                "--max-errors",
                "1",
                *FAST,
            ]
        )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("morduc-client run: giving up after 2 bad replies (2 malformed,")
    assert "Traceback" not in "\n".join(err)


def test_unreachable_server_is_one_clear_line(
    tmp_path: Path, free_port: int, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "run",
            "--url",
            f"http://127.0.0.1:{free_port}",
            "--frames",
            "1",
            "--out",
            str(tmp_path),
            "--retries",
            "1",
            "--backoff",
            "0.01",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("morduc-client run: cannot fetch http://127.0.0.1:")
    assert "after 2 tries" in err[-1]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--url", "localhost:80", "--out", "X"], "not an http://host[:port] server URL"),
        (["run", "--url", "http://127.0.0.1:9"], "--out DIR is required"),
        (["run", "--out", "X"], "--url is required"),
        (
            ["run", "--url", "http://127.0.0.1:9", "--out", "X", "--moves", "fow,up"],
            "unknown move 'up'",
        ),
        (
            ["run", "--url", "http://127.0.0.1:9", "--out", "X", "--canny-aperture", "4"],
            "canny_aperture must be 3, 5 or 7",
        ),
        (
            ["run", "--url", "http://127.0.0.1:9", "--out", "X", "--moves-file", "/nonexistent"],
            "cannot read moves file",
        ),
        (["replay", "/nonexistent", "--out", "X"], "no such file or directory"),
        (["run", "--config", "/nonexistent.toml"], "cannot read config"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_config_file_supplies_options_and_flags_win(tmp_path: Path) -> None:
    config = tmp_path / "client.toml"
    config.write_text(
        'frames = 2\nmoves = ["fow", "lft"]\n\n[fusion]\nmode = "colors"\n'
        "laser_left_deg = 20\nmax_line_dist_mm = 1000\n"
    )
    out = tmp_path / "out"
    with fakes.ScriptedServer([]) as server:
        code = main(
            [
                "run",
                "--config",
                str(config),
                "--url",
                server.url,
                "--out",
                str(out),
                "--laser-left-deg",
                "25",
                *FAST,
            ]
        )
        paths = [r.split(b" ")[1].decode() for r in server.requests]
    assert code == 0
    assert paths == ["/datilaserandimg.fow.jpg", "/datilaserandimg.lft.jpg"]
    reply = parse_reply(fakes.morduc_reply("/datilaserandimg.fow.jpg", 0))
    expected = process_reply(
        reply,
        parse_resource("datilaserandimg.fow.jpg"),
        FusionOptions(mode="colors", laser_left_deg=25, max_line_dist_mm=1000),  # type: ignore[arg-type]
    )
    written = cv2.imdecode(np.frombuffer((out / "frame_000001.jpg").read_bytes(), np.uint8), 1)
    assert np.array_equal(written, cv2.imdecode(np.frombuffer(expected.jpeg, np.uint8), 1))


def test_bad_config_key_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[fusion]\ncanny_treshold = 3\n")
    assert main(["run", "--config", str(config), "--url", "http://127.0.0.1:9", "--out", "x"]) == 2
    assert "fusion.canny_treshold" in capsys.readouterr().err


def test_record_saves_replies_byte_for_byte_and_replay_fuses_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recorded = tmp_path / "rec"
    legacy = fakes.legacy_reply(1)
    with fakes.ScriptedServer([fakes.morduc_reply("/datilaserandimg.fow.jpg", 0), legacy]) as srv:
        code = main(
            ["record", "--url", srv.url, "--moves", "fow,fow,rgh", "--out", str(recorded), *FAST]
        )
        sent = list(srv.sent)
    assert code == 0
    files = sorted(recorded.glob("*.http"))
    assert [f.name for f in files] == [
        "000001_datilaserandimg.fow.jpg.http",
        "000002_datilaserandimg.fow.jpg.http",
        "000003_datilaserandimg.rgh.jpg.http",
    ]
    assert [f.read_bytes() for f in files] == sent
    assert files[1].read_bytes() == legacy
    # The recorded files decode with the lead's decoder.
    assert main(["decode", str(files[1])]) == 0
    capsys.readouterr()

    (recorded / "000004_broken.http").write_bytes(
        b"HTTP/1.1 200 OK\r\nContent-Length: 99\r\n\r\nxx"
    )
    replayed = tmp_path / "replayed"
    code = main(["replay", str(recorded), "--out", str(replayed), "--mode", "colors"])
    assert code == 0
    out = capsys.readouterr()
    assert "wrote 3 frames" in out.out and "1 malformed replies skipped" in out.out
    records = frames_of(replayed)
    assert [r["resource"] for r in records] == [
        "datilaserandimg.fow.jpg",
        "datilaserandimg.fow.jpg",
        "datilaserandimg.rgh.jpg",
    ]
    assert records[1]["odometry"]["x_mm"] is None  # type: ignore[index]
    assert len(list(replayed.glob("frame_*.jpg"))) == 3


def test_replay_matches_the_live_run(tmp_path: Path) -> None:
    for command in ("record", "run"):
        with fakes.ScriptedServer([]) as server:
            out = str(tmp_path / command)
            argv = [command, "--url", server.url, "--frames", "2", "--out", out, *FAST]
            assert main(argv) == 0
    assert main(["replay", str(tmp_path / "record"), "--out", str(tmp_path / "replay")]) == 0
    for name in ("frame_000001.jpg", "frame_000002.jpg"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "replay" / name).read_bytes()


REPLAY_LOADS = """
import os, sys
from client.cli import main
numpy_at_import = "numpy" in sys.modules
code = main(["replay", sys.argv[1], "--out", sys.argv[2]])
import cv2
threads = len(os.listdir("/proc/self/task")) if os.path.isdir("/proc/self/task") else 0
loaded = sorted(m for m in ("aiohttp", "rosbags") if m in sys.modules)
print(code, cv2.getNumThreads(), numpy_at_import, os.environ["OPENBLAS_NUM_THREADS"], loaded)
print(threads)
"""


def replay_in_a_process(out: Path, blas: str | None) -> tuple[list[str], int]:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if blas is not None:
        env["OPENBLAS_NUM_THREADS"] = blas
    recorded = REPO / "fixtures" / "replies" / "lab"
    lines = subprocess.run(
        [sys.executable, "-c", REPLAY_LOADS, str(recorded), str(out)],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
        env=env,
    ).stdout.splitlines()
    return lines[-2].split(), int(lines[-1])


@pytest.mark.slow
def test_replay_loads_no_http_client_and_runs_on_one_thread(tmp_path: Path) -> None:
    """Neither OpenCV's pool nor OpenBLAS's threads: numpy loads after the setting, and a
    setting in the environment is kept."""
    summary, threads = replay_in_a_process(tmp_path / "one", None)
    assert summary == ["0", "1", "False", "1", "[]"]
    summary, more_threads = replay_in_a_process(tmp_path / "two", "2")
    assert summary == ["0", "1", "False", "2", "[]"]
    if threads:  # Linux: the process's threads are listed in /proc
        assert more_threads > threads


@pytest.mark.parametrize("command", ["run", "record"])
def test_token_goes_with_each_move_and_only_with_moves(command: str, tmp_path: Path) -> None:
    with fakes.ScriptedServer([]) as server:
        argv = ["--url", server.url, "--moves", "fow,none", "--token", "s3cret-T0ken"]
        code = main([command, *argv, "--out", str(tmp_path), *FAST])
        requests = list(server.requests)
    assert code == 0 and len(requests) == 2
    assert requests[0].startswith(b"GET /datilaserandimg.fow.jpg ")
    assert b"\r\nX-Morduc-Token: s3cret-T0ken\r\n" in requests[0]
    assert b"X-Morduc-Token" not in requests[1]


def test_a_token_that_could_split_the_request_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "--url", "http://127.0.0.1:9", "--token", "a\r\nX: y", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "token: the token must be printable ASCII without spaces" in capsys.readouterr().err
