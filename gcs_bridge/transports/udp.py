"""UDP links in pymavlink/MAVProxy notation (``udpin:HOST:PORT`` listens, ``udpout:HOST:PORT`` sends),
as asyncio datagram endpoints. Shared by the bridge and the simulator; knows nothing of MAVLink.

``udpin`` binds HOST:PORT and answers whoever sent last (a GCS or a vehicle that connects to us);
``udpout`` binds an ephemeral port and sends to HOST:PORT (and accepts replies from there only).
"""

from __future__ import annotations

import asyncio
import ipaddress
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

LINK_MODES = ("udpin", "udpout")


class LinkError(ValueError):
    """A link string a person wrote is not usable; the message is one sentence."""


@dataclass(frozen=True, slots=True)
class LinkSpec:
    mode: str    # "udpin" | "udpout"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_link(text: str) -> LinkSpec:
    """``udpin:127.0.0.1:14560`` -> LinkSpec. Raises LinkError with one sentence."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in LINK_MODES:
        raise LinkError(f"link {text!r} must look like udpin:HOST:PORT or udpout:HOST:PORT")
    mode, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise LinkError(f"link {text!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise LinkError(f"link {text!r}: port {port} is out of range")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise LinkError(f"link {text!r}: host {host!r} is not an IP address") from None
    return LinkSpec(mode, host, port)


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    tx_datagrams: int = 0
    tx_dropped_no_peer: int = 0   # udpin before anyone has spoken to us
    tx_errors: int = 0
    rx_foreign: int = 0           # udpout: datagrams from an address we do not talk to


@dataclass(eq=False)
class UdpLink(asyncio.DatagramProtocol):
    """One UDP link. ``on_datagram(data, now)`` is called for every accepted datagram."""

    spec: LinkSpec
    on_datagram: Callable[[bytes], None]
    stats: LinkStats = field(default_factory=LinkStats)
    peer: tuple[str, int] | None = None
    _transport: asyncio.DatagramTransport | None = None

    @classmethod
    async def open(cls, spec: LinkSpec, on_datagram: Callable[[bytes], None]) -> UdpLink:
        loop = asyncio.get_running_loop()
        link = cls(spec, on_datagram)
        if spec.mode == "udpin":
            await loop.create_datagram_endpoint(lambda: link, local_addr=(spec.host, spec.port))
        else:
            link.peer = (spec.host, spec.port)
            await loop.create_datagram_endpoint(lambda: link, local_addr=(spec.host, 0))
        return link

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._transport is not None
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # create_datagram_endpoint hands its protocol a datagram transport
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.spec.mode == "udpout" and addr[:2] != self.peer:
            self.stats.rx_foreign += 1
            return
        if self.spec.mode == "udpin":
            self.peer = addr[:2]
        self.stats.rx_datagrams += 1
        self.on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on loopback when the other side is not up yet: count, keep going
        self.stats.tx_errors += 1

    def send(self, data: bytes) -> bool:
        """Send one datagram; False (and counted) if there is nobody to send to or the socket refused."""
        if self._transport is None or self.peer is None:
            self.stats.tx_dropped_no_peer += 1
            return False
        try:
            self._transport.sendto(data, self.peer)
        except OSError:
            self.stats.tx_errors += 1
            return False
        self.stats.tx_datagrams += 1
        return True

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
