"""Bounded reading of the JSON documents a peer sends: ``/camera.json``, ``/status.json``,
``/scan.json``, recordings' ``camera.json`` and ``record.jsonl`` lines.

Python's ``json.loads`` trusts its input: it reads a document of any size, a 5000-digit
integer ends in a plain ``ValueError`` (the interpreter's digit limit), 200,000 nested ``[``
in a ``RecursionError``, and ``NaN``, ``Infinity`` or ``1e999`` become floats no JSON encoder
writes back. :func:`parse_json` bounds all of it (the document's bytes, its nesting, each
number's length) and refuses non-finite numbers, raising a :class:`~protocol.errors.JsonError`
that names the document and what was wrong. :class:`JsonBody` applies the same byte limit
while the bytes still arrive, so an endless body stops at the limit, not at a timeout.

Sans-IO: bytes in, a value or an error out.
"""

from __future__ import annotations

import json
import math
import re
from typing import TypeAlias

import numpy as np

from protocol.errors import JsonError, JsonSizeError

MAX_JSON_BYTES = 1 << 20
"""A JSON document is at most 1 MiB: a camera model is under 1 kB, a status under 10 kB."""
MAX_JSON_DEPTH = 32
"""Arrays and objects nest at most this deep (the robot's documents nest three)."""
MAX_JSON_NUMBER_CHARS = 40
"""A number literal is at most this long: ``repr`` of any float takes 24 characters, a 64-bit
integer 20; longer ones would cost quadratic time to convert, and past 4,300 digits fail."""

JsonValue: TypeAlias = "bool | int | float | str | list[JsonValue] | dict[str, JsonValue] | None"

# A JSON string, closing quote optional: an unterminated one runs to the end in one match
# (the parser then reports it), so the scan stays linear whatever the quotes.
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"?', re.DOTALL)
_NESTING = np.zeros(256, dtype=np.int8)
_NESTING[[ord("["), ord("{")]] = 1
_NESTING[[ord("]"), ord("}")]] = -1
_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def nesting_depth(data: bytes) -> int:
    """How deep the arrays and objects of JSON ``data`` nest (brackets in strings ignored).

    >>> nesting_depth(b'{"a": [1, [2]], "b": "[[["}')
    3
    """
    outside_strings = _STRING.sub(b"", data)
    if not outside_strings:
        return 0
    steps = _NESTING[np.frombuffer(outside_strings, dtype=np.uint8)]
    return max(0, int(np.cumsum(steps, dtype=np.int64).max()))


def parse_json(
    data: bytes | bytearray | memoryview | str,
    what: str = "JSON document",
    *,
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    allow_non_finite: bool = False,
) -> JsonValue:
    """The value of the JSON document ``data`` (UTF-8), read within bounds.

    Raises :class:`~protocol.errors.JsonSizeError` past ``max_bytes`` and
    :class:`~protocol.errors.JsonError` for anything else wrong: not UTF-8, not JSON,
    nested deeper than ``max_depth``, a number longer than :data:`MAX_JSON_NUMBER_CHARS`, or
    a non-finite number (``NaN``, ``Infinity``, an overflowing ``1e999``). With
    ``allow_non_finite`` the literals ``NaN``, ``Infinity`` and ``-Infinity`` are read as
    floats (a scan's REP 117 ranges); an overflowing number is still refused.

    >>> parse_json(b'{"fx": 525.5, "size": [640, 480]}')
    {'fx': 525.5, 'size': [640, 480]}
    >>> parse_json(b'[1e999]', "/status.json")
    Traceback (most recent call last):
    ...
    protocol.errors.JsonError: /status.json: the number 1e999 is beyond a float's range
    """
    if isinstance(data, str):
        if len(data) > max_bytes:  # every character is at least one byte
            raise _too_large(what, len(data), max_bytes, "characters")
        raw = data.encode("utf-8", "surrogatepass")
    else:
        raw = bytes(data)
    if len(raw) > max_bytes:
        raise _too_large(what, len(raw), max_bytes)
    depth = nesting_depth(raw)
    if depth > max_depth:
        raise JsonError(f"{what}: arrays and objects nested {depth} deep, at most {max_depth}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise JsonError(f"{what}: not UTF-8 at byte {err.start}") from err
    numbers = _Numbers(what, allow_non_finite)
    try:
        value: JsonValue = json.loads(
            text,
            parse_int=numbers.integer,
            parse_float=numbers.real,
            parse_constant=numbers.constant,
        )
    except JsonError:
        raise
    except json.JSONDecodeError as err:
        raise JsonError(f"{what}: not JSON: {err}") from err
    except (ValueError, RecursionError) as err:  # pragma: no cover - bounded above
        raise JsonError(f"{what}: not readable JSON: {err}") from err
    return value


def parse_json_object(
    data: bytes | bytearray | memoryview | str,
    what: str = "JSON document",
    *,
    max_bytes: int = MAX_JSON_BYTES,
    allow_non_finite: bool = False,
) -> dict[str, JsonValue]:
    """:func:`parse_json` of a document that must be a JSON object.

    >>> parse_json_object(b"[]", "/camera.json")
    Traceback (most recent call last):
    ...
    protocol.errors.JsonError: /camera.json: must be a JSON object, got an array
    """
    value = parse_json(data, what, max_bytes=max_bytes, allow_non_finite=allow_non_finite)
    if not isinstance(value, dict):
        raise JsonError(f"{what}: must be a JSON object, got {json_kind(value)}")
    return value


def json_kind(value: JsonValue) -> str:
    """What a JSON value is, in JSON's words (``an array``, ``a string``...)."""
    kinds: dict[type, str] = {
        dict: "an object",
        list: "an array",
        str: "a string",
        bool: "a boolean",
        int: "a number",
        float: "a number",
        type(None): "null",
    }
    return kinds.get(type(value), type(value).__name__)


class JsonBody:
    """One JSON document's bytes as they arrive, refused the moment they pass ``max_bytes``.

    ``declared`` is the body's announced length (``Content-Length``), refused at once when
    over the limit. :meth:`feed` raises :class:`~protocol.errors.JsonSizeError` as soon as
    the bytes received pass the limit, so a reader stops there; :meth:`document` parses
    what came.

    >>> body = JsonBody("/camera.json", max_bytes=8)
    >>> body.feed(b'{"a":')
    >>> body.feed(b' 12345}')
    Traceback (most recent call last):
    ...
    protocol.errors.JsonSizeError: /camera.json: more than 8 bytes, the limit for a JSON document
    """

    def __init__(
        self, what: str, max_bytes: int = MAX_JSON_BYTES, declared: int | None = None
    ) -> None:
        if declared is not None and declared > max_bytes:
            raise _too_large(what, declared, max_bytes, "bytes announced (Content-Length)")
        self.what = what
        self.max_bytes = max_bytes
        self._buffer = bytearray()

    @property
    def received(self) -> int:
        """The bytes fed so far."""
        return len(self._buffer)

    @property
    def data(self) -> bytes:
        """The bytes fed so far, for a reader of its own (a pydantic model's)."""
        return bytes(self._buffer)

    def feed(self, chunk: bytes) -> None:
        """Append received bytes; :class:`~protocol.errors.JsonSizeError` past the limit."""
        if len(self._buffer) + len(chunk) > self.max_bytes:
            raise JsonSizeError(
                f"{self.what}: more than {self.max_bytes} bytes, the limit for a JSON document",
                self.max_bytes,
            )
        self._buffer += chunk

    def document(self, *, allow_non_finite: bool = False) -> JsonValue:
        """The value of the bytes received (:func:`parse_json`)."""
        return parse_json(
            self._buffer, self.what, max_bytes=self.max_bytes, allow_non_finite=allow_non_finite
        )


def _too_large(what: str, size: int, limit: int, unit: str = "bytes") -> JsonSizeError:
    return JsonSizeError(
        f"{what}: {size} {unit}, over the limit of {limit} bytes for a JSON document", limit
    )


class _Numbers:
    """The number hooks of one :func:`parse_json` call: bounded length, finite values."""

    def __init__(self, what: str, allow_non_finite: bool) -> None:
        self.what = what
        self.allow_non_finite = allow_non_finite

    def _bounded(self, text: str) -> str:
        if len(text) > MAX_JSON_NUMBER_CHARS:
            raise JsonError(
                f"{self.what}: a number of {len(text)} characters (at most "
                f"{MAX_JSON_NUMBER_CHARS}): {text[:16]}..."
            )
        return text

    def integer(self, text: str) -> int:
        return int(self._bounded(text))

    def real(self, text: str) -> float:
        value = float(self._bounded(text))
        if not math.isfinite(value):
            raise JsonError(f"{self.what}: the number {text} is beyond a float's range")
        return value

    def constant(self, name: str) -> float:
        if not self.allow_non_finite:
            raise JsonError(f"{self.what}: {name} where a finite number is needed")
        return _NON_FINITE[name]
