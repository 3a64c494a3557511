"""The console's operator distances and its move gate, pure: hull clearance along the path,
directions in words, obstacle rows, the footprint's verdict and shapes, and no move sent
unless the view is live (hypothesis)."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from client.teleguide.clearance import (
    Hull,
    Verdict,
    direction_words,
    floor_shapes,
    forward_verdict,
    image_shapes,
    nearest_in_path,
    obstacle_rows,
)
from client.teleguide.documents import SafetyView, StatusSettings, safety_view
from client.teleguide.events import MoveOutcome
from client.teleguide.feed import Feed
from client.teleguide.liveness import LinkClock, judge
from client.teleguide.moves import MoveForwarder
from client.teleguide.ordering import FrameOrder
from client.teleguide.state import ChangeSignal, SessionState
from protocol.camera import parse_camera_model
from protocol.headers import NO_RETURN
from protocol.resources import Move

HULL = Hull()
samples = st.lists(
    st.one_of(st.integers(0, 20_000), st.sampled_from([NO_RETURN, 8183, 8190])),
    min_size=181,
    max_size=181,
)


def _naive_nearest(scan: list[int], hull: Hull) -> tuple[float, int] | None:
    """The slow, obvious reading of the rule: each return, its point, in the path or not."""
    best = None
    for bearing, value in enumerate(scan):
        if 8183 <= value <= 8191:
            continue
        angle = math.radians(bearing - 90)
        ahead, left = value * math.cos(angle), value * math.sin(angle)
        if ahead <= 1e-9 or abs(left) > hull.radius_mm + hull.margin_mm:  # 0 and 180: beside
            continue
        clearance = max(0.0, value - hull.radius_mm)
        if best is None or clearance < best[0]:
            best = (clearance, bearing)
    return best


@given(samples)
@settings(max_examples=200, deadline=None)
def test_the_clearance_along_the_path_is_the_nearest_return_in_it(scan: list[int]) -> None:
    nearest = nearest_in_path(scan, HULL)
    expected = _naive_nearest(scan, HULL)
    if expected is None:
        assert nearest is None
    else:
        assert nearest is not None
        assert nearest.clearance_mm == pytest.approx(expected[0])
        assert max(0.0, scan[nearest.bearing_deg] - HULL.radius_mm) == pytest.approx(expected[0])
        assert nearest.range_mm == scan[nearest.bearing_deg]


@pytest.mark.parametrize(
    ("bearing", "words"),
    [
        (90, "ahead"),
        (92, "ahead"),
        (102, "12° left"),
        (78, "12° right"),
        (180, "90° left"),
        (0, "90° right"),
    ],
)
def test_directions_as_people_say_them(bearing: int, words: str) -> None:
    assert direction_words(bearing) == words


def test_obstacles_seen_by_both_eyes_are_listed_once_nearest_first() -> None:
    scan = [5000] * 181
    scan[100] = 900  # 10 degrees left, in the path
    scan[60] = 700  # 30 degrees right, beside it
    groups = [
        {"bearings_deg": [104, 96]},  # the left eye's view of the first
        {"bearings_deg": [64, 55]},
        {"bearings_deg": [102, 95]},  # the right eye's view of the first
    ]
    rows = obstacle_rows(groups, scan, HULL)
    assert [row["bearing_deg"] for row in rows] == [60, 100]
    assert rows[0]["text"] == "450 mm from the hull, 30° right"
    assert rows[1]["text"] == "650 mm from the hull, 10° left (in the path)"
    assert rows[1]["laser_mm"] == 900


def _view(fow: str, clearance: float | None) -> SafetyView:
    return safety_view(
        {"moves": {"fow": fow, "bak": "ok", "lft": "ok", "rgh": "ok"}, "clearance_mm": clearance}
    )


@given(st.floats(0, 10_000), st.sampled_from(["ok", "refused obstacle 120", "refused unseen"]))
def test_the_footprint_is_refused_exactly_when_the_move_would_be(
    clearance: float, fow: str
) -> None:
    verdict = forward_verdict(_view(fow, clearance), HULL)
    if fow != "ok":
        assert verdict is Verdict.REFUSED
    elif clearance < HULL.stop_mm + 2 * HULL.step_mm:
        assert verdict is Verdict.NEAR  # warned before the wall, still allowed
    else:
        assert verdict is Verdict.CLEAR
    assert forward_verdict(None, HULL) is Verdict.UNKNOWN


def test_the_hull_comes_from_the_robot_s_settings() -> None:
    hull = Hull.of(StatusSettings(robot_width_mm=600, step_mm=50, safety_stop_mm=200))
    assert (hull.radius_mm, hull.step_mm, hull.stop_mm, hull.margin_mm) == (300, 50, 200, 100)
    assert Hull.of(StatusSettings()) == HULL


def test_the_footprint_on_the_floor_and_in_the_image() -> None:
    shapes = floor_shapes(HULL, 1200.0)
    assert shapes["stop"] == [[1150.0, -250.0], [1150.0, 250.0]]  # the obstacle less the stop
    assert max(x for x, _ in shapes["step"]) == pytest.approx(HULL.radius_mm + HULL.step_mm)
    assert "stop" not in floor_shapes(HULL, 200.0)  # already within the stop
    eye = {"width": 640, "height": 480, "fx": 384.4, "fy": 384.4, "cx": 319.5, "cy": 239.5}
    camera = parse_camera_model(
        '{"left": %s, "right": %s, "baseline_mm": 120, "head_forward_mm": 100, '
        '"head_height_mm": 1000, "laser_height_mm": 300}' % ((str(eye).replace("'", '"'),) * 2)
    )
    eyes = image_shapes(floor_shapes(HULL, 3000.0), camera, HULL.radius_mm)
    left = eyes["left"]
    assert "step" not in left  # under the level head's view: the floor shows from 1.7 m
    assert all(0.99 <= v <= 1.0 for _, v in left["edge"])  # where the path comes into view
    assert all(0 <= u <= 1 and 0.5 < v <= 1.0 for u, v in left["path"])
    assert left["edge"][0][0] > left["edge"][1][0]  # its right side is to the right
    assert eyes["right"]["edge"][0][0] < left["edge"][0][0]  # the right eye sees it leftward


class RecordingLink:
    """A link that records what it was asked to fetch (and never answers: not needed)."""

    def __init__(self) -> None:
        self.asked: list[Any] = []
        self.host = "127.0.0.1:1"

    async def fetch(self, resource: Any, headers: Any = None) -> Any:
        self.asked.append(resource)
        raise AssertionError("not reached in this test")


@given(
    unreachable=st.booleans(),
    shown_age=st.floats(0, 5),
    newest_age=st.floats(0, 5),
    heard_age=st.floats(0, 5),
    current=st.booleans(),
)
@settings(max_examples=150, deadline=None)
def test_no_move_is_sent_unless_the_view_is_live(
    unreachable: bool, shown_age: float, newest_age: float, heard_age: float, current: bool
) -> None:
    newest_age = min(newest_age, shown_age)
    clock = LinkClock(
        now=100.0,
        shown_received_at=100.0 - shown_age,
        newest_received_at=100.0 - newest_age,
        shown_is_current_robot=current,
        heard_at=100.0 - min(heard_age, newest_age),
        unreachable="timed out" if unreachable else None,
        frame_period_s=1 / 30,
    )
    view = judge(clock)
    link = RecordingLink()
    verdicts: Feed[MoveOutcome] = Feed()
    forwarder = MoveForwarder(
        SessionState(),
        FrameOrder(),
        ChangeSignal(),
        verdicts=verdicts,
        liveness=lambda: view,
        hull=Hull,
        take=lambda reply: None,
    )

    async def press() -> MoveOutcome:
        try:
            return await forwarder.move(link, Move.FORWARD, "key ArrowUp")  # type: ignore[arg-type]
        except AssertionError:
            return MoveOutcome(Move.FORWARD, None, 200, "sent")

    outcome = asyncio.run(press())
    if view.live:
        assert link.asked, view  # a live view does not refuse
    else:
        assert link.asked == [] and outcome.status == 409  # not sent, and said why
        assert view.reason in outcome.text and "driving blind is refused" in outcome.text
