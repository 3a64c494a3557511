"""What the LMS200 driver tells its users: its errors and their wording, its counters, its stats.

The stats are the driver's section of ``/status.json``: the line's counters from the
session's stream reader (docs/protocol.md section 4: frames dropped for a bad length, command
code or CRC), the driver's own counters and its state.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

import serial

from protocol.lms200.telegram import Variant
from server.errors import DeviceError
from server.lms200.config import LMS200Config

SERIAL_ERRORS: Final = (serial.SerialException, OSError, TypeError, AttributeError)
"""What pyserial raises from a port that went away (closed under a read, unplugged)."""
COUNTERS: Final = ("naks", "timeouts", "refused", "reconnects", "startups", "thread_errors")
"""The driver's own counters (the line's come from its session)."""


class LMS200PortError(DeviceError):
    """The serial port could not be opened, or was lost."""


class StoppedError(DeviceError):
    """The driver is closing: the command in progress was abandoned."""


def reason(err: BaseException) -> str:
    """The operating system's reason where pyserial wraps it (its message repeats the path).

    >>> import serial
    >>> try:
    ...     raise serial.SerialException("could not open port /dev/x") from FileNotFoundError(
    ...         2, "No such file or directory"
    ...     )
    ... except serial.SerialException as err:
    ...     reason(err)
    'No such file or directory'
    """
    for cause in (err, err.__cause__, err.__context__):
        if (
            isinstance(cause, OSError)
            and cause.strerror
            and not isinstance(cause, serial.SerialException)
        ):
            return cause.strerror
    return str(err)


def driver_stats(
    config: LMS200Config,
    line: Mapping[str, int],
    counters: Mapping[str, int],
    *,
    baud: int,
    variant: Variant,
    connected: bool,
    age_ms: float | None,
    stale: bool,
    last_error: str | None,
) -> dict[str, Any]:
    """The driver's ``/status.json`` section from the session's ``line`` counters and its own."""
    return {
        "url": config.url,
        "mode": config.mode,
        "baud": baud,
        "variant": f"{variant.angle},{variant.resolution}",
        "connected": connected,
        "scans": line["scans"],
        "age_ms": None if age_ms is None else round(age_ms, 1),
        "stale": stale,
        "dropped_frames": line["bad_crc"] + line["bad_length"] + line["bad_command"],
        "bad_crc": line["bad_crc"],
        "bad_length": line["bad_length"],
        "bad_command": line["bad_command"],
        "garbage_bytes": line["garbage_bytes"],
        "bad_scans": line["bad_scans"],
        **counters,
        "last_error": last_error,
    }
