"""The resource grammar: every form of docs/protocol.md section 1, and every way to get it wrong."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import ProtocolError, ResourceError
from protocol.resources import (
    Extension,
    Move,
    Resource,
    Service,
    all_resources,
    build_resource,
    parse_path,
    parse_resource,
)


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        ("/stereo.jpg", Resource(Service.STEREO, None, Extension.JPG)),
        ("/stereo.fow.jpg", Resource(Service.STEREO, Move.FORWARD, Extension.JPG)),
        ("/laser.bak.txt", Resource(Service.LASER, Move.BACKWARD, Extension.TXT)),
        ("/datilaserandImg.rgh.jpg", Resource(Service.DATILASERANDIMG, Move.RIGHT, Extension.JPG)),
        ("/LASERIMG.LFT.JPG", Resource(Service.LASERIMG, Move.LEFT, Extension.JPG)),
        ("/laser.jpg", Resource(Service.LASER, None, Extension.JPG)),
        ("/laser.txt", Resource(Service.LASER, None, Extension.TXT)),
        ("/datilaserandimg.jpg?x=1&y=2", Resource(Service.DATILASERANDIMG, None, Extension.JPG)),
        ("laser.txt", Resource(Service.LASER, None, Extension.TXT)),
    ],
)
def test_protocol_examples_parse(path: str, expected: Resource) -> None:
    assert parse_resource(path) == expected


@pytest.mark.parametrize(
    ("path", "named"),
    [
        ("/camera.jpg", "unknown service 'camera'"),
        ("/stereo.up.jpg", "unknown move 'up'"),
        ("/stereo.png", "unknown extension 'png'"),
        ("/stereo.txt", "no resource stereo.txt"),
        ("/laserimg.fow.txt", "no resource laserimg.txt"),
        ("/../etc/passwd", "illegal resource '/../etc/passwd'"),
        ("/a/stereo.jpg", "illegal resource '/a/stereo.jpg'"),
        ("/stereo..jpg", "illegal resource"),
        ("/stereo.fow.fow.jpg", "illegal resource"),
        ("/", "illegal resource '/'"),
        ("", "illegal resource ''"),
    ],
)
def test_bad_paths_name_what_was_wrong_and_list_valid_forms(path: str, named: str) -> None:
    with pytest.raises(ResourceError) as info:
        parse_resource(path)
    message = str(info.value)
    assert named in message
    assert "datilaserandimg.jpg" in message
    assert "fow, bak, lft, rgh" in message


def test_resource_error_is_a_protocol_error() -> None:
    assert issubclass(ResourceError, ProtocolError)


def test_table_parts_match_the_thesis() -> None:
    parts = {r.name: r.parts for r in all_resources() if r.move is None}
    assert parts["stereo.jpg"].image and parts["stereo.jpg"].odometry
    assert not parts["stereo.jpg"].laser_data and not parts["stereo.jpg"].laser_map
    assert parts["laser.jpg"].laser_map and not parts["laser.jpg"].image
    assert parts["laserimg.jpg"].laser_map and parts["laserimg.jpg"].image
    assert parts["laser.txt"].laser_data and not parts["laser.txt"].odometry
    assert parts["datilaserandimg.jpg"].laser_data and parts["datilaserandimg.jpg"].image
    assert parts["datilaserandimg.jpg"].odometry


def test_every_resource_counts() -> None:
    # Six (service, extension) pairs, each with no move and four moves.
    assert len(all_resources()) == 30
    assert len({r.name for r in all_resources()}) == 30


def test_content_types() -> None:
    assert parse_resource("/laser.txt").content_type == "text/plain"
    assert parse_resource("/laser.jpg").content_type == "image/jpeg"


resources = st.sampled_from(all_resources())


@given(resources)
def test_round_trip(resource: Resource) -> None:
    assert parse_resource(build_resource(resource)) == resource


@given(resources, st.data())
def test_case_insensitive(resource: Resource, data: st.DataObject) -> None:
    path = build_resource(resource)
    flips = data.draw(st.lists(st.booleans(), min_size=len(path), max_size=len(path)))
    mixed = "".join(c.upper() if f else c for c, f in zip(path, flips, strict=True))
    assert parse_resource(mixed) == resource


@given(st.text(max_size=30))
def test_any_text_parses_or_raises_resource_error(text: str) -> None:
    try:
        parse_resource(text)
    except ResourceError:
        pass


@pytest.mark.parametrize(
    "decoded", ["/laser.fow.txt?x", "/laser.fow.txt#x", "/laser.txt?", "/stereo.jpg/x"]
)
def test_a_decoded_path_with_characters_outside_the_grammar_is_refused(decoded: str) -> None:
    # "/laser.fow.txt%3fx" arrives decoded as "/laser.fow.txt?x": no query to drop there.
    with pytest.raises(ResourceError, match="illegal resource"):
        parse_path(decoded)
    assert parse_path("/laser.fow.txt") == Resource(Service.LASER, Move.FORWARD, Extension.TXT)
