"""Where an LMS200 is and how to run it: the driver's configuration from a port URL."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal
from urllib.parse import parse_qsl, urlencode

from protocol.errors import TelegramError
from protocol.lms200.telegram import BAUD_MODES, POWER_UP_BAUD, Variant
from server.errors import SourceSpecError

Mode = Literal["continuous", "poll"]
OPTION_KEYS = frozenset({"baud", "target_baud", "mode", "variant", "max_age_ms"})
"""Query keys the driver takes from a port URL; any others stay for pyserial."""


@dataclass(frozen=True, slots=True)
class LMS200Config:
    """Where the scanner is and how to run it.

    ``url`` is what ``serial.serial_for_url`` opens. ``baud`` is the rate tried first (the
    scanner powers up at 9600); ``target_baud`` the rate to switch to after start-up
    (``None``: stay). ``mode`` ``continuous`` lets the scanner stream; ``poll`` asks for
    each scan. A scan older than ``max_age_ms`` is stale.
    """

    url: str
    baud: int = POWER_UP_BAUD
    target_baud: int | None = None
    mode: Mode = "continuous"
    variant: Variant = field(default_factory=Variant)
    max_age_ms: float = 1000.0
    ack_timeout_s: float = 0.1
    reply_timeout_s: float = 0.3
    retries: int = 3
    startup_attempts: int = 2
    """``start(wait=True)`` gives up after this many failed start-ups (at once if no port)."""
    detect_baud: bool = True
    reconnect_min_s: float = 0.1
    reconnect_max_s: float = 2.0
    silence_s: float = 2.0
    """Continuous mode: with no scan for this long, run the start-up again."""

    def __post_init__(self) -> None:
        if not self.url:
            raise SourceSpecError("an LMS200 needs a port URL, e.g. lms200:/dev/ttyUSB0")
        for name in ("baud", "target_baud"):
            value = getattr(self, name)
            if value is not None and value not in BAUD_MODES:
                raise SourceSpecError(
                    f"LMS200 {name}={value} is not a rate the scanner has; "
                    f"choose one of {sorted(BAUD_MODES)}"
                )
        if self.mode not in ("continuous", "poll"):
            raise SourceSpecError(f"LMS200 mode={self.mode!r}: expected continuous or poll")
        if self.max_age_ms <= 0:
            raise SourceSpecError(f"LMS200 max_age_ms={self.max_age_ms} must be positive")
        if self.retries < 1:
            raise SourceSpecError(f"LMS200 retries={self.retries} must be at least 1")

    @classmethod
    def from_url(cls, url: str, **overrides: Any) -> LMS200Config:
        """Split the driver's options out of ``url``'s query; ``overrides`` win over them.

        ``/dev/ttyUSB0?baud=38400&target_baud=500000&mode=poll&variant=180,100`` opens
        ``/dev/ttyUSB0``; query keys other than :data:`OPTION_KEYS` stay in the URL.
        """
        base, _, query = url.partition("?")
        options: dict[str, str] = {}
        rest: list[tuple[str, str]] = []
        for key, value in parse_qsl(query, keep_blank_values=True):
            if key in OPTION_KEYS:
                options[key] = value
            else:
                rest.append((key, value))
        port_url = base + ("?" + urlencode(rest) if rest else "")
        values: dict[str, Any] = {}
        try:
            if "baud" in options:
                values["baud"] = int(options["baud"])
            if "target_baud" in options:
                target = options["target_baud"]
                values["target_baud"] = int(target) if target not in ("", "none") else None
            if "mode" in options:
                values["mode"] = options["mode"]
            if "variant" in options:
                values["variant"] = Variant.parse(options["variant"])
            if "max_age_ms" in options:
                values["max_age_ms"] = float(options["max_age_ms"])
        except (ValueError, TelegramError) as err:
            raise SourceSpecError(f"illegal LMS200 option in {url!r}: {err}") from err
        if isinstance(overrides.get("variant"), str):
            overrides["variant"] = Variant.parse(overrides["variant"])
        values.update(overrides)
        return cls(url=port_url, **values)
