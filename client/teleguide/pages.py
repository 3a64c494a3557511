"""The console's open pages: a token per page load, tied to its browser, at most ``--max-pages``.

A page's token is minted only for a load of the page itself from the browser's own address
bar or the console's own pages (``Sec-Fetch-Site`` ``none`` or ``same-origin``, or a tool
without ``Sec-Fetch-*``): no other site can mint one, so none can evict the operator's. Each
token is bound to the browser's ``SameSite=Strict`` cookie (signed by this console run), which
the browser never sends with another site's request, so a token that leaked is no use there.
Pages beyond ``--max-pages`` are refused (503) unless an older one has gone away.
"""

from __future__ import annotations

import base64
import collections
import hashlib
import hmac
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass

BROWSER_COOKIE = "teleguide_browser"
"""The cookie naming the operator's browser to this console run."""
COOKIE_ATTRIBUTES = "Path=/; HttpOnly; SameSite=Strict"
CONNECT_GRACE_S = 10.0
"""A page just loaded keeps its place this long before its WebSocket opens."""
SOCKETS_PER_PAGE = 2
"""WebSockets one page may hold at once (a reconnect overlapping the old one)."""
MINTING_SITES = frozenset({"none", "same-origin"})
"""``Sec-Fetch-Site`` values of a load that may mint a page token."""


@dataclass(slots=True)
class Page:
    """One page load: its browser, when it was issued, its open WebSockets."""

    browser: str
    issued_at: float
    sockets: int = 0


class PageTokens:
    """The tokens of the pages this console served, oldest first."""

    def __init__(self, max_pages: int, clock: Callable[[], float] = time.monotonic) -> None:
        if max_pages < 1:
            raise ValueError(f"max_pages must be at least 1, got {max_pages}")
        self.max_pages = max_pages
        self._clock = clock
        self._secret = secrets.token_bytes(32)
        self._pages: collections.OrderedDict[str, Page] = collections.OrderedDict()

    def __len__(self) -> int:
        return len(self._pages)

    def browser_of(self, cookie: str | None) -> str | None:
        """The browser a cookie value names, ``None`` unless this console run signed it."""
        if not cookie or cookie.count(".") != 1:
            return None
        browser, signature = cookie.split(".")
        return browser if hmac.compare_digest(signature, self._sign(browser)) else None

    def new_browser(self) -> tuple[str, str]:
        """A new browser name and the cookie value that carries it."""
        browser = secrets.token_urlsafe(18)
        return browser, f"{browser}.{self._sign(browser)}"

    def issue(self, browser: str) -> str | None:
        """A fresh token for a page of ``browser``; ``None`` when ``max_pages`` are open."""
        if len(self._pages) >= self.max_pages and not self._evict_one():
            return None
        token = secrets.token_urlsafe(24)
        self._pages[token] = Page(browser, self._clock())
        return token

    def valid(self, token: str | None, browser: str | None) -> bool:
        """Whether ``token`` was issued to a page of ``browser``."""
        page = self._pages.get(token or "")
        return page is not None and browser is not None and page.browser == browser

    def open_socket(self, token: str) -> bool:
        """Count a WebSocket of ``token``'s page; False (refused) past its share."""
        page = self._pages.get(token)
        if page is None or page.sockets >= SOCKETS_PER_PAGE:
            return False
        page.sockets += 1
        return True

    def close_socket(self, token: str) -> None:
        """A WebSocket of ``token``'s page closed."""
        page = self._pages.get(token)
        if page is not None:
            page.sockets = max(0, page.sockets - 1)
            page.issued_at = self._clock()  # a reconnect has its grace again

    @property
    def open_sockets(self) -> int:
        """WebSockets open now, over all pages."""
        return sum(page.sockets for page in self._pages.values())

    def _evict_one(self) -> bool:
        """Forget the oldest page that has gone away; False when every page is open."""
        now = self._clock()
        for token, page in self._pages.items():
            if page.sockets == 0 and now - page.issued_at > CONNECT_GRACE_S:
                del self._pages[token]
                return True
        return False

    def _sign(self, browser: str) -> str:
        digest = hmac.new(self._secret, browser.encode("ascii"), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(digest[:18]).decode("ascii")
