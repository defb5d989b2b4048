"""The simulator's CAN bus, on which its emulated ESCs (``sim_vehicle.esc_emulation``) listen and talk.

``--can socketcand:HOST:PORT`` serves the bus over the socketcand TCP protocol (this machine has no
SocketCAN; python-can's ``socketcand`` interface and ``gcs_bridge.transports.can_bus.SocketcandBus`` are
clients). Only rawmode is implemented, whose text codec is shared with the client in
``gcs_bridge.transports.can_bus`` (see its docstring for the exchange).

python-can's client compares each handshake reply with a single ``recv``, so every reply is its own
write and no frame goes to a client until HANDSHAKE_SETTLE_S after its ``< ok >`` to rawmode. The
server is a hub: a frame from one client goes to every other client and to the ESCs; the ESCs' frames
go to every client. ``--can IFACE:CHANNEL`` (e.g. ``socketcan:vcan0`` where SocketCAN exists) joins a
python-can bus instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import can

from gcs_bridge.transports.can_bus import (
    SOCKETCAND_DEFAULT_CHANNEL,
    CanBusSpec,
    SocketcandMessages,
    frame_from_message,
    frame_text,
    message_from_frame,
    open_bus,
    parse_send,
    route_python_can_logging,
)
from protocols.dronecan import CanFrame
from sim_vehicle.config import ScenarioError
from sim_vehicle.esc_emulation import EscBank
from sim_vehicle.thrusters import ActuatorCommand

HANDSHAKE_SETTLE_S = 0.05
MAX_CLIENT_BACKLOG_BYTES = 1 << 20       # a client that stops reading is dropped, not buffered for ever
PUBLISH_PERIOD_S = 0.005


@dataclass(frozen=True, slots=True)
class CanHostSpec:
    """``socketcand`` with ``host``/``port`` (serve), or a python-can ``interface`` and ``channel`` (join)."""

    interface: str
    channel: str = ""
    host: str = ""
    port: int = 0

    def __str__(self) -> str:
        return f"socketcand:{self.host}:{self.port}" if self.interface == "socketcand" else \
            f"{self.interface}:{self.channel}"


def parse_can_host(text: str) -> CanHostSpec:
    """``socketcand:127.0.0.1:29536`` or ``socketcan:vcan0`` -> spec; ScenarioError (one sentence)."""
    kind, sep, rest = text.partition(":")
    if kind == "socketcand":
        host, sep2, port_text = rest.rpartition(":")
        try:
            port = int(port_text)
            ipaddress.ip_address(host)
        except ValueError:
            port = -1
        if not sep2 or not 0 <= port <= 65535:
            raise ScenarioError(f"--can {text!r} must look like socketcand:HOST:PORT with an IP address host")
        return CanHostSpec("socketcand", SOCKETCAND_DEFAULT_CHANNEL, host, port)
    if not sep or not kind or not rest:
        raise ScenarioError(f"--can {text!r} must look like socketcand:HOST:PORT or INTERFACE:CHANNEL "
                            "(e.g. socketcan:vcan0)")
    return CanHostSpec(kind, rest)


@dataclass
class HostStats:
    clients: int = 0
    frames_from_clients: int = 0
    frames_to_clients: int = 0
    bad_messages: int = 0
    dropped_clients: int = 0
    send_errors: int = 0


class _Client(asyncio.Protocol):
    def __init__(self, server: SocketcandServer) -> None:
        self.server = server
        self.transport: asyncio.Transport | None = None
        self.state = "hello"
        self.live = False
        self._messages = SocketcandMessages()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # a stream server hands its protocol a stream transport
        self.transport = transport = cast(asyncio.Transport, transport)
        self.server.clients.add(self)
        self.server.stats.clients += 1
        transport.write(b"< hi >")

    def connection_lost(self, exc: Exception | None) -> None:
        self.server.clients.discard(self)
        self.live = False

    def _go_live(self) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.live = True

    def data_received(self, data: bytes) -> None:
        garbage = self._messages.garbage
        messages = self._messages.feed(data)
        self.server.stats.bad_messages += self._messages.garbage - garbage
        for message in messages:
            self._handle(message)

    def _handle(self, message: str) -> None:
        words = message[1:-1].split()
        assert self.transport is not None
        if words == ["echo"]:
            self.transport.write(b"< echo >")
        elif self.state == "hello" and len(words) == 2 and words[0] == "open":
            self.state = "open"
            self.transport.write(b"< ok >")
        elif self.state == "open" and words == ["rawmode"]:
            self.state = "raw"
            self.transport.write(b"< ok >")
            asyncio.get_running_loop().call_later(HANDSHAKE_SETTLE_S, self._go_live)
        elif self.state == "raw" and words and words[0] == "send":
            frame = parse_send(message)
            if frame is None:
                self.server.stats.bad_messages += 1
            else:
                self.server.deliver(frame, self)
        else:
            self.server.stats.bad_messages += 1
            self.transport.write(b"< error unsupported >")


class SocketcandServer:
    """A rawmode socketcand hub on ``host:port`` (port 0: any free port, see ``port``)."""

    def __init__(self, host: str, port: int, on_frame: Callable[[CanFrame], None]) -> None:
        self.host, self._port = host, port
        self.on_frame = on_frame
        self.clients: set[_Client] = set()
        self.stats = HostStats()
        self._server: asyncio.Server | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(lambda: _Client(self), self.host, self._port)

    @property
    def port(self) -> int:
        assert self._server is not None
        return int(self._server.sockets[0].getsockname()[1])

    def deliver(self, frame: CanFrame, source: _Client) -> None:
        """A frame a client sent: to the ESCs and to every other client."""
        self.stats.frames_from_clients += 1
        self.on_frame(frame)
        others = [c for c in self.clients if c is not source and c.live]
        if others:
            self._write(others, frame_text(frame, time.time()))

    def send(self, frames: Sequence[CanFrame]) -> None:
        """The simulator's own frames (the ESCs'): to every client."""
        clients = [c for c in self.clients if c.live]
        if not frames or not clients:
            return
        now = time.time()
        data = b"".join(frame_text(f, now) for f in frames)
        self.stats.frames_to_clients += len(frames) * len(clients)
        self._write(clients, data)

    def _write(self, clients: Sequence[_Client], data: bytes) -> None:
        for c in clients:
            t = c.transport
            if t is None or t.is_closing():
                continue
            if t.get_write_buffer_size() > MAX_CLIENT_BACKLOG_BYTES:
                self.stats.dropped_clients += 1
                c.live = False
                t.abort()
                continue
            t.write(data)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            for c in list(self.clients):
                if c.transport is not None:
                    c.transport.abort()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)


class PythonCanHost:
    """Join an existing python-can bus (e.g. socketcan vcan0): a reader thread hands frames to the loop."""

    def __init__(self, interface: str, channel: str, on_frame: Callable[[CanFrame], None]) -> None:
        self.interface, self.channel = interface, channel
        self.on_frame = on_frame
        self.stats = HostStats()
        self._bus: can.BusABC | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        spec = CanBusSpec(self.interface, self.channel)
        route_python_can_logging("sim-vehicle")
        try:
            bus = await loop.run_in_executor(None, open_bus, spec)
        except (can.CanError, ImportError, ValueError) as exc:
            raise OSError(f"cannot open the CAN bus {self.interface}:{self.channel} ({exc})") from None
        self._bus = bus
        self._thread = threading.Thread(target=self._reader, args=(loop, bus), daemon=True, name="sim-can-rx")
        self._thread.start()

    def _reader(self, loop: asyncio.AbstractEventLoop, bus: can.BusABC) -> None:
        while not self._stop.is_set():
            try:
                msg = bus.recv(0.1)
            except Exception:  # noqa: BLE001 - the bus went away; the ESCs time out on their own
                return
            frame = None if msg is None else frame_from_message(msg)
            if frame is None:
                continue
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._deliver, frame)

    def _deliver(self, frame: CanFrame) -> None:
        self.stats.frames_from_clients += 1
        self.on_frame(frame)

    def send(self, frames: Sequence[CanFrame]) -> None:
        bus = self._bus
        if bus is None:
            return
        for f in frames:
            try:
                bus.send(message_from_frame(f), timeout=0.0)
                self.stats.frames_to_clients += 1
            except Exception:  # noqa: BLE001 - a full queue drops the frame, as an ESC's CAN driver would
                self.stats.send_errors += 1

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 1.0)
        if self._bus is not None:
            self._bus.shutdown()


class EscCanNode:
    """The ESC bank on a CAN host, on the simulator's event loop. The ESC clock is seconds since
    ``start`` (in real time, the simulation time)."""

    def __init__(self, bank: EscBank, spec: CanHostSpec) -> None:
        self.bank = bank
        self.spec = spec
        self.host: SocketcandServer | PythonCanHost
        if spec.interface == "socketcand":
            self.host = SocketcandServer(spec.host, spec.port, self._on_frame)
        else:
            self.host = PythonCanHost(spec.interface, spec.channel, self._on_frame)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0
        self._task: asyncio.Task[None] | None = None

    @property
    def where(self) -> str:
        if isinstance(self.host, SocketcandServer):
            return f"socketcand:{self.spec.host}:{self.host.port}"
        return str(self.spec)

    def now(self) -> float:
        assert self._loop is not None
        return self._loop.time() - self._t0

    async def start(self) -> None:
        """Open the bus (OSError if it cannot be) and start publishing."""
        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time()
        await self.host.start()
        self._task = asyncio.create_task(self._publish())

    def _on_frame(self, frame: CanFrame) -> None:
        self.bank.receive(frame, self.now())

    async def _publish(self) -> None:
        while True:
            await asyncio.sleep(PUBLISH_PERIOD_S)
            frames = self.bank.frames_due(self.now())
            if frames:
                self.host.send(frames)

    def actuator_command(self) -> ActuatorCommand | None:
        """What the ESCs run the thrusters on now (None: no live command)."""
        return self.bank.actuator_command(self.now())

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        await self.host.close()
