"""The client's configuration: one model for ``--config FILE.toml`` and the flags.

Options come from flags, else ``--config FILE.toml`` (the same names with underscores;
fusion options under ``[fusion]``), else the defaults. Bad input is a :class:`UsageError`
(one line, exit code 2), never a traceback.
"""

from __future__ import annotations

import argparse
import re
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from client.fusion import FusionOptions
from client.inputs import read_text_file
from client.pipeline import DEFAULT_JPEG_QUALITY, MAX_FRAME_PIXELS
from client.plan import RetryPolicy, parse_moves, read_moves_file
from client.ros.topics import DEFAULT_PICKS, TopicError, parse_topics
from protocol.errors import ProtocolError
from protocol.jsondoc import MAX_JSON_BYTES
from protocol.resources import Move, Resource, Service, parse_resource

MAX_PIXELS_LIMIT = 1 << 30
"""``--max-pixels`` at most: OpenCV's own limit for an image (a 3 GB frame)."""
MAX_JSON_BYTES_LIMIT = 1 << 30
"""``--max-json-bytes`` at most 1 GiB."""
IMAGE_SERVICES = (Service.DATILASERANDIMG, Service.STEREO, Service.LASERIMG, Service.LASER)
"""The services ``run`` can turn into frames (``datilaserandimg`` is the fused one)."""

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
_TOKEN = re.compile(r"[\x21-\x7e]+")
"""A header value that cannot split the request: visible ASCII, no spaces."""


class UsageError(ValueError):
    """Bad input from the command line or the config file (exit code 2)."""


class GiveUpError(RuntimeError):
    """More malformed replies than ``--max-errors`` allows."""


class ClientConfig(BaseModel):
    """Everything a client command can be told, from ``--config`` and the flags."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    url: str | None = Field(None, description="the Morduc server, http://host:port")
    service: Service = Field(Service.DATILASERANDIMG, description="the service to request")
    moves: str | list[str] | None = Field(None, description="moves, e.g. fow,fow,lft")
    moves_file: Path | None = Field(None, description="a file of moves")
    resources: str | list[str] | None = Field(
        None, description="record: the exact resources to request, e.g. laser.fow.txt,stereo.jpg"
    )
    frames: int | None = Field(None, gt=0, description="frames to fetch")
    duration: float | None = Field(None, gt=0, description="seconds to run")
    rate: float | None = Field(None, gt=0, description="at most this many requests a second")
    out: Path | None = Field(None, description="output directory")
    rosbag: Path | None = Field(None, description="a new folder for a ROS 2 bag (MCAP) as well")
    topics: str | list[str] | None = Field(
        None, description="the bag's topics, e.g. scan,odom,tf,left (default: docs/bags.md)"
    )
    max_rate: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="at most this many messages a second per topic"
    )
    jpeg_quality: int = Field(DEFAULT_JPEG_QUALITY, ge=1, le=100, description="JPEG quality")
    max_pixels: int = Field(
        MAX_FRAME_PIXELS,
        gt=0,
        le=MAX_PIXELS_LIMIT,
        description="frames declaring more pixels are refused",
    )
    max_json_bytes: int = Field(
        MAX_JSON_BYTES,
        gt=0,
        le=MAX_JSON_BYTES_LIMIT,
        description="JSON documents (/camera.json, camera.json, record.jsonl lines) longer "
        "than this are refused",
    )
    mjpeg_port: int | None = Field(None, ge=0, le=65535, description="MJPEG re-server port")
    mjpeg_host: str = Field("127.0.0.1", description="MJPEG re-server address")
    token: str | None = Field(
        None, description="the server's move token, sent as X-Morduc-Token with each move"
    )
    max_errors: int = Field(
        10, ge=0, description="bad replies (malformed or refused) tolerated before giving up"
    )
    retries: int = Field(5, ge=0, description="retries of a connection error")
    backoff: float = Field(0.2, ge=0, le=60, description="first retry delay in s, doubling")
    timeout: float = Field(10.0, gt=0, le=600, description="seconds to wait for one reply")
    camera_model: Path | None = Field(
        None, description="the head's camera.json (default: the server's, or the recording's)"
    )
    fusion: FusionOptions = Field(default_factory=FusionOptions)

    @field_validator("token")
    @classmethod
    def _visible_ascii(cls, token: str | None) -> str | None:
        if token is not None and not _TOKEN.fullmatch(token):
            raise ValueError("the token must be printable ASCII without spaces")
        return token

    @property
    def retry_policy(self) -> RetryPolicy:
        """The fetchers' retry policy."""
        return RetryPolicy(retries=self.retries, backoff_s=self.backoff, timeout_s=self.timeout)

    def topic_picks(self) -> frozenset[str]:
        """The bag's (or the live bridge's) topics: ``topics``, else the default set."""
        if self.topics is None:
            return DEFAULT_PICKS
        try:
            return parse_topics(self.topics)
        except TopicError as err:
            raise UsageError(str(err)) from err

    def move_list(self) -> list[Move | None]:
        """The moves of ``moves`` or ``moves_file``; :class:`UsageError` on a bad one."""
        if self.moves is not None and self.moves_file is not None:
            raise UsageError("give --moves or --moves-file, not both")
        try:
            if self.moves_file is not None:
                return read_moves_file(self.moves_file)
            if isinstance(self.moves, list):
                return parse_moves(",".join(self.moves))
            return parse_moves(self.moves or "")
        except OSError as err:
            raise UsageError(f"cannot read moves file {self.moves_file}: {err.strerror}") from err
        except ValueError as err:
            raise UsageError(str(err)) from err

    def resource_list(self) -> list[Resource] | None:
        """The resources of ``resources`` (any service, move and extension), else ``None``."""
        if self.resources is None:
            return None
        for option in ("moves", "moves_file", "frames", "service"):
            if option in self.model_fields_set:
                flag = "--" + option.replace("_", "-")
                raise UsageError(f"give --resources or {flag}, not both")
        words = self.resources if isinstance(self.resources, list) else [self.resources]
        names = [name for word in words for name in word.replace(",", " ").split()]
        if not names:
            raise UsageError("--resources names no resource")
        try:
            return [parse_resource(name) for name in names]
        except ProtocolError as err:
            raise UsageError(str(err)) from err


COMMAND_TABLES = ("teleguide",)
"""``--config`` tables of one command's own keys: that command reads them, the others skip them."""

ConfigT = TypeVar("ConfigT", bound=ClientConfig)


def _first_line(err: BaseException) -> str:
    return (str(err) or type(err).__name__).splitlines()[0][:200]


def validation_message(err: ValidationError) -> str:
    problems = []
    for error in err.errors():
        where = ".".join(str(part) for part in error["loc"])
        message = error["msg"].removeprefix("Value error, ")
        problems.append(f"{where}: {message}" if where else message)
    return "; ".join(problems)


def load_config(
    args: argparse.Namespace,
    model: type[ConfigT] = ClientConfig,  # type: ignore[assignment]
    table: str | None = None,
) -> ConfigT:
    """Merge the defaults, ``--config FILE.toml`` and the flags (flags win) into ``model``.

    ``table`` names the command's own table of ``COMMAND_TABLES``, read as top-level keys.
    """
    data: dict[str, Any] = {}
    if args.config is not None:
        try:
            data = tomllib.loads(read_text_file(Path(args.config)))
        except OSError as err:
            raise UsageError(f"cannot read config {args.config}: {err.strerror}") from err
        except (ValueError, RecursionError) as err:  # ValueError: also an int past 4,300 digits
            raise UsageError(f"config {args.config} is not TOML: {_first_line(err)}") from err
    fusion = dict(data.pop("fusion", None) or {})
    tables = {name: data.pop(name, None) for name in COMMAND_TABLES}
    if table is not None and isinstance(tables[table], dict):
        data.update(tables[table])
    for name in model.model_fields:
        value = getattr(args, name, None)
        if value is not None:
            data[name] = value
    for name in FusionOptions.model_fields:
        value = getattr(args, f"fusion_{name}", None)
        if value is not None:
            fusion[name] = value
    try:
        return model(**data, fusion=fusion)
    except ValidationError as err:
        where = f"config {args.config}: " if args.config is not None else ""
        raise UsageError(where + validation_message(err)) from err
    except TypeError as err:
        raise UsageError(f"config {args.config}: {err}") from err
