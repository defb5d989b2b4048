"""Loopback latency of the bridge: one telemetry datagram (ODOMETRY) in -> the actuator datagram
(HIL_ACTUATOR_CONTROLS) answering it out, against a bare asyncio UDP echo measured in the same run,
and the highest telemetry rate the bridge answers with no missed deadline (reply before the next sample).
The bridge runs disarmed (no GCS arms it): the reply is the zero command, so this measures the datagram
path without the control step (tools/bench_datagram.py and bench_control.py measure that).

    python tools/bench_latency.py [--samples 2000]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_targets import report_target  # noqa: E402

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402

BRIDGE_ROW = "bridge: ODOMETRY in -> HIL_ACTUATOR_CONTROLS out"
ECHO_SERVER = """
import asyncio, sys
class Echo(asyncio.DatagramProtocol):
    def connection_made(self, t): self.t = t
    def datagram_received(self, data, addr): self.t.sendto(data, addr)
async def main():
    loop = asyncio.get_running_loop()
    await loop.create_datagram_endpoint(Echo, local_addr=("127.0.0.1", int(sys.argv[1])))
    await asyncio.sleep(3600)
asyncio.run(main())
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _odometry(codec: MavlinkCodec, k: int) -> bytes:
    return codec.encode(ev.Odometry(time_usec=(k + 1) * 10_000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0),
                                    q=(1.0, 0, 0, 0), velocity_m_s=(0.01 * (k % 7), 0, 0),
                                    angular_velocity_rad_s=(0, 0, 0)))


def probe_socket() -> socket.socket:
    """The prober's socket. One for every round against a process: a vehicle has one address, and the
    bridge's ``udpin`` sends to every peer seen within 5 s (a new socket per round would double its sends)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def round_trips(port: int, payloads: list[bytes], period_s: float, answer, timeout_s: float = 0.05,
                sock: socket.socket | None = None):
    """Send each payload at ``period_s`` and time the reply that ``answer(data, k)`` accepts (timed when it
    arrives, before ``answer`` looks at it, as the echo's replies are). Returns (latencies in µs, missed
    deadlines)."""
    own = sock is None
    if sock is None:
        sock = probe_socket()
    sock.settimeout(timeout_s)
    latencies, missed = [], 0
    next_t = time.perf_counter()
    for k, data in enumerate(payloads):
        while time.perf_counter() < next_t:
            pass
        t0 = time.perf_counter_ns()
        sock.sendto(data, ("127.0.0.1", port))
        deadline = t0 + int(period_s * 1e9)
        got = False
        while not got:
            try:
                reply = sock.recv(65536)
            except TimeoutError:
                break
            t1 = time.perf_counter_ns()
            if answer(reply, k):
                latencies.append((t1 - t0) / 1e3)
                missed += t1 > deadline
                got = True
        if not got:
            missed += 1
        next_t += period_s
    if own:
        sock.close()
    else:
        _drain(sock)
    return np.array(latencies), missed


def _drain(sock: socket.socket) -> None:
    """Drop replies that came after their round's timeout, so that the next round starts clean."""
    sock.setblocking(False)
    try:
        while True:
            sock.recv(65536)
    except (BlockingIOError, InterruptedError):
        pass
    finally:
        sock.setblocking(True)


def odometry_probe(n: int) -> tuple[list[bytes], Callable[[bytes, int], bool]]:
    """``n`` ODOMETRY datagrams (sample k at (k + 1) * 10 ms) and the test of whether a datagram holds
    the bridge's HIL_ACTUATOR_CONTROLS answer to sample k."""
    codec = MavlinkCodec(1, 1)
    payloads = [_odometry(codec, k) for k in range(n)]
    reader = MavlinkCodec(99, 1)

    def is_answer(data: bytes, k: int) -> bool:
        return any(isinstance(e, ev.HilActuatorControls) and e.time_usec == (k + 1) * 10_000
                   for e in reader.feed(data, 0.0))

    return payloads, is_answer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    args = parser.parse_args()
    n = args.samples
    echo_port, vehicle_port, gcs_port = free_port(), free_port(), free_port()
    procs = [subprocess.Popen([sys.executable, "-c", ECHO_SERVER, str(echo_port)]),
             subprocess.Popen([sys.executable, "-m", "gcs_bridge.cli", "run", "--vehicle",
                               "configs/vehicles/bluerov2_heavy.toml", "--vehicle-link",
                               f"udpin:127.0.0.1:{vehicle_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}"],
                              cwd=ROOT, stderr=subprocess.DEVNULL)]
    socks: dict[str, socket.socket] = {}
    try:
        time.sleep(2.0)
        payloads, is_answer = odometry_probe(n)

        print("| path | p50 µs | p99 µs | max µs |\n|---|---|---|---|")
        results = {}
        for name, port, answer in (("bare asyncio UDP echo", echo_port, lambda d, k: True),
                                   (BRIDGE_ROW, vehicle_port, is_answer)):
            sock = socks[name] = probe_socket()
            round_trips(port, payloads[:200], 0.002, answer, sock=sock)          # warm-up
            lat, _ = round_trips(port, payloads, 0.002, answer, sock=sock)
            results[name] = lat
            print(f"| {name} | {np.percentile(lat, 50):.0f} | {np.percentile(lat, 99):.0f} | {lat.max():.0f} |")
        echo_p50, echo_p99 = np.percentile(results["bare asyncio UDP echo"], [50, 99])
        bridge_p50, bridge_p99 = np.percentile(results[BRIDGE_ROW], [50, 99])
        print(f"\nratio to the echo floor: p50 {bridge_p50 / echo_p50:.1f}x, p99 {bridge_p99 / echo_p99:.1f}x")
        print("\n| telemetry rate | answered | missed deadlines (reply after the next sample) |\n|---|---|---|")
        for rate in (200, 400, 1000, 2000):
            lat, missed = round_trips(vehicle_port, payloads[: min(n, rate * 3)], 1.0 / rate, is_answer,
                                      sock=socks[BRIDGE_ROW])
            print(f"| {rate} Hz | {len(lat)} | {missed} |")
        for stat, bridge_us, echo_us, factor in (("p50", bridge_p50, echo_p50, 1.5),
                                                 ("p99", bridge_p99, echo_p99, 2.0)):
            report_target(f"loopback ODOMETRY → HIL_ACTUATOR_CONTROLS, {stat}",
                          f"{bridge_us / echo_us:.1f}× ({bridge_us:.0f} µs)", f"{echo_us:.0f} µs echo {stat}",
                          f"≤ {factor:g}×", met=bool(bridge_us <= factor * echo_us))
    finally:
        for sock in socks.values():
            sock.close()
        for p in procs:
            p.terminate()
            p.wait(5)


if __name__ == "__main__":
    main()
