"""The bounded JSON reader: what a hostile peer's document cannot do (size, nesting, number
length, non-finite values), and that every well-formed document within bounds reads as
``json.loads`` reads it."""

from __future__ import annotations

import json
import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.camera import CameraModelError, parse_camera_model
from protocol.errors import JsonError, JsonSizeError, ProtocolError
from protocol.jsondoc import (
    MAX_JSON_BYTES,
    MAX_JSON_DEPTH,
    JsonBody,
    JsonValue,
    nesting_depth,
    parse_json,
    parse_json_object,
)

finite_json: st.SearchStrategy[JsonValue] = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(), inner, max_size=5),
    max_leaves=30,
)


def depth_of(value: object) -> int:
    """The oracle: how deep arrays and objects nest, by walking the value."""
    if isinstance(value, list):
        return 1 + max((depth_of(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((depth_of(v) for v in value.values()), default=0)
    return 0


@given(finite_json)
def test_a_document_within_bounds_reads_as_json_loads_reads_it(value: JsonValue) -> None:
    text = json.dumps(value)
    if depth_of(value) <= MAX_JSON_DEPTH:
        assert parse_json(text.encode()) == json.loads(text)
        assert parse_json(text) == json.loads(text)


@given(finite_json)
def test_the_nesting_depth_is_the_values_depth_whatever_the_strings_hold(
    value: JsonValue,
) -> None:
    assert nesting_depth(json.dumps(value).encode()) == depth_of(value)
    assert nesting_depth(json.dumps(value, ensure_ascii=False).encode()) == depth_of(value)


@given(st.binary(max_size=300))
def test_any_bytes_give_a_value_or_a_json_error(data: bytes) -> None:
    try:
        parse_json(data)
    except JsonError as err:
        assert str(err).startswith("JSON document: ")


@given(st.text(alphabet='[]{}",:\\0123456789.eE-+ aNIfinty', max_size=200))
def test_any_json_like_text_gives_a_value_or_a_json_error(text: str) -> None:
    try:
        value = parse_json(text)
    except JsonError:
        return
    assert value == json.loads(text)


def test_a_5000_digit_integer_is_a_json_error_naming_its_length() -> None:
    with pytest.raises(JsonError, match=r"^/camera.json: a number of 5000 characters") as info:
        parse_json(b'{"fx": ' + b"9" * 5000 + b"}", "/camera.json")
    assert len(str(info.value)) < 120


def test_a_long_fraction_is_refused_too() -> None:
    with pytest.raises(JsonError, match="a number of 5002 characters"):
        parse_json(b"[0." + b"1" * 5000 + b"]")


def test_200k_nested_brackets_are_a_json_error_not_a_recursion_error() -> None:
    with pytest.raises(JsonError, match=f"nested 200000 deep, at most {MAX_JSON_DEPTH}"):
        parse_json(b"[" * 200_000)
    with pytest.raises(JsonError, match="nested 100000 deep"):
        parse_json(b'{"a":' * 100_000)


def test_brackets_in_strings_do_not_count_as_nesting() -> None:
    text = json.dumps({"note": "[" * 1000 + '\\"{{' + "]"})
    assert parse_json(text) == json.loads(text)


def test_nesting_at_the_limit_is_read() -> None:
    deep = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert depth_of(parse_json(deep)) == MAX_JSON_DEPTH
    with pytest.raises(JsonError, match="nested 33 deep"):
        parse_json("[" + deep + "]")


@pytest.mark.parametrize(
    ("number", "message"),
    [
        ("NaN", "NaN where a finite number is needed"),
        ("Infinity", "Infinity where a finite number is needed"),
        ("-Infinity", "-Infinity where a finite number is needed"),
        ("1e999", "the number 1e999 is beyond a float's range"),
        ("-1e999", "the number -1e999 is beyond a float's range"),
    ],
)
def test_a_non_finite_number_is_refused(number: str, message: str) -> None:
    with pytest.raises(JsonError, match=f"^/status.json: {message}"):
        parse_json(f'{{"move_rate": {number}}}', "/status.json")


def test_non_finite_literals_where_allowed_but_never_an_overflow() -> None:
    value = parse_json("[NaN, Infinity, -Infinity]", allow_non_finite=True)
    assert isinstance(value, list)
    assert math.isnan(value[0]) and value[1:] == [math.inf, -math.inf]  # type: ignore[index]
    with pytest.raises(JsonError, match="beyond a float's range"):
        parse_json("[1e400]", allow_non_finite=True)


def test_a_document_over_the_limit_is_refused_before_it_is_parsed() -> None:
    with pytest.raises(JsonSizeError, match="11 bytes, over the limit of 10 bytes") as info:
        parse_json(b"[" + b"1," * 4 + b"1]", max_bytes=10)
    assert info.value.limit == 10
    with pytest.raises(JsonSizeError, match="characters, over the limit"):
        parse_json("[" + "0," * MAX_JSON_BYTES + "0]")
    with pytest.raises(JsonSizeError, match="bytes, over the limit of 10"):
        parse_json('["' + "é" * 5 + '"]', max_bytes=10)  # 8 characters, 13 bytes


def test_the_body_stops_at_the_limit_while_it_arrives() -> None:
    body = JsonBody("/camera.json", max_bytes=100)
    for _ in range(10):
        body.feed(b" " * 10)
    assert body.received == 100
    with pytest.raises(JsonSizeError, match="more than 100 bytes"):
        body.feed(b" ")
    assert body.received == 100  # the refused chunk was not kept


def test_an_announced_length_over_the_limit_is_refused_at_once() -> None:
    with pytest.raises(JsonSizeError, match="10737418240 bytes announced"):
        JsonBody("/camera.json", max_bytes=MAX_JSON_BYTES, declared=10 << 30)


def test_a_body_fed_in_pieces_reads_as_a_whole() -> None:
    text = json.dumps({"left": {"fx": 500.5}, "é": [1, 2]}).encode()
    body = JsonBody("/camera.json")
    for byte in text:
        body.feed(bytes([byte]))
    assert body.document() == json.loads(text)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "not JSON: Expecting value"),
        (b"{", "not JSON: Expecting property name"),
        (b'{"a": 1} {}', "not JSON: Extra data"),
        (b'["\xff"]', "not UTF-8 at byte 2"),
        (b'"unterminated', "not JSON: Unterminated string"),
    ],
)
def test_a_malformed_document_names_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(JsonError, match=f"^record.jsonl line 3: {message}"):
        parse_json(data, "record.jsonl line 3")


def test_an_object_is_asked_for_and_the_error_says_what_came() -> None:
    assert parse_json_object(b'{"a": 1}') == {"a": 1}
    with pytest.raises(JsonError, match="must be a JSON object, got a string"):
        parse_json_object(b'"a"')


@pytest.mark.timeout(60)
def test_escaped_quotes_without_an_end_are_read_in_linear_time() -> None:
    # a quadratic string scan would take hours on this megabyte
    with pytest.raises(JsonError, match="Unterminated string"):
        parse_json(b'"' + b'\\"' * (MAX_JSON_BYTES // 2 - 1))


def test_every_error_is_a_protocol_error() -> None:
    assert issubclass(JsonSizeError, JsonError) and issubclass(JsonError, ProtocolError)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("9" * 5000, "a number of 5000 characters"),
        ("NaN", "NaN where a finite number is needed"),
        ("1e999", "the number 1e999 is beyond a float's range"),
        ("[" * 200_000, "arrays and objects nested 200001 deep"),
    ],
)
def test_the_camera_model_is_read_within_the_same_bounds(value: str, message: str) -> None:
    with pytest.raises(CameraModelError, match=f"^/camera.json: {re.escape(message)}"):
        parse_camera_model('{"baseline_mm": ' + value + "}", "/camera.json")
