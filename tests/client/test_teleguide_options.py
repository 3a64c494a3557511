"""The console's options form, changes, saved TOML, telemetry helpers and controls table."""

from __future__ import annotations

import argparse
import math
import socket
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from client.cli import build_parser, main
from client.config import ClientConfig, UsageError, load_config
from client.fusion import Eye, FusionOptions, Mode
from client.pipeline import process_reply
from client.teleguide.controls import CONTROLS, control_of, next_eye
from client.teleguide.options import (
    FUSION_PREFIX,
    TELEGUIDE_TABLE,
    OptionsError,
    TeleguideConfig,
    apply_changes,
    form_fields,
    to_toml,
    toml_string,
)
from client.teleguide.telemetry import RateMeter, motion_banner
from protocol.reply import parse_reply
from protocol.resources import Move, parse_resource


def test_the_form_has_every_fusion_option_and_the_console_s_own() -> None:
    fields = {f["name"]: f for f in form_fields(TeleguideConfig(url="http://127.0.0.1:8080"))}
    for name in FusionOptions.model_fields:
        assert FUSION_PREFIX + name in fields
    assert fields["url"]["group"] == "Network"
    assert fields["fusion.canny_aperture"]["group"] == "Edge detection"
    assert fields["fusion.mode"] == {
        **fields["fusion.mode"],
        "kind": "choice",
        "choices": [m.value for m in Mode],
        "value": "colors+lines",
    }
    alpha = fields["fusion.alpha"]
    assert (alpha["kind"], alpha["min"], alpha["max"], alpha["step"]) == ("number", 0, 1, "any")
    assert fields["repeat_hz"]["value"] == 5.0
    groups = [f["group"] for f in fields.values()]
    assert groups.index("Network") < groups.index("Laser") < groups.index("Edge detection")


def test_the_form_never_carries_the_move_token() -> None:
    fields = {f["name"]: f for f in form_fields(TeleguideConfig(token="s3cret"))}
    assert fields["token"]["kind"] == "secret"
    assert fields["token"]["value"] == ""
    assert fields["token"]["set"] is True


def test_changes_are_validated_by_the_model_as_a_whole() -> None:
    config = TeleguideConfig()
    changed = apply_changes(config, {"fusion.mode": "lines", "repeat_hz": "2.5"})
    assert changed.fusion.mode is Mode.LINES
    assert changed.repeat_hz == 2.5
    assert config.fusion.mode is Mode.COLORS_AND_LINES  # the old one untouched
    with pytest.raises(OptionsError) as refused:
        apply_changes(config, {"fusion.canny_low_threshold": "200"})  # above the high one
    assert list(refused.value.errors) == ["fusion.canny_low_threshold"]
    assert "above canny_high_threshold" in refused.value.errors["fusion.canny_low_threshold"]
    with pytest.raises(OptionsError) as unknown:
        apply_changes(config, {"host": "0.0.0.0", "fusion.nope": 1})
    assert set(unknown.value.errors) == {"host", "fusion.nope"}
    with pytest.raises(OptionsError) as bad_url:
        apply_changes(config, {"url": "ftp://robot"})
    assert "url" in bad_url.value.errors


def test_an_empty_token_unsets_it() -> None:
    assert apply_changes(TeleguideConfig(token="t"), {"token": ""}).token is None


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["teleguide", *argv])


def test_saved_toml_is_read_back_by_config_for_teleguide_and_run(tmp_path: Path) -> None:
    config = apply_changes(
        TeleguideConfig(url="http://10.0.0.5:8080", port=9000, token="never-saved"),
        {"fusion.mode": "colors", "fusion.eye": "both", "fusion.alpha": "0.5", "repeat_hz": "3"},
    )
    text = to_toml(config)
    assert "never-saved" not in text
    saved = tmp_path / "teleguide.toml"
    saved.write_text(text, encoding="utf-8")
    back = load_config(_args("--config", str(saved)), TeleguideConfig, TELEGUIDE_TABLE)
    assert back.model_dump(exclude={"token"}) == config.model_dump(exclude={"token"})
    assert tomllib.loads(text)["fusion"]["eye"] == "both"
    run_args = build_parser().parse_args(["run", "--config", str(saved)])
    run_config = load_config(run_args)
    assert type(run_config) is ClientConfig
    assert run_config.fusion == config.fusion


def test_teleguide_flags_win_over_its_config_table(tmp_path: Path) -> None:
    saved = tmp_path / "t.toml"
    saved.write_text("[teleguide]\nport = 9001\nrepeat_hz = 2.0\n", encoding="utf-8")
    config = load_config(
        _args("--config", str(saved), "--repeat-hz", "4", "--mode", "lines"),
        TeleguideConfig,
        TELEGUIDE_TABLE,
    )
    assert (config.port, config.repeat_hz, config.fusion.mode) == (9001, 4.0, Mode.LINES)
    with pytest.raises(UsageError, match="repeat_hz"):
        load_config(_args("--repeat-hz", "0"), TeleguideConfig, TELEGUIDE_TABLE)


@pytest.mark.parametrize(
    ("motion", "banner"),
    [
        ("ok", None),
        (None, None),
        ("refused obstacle 280", "refused: obstacle 280 mm from the hull"),
        ("refused bumper", "refused: a bumper is pressed on that side"),
        ("refused laser stale", "refused: the laser scan is too old to trust"),
        ("refused laser missing", "refused: there is no laser scan"),
        ("refused unseen", "refused: no sensor has seen part of the path yet"),
        ("blocked 37", "blocked: the robot moved 37 mm of its step"),
        ("refused something new", "refused something new"),
        ("something new", "something new"),
    ],
)
def test_the_motion_banner(motion: str | None, banner: str | None) -> None:
    assert motion_banner(motion) == banner


def test_the_rate_meter() -> None:
    meter = RateMeter(window_s=2.0)
    for i in range(11):
        meter.tick(100.0 + i * 0.1)
    assert meter.rate(101.0) == pytest.approx(10.0)
    assert meter.rate(110.0) == 0.0


def test_the_controls_table() -> None:
    moves = {c.value for c in CONTROLS if c.action == "move"}
    assert moves == {m.value for m in Move}
    keys = [key for c in CONTROLS for key in c.keys]
    assert len(keys) == len(set(keys))
    assert {"ArrowUp", "w", "1", "2", "3", "e", " "} <= set(keys)
    assert {c.value for c in CONTROLS if c.action == "mode"} == {m.value for m in Mode}
    assert next_eye(Eye.LEFT) is Eye.RIGHT and next_eye(Eye.BOTH) is Eye.ANAGLYPH
    assert next_eye(Eye.SIDE_BY_SIDE) is Eye.LEFT
    with pytest.raises(KeyError, match="valid: fow"):
        control_of("jump")


def test_cli_mistakes_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["teleguide"]) == 2
    assert capsys.readouterr().err == (
        "morduc-client teleguide: --url is required (or url = ... in the config)\n"
    )
    assert main(["teleguide", "--url", "ftp://robot"]) == 2
    assert "not an http://host[:port] server URL" in capsys.readouterr().err
    assert main(["teleguide", "--url", "http://127.0.0.1:1", "--repeat-hz", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morduc-client teleguide: repeat_hz: ") and err.count("\n") == 1


def test_a_taken_port_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = main(["teleguide", "--url", "http://127.0.0.1:1", "--port", str(port)])
    assert code == 1
    err = capsys.readouterr().err
    assert err == (
        f"morduc-client teleguide: cannot listen on 127.0.0.1:{port}: Address already in use\n"
    )


FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "replies" / "lab"


def _number_fields() -> list[dict[str, object]]:
    return [f for f in form_fields(TeleguideConfig()) if f["kind"] == "number"]


def test_every_number_of_the_form_has_finite_bounds() -> None:
    for field in _number_fields():
        low, high = field.get("min"), field.get("max")
        assert isinstance(low, int | float) and isinstance(high, int | float), field["name"]
        assert math.isfinite(low) and math.isfinite(high) and low <= high, field["name"]


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("timeout", "Infinity"),
        ("timeout", "inf"),
        ("backoff", "inf"),
        ("backoff", "nan"),
        ("fusion.max_laser_dist_mm", "1e30"),
        ("fusion.max_laser_dist_mm", 10**30),
        ("fusion.canny_high_threshold", "inf"),
        ("fusion.laser_disparity", "1e308"),
        ("repeat_hz", "nan"),
    ],
)
def test_an_unbounded_number_is_refused_by_its_field(name: str, value: object) -> None:
    with pytest.raises(OptionsError) as refused:
        apply_changes(TeleguideConfig(), {name: value})
    assert list(refused.value.errors) == [name]


def _within_bounds(field: dict[str, object]) -> st.SearchStrategy[object]:
    low, high = field["min"], field["max"]
    assert isinstance(low, int | float) and isinstance(high, int | float)
    if field["step"] == 1:
        return st.integers(math.ceil(low), math.floor(high))
    return st.floats(float(low), float(high), allow_nan=False)


@st.composite
def form_changes(draw: st.DrawFn) -> dict[str, object]:
    """Any values within the form's bounds for a few of its fields."""
    fields = draw(st.lists(st.sampled_from(_number_fields()), min_size=1, max_size=6))
    return {str(f["name"]): draw(_within_bounds(f)) for f in fields}


@given(changes=form_changes())
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_any_options_within_the_bounds_fuse_and_save_a_toml_that_loads_back(
    changes: dict[str, object], tmp_path_factory: pytest.TempPathFactory
) -> None:
    try:
        config = apply_changes(TeleguideConfig(url="http://127.0.0.1:8080"), changes)
    except OptionsError:  # a check across fields (low above high): refused, nothing changed
        assume(False)
        return
    reply = parse_reply((FIXTURE / "000005_datilaserandimg.bak.jpg.http").read_bytes())
    frame = process_reply(reply, parse_resource("datilaserandimg.bak.jpg"), config.fusion)
    assert frame.jpeg[:2] == b"\xff\xd8"
    saved = tmp_path_factory.mktemp("saved") / "teleguide.toml"
    saved.write_text(to_toml(config), encoding="utf-8")
    back = load_config(_args("--config", str(saved)), TeleguideConfig, TELEGUIDE_TABLE)
    assert back.model_dump(exclude={"token"}) == config.model_dump(exclude={"token"})


@given(
    host=st.text(
        st.characters(codec="utf-8", exclude_categories=("Cs", "Cc", "Zs", "Zl", "Zp")),
        min_size=1,
        max_size=12,
    )
)
@settings(max_examples=60, deadline=None)
def test_a_robot_url_in_any_script_saves_a_toml_that_loads_back(host: str) -> None:
    try:
        config = TeleguideConfig(url=f"http://{host}.local:8080")
    except ValidationError:  # not a host name at all (a slash, a colon, ...): refused
        return
    assert config.url is not None and config.url.isascii()
    loaded = tomllib.loads(to_toml(config))
    assert loaded["url"] == config.url
    assert TeleguideConfig(url=loaded["url"]).url == config.url


def test_the_robot_url_is_its_plain_root() -> None:
    assert TeleguideConfig(url="http://🤖.local:8080").url == "http://xn--yp9h.local:8080"
    assert TeleguideConfig(url="http://[::1]:8080/").url == "http://[::1]:8080"
    for bad in ("http://a:b@host:1", "http://host/x", "http://host?token=1", "ftp://h"):
        with pytest.raises(ValidationError):
            TeleguideConfig(url=bad)
    assert toml_string('a"b\\c\n\x01é') == '"a\\"b\\\\c\\n\\u0001é"'
    tricky = 'a"b\\c\n\x01é'
    assert tomllib.loads("x = " + toml_string(tricky))["x"] == tricky


def test_a_new_url_clears_the_token_unless_one_comes_with_it() -> None:
    config = TeleguideConfig(url="http://10.0.0.5:8080", token="for-10-0-0-5")
    assert apply_changes(config, {"url": "http://10.0.0.6:8080"}).token is None
    both = apply_changes(config, {"url": "http://10.0.0.6:8080", "token": "for-6"})
    assert both.token == "for-6"
    assert apply_changes(config, {"timeout": "5"}).token == "for-10-0-0-5"
