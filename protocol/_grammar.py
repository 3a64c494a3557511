"""Shared helper for the regex grammar pieces (in the manner of h11's ``_abnf``)."""

import re

from protocol.errors import ProtocolError


def validate(
    regex: re.Pattern[str], data: str, error: type[ProtocolError], msg: str
) -> re.Match[str]:
    """Full-match ``data`` against ``regex`` or raise ``error(msg.format(data))``."""
    match = regex.fullmatch(data)
    if match is None:
        raise error(msg.format(data))
    return match
