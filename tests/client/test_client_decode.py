"""``morduc-client decode``: text and JSON output, malformed files named on stderr."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from client.cli import main
from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData, Odometry
from protocol.reply import build_morduc_reply, build_reply
from protocol.resources import parse_resource

JPEG = b"\xff\xd8\xff\xe0fake-but-framed\xff\xd9"
SAMPLES = tuple([NO_RETURN] * 10 + [1200 + i for i in range(LASER_SAMPLES - 10)])


def write_reply(folder: Path, name: str, raw: bytes) -> Path:
    path = folder / name
    path.write_bytes(raw)
    return path


@pytest.fixture
def good(tmp_path: Path) -> Path:
    raw = build_morduc_reply(
        parse_resource("/datilaserandimg.fow.jpg"),
        JPEG,
        Odometry(42, 100.0, 0.0, 0.0, 0, 1200),
        LaserData(SAMPLES),
    )
    return write_reply(tmp_path, "0001_datilaserandimg.fow.jpg.http", raw)


def test_text_summary(good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["decode", str(good)]) == 0
    out = capsys.readouterr().out
    assert "200 OK datilaserandimg.fow.jpg" in out
    assert "tick 42 ms, x 100 mm, y 0 mm, theta 0 deg, collisions 0x0000, minlas 1200 mm" in out
    assert "laser: 181 samples, min 1200 mm, 10 no-return" in out
    assert f"body: image/jpeg, {len(JPEG)} bytes" in out


def test_json_has_every_field_and_samples(good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["decode", "--json", str(good)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["file"] == str(good)
    assert info["resource"] == "datilaserandimg.fow.jpg"
    assert info["odometry"]["tick_count_ms"] == 42
    assert info["laser"]["samples"] == list(SAMPLES)
    assert info["laser"]["no_return"] == 10
    assert info["body_bytes"] == len(JPEG)


def test_malformed_file_is_named_and_exit_is_nonzero(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = write_reply(
        tmp_path,
        "laser.txt.http",
        build_reply(b"Laser/1/2/", [("Content-Type", "text/plain"), ("Data", "Laser/1/2/")]),
    )
    missing = tmp_path / "missing.http"
    assert main(["decode", str(good), str(bad), str(missing)]) == 1
    captured = capsys.readouterr()
    assert "datilaserandimg.fow.jpg" in captured.out
    assert f"{bad}: laser.txt: expected 181 laser samples, got 2" in captured.err
    assert f"{missing}: No such file or directory" in captured.err


def test_resource_from_flag_makes_missing_parts_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = build_reply(JPEG, [("Server", r"Morduc/1\0\0\0\0\0"), ("Content-Type", "image/jpeg")])
    path = write_reply(tmp_path, "recorded.http", raw)
    assert main(["decode", str(path)]) == 0
    assert main(["decode", "--resource", "datilaserandimg.jpg", str(path)]) == 1
    assert "no 'Data: Laser/...' header" in capsys.readouterr().err


@pytest.mark.slow
def test_console_script_exits_nonzero_without_traceback(tmp_path: Path) -> None:
    path = write_reply(tmp_path, "junk.http", b"\x00\x01garbage")
    proc = subprocess.run(
        [sys.executable, "-m", "client.cli", "decode", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert "junk.http: not an HTTP reply" in proc.stderr


def test_the_thesis_s_five_field_form_has_no_x(capsys: pytest.CaptureFixture[str]) -> None:
    legacy = Path(__file__).resolve().parents[2] / "fixtures/replies/legacy"
    assert main(["decode", str(legacy / "server_5field_datilaserandimg.jpg.http")]) == 0
    out = capsys.readouterr().out
    assert "tick 123456 ms, x unknown, y 0 mm," in out
    assert "unknown mm" not in out


def test_numbers_too_long_to_convert_are_one_line_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    huge = "9" * 5000
    samples = "/".join([huge] + ["100"] * (LASER_SAMPLES - 1))
    files = [
        write_reply(
            tmp_path,
            "1_laser.txt.http",
            build_reply(f"Laser/{samples}/".encode(), [("Content-Type", "text/plain")]),
        ),
        write_reply(
            tmp_path,
            "2_stereo.jpg.http",
            build_reply(
                JPEG,
                [("Server", f"Morduc/{huge}\\0\\0\\0\\0\\300"), ("Content-Type", "image/jpeg")],
            ),
        ),
        write_reply(
            tmp_path,
            "3_stereo.jpg.http",
            f"HTTP/1.1 200 OK\r\nContent-Length: {huge}\r\n\r\n".encode(),
        ),
    ]
    assert main(["decode", *map(str, files)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(len(line) < 300 for line in err), err
    assert "laser sample 0 has 5000 digits" in err[0]
    assert "TickCount has 5000 digits" in err[1]
    assert "illegal Content-Length" in err[2]
