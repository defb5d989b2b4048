"""Process-level test fixtures: start `sim-vehicle` and `gcs-bridge run` as real subprocesses on
127.0.0.1 with free ports, talk to them over UDP, and stop exactly the processes started here."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    stderr_path: Path

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout)
        return self.popen.returncode

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")


def start(name: str, args: list[str], tmp: Path) -> Proc:
    err = tmp / f"{name}.stderr"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    with open(err, "wb") as stderr:       # the child has its own copy of the descriptor
        popen = subprocess.Popen([PY, *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr, env=env)
    return Proc(name, popen, err)


@contextlib.contextmanager
def processes(*procs_args: tuple[str, list[str]], tmp: Path) -> Iterator[list[Proc]]:
    procs: list[Proc] = []
    try:
        for name, args in procs_args:
            procs.append(start(name, args, tmp))
        yield procs
    finally:
        for p in reversed(procs):
            p.stop()


def bridge_args(vehicle: str, gcs_port: int, vehicle_port: int, *extra: str) -> list[str]:
    return ["-m", "gcs_bridge.cli", "run", "--vehicle", f"configs/vehicles/{vehicle}.toml",
            "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}", *extra]


def sim_args(vehicle: str, vehicle_port: int, *extra: str) -> list[str]:
    return ["-m", "sim_vehicle.cli", "--vehicle", f"configs/vehicles/{vehicle}.toml",
            "--link", f"udpout:127.0.0.1:{vehicle_port}", *extra]


@dataclass
class TestGcs:
    __test__ = False   # not a pytest test class
    """A minimal GCS on a UDP socket: send events to the bridge, collect what it sends back. Like every
    ground station it sends its HEARTBEAT at 1 Hz while it pumps (the bridge's GCS-loss failsafe)."""

    port: int
    codec: MavlinkCodec = field(default_factory=lambda: MavlinkCodec(255, 190))
    sock: socket.socket = field(init=False)
    peer: tuple[str, int] | None = None
    events: list[tuple[float, ev.MavlinkEvent]] = field(default_factory=list)
    heartbeat_period_s: float | None = 1.0
    _last_heartbeat_s: float = field(default=-math.inf, init=False)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.setblocking(False)

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            if self.peer is not None and self.heartbeat_period_s is not None and \
                    time.monotonic() - self._last_heartbeat_s >= self.heartbeat_period_s:
                self._last_heartbeat_s = time.monotonic()
                self.send(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))
            try:
                data, addr = self.sock.recvfrom(65536)
            except BlockingIOError:
                if time.monotonic() >= end:
                    return
                time.sleep(0.002)
                continue
            self.peer = addr
            now = time.monotonic()
            self.events.extend((now, e) for e in self.codec.feed(data, now))

    def send(self, event: ev.MavlinkEvent) -> None:
        assert self.peer is not None, "the bridge has not spoken yet"
        self.sock.sendto(self.codec.encode(event), self.peer)

    def command(self, cmd: int, *p: float) -> None:
        self.send(ev.CommandLong(command=cmd, params=tuple(p) + (0.0,) * (7 - len(p)), target_system=1,
                                 target_component=1))

    def wait_for(self, predicate, timeout: float = 10.0):
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            self.pump(0.02)
            for _, e in self.events[seen:]:
                if predicate(e):
                    return e
            seen = len(self.events)
        raise AssertionError(f"timed out after {timeout} s waiting; saw {len(self.events)} events")

    def of_type(self, kind, since: float = 0.0):
        return [e for t, e in self.events if isinstance(e, kind) and t >= since]

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> TestGcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


ZERO_VELOCITY = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=12, type_mask=1479, target_system=1,
                                             target_component=1)


def arm(gcs: TestGcs, timeout: float = 15.0) -> None:
    """Heartbeat, a zero setpoint, offboard mode and arm, retried until the bridge accepts (it needs
    telemetry first)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        gcs.pump(0.05)
        if gcs.peer is None:
            continue
        gcs.send(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))
        gcs.send(ZERO_VELOCITY)             # the setpoint stream PX4 (and the bridge) want before OFFBOARD
        gcs.command(176, 1.0, 6.0)
        gcs.command(400, 1.0)
        gcs.pump(0.2)
        if any(isinstance(e, ev.CommandAck) and e.command == 400 and e.result == 0 for _, e in gcs.events):
            return
    raise AssertionError("bridge did not accept arming")


__all__ = ["PY", "ROOT", "Proc", "TestGcs", "arm", "asyncio", "bridge_args", "free_udp_port", "processes", "sim_args",
           "start"]
