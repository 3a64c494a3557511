"""The console's options form, changes, saved TOML, telemetry helpers and controls table."""

from __future__ import annotations

import argparse
import socket
import tomllib
from pathlib import Path

import pytest

from client.cli import build_parser, main
from client.config import ClientConfig, UsageError, load_config
from client.fusion import Eye, FusionOptions, Mode
from client.teleguide.controls import CONTROLS, control_of, next_eye
from client.teleguide.options import (
    FUSION_PREFIX,
    TELEGUIDE_TABLE,
    OptionsError,
    TeleguideConfig,
    apply_changes,
    form_fields,
    to_toml,
)
from client.teleguide.telemetry import RateMeter, motion_banner
from protocol.resources import Move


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
        ("refused obstacle 280", "refused: obstacle 280 mm ahead"),
        ("refused bumper", "refused: a front bumper is pressed"),
        ("refused laser stale", "refused: the laser scan is stale"),
        ("refused laser missing", "refused: laser missing"),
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
    assert next_eye(Eye.LEFT) is Eye.RIGHT and next_eye(Eye.BOTH) is Eye.LEFT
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
