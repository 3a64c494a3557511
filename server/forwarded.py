"""Who a request comes from when reverse proxies stand between the client and the robot.

Only a peer inside ``--trusted-proxy`` is believed about the client: its ``X-Forwarded-For``
and ``Forwarded`` (RFC 7239) chains are read from the right, skipping the trusted proxies,
and the first other address is the client. From any other peer both headers are ignored,
so a client cannot name itself into ``--allow-move``. A connection over the ``--unix``
socket has no address: it is the peer :data:`UNIX_PEER`, trusted where ``--trusted-proxy``
says ``unix`` (the socket file's permissions say who can be it; any local process can bind
any loopback address). Pure functions over strings.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from server.config import UNIX_PROXY, Network

Address = ipaddress.IPv4Address | ipaddress.IPv6Address
UNIX_PEER: Literal["unix"] = UNIX_PROXY
"""The peer of a connection over the ``--unix`` socket, as ``--trusted-proxy`` names it."""
Peer = Address | Literal["unix"]

# RFC 7239 section 4: forwarded-pair = token "=" value; value = token / quoted-string
_TOKEN = r"[!#$%&'*+.^_`|~0-9A-Za-z-]+"
_QUOTED = r'"(?:[^"\\]|\\.)*"'
_PAIR = re.compile(rf"\s*(?:({_TOKEN})\s*=\s*({_TOKEN}|{_QUOTED}))?\s*([;,]|$)")


@dataclass(frozen=True, slots=True)
class Client:
    """The client of a request: ``address`` (``None`` when it cannot be told) and its peer."""

    address: Address | None
    peer: Peer | None
    problem: str | None = None

    def __str__(self) -> str:
        who = str(self.address) if self.address is not None else "an unknown client"
        if self.address != self.peer:
            who += f" (via {proxy_name(self.peer)})"
        return who


def proxy_name(peer: Peer | None) -> str:
    """How messages name the proxy a request came through."""
    return "the proxy on the unix socket" if peer == UNIX_PEER else f"proxy {peer}"


def parse_address(text: str) -> Address | None:
    """An address as a peer or a proxy header writes it; ``None`` when it is not one.

    Accepts ``192.0.2.1``, ``192.0.2.1:80``, ``2001:db8::1``, ``[2001:db8::1]:80``, quoted or
    not; drops a zone id; gives an IPv4-mapped IPv6 address as IPv4. ``unknown`` and RFC 7239
    obfuscated names (``_hidden``) are ``None``.
    """
    text = text.strip().strip('"')
    if text.startswith("["):
        text = text[1:].split("]", 1)[0]
    elif text.count(":") == 1:
        text = text.split(":", 1)[0]
    try:
        address = ipaddress.ip_address(text.split("%", 1)[0])
    except ValueError:
        return None
    if address.version == 6 and address.ipv4_mapped is not None:
        return address.ipv4_mapped
    return address


def forwarded_for(values: Sequence[str]) -> list[str] | None:
    """The ``for=`` node of each element of ``Forwarded`` header lines; ``None`` if malformed.

    An element without ``for=`` gives ``""`` (a hop that did not say whom it served).
    """
    nodes: list[str] = []
    for value in values:
        node, position = "", 0
        while position < len(value):
            match = _PAIR.match(value, position)
            if match is None or match.end() == position:
                return None
            name, given, separator = match.groups()
            if name is not None and name.lower() == "for":
                node = given[1:-1].replace("\\", "") if given.startswith('"') else given
            if separator != ";":
                nodes.append(node)
                node = ""
            position = match.end()
    return nodes


def _chain_client(chain: Sequence[str], trusted: Sequence[Network]) -> Address | str | None:
    """The right-most address of ``chain`` outside ``trusted`` (the left-most if all are in);
    the bad entry met first as a string; ``None`` for an empty chain."""
    address: Address | None = None
    for entry in reversed(chain):
        address = parse_address(entry)
        if address is None:
            return entry
        if not any(address in network for network in trusted):
            return address
    return address


def resolve_client(
    peer: str | None,
    forwarded_for_values: Sequence[str],
    forwarded_values: Sequence[str],
    trusted: Sequence[Network],
    trust_unix: bool = False,
) -> Client:
    """The client of a request from ``peer`` (an address, or :data:`UNIX_PEER`) with these
    header lines (in their order); ``trust_unix``: the unix socket's peer is a trusted proxy."""
    address: Peer | None
    if peer == UNIX_PEER:
        address = UNIX_PEER
        if not trust_unix:
            return Client(
                None, address, "the unix socket's proxy is not trusted (--trusted-proxy unix)"
            )
    else:
        address = parse_address(peer or "")
        if address is None or not any(address in network for network in trusted):
            return Client(address, address)
    direct = None if address == UNIX_PEER else address
    found: dict[str, Address] = {}
    chains = {
        "X-Forwarded-For": [e for v in forwarded_for_values for e in v.split(",") if e.strip()],
        "Forwarded": forwarded_for(forwarded_values),
    }
    for header, chain in chains.items():
        if chain is None:
            return Client(None, address, f"{proxy_name(address)} sent a malformed {header} header")
        client = _chain_client(chain, trusted)
        if isinstance(client, str):
            return Client(None, address, f"{header} from {proxy_name(address)} names {client!r}")
        if client is not None:
            found[header] = client
    if len(set(found.values())) > 1:
        named = " and ".join(f"{h} {a}" for h, a in found.items())
        return Client(None, address, f"{proxy_name(address)} names two clients: {named}")
    client = next(iter(found.values()), direct)
    if client is None:
        return Client(None, address, f"{proxy_name(address)} named no client")
    return Client(client, address)
