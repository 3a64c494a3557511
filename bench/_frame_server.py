"""An aiohttp server with one body of each size, written two ways: ``/joined/<bytes>``
(``web.Response``: head and body joined in one copy) and ``/apart/<bytes>``
(:class:`server.app.FrameResponse`: the head, then the body from its own bytes)."""

from __future__ import annotations

import argparse
import os

from aiohttp import web

from server.app import FrameResponse

RESPONSES: dict[str, type[web.Response]] = {"joined": web.Response, "apart": FrameResponse}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--sizes", required=True, help="body sizes in bytes, comma-separated")
    args = parser.parse_args()
    bodies = {int(size): os.urandom(int(size)) for size in args.sizes.split(",")}
    headers = {"Content-Type": "image/jpeg"}

    async def handler(request: web.Request) -> web.Response:
        body = bodies[int(request.match_info["size"])]
        return RESPONSES[request.match_info["way"]](body=body, headers=headers)

    app = web.Application()
    app.router.add_get("/{way:joined|apart}/{size:[0-9]+}", handler)
    web.run_app(app, host="127.0.0.1", port=args.port, print=None, access_log=None)


if __name__ == "__main__":
    main()
