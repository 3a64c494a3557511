"""What a hostile server cannot do to the client: bodies past the cap in either framing,
JPEGs declaring more pixels than the limit, numbers too long to convert."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from client.cli import main
from client.fusion import FusionOptions
from client.pipeline import MAX_FRAME_PIXELS, decode_jpeg, process_reply
from protocol.errors import ReplyError
from protocol.headers import Odometry
from protocol.reply import build_morduc_reply, parse_reply
from protocol.resources import parse_resource
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]


fakes: Any = load_module(Path(__file__).with_name("client_fakes.py"))
servers: Any = load_module(REPO / "tests" / "threaded_servers.py")

STILL = parse_resource("datilaserandimg.jpg")
FAST = ["--retries", "0", "--backoff", "0.01", "--timeout", "10"]


def declaring(data: bytes, width: int, height: int) -> bytes:
    """A JPEG whose SOF header claims ``width`` x ``height``: a decompression bomb."""
    at = data.find(b"\xff\xc0")
    assert at >= 0
    return data[: at + 5] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + data[at + 9 :]


def bomb_reply(width: int, height: int) -> bytes:
    body = declaring(fakes.stereo_jpeg(), width, height)
    return build_morduc_reply(STILL, body, fakes.odometry(0), fakes.laser())


def test_a_frame_over_the_pixel_limit_is_refused_before_decoding() -> None:
    reply = parse_reply(bomb_reply(16000, 16000))
    with pytest.raises(ReplyError, match="16000x16000 pixels is over the limit of 4915200"):
        process_reply(reply, STILL, FusionOptions())
    assert MAX_FRAME_PIXELS == 4 * 1280 * 960


def test_a_jpeg_neither_decoder_reads_is_a_reply_error_naming_its_size() -> None:
    data = fakes.stereo_jpeg()
    cut = data[: data.find(b"\xff\xda") + 20]  # the frame header, then the scan cut short
    with pytest.raises(ReplyError, match=r"stereo.jpg: \d+ bytes of a 320x120 JPEG do not decode"):
        decode_jpeg(cut, "stereo.jpg")


@pytest.mark.parametrize("command", ["run", "replay"])
def test_a_decompression_bomb_is_a_counted_skipped_reply(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = fakes.morduc_reply("/datilaserandimg.jpg", 1)
    script = [bomb_reply(32000, 32000), good]
    out = tmp_path / "out"
    if command == "run":
        with fakes.ScriptedServer(script) as server:
            code = main(["run", "--url", server.url, "--frames", "2", "--out", str(out), *FAST])
    else:
        for index, data in enumerate(script):
            (tmp_path / f"{index}_datilaserandimg.jpg.http").write_bytes(data)
        code = main(["replay", str(tmp_path), "--out", str(out)])
    assert code == 0
    captured = capsys.readouterr()
    assert "wrote 1 frames" in captured.out and "1 malformed replies skipped" in captured.out
    assert "Traceback" not in captured.err


def test_max_pixels_lets_a_bigger_camera_through(tmp_path: Path) -> None:
    image = np.zeros((60, 80, 3), dtype=np.uint8)
    ok, body = cv2.imencode(".jpg", image)
    assert ok
    stereo = parse_resource("stereo.jpg")
    raw = build_morduc_reply(stereo, body.tobytes(), Odometry(1, 0.0, 0.0, 0.0, 0, 300))
    (tmp_path / "one_stereo.jpg.http").write_bytes(raw)
    out = tmp_path / "out"
    assert main(["replay", str(tmp_path), "--out", str(out), "--max-pixels", "4000"]) == 1
    assert main(["replay", str(tmp_path), "--out", str(out), "--max-pixels", "4800"]) == 0


async def _endless(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Answer a request with a body that never ends (no Content-Length)."""
    try:
        await reader.readuntil(b"\r\n\r\n")
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: image/jpeg\r\n\r\n")
        chunk = b"\xff" * 65536
        while True:
            writer.write(chunk)
            await writer.drain()
    except (ConnectionError, asyncio.IncompleteReadError):
        pass
    finally:
        writer.close()


async def _huge_length(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Announce 10 GiB and send a little."""
    try:
        await reader.readuntil(b"\r\n\r\n")
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Length: 10737418240\r\n\r\n" + b"x" * 1000)
        await writer.drain()
        await reader.read()
    except (ConnectionError, asyncio.IncompleteReadError):
        pass
    finally:
        writer.close()


CAMERA_FAULTS = {
    "endless": "more than 1048576 bytes, the limit for a JSON document (--max-json-bytes)",
    "huge length": "10737418240 bytes announced (Content-Length), over the limit of 1048576 "
    "bytes for a JSON document (--max-json-bytes)",
}
FAULTS = {
    "endless": (_endless, "exceeds 1048576 bytes"),
    "huge length": (_huge_length, "Content-Length 10737418240 exceeds"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", [(c, f) for c in ("run", "record") for f in sorted(FAULTS)])
def test_a_body_past_the_cap_is_refused_in_either_framing(
    case: tuple[str, str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    command, fault = case
    handler, message = FAULTS[fault]
    monkeypatch.setattr("client.fetch.MAX_BODY_BYTES", 1 << 20)  # 64 MB in use; 1 MB here
    with servers.RawTcpServer(handler) as server:
        code = main([command, "--url", server.url, "--frames", "1", "--out", str(tmp_path), *FAST])
    assert code == 1  # nothing usable came
    # the camera model's request met the same server: refused at the JSON cap, and counted
    assert "2 malformed replies skipped" in capsys.readouterr().out
    assert any(message in r.getMessage() for r in caplog.records), caplog.records
    camera = [r.getMessage() for r in caplog.records if "camera model" in r.getMessage()]
    assert camera == [f"malformed camera model: /camera.json: {CAMERA_FAULTS[fault]}"]
