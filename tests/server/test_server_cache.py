"""What a caching proxy relies on: a frame's ETag, stale at once, revalidation by the next frame."""

from __future__ import annotations

from .conftest import MakeClient


def seq(etag: str) -> int:
    return int(etag.strip('"'))


async def test_read_only_replies_name_their_frame_and_are_stale_at_once(
    make_client: MakeClient,
) -> None:
    client = await make_client(scene="empty")
    for path in ("/datilaserandImg.jpg", "/laser.txt", "/scan.json", "/scan.json?source=laser"):
        response = await client.get(path)
        assert response.status == 200
        assert seq(response.headers["ETag"]) >= 0
        assert response.headers["X-Accel-Expires"] == "@1"
    moved = await client.get("/laser.lft.txt")
    assert moved.status == 200
    assert "ETag" not in moved.headers and "X-Accel-Expires" not in moved.headers
    refused = await client.get("/scan.json?source=stereo")  # errors are never cacheable
    assert refused.status == 503 and "X-Accel-Expires" not in refused.headers


async def test_revalidating_the_latest_frame_waits_for_the_next(make_client: MakeClient) -> None:
    client = await make_client(scene="empty", fps=20.0)
    first = await client.get("/laser.txt")
    tag = first.headers["ETag"]
    later = await client.get("/laser.txt", headers={"If-None-Match": f'"0", {tag}'})
    assert later.status == 200
    assert seq(later.headers["ETag"]) > seq(tag)
    again = await client.get("/scan.json", headers={"If-None-Match": later.headers["ETag"]})
    assert seq(again.headers["ETag"]) > seq(later.headers["ETag"])


async def test_an_older_or_foreign_etag_gets_the_latest_at_once(make_client: MakeClient) -> None:
    client = await make_client(scene="empty", fps=2.0)
    first = await client.get("/laser.txt")
    for given in ('"999999"', "*", 'W/"x"', '"0"'):
        response = await client.get("/laser.txt", headers={"If-None-Match": given})
        assert response.status == 200
        # at 2 frames a second, waiting for the next frame would have shown
        assert seq(response.headers["ETag"]) - seq(first.headers["ETag"]) <= 1
