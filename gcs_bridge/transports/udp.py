"""UDP links in pymavlink/MAVProxy notation (``udpin:HOST:PORT`` listens, ``udpout:HOST:PORT`` sends),
as asyncio datagram endpoints. Shared by the bridge and the simulator; knows nothing of MAVLink.

``udpin`` binds HOST:PORT and sends to every peer seen within `PEER_IDLE_S` (as pymavlink's udpin sends
to every peer; idle ones expire, so one that went away stops costing datagrams). By default every
datagram makes its sender a peer; with ``learn_peers=False`` only the owner's `learn_peer` does — the
bridge calls it for a datagram that authenticated, so garbage from another port cannot redirect or
starve the telemetry. ``udpout`` binds an ephemeral port and sends to HOST:PORT (and accepts replies
from there only).
"""

from __future__ import annotations

import asyncio
import ipaddress
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

LINK_MODES = ("udpin", "udpout")
PEER_IDLE_S = 5.0   # a GCS sends HEARTBEAT at 1 Hz: five missed and it is gone
MAX_PEERS = 16      # a bound on fan-out whatever learns peers
MAX_DRAINED = 512   # datagrams `read_waiting` takes at once (a full default receive buffer holds ~170)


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
    peers_learned: int = 0        # udpin: peers added (a returning peer after it expired counts again)
    peers_expired: int = 0


Address = tuple[str, int]


@dataclass(eq=False)
class UdpLink(asyncio.DatagramProtocol):
    """One UDP link. ``on_datagram(data)`` is called for every accepted datagram; during the call
    `source` is its sender."""

    spec: LinkSpec
    on_datagram: Callable[[bytes], None]
    learn_peers: bool = True
    clock: Callable[[], float] = time.monotonic
    stats: LinkStats = field(default_factory=LinkStats)
    peers: dict[Address, float] = field(default_factory=dict)   # address -> last seen (clock)
    source: Address | None = None
    _transport: asyncio.DatagramTransport | None = None
    _reader: socket.socket | None = None     # the same socket (made by read_waiting), to read what is queued

    @classmethod
    async def open(cls, spec: LinkSpec, on_datagram: Callable[[bytes], None], *,
                   learn_peers: bool = True) -> UdpLink:
        loop = asyncio.get_running_loop()
        link = cls(spec, on_datagram, learn_peers=learn_peers)
        if spec.mode == "udpin":
            await loop.create_datagram_endpoint(lambda: link, local_addr=(spec.host, spec.port))
        else:
            link.peers[(spec.host, spec.port)] = math.inf
            await loop.create_datagram_endpoint(lambda: link, local_addr=(spec.host, 0))
        return link

    @property
    def peer(self) -> Address | None:
        """The most recently seen peer (for udpout: the one address we talk to)."""
        return max(self.peers, key=self.peers.__getitem__) if self.peers else None

    def learn_peer(self, address: Address) -> None:
        """Add or refresh ``address`` as a peer (udpin; a udpout link talks to its address only)."""
        if self.spec.mode != "udpin":
            return
        address = (str(address[0]), int(address[1]))
        if address not in self.peers:
            self._expire_idle_peers()
            if len(self.peers) >= MAX_PEERS:
                del self.peers[min(self.peers, key=self.peers.__getitem__)]
            self.stats.peers_learned += 1
        self.peers[address] = self.clock()

    def _expire_idle_peers(self) -> None:
        if self.spec.mode != "udpin":
            return
        cutoff = self.clock() - PEER_IDLE_S
        for address in [a for a, seen in self.peers.items() if seen < cutoff]:
            del self.peers[address]
            self.stats.peers_expired += 1

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._transport is not None
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # create_datagram_endpoint hands its protocol a datagram transport
        self._transport = cast(asyncio.DatagramTransport, transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self._close_reader()

    def _accept(self, addr: tuple[str, int]) -> Address | None:
        source = (str(addr[0]), int(addr[1]))
        if self.spec.mode == "udpout" and source not in self.peers:
            self.stats.rx_foreign += 1
            return None
        if self.spec.mode == "udpin" and self.learn_peers:
            self.learn_peer(source)
        self.stats.rx_datagrams += 1
        return source

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        source = self._accept(addr)
        if source is None:
            return
        self.source = source
        try:
            self.on_datagram(data)
        finally:
            self.source = None

    def read_waiting(self) -> list[bytes]:
        """The datagrams already queued behind the one being handled, read now, accepted as
        `datagram_received` accepts them (the event loop reads one per turn: a receiver slower than its
        sender would otherwise work through a full receive buffer, the oldest first)."""
        waiting: list[bytes] = []
        if self._reader is None and self._transport is not None:
            self._reader = self._transport.get_extra_info("socket").dup()
            self._reader.setblocking(False)
        while self._reader is not None and len(waiting) < MAX_DRAINED:
            try:
                data, addr = self._reader.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:     # a pending ICMP error surfaces on a read
                self.stats.tx_errors += 1
                break
            if self._accept(addr) is not None:
                waiting.append(data)
        return waiting

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on loopback when the other side is not up yet: count, keep going
        self.stats.tx_errors += 1

    def send(self, data: bytes) -> bool:
        """Send one datagram to every live peer; False (and counted) if there is nobody to send to or
        the socket refused."""
        self._expire_idle_peers()
        if self._transport is None or not self.peers:
            self.stats.tx_dropped_no_peer += 1
            return False
        sent = False
        for address in self.peers:
            sent = self.send_to(data, address) or sent
        return sent

    def send_to(self, data: bytes, address: Address) -> bool:
        """Send one datagram to ``address`` only (a reply to a sender that is not a peer)."""
        if self._transport is None:
            self.stats.tx_dropped_no_peer += 1
            return False
        try:
            self._transport.sendto(data, address)
        except OSError:
            self.stats.tx_errors += 1
            return False
        self.stats.tx_datagrams += 1
        return True

    def _close_reader(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def close(self) -> None:
        self._close_reader()
        if self._transport is not None:
            self._transport.close()
            self._transport = None
