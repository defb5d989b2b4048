"""The python-can side of CAN, shared by the bridge (``gcs_bridge.can_link``) and the simulator
(``sim_vehicle.can_host``): ``can.Message`` ⇄ ``protocols.dronecan.CanFrame``, the bus a person names
(``CanBusSpec``, ``parse_can_bus``, ``open_bus``), and the socketcand rawmode protocol, both its text
codec (the simulator's server speaks it too) and a client bus that owns its TCP socket.

Why an own socketcand client instead of python-can's ``SocketCanDaemonBus``: that client keeps its socket
private, retries a refused connect for 10 s without pausing, blocks for ever in a send the server does
not read, and, once the server closes the connection, returns "no message" at once for ever (a reader
spins). :class:`SocketcandBus` is a public ``can.BusABC`` subclass (python-can's documented way to add an
interface: override ``send``, ``_recv_internal``, ``shutdown``, ``fileno``) that connects once with a
timeout, sends with a timeout, and raises ``can.CanOperationError`` when the connection is gone. It speaks
exactly the text python-can's client speaks (python-can 4.6.1 ``interfaces/socketcand/socketcand.py``)::

    server: < hi >                    client: < open can0 >
    server: < ok >                    client: < rawmode >
    server: < ok >                    (from here on, both ways)
    client: < send 0804060A 8 65 c5 0 3 a0 3d 1 80 >      hex id (8 digits = extended), hex dlc, hex bytes
    server: < frame 0804060A 1712.000100 65C50003A03D0180 >   hex id, seconds.microseconds, hex data
"""

from __future__ import annotations

import collections
import contextlib
import logging
import select
import socket
import sys
import time
from dataclasses import dataclass
from typing import Any

import can

from protocols.dronecan import CanFrame

SOCKETCAND_DEFAULT_CHANNEL = "can0"
SOCKETCAND_CONNECT_TIMEOUT_S = 0.5   # connect and handshake; the caller retries at its own pace
SOCKETCAND_SEND_TIMEOUT_S = 0.5      # a send the server does not take within this raises (OSError)
SOCKETCAND_MAX_MESSAGE_CHARS = 200   # longer without a closing ">" is garbage, dropped
STANDARD_ID_MAX = 0x7FF
EXTENDED_ID_MAX = 0x1FFFFFFF


class CanConfigError(ValueError):
    """A CAN setting a person gave is unusable; the message is one sentence."""


# ---------------------------------------------------------------------------------------------- frames

def message_from_frame(frame: CanFrame) -> can.Message:
    """The python-can message that carries ``frame`` (a classic CAN data frame)."""
    return can.Message(arbitration_id=frame.id, is_extended_id=frame.extended, data=frame.data)


def frame_from_message(msg: can.Message) -> CanFrame | None:
    """The data frame ``msg`` carries; None for an error or remote frame (no DroneCAN payload)."""
    if msg.is_error_frame or msg.is_remote_frame:
        return None
    return CanFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id)


# ---------------------------------------------------------------------------------------------- bus spec

@dataclass(frozen=True, slots=True)
class CanBusSpec:
    """A python-can bus: ``interface`` (socketcan, slcan, socketcand, virtual, …), ``channel`` (can0,
    /dev/ttyACM0, a virtual channel name; for socketcand the server's CAN interface), ``bitrate`` where
    the interface sets it, and socketcand's server ``host``/``port``."""

    interface: str
    channel: str
    bitrate: int | None = None
    host: str | None = None
    port: int | None = None

    def __str__(self) -> str:
        where = f"{self.host}:{self.port}/{self.channel}" if self.interface == "socketcand" else self.channel
        return f"{self.interface}:{where}"


def parse_can_bus(interface: str, channel: str | None, bitrate: int | None = None) -> CanBusSpec:
    """Validate the CLI/profile values; socketcand takes ``HOST:PORT[:CHANNEL]`` as its channel."""
    if interface not in can.VALID_INTERFACES:
        raise CanConfigError(f"--can-interface {interface!r} is not a python-can interface "
                             f"(e.g. socketcan, slcan, socketcand, virtual)")
    if bitrate is not None and not 10_000 <= bitrate <= 8_000_000:
        raise CanConfigError(f"--can-bitrate must be between 10000 and 8000000 bit/s, got {bitrate}")
    if interface == "socketcand":
        parts = (channel or "").split(":")
        if len(parts) not in (2, 3) or not parts[0]:
            raise CanConfigError(f"--can-channel {channel!r}: socketcand needs HOST:PORT[:CHANNEL], "
                                 "e.g. 127.0.0.1:29536")
        try:
            port = int(parts[1])
        except ValueError:
            raise CanConfigError(f"--can-channel {channel!r}: port {parts[1]!r} is not a number") from None
        if not 1 <= port <= 65535:
            raise CanConfigError(f"--can-channel {channel!r}: port {port} is out of range")
        name = parts[2] if len(parts) == 3 and parts[2] else SOCKETCAND_DEFAULT_CHANNEL
        return CanBusSpec(interface, name, bitrate, parts[0], port)
    if not channel:
        raise CanConfigError(f"--can-channel is required for {interface} (e.g. can0, vcan0, /dev/ttyACM0)")
    return CanBusSpec(interface, channel, bitrate)


def open_bus(spec: CanBusSpec) -> can.BusABC:
    """Open the bus a spec names (blocking, at most ~SOCKETCAND_CONNECT_TIMEOUT_S for socketcand: call it
    off the event loop). Raises OSError or ``can.CanError`` if it cannot be opened."""
    if spec.interface == "socketcand":
        if spec.host is None or spec.port is None:
            raise CanConfigError(f"the socketcand bus {spec} has no server host and port")
        return SocketcandBus(spec.channel, spec.host, spec.port)
    kwargs: dict[str, Any] = {"interface": spec.interface, "channel": spec.channel}
    if spec.bitrate is not None:
        kwargs["bitrate"] = spec.bitrate
    return can.Bus(**kwargs)


# ---------------------------------------------------------------------------------------------- python-can's logging

PYTHON_CAN_LOG_PERIOD_S = 5.0
# python-can's stock socketcand client logs a TCP read that ends mid-message at WARNING: normal, counted only
_ROUTINE = ("Got incomplete message",)


class PythonCanLog(logging.Handler):
    """python-can's ``can`` loggers, routed: each distinct message at most once per ``period_s`` on stderr with
    the program's prefix (how many were held back in between), routine noise only counted. Without a handler
    Python's last-resort handler prints python-can's warnings raw on stderr."""

    def __init__(self, prefix: str, period_s: float = PYTHON_CAN_LOG_PERIOD_S, stream: Any = None) -> None:
        super().__init__(logging.INFO)
        self.prefix, self.period_s, self.stream = prefix, period_s, stream
        self.records = 0
        self.routine = 0
        self._last: dict[str, tuple[float, int]] = {}    # message -> (last printed, held back since)

    def emit(self, record: logging.LogRecord) -> None:
        self.records += 1
        text = record.getMessage()
        if text.startswith(_ROUTINE):
            self.routine += 1
            return
        now = time.monotonic()
        printed, held = self._last.get(text, (-float("inf"), 0))
        if now - printed < self.period_s:
            self._last[text] = (printed, held + 1)
            return
        self._last[text] = (now, 0)
        more = f" ({held} more since)" if held else ""
        stream = self.stream if self.stream is not None else sys.stderr
        with contextlib.suppress(OSError, ValueError):   # stderr closed: logging must never take the bus down
            print(f"{self.prefix}: python-can {record.name} {record.levelname.lower()}: {text}{more}", file=stream)


def route_python_can_logging(prefix: str) -> PythonCanLog:
    """Install (once per process) the ``PythonCanLog`` handler on python-can's ``can`` logger; returns it."""
    logger = logging.getLogger("can")
    for handler in logger.handlers:
        if isinstance(handler, PythonCanLog):
            return handler
    handler = PythonCanLog(prefix)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False       # the program's own root handlers, if any, would print it twice
    return handler


# ---------------------------------------------------------------------------------------------- socketcand text

def _id_text(frame: CanFrame) -> str:
    return f"{frame.id & EXTENDED_ID_MAX:08X}" if frame.extended else f"{frame.id & STANDARD_ID_MAX:03X}"


def send_text(frame: CanFrame) -> bytes:
    """The client's ``< send ID DLC B0 B1 … >`` (python-can's spelling: lower-case bytes, no padding)."""
    data = " ".join(f"{b:x}" for b in frame.data)
    return f"< send {_id_text(frame)} {len(frame.data):X} {data} >".encode("ascii")


def frame_text(frame: CanFrame, timestamp_s: float) -> bytes:
    """The server's ``< frame ID SECS.USECS HEXDATA >``."""
    return f"< frame {_id_text(frame)} {timestamp_s:.6f} {frame.data.hex().upper()} >".encode("ascii")


def parse_send(message: str) -> CanFrame | None:
    """``< send ID DLC B0 B1 … >`` -> frame; None if malformed."""
    parts = message[1:-1].split()
    if len(parts) < 3 or parts[0] != "send":
        return None
    try:
        can_id, dlc = int(parts[1], 16), int(parts[2], 16)
        data = bytes(int(b, 16) for b in parts[3:])
    except ValueError:
        return None
    extended = len(parts[1]) > 3
    if dlc != len(data) or dlc > 8 or can_id > (EXTENDED_ID_MAX if extended else STANDARD_ID_MAX):
        return None
    return CanFrame(can_id, data, extended)


def parse_frame(message: str) -> tuple[CanFrame, float] | None:
    """``< frame ID SECS.USECS HEXDATA >`` -> (frame, timestamp s); None if malformed."""
    parts = message[1:-1].split()
    if len(parts) not in (3, 4) or parts[0] != "frame":
        return None
    try:
        can_id, timestamp_s = int(parts[1], 16), float(parts[2])
        data = bytes.fromhex(parts[3]) if len(parts) == 4 else b""
    except ValueError:
        return None
    extended = len(parts[1]) != 3
    if len(data) > 8 or can_id > (EXTENDED_ID_MAX if extended else STANDARD_ID_MAX):
        return None
    return CanFrame(can_id, data, extended), timestamp_s


class SocketcandMessages:
    """Splits a socketcand byte stream into ``< … >`` messages (a message may span reads)."""

    __slots__ = ("_buffer", "garbage")

    def __init__(self) -> None:
        self._buffer = ""
        self.garbage = 0            # over-long fragments dropped

    def feed(self, data: bytes) -> list[str]:
        self._buffer += data.decode("ascii", "replace")
        out: list[str] = []
        while True:
            start = self._buffer.find("<")
            if start < 0:
                self._buffer = ""
                return out
            end = self._buffer.find(">", start + 1)
            if end < 0:
                if len(self._buffer) - start > SOCKETCAND_MAX_MESSAGE_CHARS:
                    self.garbage += 1
                    self._buffer = ""
                else:
                    self._buffer = self._buffer[start:]
                return out
            out.append(self._buffer[start:end + 1])
            self._buffer = self._buffer[end + 1:]


# ---------------------------------------------------------------------------------------------- socketcand client

class SocketcandBus(can.BusABC):
    """A socketcand rawmode client on its own TCP socket (see the module docstring).

    ``send`` ignores its ``timeout`` argument, as python-can's client does: a TCP stream cannot drop half a
    message, so a send waits up to ``send_timeout_s`` and then raises ``OSError`` (the connection must be
    re-opened). ``recv`` raises ``can.CanOperationError`` once the server has closed the connection."""

    def __init__(self, channel: str, host: str, port: int, *,
                 connect_timeout_s: float = SOCKETCAND_CONNECT_TIMEOUT_S,
                 send_timeout_s: float = SOCKETCAND_SEND_TIMEOUT_S, **kwargs: Any) -> None:
        self.channel = channel
        self.channel_info = f"socketcand on {channel}@{host}:{port}"
        self._messages = SocketcandMessages()
        self._received: collections.deque[can.Message] = collections.deque()
        self._handshake: collections.deque[str] = collections.deque()
        self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        try:
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            deadline = time.monotonic() + connect_timeout_s
            self._expect("< hi >", deadline)
            self._sock.sendall(f"< open {channel} >".encode("ascii"))
            self._expect("< ok >", deadline)
            self._sock.sendall(b"< rawmode >")
            self._expect("< ok >", deadline)
            for message in self._handshake:        # frames that came right behind the last "< ok >"
                self._take(message)
            self._handshake.clear()
            self._sock.settimeout(send_timeout_s)
            super().__init__(channel=channel, **kwargs)
        except BaseException:
            self._sock.close()
            raise

    def _expect(self, reply: str, deadline: float) -> None:
        while not self._handshake:
            left = deadline - time.monotonic()
            if left <= 0:
                raise can.CanInitializationError(f"socketcand server: no {reply!r} in time")
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            if not data:
                raise can.CanInitializationError(f"socketcand server closed the connection before {reply!r}")
            self._handshake.extend(self._messages.feed(data))
        got = self._handshake.popleft()
        if got != reply:
            raise can.CanInitializationError(f"socketcand server: expected {reply!r}, got {got!r}")

    def _take(self, message: str) -> None:
        if message.startswith("< frame "):
            parsed = parse_frame(message)
            if parsed is not None:
                frame, timestamp_s = parsed
                self._received.append(can.Message(timestamp=timestamp_s, arbitration_id=frame.id,
                                                  is_extended_id=frame.extended, data=frame.data,
                                                  is_rx=True, channel=self.channel))
        elif message.startswith("< error "):
            # socketcand sends no error details: python-can's client makes it a one-byte error frame
            parts = message[1:-1].split()
            try:
                can_id, timestamp_s = int(parts[1], 16), float(parts[2])
            except (IndexError, ValueError):
                return
            self._received.append(can.Message(timestamp=timestamp_s, arbitration_id=can_id & EXTENDED_ID_MAX,
                                              is_extended_id=True, is_error_frame=True, data=b"\x00",
                                              is_rx=True, channel=self.channel))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._received:
            return self._received.popleft(), False
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout)
            if not ready:
                return None, False
            data = self._sock.recv(4096)
        except (OSError, ValueError) as exc:     # ValueError: the socket was closed under us
            raise can.CanOperationError(f"socketcand connection failed: {exc}") from exc
        if not data:
            raise can.CanOperationError("the socketcand server closed the connection")
        if hasattr(socket, "TCP_QUICKACK"):
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
        for message in self._messages.feed(data):
            self._take(message)
        return (self._received.popleft() if self._received else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        del timeout   # see the class docstring
        frame = CanFrame(msg.arbitration_id, bytes(msg.data[:msg.dlc]), msg.is_extended_id)
        self._sock.sendall(send_text(frame))

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
