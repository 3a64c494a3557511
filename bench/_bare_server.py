"""The framework's ceiling: a bare aiohttp handler returning one recorded reply's bytes."""

from __future__ import annotations

import argparse
import urllib.request

from aiohttp import web


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--copy-from", required=True, help="URL whose reply to serve")
    args = parser.parse_args()
    with urllib.request.urlopen(args.copy_from) as response:
        body = response.read()
        keep = ("Server", "Data", "Content-Type", "X-Morduc-Resource", "X-Laser-Age-Ms")
        headers = {k: v for k, v in response.headers.items() if k in keep}

    async def handler(request: web.Request) -> web.Response:
        return web.Response(body=body, headers=headers)

    app = web.Application()
    app.router.add_get("/{name}", handler)
    web.run_app(app, host="127.0.0.1", port=args.port, print=None, access_log=None)


if __name__ == "__main__":
    main()
