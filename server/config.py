"""The server's one settings model: defaults < ``--config FILE.toml`` < ``MORDUC_*`` < flags."""

from __future__ import annotations

import ipaddress
import os
import re
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

ScanMethod = Literal["max", "min", "mean", "median"]
Network = ipaddress.IPv4Network | ipaddress.IPv6Network
MAX_SEED = 2**64 - 1
"""The largest simulator seed (numpy's generators take any integer from 0 up; 64 bits is
plenty, and a bound keeps a thousand-digit seed out)."""


class ServerSettings(BaseSettings):
    """Everything ``morduc-server`` can be told. Each field is a flag, an env var and a key."""

    model_config = SettingsConfigDict(
        env_prefix="MORDUC_", extra="forbid", frozen=True, allow_inf_nan=False
    )

    host: str = Field(
        "127.0.0.1",
        description="address to listen on: 127.0.0.1 loopback only, 0.0.0.0 every IPv4 "
        "address, :: every IPv6 and IPv4 address",
    )
    port: int = Field(8080, ge=0, le=65535, description="TCP port (0 = any free port)")
    max_connections: int = Field(
        512, ge=1, description="open connections at most; beyond it new ones get 503 and close"
    )
    max_streams: int = Field(
        32, ge=0, description="/stream.mjpg viewers at most; beyond it 503 with Retry-After"
    )
    header_timeout_s: float = Field(
        5.0, gt=0, description="seconds a connection has to send a whole request head"
    )
    keepalive_timeout_s: float = Field(
        5.0, gt=0, description="seconds an idle keep-alive connection stays open"
    )
    max_connections_per_client: int = Field(
        64,
        ge=1,
        description="open connections from one client address at most (an IPv6 client: its "
        "/64), looked at before --max-connections; beyond it new ones get 503 and close. "
        "Connections over --unix and from --trusted-proxy peers carry many clients: they "
        "count only toward --max-connections",
    )
    unix: Path | None = Field(
        None,
        description="also listen on this Unix socket, for a reverse proxy on the robot's "
        "machine (deploy/nginx.conf); with --trusted-proxy unix, what the proxy says there "
        "names the client",
    )
    unix_mode: str = Field(
        "660",
        description="permissions of the --unix socket file, octal (660: its owner and "
        "group may connect, nobody else)",
    )
    camera: str = Field(
        "sim",
        description="camera source: sim[:SCENE] | v4l2:N | v4l2:N,M | file:PATH (video or glob)",
    )
    laser: str = Field(
        "sim",
        description="laser source: sim[:SCENE] | lms200:<pyserial URL> | stereo | "
        "both[:PRIMARY] | fused[:PRIMARY] (PRIMARY = sim or lms200:URL, sim when left out; "
        "the mode's own options go before that colon: fused?row=240:lms200:URL?baud=38400)",
    )
    drive: str = Field("sim", description="drive source: sim[:SCENE]")
    scene: str = Field("lab", description="simulator scene: a built-in name or a .toml path")
    seed: int = Field(
        0,
        ge=0,
        le=MAX_SEED,
        description="simulator seed, 0 to 2**64-1: the same seed gives the same laser noise "
        "and wheel slip; with --clock wall, TickCount and which scan a reply carries still "
        "follow the clock",
    )
    clock: Literal["wall", "steps"] = Field(
        "wall",
        description="what the replies' time follows: wall (TickCount in ms since start) or "
        "steps (one frame period per step made, Date fixed, laser age 0, the simulated "
        "laser's noise following the pose: a recorded drive repeats byte for byte; needs "
        "the simulated laser and drive)",
    )
    fps: float = Field(30.0, gt=0, le=240, description="camera frame rate to capture at")
    width: int = Field(640, ge=16, le=4096, description="simulated camera width per eye (px)")
    height: int = Field(480, ge=16, le=4096, description="simulated camera height (px)")
    baseline_mm: float = Field(120.0, ge=50, le=200, description="simulated stereo baseline (mm)")
    step_mm: float = Field(100.0, gt=0, le=2000, description="length of one fow/bak step (mm)")
    step_deg: float = Field(10.0, gt=0, le=180, description="angle of one lft/rgh step (degrees)")
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of every image")
    laser_max_age_ms: float = Field(
        500.0, gt=0, description="a laser scan older than this is reported stale"
    )
    scan_row: int | None = Field(
        None, ge=0, description="image row of the stereo scan (default: the principal row)"
    )
    scan_method: ScanMethod = Field(
        "median", description="how the stereo scan reduces each bearing's window of disparities"
    )
    stereo_disparities: int = Field(
        96,
        ge=16,
        le=512,
        multiple_of=16,
        description="stereo scan disparity search range in px (96 sees down to ~0.5 m)",
    )
    stereo_offset_mm: str | None = Field(
        None,
        description="where the left eye sits from the laser, 'AHEAD,LEFT' in mm "
        "(default: the simulator's mounting, else 0,0)",
    )
    calib: Path | None = Field(
        None,
        description="stereo calibration file of real cameras (from morduc-stereo calibrate); "
        "checked at start-up",
    )
    head_forward_mm: float | None = Field(
        None,
        description="the stereo head's optical centre ahead of the laser, mm (with --calib; "
        "default: the simulator's mounting)",
    )
    head_height_mm: float | None = Field(
        None,
        gt=0,
        description="the stereo head's optical centre above the floor, mm (with "
        "--calib; default: the simulator's)",
    )
    laser_height_mm: float | None = Field(
        None,
        ge=0,
        description="the laser plane above the floor, mm (with --calib; default: the simulator's)",
    )
    safety_stop_mm: float = Field(
        300.0,
        ge=0,
        description="refuse a forward step that would bring the hull this near a laser "
        "return in the path",
    )
    robot_width_mm: float | None = Field(
        None,
        gt=0,
        description="the robot's width for the safety stop's path "
        "(default: the drive's own, twice its radius: 500 for the simulator)",
    )
    path_margin_mm: float = Field(
        100.0, ge=0, description="margin each side of the robot's path for the safety stop"
    )
    laser_latency_ms: float = Field(
        0.0,
        ge=0,
        description="how long before its stamp a scan may have been measured (a delivery "
        "delay its driver cannot see, e.g. a serial line over a network): the safety stop "
        "checks each scan from every pose of that window",
    )
    allow_move: str = Field(
        "127.0.0.0/8,::1", description="clients allowed to move the robot: CIDR,CIDR,..."
    )
    move_token: str | None = Field(
        None, description="when set, moves need header X-Morduc-Token or query token="
    )
    move_rate: float = Field(10.0, gt=0, description="moves per second allowed per client")
    trusted_proxy: str | None = Field(
        None,
        description="reverse proxies whose X-Forwarded-For / Forwarded name the client: "
        "CIDR,CIDR,... and 'unix' for the --unix socket's peers (from any other peer those "
        "headers are ignored)",
    )

    @field_validator("allow_move")
    @classmethod
    def _cidrs(cls, value: str) -> str:
        _networks(value)
        return value

    @field_validator("trusted_proxy")
    @classmethod
    def _proxies(cls, value: str | None) -> str | None:
        _networks(value, UNIX_PROXY)
        return value

    @field_validator("unix")
    @classmethod
    def _socket_path(cls, value: Path | None) -> Path | None:
        if value is not None and not 0 < len(os.fsencode(value)) <= MAX_UNIX_PATH_BYTES:
            raise ValueError(f"a Unix socket path is 1 to {MAX_UNIX_PATH_BYTES} bytes long")
        return value

    @field_validator("unix_mode")
    @classmethod
    def _mode(cls, value: str) -> str:
        if not re.fullmatch(r"0?[0-7]{3}", value):
            raise ValueError("expected octal permissions such as 660")
        return value

    @field_validator("calib")
    @classmethod
    def _calibration_file(cls, value: Path | None) -> Path | None:
        # checked at start-up whatever the laser, not first when the stereo scan opens it
        if value is not None and not value.is_file():
            why = "is not a file" if value.exists() else "does not exist"
            raise ValueError(f"calibration file {value} {why}")
        return value

    @field_validator("stereo_offset_mm")
    @classmethod
    def _offset(cls, value: str | None) -> str | None:
        if value is not None:
            parts = value.split(",")
            if len(parts) != 2:
                raise ValueError("expected AHEAD,LEFT in mm, e.g. 100,60")
            [float(p) for p in parts]
        return value

    def allowed_networks(self) -> list[Network]:
        """The parsed ``allow_move`` networks."""
        return _networks(self.allow_move)

    def trusted_proxies(self) -> list[Network]:
        """The parsed ``trusted_proxy`` networks (none by default; ``unix`` is not one)."""
        return _networks(self.trusted_proxy, UNIX_PROXY)

    def trusts_unix_proxy(self) -> bool:
        """Whether ``trusted_proxy`` names the peers of the ``--unix`` socket."""
        return UNIX_PROXY in _parts(self.trusted_proxy)

    def unix_permissions(self) -> int:
        """``unix_mode`` as a number (``0o660``)."""
        return int(self.unix_mode, 8)


UNIX_PROXY: Literal["unix"] = "unix"
"""How ``--trusted-proxy`` names the peer of a connection over the ``--unix`` socket."""
MAX_UNIX_PATH_BYTES = 107
"""The longest path a Unix socket can be bound to on Linux (``sun_path`` less its NUL)."""


def _parts(value: str | None) -> list[str]:
    return [part.strip() for part in (value or "").split(",") if part.strip()]


def _networks(value: str | None, *words: str) -> list[Network]:
    """``CIDR,CIDR,...`` parsed, less the ``words`` it may also hold; a bad part raises
    ``ValueError`` naming it."""
    return [ipaddress.ip_network(part, strict=False) for part in _parts(value) if part not in words]


class SettingsError(ValueError):
    """A bad setting; the message is one line naming the setting and the value."""


def load_settings(config_file: Path | None = None, **flags: Any) -> ServerSettings:
    """Settings from defaults, then the TOML file, then ``MORDUC_*``, then ``flags``."""
    if config_file is not None and not config_file.is_file():
        raise SettingsError(f"config file {str(config_file)!r} not found")

    class _Settings(ServerSettings):
        @classmethod
        def settings_customise_sources(
            cls,
            settings_cls: type[BaseSettings],
            init_settings: PydanticBaseSettingsSource,
            env_settings: PydanticBaseSettingsSource,
            dotenv_settings: PydanticBaseSettingsSource,
            file_secret_settings: PydanticBaseSettingsSource,
        ) -> tuple[PydanticBaseSettingsSource, ...]:
            sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
            if config_file is not None:
                sources.append(TomlConfigSettingsSource(settings_cls, toml_file=config_file))
            return tuple(sources)

    given = {k: v for k, v in flags.items() if v is not None}
    try:
        settings = _Settings(**given)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "settings"
        given = first.get("input")
        shown = str(given) if isinstance(given, Path) else given
        raise SettingsError(
            f"bad setting {where}={shown!r}: {first['msg'].removeprefix('Value error, ')}"
        ) from err
    except ValueError as err:  # a TOML file that does not parse
        raise SettingsError(f"config file {config_file}: {err}") from err
    return ServerSettings.model_construct(**settings.model_dump())
