"""UdpLink's udpin peers: many at once, idle ones expire, and with ``learn_peers=False`` only the owner
decides who is one (the bridge: a sender whose signature verified). Real loopback sockets, a fake clock."""

from __future__ import annotations

import asyncio
import socket

from gcs_bridge.transports.udp import PEER_IDLE_S, LinkSpec, UdpLink


def _client() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _received(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(100))
        except BlockingIOError:
            return out


def test_udpin_sends_to_every_learned_peer_and_forgets_idle_ones():
    async def scenario() -> None:
        now = [100.0]
        seen: list[bytes] = []
        link = await UdpLink.open(LinkSpec("udpin", "127.0.0.1", 0), seen.append, learn_peers=False)
        link.clock = lambda: now[0]
        a, b, junk = _client(), _client(), _client()
        try:
            junk.sendto(b"junk", link.local_address)
            await asyncio.sleep(0.05)
            assert seen == [b"junk"] and link.peers == {}, "a datagram alone makes no peer"
            assert not link.send(b"t0") and link.stats.tx_dropped_no_peer == 1
            link.learn_peer(a.getsockname())
            link.learn_peer(b.getsockname())
            assert link.send(b"t1")
            await asyncio.sleep(0.05)
            assert _received(a) == [b"t1"] and _received(b) == [b"t1"] and _received(junk) == []
            now[0] += PEER_IDLE_S - 1
            link.learn_peer(a.getsockname())       # a is still talking, b went quiet
            now[0] += 2
            link.send(b"t2")
            await asyncio.sleep(0.05)
            assert _received(a) == [b"t2"] and _received(b) == []
            assert link.stats.peers_expired == 1 and link.peer == a.getsockname()
        finally:
            link.close()
            for s in (a, b, junk):
                s.close()

    asyncio.run(scenario())


def test_udpin_by_default_learns_every_sender_as_pymavlink_does():
    async def scenario() -> None:
        link = await UdpLink.open(LinkSpec("udpin", "127.0.0.1", 0), lambda _: None)
        a, b = _client(), _client()
        try:
            a.sendto(b"x", link.local_address)
            b.sendto(b"y", link.local_address)
            await asyncio.sleep(0.05)
            assert set(link.peers) == {a.getsockname(), b.getsockname()}
        finally:
            link.close()
            a.close()
            b.close()

    asyncio.run(scenario())
