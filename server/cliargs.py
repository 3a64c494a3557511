"""What the server's command lines share: checked number types and help that states each
default once (the one-line parser and the process settings are :mod:`commandline`'s)."""

from __future__ import annotations

import argparse
import math


class DefaultsOnceFormatter(argparse.HelpFormatter):
    """Help that states an option's default once: appended where the help does not already
    say it, and never for options without one ("(default: None)")."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not action.option_strings or "default" in text.lower():
            return text
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)"


def default_note(description: str, default: object) -> str:
    """``description`` with its default stated once (nothing for ``None``)."""
    if default is None or "default" in description.lower():
        return description
    return f"{description} (default: {default})"


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a {what}: {text!r}") from None


def finite(text: str) -> float:
    """An argparse type: any finite number."""
    value = _number(text, "number")
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive(text: str) -> float:
    """An argparse type: a finite number above zero."""
    value = _number(text, "number")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def seconds(text: str) -> float:
    """An argparse type: a positive number of seconds."""
    value = _number(text, "number of seconds")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def fraction(text: str) -> float:
    """An argparse type: a rate within 0..1."""
    value = _number(text, "number")
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a rate is within 0..1, got {text}")
    return value
