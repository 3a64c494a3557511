"""A device that keeps failing is warned about once, then once a minute, not at every retry."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

REPEAT_S = 60.0
"""How long the same trouble stays quiet (at DEBUG) after it was warned about."""


class Complaints:
    """Warnings about one device's failures: the first, a changed cause, then once a minute.

    ``failed(cause)`` warns when the trouble begins, when its cause changes, or when
    :data:`REPEAT_S` passed since the last warning (saying how many attempts failed
    meanwhile); other failures go to DEBUG. ``recovered(what)`` logs at INFO and ends it.
    """

    def __init__(
        self,
        logger: logging.Logger,
        device: str,
        clock: Callable[[], float] = time.monotonic,
        repeat_s: float = REPEAT_S,
    ) -> None:
        self.logger = logger
        self.device = device
        self.clock = clock
        self.repeat_s = repeat_s
        self._cause: str | None = None
        self._warned_at = 0.0
        self._quiet = 0

    def failed(self, cause: str) -> None:
        """One more failed attempt, for ``cause``."""
        now = self.clock()
        if cause != self._cause:
            self.logger.warning("%s unavailable: %s (retrying)", self.device, cause)
        elif now - self._warned_at >= self.repeat_s:
            self.logger.warning(
                "%s still unavailable after %d more attempts: %s",
                self.device,
                self._quiet + 1,
                cause,
            )
        else:
            self._quiet += 1
            self.logger.debug("%s unavailable: %s", self.device, cause)
            return
        self._cause, self._warned_at, self._quiet = cause, now, 0

    def recovered(self, what: str) -> None:
        """The device works again (or for the first time)."""
        self.logger.info("%s %s", self.device, what)
        self._cause, self._quiet = None, 0
