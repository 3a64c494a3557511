"""Issue 32, the command-line client's half: a hostile robot server and hostile files.

Each case runs ``morduc-client`` in a child process against the hostile input and checks
that it ends by itself, says on one line what was wrong and with what, counts it against
``--max-errors``, goes on with the next reply, and never holds more than 600 MB.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from client.cli import main
from protocol.camera import build_camera_model, parse_camera_model
from protocol.image import ImageSizeError
from protocol.reply import MAX_BODY_BYTES, MAX_HEADER_BYTES, parse_reply
from tests.conftest import load_module

pytestmark = pytest.mark.slow  # every case runs a command in a process and reads its peak memory

hostile: Any = load_module(Path(__file__).with_name("hostile.py"))

MODEL_JSON: str = build_camera_model(hostile.MODEL)
DIGITS = "9" * 5000


def model_with(baseline: str) -> bytes:
    """The test head's camera model with ``baseline_mm`` written as ``baseline``."""
    document = json.loads(MODEL_JSON)
    document["baseline_mm"] = "BASELINE"
    return json.dumps(document).replace('"BASELINE"', baseline).encode()


DOCUMENTS: dict[str, tuple[Any, str]] = {
    "endless": (
        hostile.endless_json,
        "more than 1048576 bytes, the limit for a JSON document (--max-json-bytes)",
    ),
    "5000 digits": (
        model_with(DIGITS),
        "a number of 5000 characters (at most 40): 9999999999999999...",
    ),
    "200k [": (b"[" * 200_000, "arrays and objects nested 200000 deep, at most 32"),
    "NaN": (model_with("NaN"), "NaN where a finite number is needed"),
    "1e999": (model_with("1e999"), "the number 1e999 is beyond a float's range"),
}
"""A hostile ``/camera.json`` (or ``camera.json``) and what the client says of it."""


def check_bounded(finished: Any) -> None:
    """No traceback, and the peak memory under the limit."""
    assert "Traceback" not in finished.err, finished.err
    assert finished.peak_mb < hostile.PEAK_LIMIT_MB, (finished.peak_mb, finished.err)


def malformed(finished: Any) -> list[str]:
    return [line for line in finished.lines() if line.startswith("malformed ")]


def write_recording(folder: Path, replies: list[bytes], camera: bytes | None = None) -> Path:
    folder.mkdir(parents=True)
    for index, data in enumerate(replies, start=1):
        (folder / f"{index:06d}_datilaserandimg.jpg.http").write_bytes(data)
    if camera is not None:
        (folder / "camera.json").write_bytes(camera)
    return folder


# -- a hostile robot server ------------------------------------------------------------------


@pytest.mark.parametrize("command", ["run", "record"])
@pytest.mark.parametrize("document", ["endless", "5000 digits", "200k [", "NaN"])
def test_a_hostile_camera_model_is_one_line_and_the_frames_go_on(
    command: str, document: str, tmp_path: Path
) -> None:
    answer, message = DOCUMENTS[document]
    out = tmp_path / "out"
    with hostile.HostileRobot(answer) as robot:
        args = [command, "--url", robot.url, "--frames", "2", "--out", str(out), *hostile.FAST]
        finished = hostile.run_client(args, tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert malformed(finished) == [f"malformed camera model: /camera.json: {message}"]
    what = "replies" if command == "record" else "frames"
    assert f"wrote 2 {what}" in finished.out and "1 malformed replies skipped" in finished.out
    if command == "run":
        assert (
            f"registration thesis ({robot.url}/camera.json is not a camera model)" in finished.err
        )
    else:
        assert not (out / "camera.json").exists()


def test_the_camera_model_counts_against_max_errors(tmp_path: Path) -> None:
    with hostile.HostileRobot(b"[" * 200_000) as robot:
        args = ["run", "--url", robot.url, "--frames", "2", "--out", str(tmp_path / "out")]
        finished = hostile.run_client([*args, *hostile.FAST, "--max-errors", "0"], tmp_path)
    check_bounded(finished)
    assert finished.code == 1
    assert finished.lines()[-1].startswith("giving up after 1 bad replies"), finished.err


@pytest.mark.parametrize("command", ["run", "record"])
def test_a_jpeg_bomb_is_refused_before_decoding_and_the_next_frame_is_used(
    command: str, tmp_path: Path
) -> None:
    bomb = hostile.bomb_jpeg()
    assert len(bomb) < 700
    out, bag = tmp_path / "out", tmp_path / "bag"

    def frames(index: int) -> bytes:
        return hostile.bomb_reply(index) if index == 0 else hostile.good_reply(index)

    with hostile.HostileRobot(None, frames) as robot:
        args = [command, "--url", robot.url, "--frames", "2", "--out", str(out), *hostile.FAST]
        finished = hostile.run_client([*args, "--rosbag", str(bag)], tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    [line] = malformed(finished)
    assert "JPEG of 32000x32000 pixels is over the limit of 4915200" in line, line
    assert "1 malformed replies skipped" in finished.out
    assert camera_topics(bag) == {"/camera/left/image_raw/compressed": 1}  # the bomb is not in it


def camera_topics(bag: Path) -> dict[str, int]:
    """How many messages the bag's left eye holds (cut from the frames it kept)."""
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {
            connection.topic: connection.msgcount
            for connection in reader.connections
            if connection.topic == "/camera/left/image_raw/compressed"
        }


# -- hostile files -----------------------------------------------------------------------------


def test_convert_refuses_a_630_byte_jpeg_declaring_32000x32000_and_converts_the_rest(
    tmp_path: Path,
) -> None:
    recording = write_recording(
        tmp_path / "rec",
        [hostile.good_reply(1), hostile.bomb_reply(2), hostile.good_reply(3)],
        MODEL_JSON.encode(),
    )
    bag = tmp_path / "bag"
    finished = hostile.run_client(["convert", str(recording), "--rosbag", str(bag)], tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert malformed(finished) == [
        f"malformed {recording}/000002_datilaserandimg.jpg.http: JPEG of 32000x32000 pixels is "
        "over the limit of 4915200"
    ]
    assert "2 replies" in finished.out and "1 malformed replies skipped" in finished.out
    assert camera_topics(bag) == {"/camera/left/image_raw/compressed": 2}


def test_convert_applies_max_pixels(tmp_path: Path) -> None:
    recording = write_recording(tmp_path / "rec", [hostile.good_reply(1)])
    args = ["convert", str(recording), "--rosbag", str(tmp_path / "bag"), "--max-pixels", "100"]
    finished = hostile.run_client(args, tmp_path)
    check_bounded(finished)
    assert finished.code == 1
    [line] = malformed(finished)
    assert "JPEG of 320x120 pixels is over the limit of 100" in line


def special_files(folder: Path) -> dict[str, str]:
    """A symlink to /dev/zero, a FIFO without a writer and a sparse file past the reply cap,
    each named as a recorded reply; file name -> what the client must say of it."""
    (folder / "000002_datilaserandimg.jpg.http").symlink_to("/dev/zero")
    os.mkfifo(folder / "000003_datilaserandimg.jpg.http")
    limit = MAX_HEADER_BYTES + MAX_BODY_BYTES
    with (folder / "000004_datilaserandimg.jpg.http").open("wb") as sparse:
        sparse.truncate(limit + 1)
    return {
        "000002_datilaserandimg.jpg.http": "not a regular file: a character device",
        "000003_datilaserandimg.jpg.http": "not a regular file: a FIFO",
        "000004_datilaserandimg.jpg.http": f"longer than the limit of {limit} bytes",
    }


@pytest.mark.parametrize("command", ["replay", "convert"])
def test_only_regular_files_are_read_each_other_named_and_counted(
    command: str, tmp_path: Path
) -> None:
    recording = write_recording(tmp_path / "rec", [hostile.good_reply(1)])
    said = special_files(recording)
    target = ["--out", str(tmp_path / "out")] if command == "replay" else ["--rosbag"]
    if command == "convert":
        target.append(str(tmp_path / "bag"))
    finished = hostile.run_client([command, str(recording), *target], tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert malformed(finished) == [
        f"malformed {recording / name}: {what}" for name, what in sorted(said.items())
    ]
    assert "3 malformed replies skipped" in finished.out


def test_replay_of_a_symlink_to_dev_zero_is_one_line(tmp_path: Path) -> None:
    link = tmp_path / "reply.http"
    link.symlink_to("/dev/zero")
    finished = hostile.run_client(["replay", str(link), "--out", str(tmp_path / "out")], tmp_path)
    check_bounded(finished)
    assert finished.code == 1  # nothing usable
    assert malformed(finished) == [f"malformed {link}: not a regular file: a character device"]


def test_decode_of_a_symlink_to_dev_zero_is_one_line(tmp_path: Path) -> None:
    link = tmp_path / "reply.http"
    link.symlink_to("/dev/zero")
    good = tmp_path / "good.http"
    good.write_bytes(hostile.good_reply(1))
    finished = hostile.run_client(["decode", str(link), str(good)], tmp_path)
    check_bounded(finished)
    assert finished.code == 1
    assert finished.err.splitlines() == [
        f"morduc-client decode: {link}: not a regular file: a character device"
    ]
    assert f"{good}: 200 OK" in finished.out


def test_replay_names_each_hostile_camera_json_and_replays_by_the_thesis(tmp_path: Path) -> None:
    expected = []
    recordings = []
    for name, slug in (
        ("5000 digits", "digits"),
        ("200k [", "nested"),
        ("NaN", "nan"),
        ("1e999", "overflow"),
    ):
        document, message = DOCUMENTS[name]
        folder = tmp_path / slug
        recordings.append(str(write_recording(folder, [hostile.good_reply(1)], document)))
        expected.append(f"malformed camera model: {folder}/camera.json: {message}")
    args = ["replay", *recordings, "--out", str(tmp_path / "out")]
    finished = hostile.run_client(args, tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert sorted(malformed(finished)) == sorted(expected)
    assert "wrote 4 frames" in finished.out and "4 malformed replies skipped" in finished.out


@pytest.mark.parametrize("document", ["5000 digits", "200k ["])
def test_convert_names_a_hostile_camera_json_and_converts_without_it(
    document: str, tmp_path: Path
) -> None:
    answer, message = DOCUMENTS[document]
    recording = write_recording(tmp_path / "rec", [hostile.good_reply(1)], answer)
    args = ["convert", str(recording), "--rosbag", str(tmp_path / "bag")]
    finished = hostile.run_client(args, tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert malformed(finished) == [f"malformed camera model: {recording}/camera.json: {message}"]


def test_convert_names_each_hostile_record_jsonl_line_and_keeps_the_good_ones(
    tmp_path: Path,
) -> None:
    recording = write_recording(tmp_path / "rec", [hostile.good_reply(i) for i in (1, 2, 3)])
    names = sorted(path.name for path in recording.glob("*.http"))
    lines = [
        json.dumps({"file": names[0], "wall_time": 1_700_000_000.5}),
        f'{{"file": "{names[1]}", "wall_time": {DIGITS}}}',
        "[" * 200_000,
        f'{{"file": "{names[1]}", "wall_time": NaN}}',
        f'{{"file": "{names[1]}", "wall_time": 1e999}}',
        json.dumps({"file": names[1], "wall_time": 1e300}),
        " " * 5000,  # blank: skipped, not counted
        "x" * 2_000_000,  # one line past the JSON cap
        json.dumps({"file": names[2], "wall_time": 1_700_000_001.0}),
    ]
    index = recording / "record.jsonl"
    index.write_text("\n".join(lines) + "\n")
    bag = tmp_path / "bag"
    finished = hostile.run_client(["convert", str(recording), "--rosbag", str(bag)], tmp_path)
    check_bounded(finished)
    assert finished.code == 0, finished.err
    assert malformed(finished) == [
        f"malformed {index} line 2: a number of 5000 characters (at most 40): 9999999999999999...",
        f"malformed {index} line 3: arrays and objects nested 200000 deep, at most 32",
        f"malformed {index} line 4: NaN where a finite number is needed",
        f"malformed {index} line 5: the number 1e999 is beyond a float's range",
        f"malformed {index} line 6: wall_time: Input should be less than 2147483648",
        f"malformed {index} line 8: longer than 1048576 bytes (--max-json-bytes)",
    ]
    assert "3 replies" in finished.out and "6 malformed replies skipped" in finished.out
    first_ns = round(1_700_000_000.5 * 1e9)  # the first reply's record.jsonl time anchors the bag
    assert (
        f"morduc.wall_time_of_first_reply_ns: '{first_ns}'" in (bag / "metadata.yaml").read_text()
    )


# -- the limits themselves ---------------------------------------------------------------------


def test_max_json_bytes_is_the_limit_of_a_camera_model(tmp_path: Path) -> None:
    size = len(MODEL_JSON.encode())
    assert parse_camera_model(MODEL_JSON) == hostile.MODEL
    recording = write_recording(tmp_path / "rec", [hostile.good_reply(1)], MODEL_JSON.encode())
    for limit, registration in ((size, "camera"), (size - 1, "thesis")):
        args = ["replay", str(recording), "--out", str(tmp_path / "out")]
        finished = hostile.run_client([*args, "--max-json-bytes", str(limit)], tmp_path)
        check_bounded(finished)
        assert finished.code == 0, finished.err
        assert f"morduc-client replay: registration {registration}" in finished.err
    assert malformed(finished) == [
        f"malformed camera model: {recording}/camera.json: longer than the limit of "
        f"{size - 1} bytes"
    ]


def test_the_bag_writes_nothing_of_a_reply_whose_jpeg_is_a_bomb(tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="rosbags is not installed (the [ros] extra)")
    from client.rosbag import DriveBag

    with DriveBag(tmp_path / "bag", max_pixels=40_000) as bag:
        with pytest.raises(ImageSizeError, match="32000x32000 pixels is over the limit of 40000"):
            bag.add_reply(parse_reply(hostile.bomb_reply()), hostile.STILL)
        assert bag.messages == 0
        bag.add_reply(parse_reply(hostile.good_reply()), hostile.STILL)
        assert bag.messages > 0


@pytest.mark.parametrize("command", ["run", "record"])
def test_max_json_bytes_is_the_limit_of_the_servers_camera_model(
    command: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    size = len(MODEL_JSON.encode())
    with hostile.fakes.ScriptedServer([], camera_json=MODEL_JSON) as server:
        args = [command, "--url", server.url, "--frames", "1", "--out", str(tmp_path / "out")]
        assert main([*args, "--max-json-bytes", str(size)]) == 0
        assert not caplog.records
        assert main([*args, "--max-json-bytes", str(size - 1)]) == 0
    assert [r.getMessage() for r in caplog.records] == [
        f"malformed camera model: /camera.json: {size} bytes announced (Content-Length), over "
        f"the limit of {size - 1} bytes for a JSON document (--max-json-bytes)"
    ]
