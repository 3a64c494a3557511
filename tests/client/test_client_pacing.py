"""Client pacing: the server's frame period from TickCount steps, the move pace, Retry-After,
and each camera frame fused or saved once."""

from __future__ import annotations

import asyncio
import itertools
import time
from datetime import UTC, datetime
from pathlib import Path

import pytest

from client.cli import main
from client.fetch import RawFetcher
from client.output import INDEX_NAME
from client.pacing import (
    DEFAULT_MOVE_RATE_HZ,
    RETRY_AFTER_MAX_S,
    Pacer,
    RepeatFilter,
    retry_after_s,
)
from client.plan import RetryPolicy
from protocol.headers import Odometry
from protocol.reply import MorducReply, build_morduc_reply, parse_reply
from protocol.resources import Resource, parse_resource
from tests.conftest import load_module

fakes = load_module(Path(__file__).with_name("client_fakes.py"))

STILL = parse_resource("datilaserandimg.jpg")
FOW = parse_resource("datilaserandimg.fow.jpg")
FAST = ["--retries", "2", "--backoff", "0.01", "--timeout", "5"]


def frame_at(tick: int, seed: int = 0) -> bytes:
    """A reply carrying camera frame ``seed`` captured at TickCount ``tick``."""
    odometry = Odometry(tick, 0.0, 0.0, 0.0, 0, 300)
    return build_morduc_reply(STILL, fakes.stereo_jpeg(seed), odometry, fakes.laser(seed))


def reply_at(tick: int, seed: int = 0) -> MorducReply:
    return parse_reply(frame_at(tick, seed))


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def asked(pacer: Pacer, resource: Resource = STILL) -> None:
    """Count a request as made now (after no wait)."""
    asyncio.run(pacer.wait(resource))


def test_an_explicit_rate_spaces_every_request() -> None:
    clock = FakeClock()
    pacer = Pacer(rate_hz=4.0, clock=clock)
    assert pacer.delay_s(STILL) == 0.0
    asked(pacer)
    clock.now += 0.05
    assert pacer.delay_s(STILL) == pytest.approx(0.2)
    assert pacer.delay_s(FOW) == pytest.approx(0.2)
    clock.now += 0.5
    assert pacer.delay_s(STILL) == 0.0


def test_without_a_rate_the_frame_period_is_learnt_from_tick_count_steps() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock)
    assert pacer.frame_period_s is None and pacer.delay_s(STILL) == 0.0
    asked(pacer)
    assert pacer.delay_s(STILL) == 0.0  # nothing learnt yet: no wait
    for tick in (1000, 1033, 1033, 1100, 1133):  # a repeat (step 0) and a skipped frame
        pacer.observe(reply_at(tick))
    assert pacer.frame_period_s == pytest.approx(0.033)
    assert pacer.delay_s(STILL) == pytest.approx(0.033)
    # Moves never faster than the server's default move rate allows.
    assert pacer.delay_s(FOW) == pytest.approx(1.0 / DEFAULT_MOVE_RATE_HZ)
    assert 1.0 / DEFAULT_MOVE_RATE_HZ > 1.0 / 10


def test_the_period_survives_capture_jitter_and_a_slow_spell() -> None:
    pacer = Pacer()
    tick = 0
    for step in [66] * 10 + [33, 33, 48, 18]:  # every second frame, then jitter: 48 + 18
        tick += step
        pacer.observe(reply_at(tick))
    assert pacer.frame_period_s == pytest.approx(0.033)


def test_tick_count_wraps_and_pauses_are_not_frame_periods() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock)
    pacer.observe(reply_at(2**32 - 10))
    pacer.observe(reply_at(40))  # wrapped: a step of 50 ms
    assert pacer.frame_period_s == pytest.approx(0.050)
    pacer.observe(reply_at(60_000))  # a minute of idle is no frame period
    assert pacer.frame_period_s == pytest.approx(0.050)
    text = MorducReply(200, "OK", (("Content-Type", "text/plain"),), b"Laser/1/")
    pacer.observe(text)  # no TickCount: nothing learnt, no error
    assert pacer.frame_period_s == pytest.approx(0.050)


def test_bad_rates_are_refused() -> None:
    with pytest.raises(ValueError, match="rate"):
        Pacer(rate_hz=0.0)
    with pytest.raises(ValueError, match="move rate"):
        Pacer(move_rate_hz=-1.0)


def _with_retry_after(value: str) -> MorducReply:
    return MorducReply(429, "Too Many Requests", (("Retry-After", value),), b"")


def test_retry_after_in_seconds_or_as_a_date() -> None:
    assert retry_after_s(_with_retry_after("1")) == 1.0
    assert retry_after_s(_with_retry_after(" 0 ")) == 0.0
    assert retry_after_s(_with_retry_after("9" * 5000)) == RETRY_AFTER_MAX_S
    now = datetime(2026, 12, 15, 8, 0, 0, tzinfo=UTC)
    assert retry_after_s(_with_retry_after("Tue, 15 Dec 2026 08:00:03 GMT"), now) == 3.0
    assert retry_after_s(_with_retry_after("Tue, 15 Dec 2026 07:00:00 GMT"), now) == 0.0
    assert retry_after_s(_with_retry_after("soon")) is None
    assert retry_after_s(MorducReply(429, "", (), b"")) is None


def test_a_repeat_is_the_same_tick_count_and_image() -> None:
    repeats = RepeatFilter()
    first = reply_at(1000)
    assert not repeats.is_repeat(STILL, first)
    repeats.use(STILL, first)
    assert repeats.is_repeat(STILL, reply_at(1000))
    assert repeats.is_repeat(FOW, reply_at(1000))  # the same service's frame, moved or not
    assert not repeats.is_repeat(STILL, reply_at(1033))
    assert not repeats.is_repeat(STILL, reply_at(1000, seed=1))  # same tick, other image
    assert not repeats.is_repeat(parse_resource("stereo.jpg"), reply_at(1000))


async def test_a_429_waits_for_its_retry_after(monkeypatch: pytest.MonkeyPatch) -> None:
    slept: list[float] = []
    real_sleep = asyncio.sleep

    async def record_sleep(delay: float) -> None:
        slept.append(delay)
        await real_sleep(0)

    monkeypatch.setattr("client.fetch.asyncio.sleep", record_sleep)
    limited = b"HTTP/1.1 429 Too Many Requests\r\nRetry-After: 2\r\nContent-Length: 0\r\n\r\n"
    busy = b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n"
    policy = RetryPolicy(retries=3, backoff_s=0.01, timeout_s=5.0)
    with fakes.ScriptedServer([limited, busy]) as server:
        async with RawFetcher(server.url, policy) as fetcher:
            fetched = await fetcher.fetch(FOW)
    assert fetched.reply.status == 200 and fetched.attempts == 3
    assert slept == [2.0, pytest.approx(0.02)]  # Retry-After, then back-off without one
    assert fetcher.busy_retried == 2 and fetcher.retried == 0


@pytest.mark.parametrize("command", ["run", "record"])
def test_a_repeated_frame_is_counted_and_not_written_again(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = [frame_at(1000), frame_at(1000), frame_at(1033, seed=1), frame_at(1033, seed=1)]
    with fakes.ScriptedServer(script) as server:
        code = main([command, "--url", server.url, "--frames", "4", "--out", str(tmp_path), *FAST])
        requests = len(server.requests)
    assert code == 0 and requests == 4
    if command == "run":
        written = (tmp_path / INDEX_NAME).read_text().splitlines()
    else:
        written = sorted(p.name for p in tmp_path.glob("*.http"))
        assert written == ["000001_datilaserandimg.jpg.http", "000003_datilaserandimg.jpg.http"]
    assert len(written) == 2
    assert "2 repeated frames skipped" in capsys.readouterr().out


def test_run_paces_itself_to_the_server_s_frame_period(tmp_path: Path) -> None:
    period_ms = 150
    arrivals: list[float] = []

    def frame(path: str, index: int) -> bytes:
        arrivals.append(time.monotonic())
        return frame_at(1000 + period_ms * index, seed=index)

    with fakes.ScriptedServer([], default=frame) as server:
        code = main(["run", "--url", server.url, "--frames", "5", "--out", str(tmp_path), *FAST])
    assert code == 0
    gaps = [b - a for a, b in itertools.pairwise(arrivals[1:])]
    # From the third request on, the client waits one learnt frame period between requests.
    assert len(gaps) == 3 and min(gaps) >= period_ms / 1000 * 0.9, gaps
