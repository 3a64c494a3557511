"""The console's frame ordering and liveness, pure: TickCount sequences with wraps, repeats,
late replies and restarts (hypothesis), no asyncio."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from client.teleguide.liveness import (
    LIVE_SLACK_S,
    OFFLINE_AFTER_S,
    SHOWN_LIMIT_S,
    LinkClock,
    ViewState,
    judge,
    live_limit_s,
)
from client.teleguide.ordering import (
    RESTART_BACKSTEP_MS,
    FrameOrder,
    FrameStamp,
    Order,
    is_after,
    tick_after,
)
from protocol.headers import TICK_WRAP

ticks = st.integers(0, TICK_WRAP - 1)
steps = st.lists(st.integers(1, 200), min_size=1, max_size=40)


@dataclass(frozen=True)
class Delivery:
    """One reply as the console receives it: which run, which frame of it, its TickCount."""

    run: int
    frame: int
    tick: int
    start: int
    """The TickCount of the run's first frame."""


@st.composite
def robot_runs(draw: st.DrawFn) -> list[Delivery]:
    """Runs of a robot (each restarts at any TickCount, wrapping past 2^32 at will), each
    frame delivered in order, sometimes twice (a repeat) or swapped with the next (late)."""
    deliveries: list[Delivery] = []
    for run in range(draw(st.integers(1, 5))):
        tick = draw(ticks)
        frames = [tick]
        for step in draw(steps):
            tick = (tick + step) % TICK_WRAP
            frames.append(tick)
        sent = [Delivery(run, index, value, frames[0]) for index, value in enumerate(frames)]
        index = 0
        while index < len(sent) - 1:
            if draw(st.integers(0, 9)) == 0:  # a reply overtaken by the next one
                sent[index], sent[index + 1] = sent[index + 1], sent[index]
                index += 1
            index += 1
        for delivery in sent:
            deliveries.append(delivery)
            if draw(st.integers(0, 9)) == 0:
                deliveries.append(delivery)  # the robot had no newer frame
    return deliveries


@given(robot_runs())
@settings(max_examples=300, deadline=None)
def test_with_a_run_identity_every_restart_starts_over_and_nothing_goes_back(
    deliveries: list[Delivery],
) -> None:
    order = FrameOrder()
    shown: list[FrameStamp] = []
    newest_frame: dict[int, int] = {}
    for index, delivery in enumerate(deliveries):
        verdict, stamp = order.see(delivery.tick, f"run-{delivery.run}")
        first_of_run = delivery.run not in newest_frame
        if first_of_run:
            assert verdict is (Order.NEW if index == 0 else Order.RESTART)
            assert stamp.epoch == delivery.run
        else:
            before = newest_frame[delivery.run]
            expected = (
                Order.NEW
                if delivery.frame > before
                else Order.REPEAT
                if delivery.frame == before
                else Order.LATE
            )
            assert verdict is expected
        if verdict.fresh:
            assert not shown or is_after(stamp, shown[-1])  # never back in time
            shown.append(stamp)
            newest_frame[delivery.run] = delivery.frame
        else:
            assert not is_after(stamp, shown[-1])
    assert len(set(shown)) == len(shown)  # no frame shown twice
    assert order.epoch == deliveries[-1].run


def test_with_a_run_identity_a_very_late_reply_is_late_not_a_restart() -> None:
    order = FrameOrder()
    order.see(90_000, "a")
    assert order.see(80_000, "a")[0] is Order.LATE  # ten seconds in flight, same run
    assert order.see(80_000)[0] is Order.RESTART  # no identity: TickCount fell back


@given(robot_runs())
@settings(max_examples=300, deadline=None)
def test_without_an_identity_a_restart_is_late_at_most_the_backstep(
    deliveries: list[Delivery],
) -> None:
    """A thesis robot names no run: a restart far behind the old TickCount starts over at
    once; one just behind shows as late only until it passes the old TickCount."""
    order = FrameOrder()
    newest_frame: dict[int, int] = {}
    for delivery in deliveries:
        before = order.newest
        verdict, stamp = order.see(delivery.tick)
        newest_of_run = delivery.frame > newest_frame.get(delivery.run, -1)
        if newest_of_run:
            newest_frame[delivery.run] = delivery.frame
        if verdict is Order.LATE and newest_of_run:  # held back by the run before it
            assert (delivery.tick - delivery.start) % TICK_WRAP < RESTART_BACKSTEP_MS
        if verdict is Order.RESTART:
            assert before is not None
            assert (before.tick_ms - delivery.tick) % TICK_WRAP >= RESTART_BACKSTEP_MS
            assert stamp.epoch == before.epoch + 1


@given(ticks, st.integers(1, TICK_WRAP // 2 - 1))
def test_tick_after_wraps(tick: int, step: int) -> None:
    later = (tick + step) % TICK_WRAP
    assert tick_after(later, tick)
    assert not tick_after(tick, later)
    assert not tick_after(tick, tick)


def test_a_retired_robot_stays_behind_and_a_new_url_starts_over() -> None:
    order = FrameOrder()
    assert order.see(5000, "a")[0] is Order.NEW
    assert order.see(100, "b")[0] is Order.RESTART
    verdict, stamp = order.see(5033, "a")  # a reply of the robot left behind, late
    assert verdict is Order.LATE and not is_after(stamp, order.newest)
    assert order.see(133, "b")[0] is Order.NEW
    order.forget()  # another URL: perhaps the same robot under another name
    verdict, stamp = order.see(166, "b")
    assert verdict is Order.RESTART and stamp.epoch == 2
    order.forget()
    verdict, stamp = order.see(133, "c")
    assert verdict is Order.RESTART and stamp.epoch == 3
    assert order.see_robot("c") is False
    assert order.see_robot("d") is True  # /status.json names another run: start over
    assert order.see(20, "d")[0] is Order.RESTART
    assert order.see(200, "c")[0] is Order.LATE  # the run before the restart, retired
    with pytest.raises(ValueError, match="TickCount out of range"):
        order.see(TICK_WRAP)


def _clock(**changes: object) -> LinkClock:
    values: dict[str, object] = {
        "now": 100.0,
        "shown_received_at": 99.95,
        "newest_received_at": None,
        "shown_is_current_robot": True,
        "heard_at": 99.99,
        "unreachable": None,
        "frame_period_s": 1 / 30,
        **changes,
    }
    return LinkClock(**values)  # type: ignore[arg-type]


@given(
    period=st.floats(1 / 240, 1.0),
    age=st.floats(0.0, 30.0),
    newest=st.floats(0.0, 30.0),
    heard=st.floats(0.0, 10.0),
)
def test_live_only_while_frames_keep_arriving(
    period: float, age: float, newest: float, heard: float
) -> None:
    newest = min(newest, age)  # the frame shown is one of those received
    heard = min(heard, newest)  # the newest frame's reply was heard too
    view = judge(
        _clock(
            frame_period_s=period,
            shown_received_at=100.0 - age,
            newest_received_at=100.0 - newest,
            heard_at=100.0 - heard,
        )
    )
    assert view.frame_age_ms == pytest.approx(age * 1000.0, abs=1e-3)
    if heard > OFFLINE_AFTER_S:
        assert view.state is ViewState.OFFLINE
    elif newest > live_limit_s(period):
        assert view.state is ViewState.STALE
        assert "no new frame for" in view.reason
    elif age > SHOWN_LIMIT_S:
        assert view.state is ViewState.STALE
        assert "the fusion is behind" in view.reason
    else:
        assert view.state is ViewState.LIVE and view.live


def test_offline_and_stale_say_why() -> None:
    assert judge(_clock(unreachable="timed out")).reason == "the robot does not answer: timed out"
    assert judge(_clock(heard_at=None)).state is ViewState.OFFLINE
    restarted = judge(_clock(shown_is_current_robot=False))
    assert restarted.state is ViewState.STALE and "restarted" in restarted.reason
    nothing = judge(_clock(shown_received_at=None))
    assert (nothing.state, nothing.frame_age_ms) == (ViewState.STALE, None)
    at_30_hz = live_limit_s(1 / 30)
    assert at_30_hz == pytest.approx(0.1 + LIVE_SLACK_S)
