"""The LMS200 as the robot's laser source: ``lms200:<serial URL>[?options]``."""

from __future__ import annotations

from typing import Any

from server.errors import DeviceError, SourceSpecError
from server.lms200.config import LMS200Config
from server.lms200.driver import LMS200Driver
from server.sources.base import LaserReading, LaserSource

SCHEME = "lms200"


class LMS200Laser(LaserSource):
    """A real (or emulated) SICK LMS200 read over pyserial.

    ``read()`` is the latest scan, ``None`` until the first arrives; ``age_ms()``,
    ``stale`` and ``stats()`` are what the server reports (``X-Laser-Age-Ms``, 503 before
    the first scan, counters in ``/status.json``). The driver starts in the background and
    keeps retrying with back-off, unless ``wait=True`` asks to fail fast.
    """

    name = "lms200"

    def __init__(self, config: LMS200Config | str, *, wait: bool = False, **options: Any) -> None:
        self.driver = LMS200Driver(config, **options)
        self.driver.start(wait=wait)

    @classmethod
    def from_spec(cls, spec: str, *, wait: bool = False, **options: Any) -> LMS200Laser:
        """Build from ``lms200:/dev/ttyUSB0?baud=38400&target_baud=500000&mode=continuous``.

        Also ``lms200:socket://host:port``, ``lms200:rfc2217://host:port``, a pty path.
        Options: ``baud``, ``target_baud``, ``mode`` (continuous|poll), ``variant``
        (``180,100``), ``max_age_ms``; keyword ``options`` override the query.
        """
        scheme, sep, url = spec.partition(":")
        if scheme.lower() != SCHEME or not sep or not url:
            raise SourceSpecError(
                f"not an LMS200 source: {spec!r}; expected lms200:<port URL>, e.g. "
                "lms200:/dev/ttyUSB0?baud=38400 or lms200:socket://host:port"
            )
        return cls(LMS200Config.from_url(url, **options), wait=wait)

    def read(self) -> LaserReading | None:
        """The latest scan; ``None`` before the first while the driver is starting.

        While the scanner is unavailable (not running, and no scan newer than ``max_age_ms``)
        this raises :class:`DeviceError` naming why, so the robot's 503 and ``/status.json``
        say it rather than serve an old scan.
        """
        reading = self.driver.latest()
        error = self.driver.error
        if error is None or not self.driver.stale:
            return reading
        if reading is None:
            raise DeviceError(f"no laser scan yet: {error}")
        age_s = (self.driver.age_ms() or 0.0) / 1000.0
        raise DeviceError(f"no laser scan for {age_s:.1f} s: {error}")

    def age_ms(self) -> float | None:
        """Milliseconds since the latest scan, ``None`` before the first."""
        return self.driver.age_ms()

    @property
    def stale(self) -> bool:
        """No scan yet, or the latest is older than ``max_age_ms``."""
        return self.driver.stale

    def stats(self) -> dict[str, Any]:
        """The driver's counters (see :meth:`LMS200Driver.stats`)."""
        return self.driver.stats()

    def close(self) -> None:
        """Stop the scanner's output, restore 9600 baud where changed, close the port."""
        self.driver.close()
