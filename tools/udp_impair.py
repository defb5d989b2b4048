"""A user-space UDP impairment proxy (this kernel has no netem): loss, duplication, reordering, delay
and jitter, corruption, each direction on its own, reproducible from a seed.

    python tools/udp_impair.py --listen 127.0.0.1:15560 --target 127.0.0.1:14560 \\
        --loss 0.3 --duplicate 0.05 --reorder 0.05 --delay 0.005 --jitter 0.05 --corrupt 0.01 --seed 1

Clients send to LISTEN; the proxy forwards to TARGET from its own port and sends TARGET's replies back to
the last client. Both directions get the same impairment unless --reply-* options say otherwise.
Loopback only.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import signal
import sys
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Impairment:
    loss: float = 0.0         # probability a datagram is dropped
    duplicate: float = 0.0    # probability it is sent twice
    reorder: float = 0.0      # probability it is held back by an extra `reorder_hold_s`
    delay_s: float = 0.0      # fixed one-way delay
    jitter_s: float = 0.0     # + uniform 0..jitter
    corrupt: float = 0.0      # probability one random byte is flipped
    reorder_hold_s: float = 0.02

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]")
        if self.delay_s < 0 or self.jitter_s < 0 or self.reorder_hold_s < 0:
            raise ValueError("delays must not be negative")


@dataclass
class ImpairStats:
    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    sent: int = 0


def plan(imp: Impairment, rng: random.Random, data: bytes) -> list[tuple[float, bytes]]:
    """What happens to one datagram: a list of (delay s, bytes) to send — empty when it is lost (pure)."""
    if rng.random() < imp.loss:
        return []
    if rng.random() < imp.corrupt and data:
        i = rng.randrange(len(data))
        data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1:]
    delay = imp.delay_s + rng.uniform(0.0, imp.jitter_s)
    if rng.random() < imp.reorder:
        delay += imp.reorder_hold_s
    copies = 2 if rng.random() < imp.duplicate else 1
    return [(delay, data)] * copies


@dataclass(eq=False)
class _Side(asyncio.DatagramProtocol):
    on_datagram: object
    transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.on_datagram(data, addr)

    def error_received(self, exc):
        pass  # the other side is not up yet: keep going


@dataclass(eq=False)
class ImpairmentProxy:
    listen: tuple[str, int]
    target: tuple[str, int]
    forward: Impairment
    reply: Impairment
    seed: int = 0
    forward_stats: ImpairStats = field(default_factory=ImpairStats)
    reply_stats: ImpairStats = field(default_factory=ImpairStats)
    vary_every_s: float = 0.0   # > 0: draw new impairments, uniform between 0 and the given values, this often
    draws: int = 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._rng_f, self._rng_r = random.Random(self.seed), random.Random(self.seed + 1)
        self._rng_vary, self._vary_base = random.Random(self.seed + 2), self.forward
        self._client: tuple[str, int] | None = None
        self._front = _Side(self._from_client)
        self._back = _Side(self._from_target)
        await loop.create_datagram_endpoint(lambda: self._front, local_addr=self.listen)
        await loop.create_datagram_endpoint(lambda: self._back, local_addr=(self.target[0], 0))

    def _send_later(self, side: _Side, stats: ImpairStats, items: list[tuple[float, bytes]], addr) -> None:
        loop = asyncio.get_running_loop()
        for delay, data in items:
            def go(data=data) -> None:
                if side.transport is not None:
                    side.transport.sendto(data, addr)
                    stats.sent += 1
            if delay <= 0:
                go()
            else:
                loop.call_later(delay, go)

    def _impair(self, imp: Impairment, rng: random.Random, stats: ImpairStats, data: bytes):
        stats.received += 1
        items = plan(imp, rng, data)
        if not items:
            stats.dropped += 1
        else:
            stats.duplicated += len(items) - 1
            stats.corrupted += items[0][1] != data
        return items

    def _maybe_vary(self) -> None:
        if self.vary_every_s <= 0:
            return
        now = asyncio.get_running_loop().time()
        if now - getattr(self, "_drawn_at", -1e9) < self.vary_every_s:
            return
        self._drawn_at = now
        rng = self._rng_vary
        base = self._vary_base
        drawn = Impairment(loss=rng.uniform(0, base.loss), duplicate=rng.uniform(0, base.duplicate),
                           reorder=rng.uniform(0, base.reorder), delay_s=rng.uniform(0, base.delay_s),
                           jitter_s=rng.uniform(0, base.jitter_s), corrupt=rng.uniform(0, base.corrupt))
        self.forward = self.reply = drawn
        self.draws += 1

    def _from_client(self, data: bytes, addr) -> None:
        self._maybe_vary()
        self._client = addr
        self._send_later(self._back, self.forward_stats,
                         self._impair(self.forward, self._rng_f, self.forward_stats, data), self.target)

    def _from_target(self, data: bytes, addr) -> None:
        if self._client is None or addr[:2] != self.target:
            return
        self._send_later(self._front, self.reply_stats, self._impair(self.reply, self._rng_r, self.reply_stats, data),
                         self._client)

    def close(self) -> None:
        for side in (self._front, self._back):
            if side.transport is not None:
                side.transport.close()


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if host not in ("127.0.0.1", "localhost") or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} must be 127.0.0.1:PORT (loopback only)")
    return "127.0.0.1", int(port)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", type=_address, required=True)
    p.add_argument("--target", type=_address, required=True)
    for name, default in (("loss", 0.0), ("duplicate", 0.0), ("reorder", 0.0), ("delay", 0.0), ("jitter", 0.0),
                          ("corrupt", 0.0)):
        p.add_argument(f"--{name}", type=float, default=default)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--vary-every", type=float, default=0.0, metavar="S",
                   help="every S seconds draw new impairments between 0 and the values given (a soak)")
    args = p.parse_args()
    try:
        imp = Impairment(loss=args.loss, duplicate=args.duplicate, reorder=args.reorder, delay_s=args.delay,
                         jitter_s=args.jitter, corrupt=args.corrupt)
    except ValueError as exc:
        print(f"udp-impair: {exc}", file=sys.stderr)
        return 2

    async def run() -> None:
        proxy = ImpairmentProxy(args.listen, args.target, imp, imp, args.seed, vary_every_s=args.vary_every)
        await proxy.start()
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await stop.wait()
        proxy.close()
        print(f"udp-impair: forward {proxy.forward_stats}; reply {proxy.reply_stats}; {proxy.draws} draws",
              file=sys.stderr)

    asyncio.run(run())
    return 0


if __name__ == "__main__":
    sys.exit(main())
