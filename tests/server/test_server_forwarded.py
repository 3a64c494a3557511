"""Who a request comes from behind ``--trusted-proxy``: the header chains, and the server."""

from __future__ import annotations

import ipaddress

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.config import Network, SettingsError, load_settings
from server.forwarded import forwarded_for, parse_address, resolve_client

from .conftest import MakeClient

PROXY = [ipaddress.ip_network("127.0.0.1/32"), ipaddress.ip_network("10.9.0.0/16")]


def client_of(
    peer: str,
    xff: list[str] | None = None,
    fwd: list[str] | None = None,
    trusted: list[Network] = PROXY,
) -> str:
    return str(resolve_client(peer, xff or [], fwd or [], trusted).address)


@pytest.mark.parametrize(
    ("text", "address"),
    [
        ("192.0.2.1", "192.0.2.1"),
        (" 192.0.2.1:8080 ", "192.0.2.1"),
        ("2001:db8::1", "2001:db8::1"),
        ('"[2001:db8::1]:4711"', "2001:db8::1"),
        ("fe80::1%eth0", "fe80::1"),
        ("::ffff:192.0.2.7", "192.0.2.7"),
        ("unknown", None),
        ("_hidden", None),
        ("", None),
        ("[::1", "::1"),
        ("1.2.3", None),
    ],
)
def test_parse_address(text: str, address: str | None) -> None:
    parsed = parse_address(text)
    assert (str(parsed) if parsed is not None else None) == address


def test_forwarded_elements_and_pairs() -> None:
    assert forwarded_for(['for=192.0.2.60;proto=http;by=203.0.113.43, for="[2001:db8::7]"']) == [
        "192.0.2.60",
        "[2001:db8::7]",
    ]
    assert forwarded_for(["For=1.2.3.4", "proto=https"]) == ["1.2.3.4", ""]
    assert (
        forwarded_for(
            ['for="1.2.3.4'],
        )
        is None
    )
    assert forwarded_for(["for=1.2.3.4:80"]) is None  # a port needs quotes (RFC 7239 6)
    assert forwarded_for(["@@@"]) is None


def test_headers_only_from_a_trusted_peer() -> None:
    assert client_of("192.0.2.9", ["127.0.0.1"]) == "192.0.2.9"
    assert client_of("192.0.2.9", fwd=["for=127.0.0.1"]) == "192.0.2.9"
    assert client_of("127.0.0.1", ["192.0.2.9"]) == "192.0.2.9"
    assert client_of("127.0.0.1", fwd=['for="192.0.2.9:5000"']) == "192.0.2.9"
    assert client_of("127.0.0.1") == "127.0.0.1"
    assert client_of("127.0.0.1", ["192.0.2.9"], trusted=[]) == "127.0.0.1"


def test_right_most_untrusted_address_is_the_client() -> None:
    # the client claimed 127.0.0.1; the first proxy (10.9.1.1) added who really called
    assert client_of("127.0.0.1", ["127.0.0.1, 198.51.100.4, 10.9.1.1"]) == "198.51.100.4"
    assert client_of("127.0.0.1", ["127.0.0.1", "198.51.100.4", "10.9.1.1"]) == "198.51.100.4"
    # every hop trusted: the left-most is the client
    assert client_of("127.0.0.1", ["10.9.3.3, 10.9.1.1"]) == "10.9.3.3"


def test_a_chain_that_cannot_be_read_leaves_the_client_unknown() -> None:
    garbled = resolve_client("127.0.0.1", ["not-an-address"], [], PROXY)
    assert garbled.address is None
    assert "'not-an-address'" in (garbled.problem or "")
    assert "unknown client (via proxy 127.0.0.1)" in str(garbled)
    malformed = resolve_client("127.0.0.1", [], ['for="oops'], PROXY)
    assert malformed.address is None and "malformed Forwarded" in (malformed.problem or "")
    two = resolve_client("127.0.0.1", ["192.0.2.1"], ["for=192.0.2.2"], PROXY)
    assert two.address is None and "two clients" in (two.problem or "")
    agree = resolve_client("127.0.0.1", ["192.0.2.1"], ["for=192.0.2.1"], PROXY)
    assert str(agree.address) == "192.0.2.1"


addresses = st.ip_addresses(v=4).map(str)


@given(
    spoofed=st.lists(st.one_of(addresses, st.text(max_size=12)), max_size=4),
    real=addresses.filter(
        lambda a: (
            ipaddress.ip_address(a) not in PROXY[0] and ipaddress.ip_address(a) not in PROXY[1]
        )
    ),
)
def test_whatever_a_client_prepends_the_proxy_named_client_wins(
    spoofed: list[str], real: str
) -> None:
    chain = ", ".join([s.replace(",", "") for s in spoofed] + [real])
    assert client_of("127.0.0.1", [chain]) == real
    assert client_of(real, [chain]) == real  # straight to the server: the header is ignored


def test_bad_trusted_proxy_is_a_setting_error() -> None:
    with pytest.raises(SettingsError, match=r"trusted_proxy='10\.0\.0\.300/8'"):
        load_settings(trusted_proxy="10.0.0.300/8")
    assert load_settings().trusted_proxies() == []


async def test_spoofed_forwarded_for_straight_to_the_server_changes_nothing(
    make_client: MakeClient,
) -> None:
    client = await make_client(allow_move="10.0.0.0/8", scene="empty")
    refused = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "10.1.2.3"})
    assert refused.status == 403
    assert "moves are not allowed from 127.0.0.1;" in await refused.text()
    forwarded = await client.get("/laser.lft.txt", headers={"Forwarded": "for=10.1.2.3"})
    assert forwarded.status == 403


async def test_a_trusted_proxy_names_the_client_for_moves_rate_and_token(
    make_client: MakeClient,
) -> None:
    client = await make_client(
        allow_move="10.0.0.0/8",
        trusted_proxy="127.0.0.1/32",
        move_rate=1.0,
        scene="empty",
        move_token="s3cret",
    )
    token = {"X-Morduc-Token": "s3cret"}
    inside = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "10.1.2.3", **token})
    assert inside.status == 200
    outside = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "192.0.2.5", **token})
    assert outside.status == 403
    assert "192.0.2.5 (via proxy 127.0.0.1)" in await outside.text()
    no_token = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "10.1.2.4"})
    assert no_token.status == 403
    assert "came from 10.1.2.4 (via proxy 127.0.0.1)" in await no_token.text()
    # one move a second each: the second of 10.1.2.3 waits, 10.1.2.5 has its own bucket
    again = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "10.1.2.3", **token})
    assert again.status == 429
    assert "too many moves from 10.1.2.3" in await again.text()
    other = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "10.1.2.5", **token})
    assert other.status == 200
    unknown = await client.get("/laser.lft.txt", headers={"X-Forwarded-For": "unknown", **token})
    assert unknown.status == 403
    assert "unknown client" in await unknown.text()
