"""The connection guard's bookkeeping, without sockets: the caps per client and in all, which
bytes start a head's clock, which end it, and the sweep that closes the late ones."""

from __future__ import annotations

import asyncio
import ipaddress

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.listen import ConnectionGuard, GuardedConnection, client_key


class Inner:
    """aiohttp's side of a connection: takes whatever it is handed."""

    def __init__(self) -> None:
        self.data = b""

    def connection_made(self, transport: object) -> None:
        pass

    def data_received(self, data: bytes) -> None:
        self.data += data

    def connection_lost(self, exc: Exception | None) -> None:
        pass


class Transport(asyncio.Transport):
    def __init__(self) -> None:
        super().__init__()
        self.written = b""
        self.closed = False

    def is_closing(self) -> bool:
        return self.closed

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self.written += bytes(data)

    def close(self) -> None:
        self.closed = True


def connection(timeout_s: float = 0.2) -> tuple[ConnectionGuard, GuardedConnection, Transport]:
    guard = ConnectionGuard(max_connections=8, header_timeout_s=timeout_s)
    conn = GuardedConnection(guard, Inner)  # type: ignore[arg-type]
    transport = Transport()
    conn.connection_made(transport)
    return guard, conn, transport


@pytest.mark.parametrize(
    ("chunks", "awaiting"),
    [
        ([b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"], False),
        ([b"GET / HTTP/1.1\r\nHost: x\r\n\r", b"\n"], False),  # the end split across reads
        ([b"GET / HTTP/1.1\nHost: x\n\n"], False),  # bare line feeds
        ([b"GET / HTTP/1.1\r\n\r\nGET / HTTP/1.1\r\n\r\n"], False),  # two pipelined
        ([b"GET / HTTP/1.1\r\n\r\nGET / HT"], True),  # the next one begun
        ([b"GET / HTTP/1.1\r\nHo", b"st: x\r\n\r\n"], False),  # a begun head ended
        ([b"GET / HTTP/1.1\r\n\r\nGET / HT", b"TP/1.1\r\n\r\n"], False),
        ([b"GET / HTTP/1.1\r\n\r\n", b"GET / HT"], True),  # begun after a whole one
        ([b"GET / HTTP/1.1\r\nHost"], True),
        ([], True),  # opened, nothing sent yet
    ],
)
async def test_the_deadline_runs_while_a_head_is_incomplete(
    chunks: list[bytes], awaiting: bool
) -> None:
    guard, conn, _ = connection()
    for chunk in chunks:
        conn.data_received(chunk)
    now = asyncio.get_running_loop().time()
    assert conn.head_overdue(now + 1.0, 0.2) is awaiting
    assert not conn.head_overdue(now, 0.2)
    guard.close()


async def test_the_sweep_closes_late_heads_only_with_a_408_for_a_begun_one() -> None:
    guard, silent, silent_transport = connection(timeout_s=0.1)
    half = GuardedConnection(guard, Inner)  # type: ignore[arg-type]
    half_transport = Transport()
    half.connection_made(half_transport)
    half.data_received(b"GET / HTTP/1.1\r\n")
    served = GuardedConnection(guard, Inner)  # type: ignore[arg-type]
    served_transport = Transport()
    served.connection_made(served_transport)
    served.data_received(b"GET / HTTP/1.1\r\n\r\n")
    await asyncio.sleep(0.3)
    assert silent_transport.closed and silent_transport.written == b""
    assert half_transport.closed and half_transport.written.startswith(b"HTTP/1.1 408 ")
    assert not served_transport.closed
    assert guard.counters["head_timeouts"] == 2
    for conn in (silent, half, served):
        conn.connection_lost(None)
    await asyncio.sleep(0.15)
    assert not guard.live and not guard.sweeping  # the sweep stops when nobody is connected


def test_client_key_is_the_address_an_ipv6_clients_64_and_none_for_a_shared_peer() -> None:
    proxies = [ipaddress.ip_network("10.9.0.0/16")]
    assert client_key(("192.0.2.7", 5000)) == "192.0.2.7"
    assert client_key(("::ffff:192.0.2.7", 5000, 0, 0)) == "192.0.2.7"
    assert client_key(("2001:db8:1:2:aaaa::1", 5000, 0, 0)) == "2001:db8:1:2::/64"
    assert client_key(("2001:db8:1:2:bbbb::9", 5000, 0, 0)) == "2001:db8:1:2::/64"
    assert client_key(("fe80::1%eth0", 5000, 0, 2)) == "fe80::/64"
    assert client_key(("10.9.3.4", 80), proxies) is None  # a trusted proxy: many clients
    assert client_key("") is None  # a Unix socket's peer has no address
    assert client_key(None) is None


@given(
    events=st.lists(
        st.tuples(st.sampled_from(["open", "close"]), st.sampled_from(["a", "b", "c", None])),
        max_size=60,
    ),
    max_connections=st.integers(1, 8),
    max_per_client=st.integers(1, 8),
)
def test_the_caps_hold_and_a_client_under_its_own_is_refused_only_when_all_are_taken(
    events: list[tuple[str, str | None]], max_connections: int, max_per_client: int
) -> None:
    async def run() -> None:
        guard = ConnectionGuard(max_connections, 30.0, max_per_client)
        open_: list[tuple[object, str | None]] = []
        for action, key in events:
            if action == "close":
                mine = [c for c in open_ if c[1] == key]
                if mine:
                    open_.remove(mine[0])
                    guard.release(mine[0][0], key)  # type: ignore[arg-type]
                continue
            connection = object()
            from_client = sum(1 for _, k in open_ if k == key and key is not None)
            refusal = guard.admit(connection, key)  # type: ignore[arg-type]
            if refusal is None:
                open_.append((connection, key))
            elif key is not None and from_client >= max_per_client:
                assert b"at most %d from one client" % max_per_client in refusal
            else:
                assert len(open_) >= max_connections  # refused only for the cap in all
                assert refusal.startswith(b"HTTP/1.1 503")
            assert len(guard.live) == len(open_) <= max_connections
            for client in ("a", "b", "c"):
                count = sum(1 for _, k in open_ if k == client)
                assert guard.per_client.get(client, 0) == count <= max_per_client
        guard.close()

    asyncio.run(run())
