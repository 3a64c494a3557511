"""The framework's ceiling: a bare aiohttp handler returning recorded replies' bytes."""

from __future__ import annotations

import argparse
import urllib.parse
import urllib.request

from aiohttp import web

WRITTEN_BY_AIOHTTP = frozenset({"content-length", "date", "connection", "transfer-encoding"})
"""Headers aiohttp writes on every reply itself; the bare handler serves every other header
of the copied reply (ETag and X-Accel-Expires too), so its bytes are ours."""


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument(
        "--copy-from",
        required=True,
        action="append",
        help="URL whose reply to serve at its own path (repeatable)",
    )
    args = parser.parse_args()
    replies: dict[str, tuple[bytes, dict[str, str]]] = {}
    for url in args.copy_from:
        with urllib.request.urlopen(url) as response:
            body = response.read()
            headers = {
                k: v for k, v in response.headers.items() if k.lower() not in WRITTEN_BY_AIOHTTP
            }
        replies[urllib.parse.urlsplit(url).path] = (body, headers)

    async def handler(request: web.Request) -> web.Response:
        body, headers = replies[request.path]
        return web.Response(body=body, headers=headers)

    app = web.Application()
    app.router.add_get("/{name}", handler)
    web.run_app(app, host="127.0.0.1", port=args.port, print=None, access_log=None)


if __name__ == "__main__":
    main()
