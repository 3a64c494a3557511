"""Shared helpers for the grammar's numbers (in the manner of h11's ``_abnf``)."""

from protocol.errors import ProtocolError

MAX_NUMBER_DIGITS = 20
"""No field of the protocol needs more digits (a 64 MB Content-Length has 8, a TickCount 10);
longer numbers are refused before conversion, which would cost quadratic time and, past
4,300 digits, raise a plain ``ValueError``."""


def decimal(text: str, what: str, error: type[ProtocolError]) -> int:
    """The non-negative decimal integer ``text``; ``error`` naming ``what`` otherwise."""
    if len(text) > MAX_NUMBER_DIGITS:
        raise error(f"{what} has {len(text)} digits, at most {MAX_NUMBER_DIGITS}: {text[:12]!r}...")
    if not text.isascii() or not text.isdigit():
        raise error(f"{what} is {text!r}: not a non-negative integer")
    return int(text)


def bounded(text: str, what: str, error: type[ProtocolError]) -> str:
    """``text`` if it is no longer than a number of the protocol can be; ``error`` otherwise."""
    if len(text) > 2 * MAX_NUMBER_DIGITS + 2:  # sign, digits, point, decimals
        raise error(f"{what} has {len(text)} characters, too long for a number: {text[:12]!r}...")
    return text
