"""``with`` for anything that has a ``close()``, written once for every package.

:func:`contextlib.closing` as a base class: ``__enter__`` gives the object itself (a class
that must start first overrides it), ``__exit__`` calls :meth:`Closing.close`. Pure Python,
no IO: it sits beside the codec because the server, the client and the tests all use it.
"""

from __future__ import annotations

import abc
from types import TracebackType
from typing import Self


class Closing(abc.ABC):
    """Something held open until :meth:`close`, usable in a ``with``."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release what is held; calling it twice is harmless."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
