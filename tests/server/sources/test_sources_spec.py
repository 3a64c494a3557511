"""The source-string grammar: ``scheme[:argument][?key=value&...]`` and the laser modes' pairs."""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.config import load_settings
from server.errors import SourceSpecError
from server.sources.spec import SourceSpec, build_spec, parse_pair, parse_spec
from server.wiring import plan

keys = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)
options = st.lists(st.tuples(keys, st.text(max_size=12)), max_size=4).map(tuple)
arguments = st.text(max_size=20)


@pytest.mark.parametrize(
    ("text", "scheme", "argument", "pairs"),
    [
        ("sim", "sim", "", ()),
        ("sim:corridor?seed=5&fps=15", "sim", "corridor", (("seed", "5"), ("fps", "15"))),
        ("stereo:?row=240", "stereo", "", (("row", "240"),)),
        ("stereo?row=240", "stereo", "", (("row", "240"),)),
        ("v4l2:0,1?fps=15", "v4l2", "0,1", (("fps", "15"),)),
        ("file:frames/img_??.jpg", "file", "frames/img_??.jpg", ()),
        ("file:frames/img_??.jpg?fps=5", "file", "frames/img_??.jpg", (("fps", "5"),)),
        ("file:a?", "file", "a?", ()),
        ("lms200:socket://host:4001", "lms200", "socket://host:4001", ()),
        ("lms200:/dev/ttyUSB0?baud=9600&target_baud=", "lms200", "/dev/ttyUSB0",
         (("baud", "9600"), ("target_baud", ""))),
        ("lms200:rfc2217://h:1?ign_set_control&baud=9600", "lms200",
         "rfc2217://h:1?ign_set_control&baud=9600", ()),
        ("stereo?calib=a%26b%3F.yaml", "stereo", "", (("calib", "a&b?.yaml"),)),
    ],
)  # fmt: skip
def test_a_spec_splits_into_scheme_argument_and_options(
    text: str, scheme: str, argument: str, pairs: tuple[tuple[str, str], ...]
) -> None:
    assert parse_spec(text) == SourceSpec(text, scheme, argument, pairs)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "expected scheme[:argument][?key=value&...]"),
        ("Sim", "expected scheme[:argument][?key=value&...]"),
        ("sim?seed", "the options after '?' are key=value items joined by '&', got 'seed'"),
        ("sim!x", "expected scheme[:argument][?key=value&...]"),
    ],
)
def test_a_spec_outside_the_grammar_names_what_is_wrong(text: str, message: str) -> None:
    with pytest.raises(SourceSpecError, match=re.escape(f"camera {text!r}: {message}")):
        parse_spec(text, "camera")


@given(st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True), arguments, options)
def test_build_then_parse_gives_the_parts_back(
    scheme: str, argument: str, pairs: tuple[tuple[str, str], ...]
) -> None:
    if not pairs and "?" in argument:
        argument = argument.replace("?", "")  # a trailing ?k=v in it would read as options
    spec = parse_spec(build_spec(scheme, argument, pairs))
    assert (spec.scheme, spec.argument, spec.options) == (scheme, argument, pairs)


@given(
    st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True),
    options,
    st.text(max_size=30).filter(lambda inner: not inner.startswith("?")),
)
def test_a_pair_keeps_the_inner_spec_whole(
    scheme: str, pairs: tuple[tuple[str, str], ...], inner: str
) -> None:
    text = build_spec(scheme, options=pairs) + (":" + inner if inner else "")
    outer, got = parse_pair(text)
    assert (outer.scheme, outer.options, got) == (scheme, pairs, inner)


def test_a_modes_options_may_follow_its_colon() -> None:
    assert parse_pair("fused:?row=240")[0].options == (("row", "240"),)
    outer, inner = parse_pair("fused:?row=240:lms200:/dev/ttyUSB0?baud=38400")
    assert outer.options == (("row", "240"),) and inner == "lms200:/dev/ttyUSB0?baud=38400"
    assert parse_pair("fused:lms200:/dev/ttyUSB0?baud=38400") == (
        SourceSpec("fused:lms200:/dev/ttyUSB0?baud=38400", "fused"),
        "lms200:/dev/ttyUSB0?baud=38400",
    )


@given(st.text(max_size=40))
def test_any_text_parses_or_is_a_source_spec_error(text: str) -> None:
    for parse in (parse_spec, parse_pair):
        try:
            parse(text)
        except SourceSpecError as err:
            assert "\n" not in str(err), "one line"


@given(st.sampled_from(["camera", "laser", "drive"]), st.text(max_size=40))
def test_any_source_setting_is_read_or_is_a_source_spec_error(kind: str, text: str) -> None:
    settings = load_settings(**{kind: text})
    try:
        plan(settings)
    except SourceSpecError:
        pass


@given(
    st.sampled_from(["sim", "v4l2:0", "file:x.mp4", "stereo", "fused", "both:sim"]),
    st.lists(st.tuples(keys | st.sampled_from(["seed", "fps", "row", "calib"]), st.text()),
             max_size=3),
)  # fmt: skip
def test_any_options_are_taken_or_are_a_source_spec_error(
    base: str, pairs: list[tuple[str, str]]
) -> None:
    kind = "laser" if base.partition(":")[0] in ("stereo", "fused", "both") else "camera"
    text = base + "?" + "&".join(f"{k}={v}" for k, v in pairs) if pairs else base
    try:
        plan(load_settings(**{kind: text}))
    except SourceSpecError:
        pass
