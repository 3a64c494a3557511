"""The grammar of a source string: ``scheme[:argument][?key=value&...]``, pure.

``sim:corridor?seed=5`` is scheme ``sim``, argument ``corridor`` and the options
``seed=5``. The options are what follows the last ``?`` when that is a list of
``key=value`` items joined by ``&`` (a key is a lower-case word; a value may be empty and
takes percent-escapes: ``%26`` for ``&``, ``%3F`` for ``?``, ``%3A`` for ``:``, ``%25`` for
``%``); any other ``?`` belongs to the argument, as a file glob's wildcard does
(``file:frames/img_??.jpg?fps=5``). What a scheme's argument and options mean is its
backend's (:mod:`server.sources.registry`); this module only splits.

A spec whose argument is a spec of its own (the laser's ``fused:lms200:URL?baud=38400``) is
:func:`parse_pair`: the outer spec's options come before the colon that starts the inner
one, ``fused?row=240:lms200:URL?baud=38400``, so the inner spec keeps its query whole.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from urllib.parse import quote, unquote

from server.errors import SourceSpecError

SCHEME = re.compile(r"[a-z][a-z0-9_]*", re.ASCII)
"""A scheme, and an option's key: a lower-case word."""

VALUE_SAFE = "/,.-_~@+*!$'()[];= "
"""What :func:`build_spec` leaves unescaped in a value: it escapes ``&``, ``?``, ``%`` and
``:`` (so that a value it writes also reads back in an outer spec of :func:`parse_pair`)."""


@dataclass(frozen=True, slots=True)
class SourceSpec:
    """One source string split: ``argument`` is ``""`` when there is none."""

    text: str
    scheme: str
    argument: str = ""
    options: tuple[tuple[str, str], ...] = ()

    def __str__(self) -> str:
        return self.text


def _option_list(query: str) -> tuple[tuple[str, str], ...] | None:
    """``query``'s ``(key, value)`` pairs, ``None`` where it is not a ``key=value&...`` list."""
    pairs = []
    for item in query.split("&"):
        key, equals, value = item.partition("=")
        if not equals or not SCHEME.fullmatch(key):
            return None
        pairs.append((key, unquote(value)))
    return tuple(pairs)


def parse_spec(text: str, kind: str = "source") -> SourceSpec:
    """``text`` split into scheme, argument and options; ``kind`` names it in errors.

    >>> spec = parse_spec("sim:corridor?seed=5&fps=15")
    >>> spec.scheme, spec.argument, spec.options
    ('sim', 'corridor', (('seed', '5'), ('fps', '15')))
    >>> parse_spec("stereo:?row=240").options
    (('row', '240'),)
    >>> parse_spec("file:img_??.jpg").argument
    'img_??.jpg'
    """
    body, mark, query = text.rpartition("?")
    options = _option_list(query) if mark else None
    if options is None:
        body, options = text, ()
    scheme = SCHEME.match(body)
    rest = body[scheme.end() :] if scheme else body
    if scheme is None or (rest and not rest.startswith(":")):
        if scheme is not None and rest.startswith("?"):
            raise malformed_options(f"{kind} {text!r}", rest[1:])
        raise SourceSpecError(f"{kind} {text!r}: expected scheme[:argument][?key=value&...]")
    return SourceSpec(text, scheme.group(), rest[1:], options)


def malformed_options(where: str, query: str) -> SourceSpecError:
    """The error of a ``?`` followed by something other than ``key=value&...``."""
    return SourceSpecError(
        f"{where}: the options after '?' are key=value items joined by '&', got {query!r}"
    )


def build_spec(scheme: str, argument: str = "", options: tuple[tuple[str, str], ...] = ()) -> str:
    """The text :func:`parse_spec` reads back as ``scheme``, ``argument`` and ``options``.

    >>> build_spec("stereo", options=(("calib", "a&b.yaml"),))
    'stereo?calib=a%26b.yaml'
    """
    text = scheme + (":" + argument if argument else "")
    if options:
        text += "?" + "&".join(f"{key}={quote(value, safe=VALUE_SAFE)}" for key, value in options)
    return text


def parse_pair(text: str, kind: str = "source") -> tuple[SourceSpec, str]:
    """An outer spec and the text of the inner spec that is its argument (``""``: none).

    The outer spec's options come before the first colon (``:?`` is read as ``?``); the
    rest, whole, is the inner spec:

    >>> outer, inner = parse_pair("fused?row=240:lms200:/dev/ttyUSB0?baud=38400")
    >>> outer.scheme, outer.options, inner
    ('fused', (('row', '240'),), 'lms200:/dev/ttyUSB0?baud=38400')
    >>> parse_pair("both:?method=max")[0].options
    (('method', 'max'),)
    """
    given = text
    name = SCHEME.match(text)
    if name is not None and text.startswith(":?", name.end()):
        text = text[: name.end()] + text[name.end() + 1 :]
    head, _, inner = text.partition(":")
    outer = parse_spec(head, f"{kind} {given!r}, its part")
    return SourceSpec(given, outer.scheme, "", outer.options), inner
