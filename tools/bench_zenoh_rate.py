"""The zenoh publish rate a subscriber really sees (a benchmark, not a test).

    python tools/bench_zenoh_rate.py [--rates 25,50,100] [--telemetry 200] [--seconds 10]

For each ``--zenoh-rate``: a router, a `sim-vehicle` streaming ODOMETRY at ``--telemetry`` Hz and a
`gcs-bridge run --zenoh`, all on loopback; a client subscriber on ``gcs_bridge/<vehicle>/state`` stamps
each sample on arrival. Prints the measured rate, its error against the configured one, and the
spacing of the samples (mean, standard deviation, p1/p99, max) — the jitter a dashboard sees — and the
latency from the bridge's zenoh timestamp to the subscriber's callback (same machine, same clock).
Every process started here is stopped here by its PID.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from process_group import free_port, stop_all  # noqa: E402

from gcs_bridge.transports.zenoh_session import ZenohSettings, open_session  # noqa: E402

PY = sys.executable


def measure(rate_hz: float, telemetry_hz: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Arrival times (s, monotonic) of the state samples over ``seconds`` after the start, and each
    sample's latency (s) from its zenoh timestamp."""
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    zflags = ["--zenoh-mode", "client", "--zenoh-connect", endpoint]
    veh, gcs = free_port(), free_port()
    path = "configs/vehicles/bluerov2_heavy.toml"
    procs: list[subprocess.Popen[bytes]] = []

    def start(argv: list[str]) -> None:
        procs.append(subprocess.Popen([PY, *argv], cwd=ROOT, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))

    arrivals: list[float] = []
    latencies: list[float] = []
    lock = threading.Lock()
    recording = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        if recording.is_set():
            t, wall = time.monotonic(), time.time()
            with lock:
                arrivals.append(t)
                if sample.timestamp is not None:
                    latencies.append(wall - sample.timestamp.get_time().timestamp())

    session = None
    try:
        start(["tools/zenoh_router.py", "--listen", endpoint])
        time.sleep(1.5)
        start(["-m", "gcs_bridge.cli", "run", "--vehicle", path, "--gcs", f"udpout:127.0.0.1:{gcs}",
               "--vehicle-link", f"udpin:127.0.0.1:{veh}", "--zenoh", "--zenoh-name", "ratecheck",
               "--zenoh-rate", f"{rate_hz:g}", *zflags])
        start(["-m", "sim_vehicle.cli", "--vehicle", path, "--link", f"udpout:127.0.0.1:{veh}",
               "--rate", f"{telemetry_hz:g}"])
        session = open_session(ZenohSettings("client", (endpoint,)))
        subscriber = session.declare_subscriber("gcs_bridge/ratecheck/state", on_state)
        time.sleep(3.0)                       # bridge up, simulator streaming
        recording.set()
        time.sleep(seconds)
        recording.clear()
        subscriber.undeclare()
    finally:
        if session is not None:
            session.close()
        stop_all(procs)
    with lock:
        return np.asarray(arrivals), np.asarray(latencies)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default="25,50,100", help="zenoh rates to measure, Hz (25,50,100)")
    parser.add_argument("--telemetry", type=float, default=200.0, help="simulator ODOMETRY rate, Hz (200)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured seconds per rate (10)")
    args = parser.parse_args()
    print(f"zenoh state samples at the subscriber, telemetry {args.telemetry:g} Hz, {args.seconds:g} s each")
    print("| --zenoh-rate | measured Hz | error | mean gap ms | std ms | p1 ms | p99 ms | max ms "
          "| latency p50 ms | p99 ms |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        t, latency = measure(rate, args.telemetry, args.seconds)
        if t.size < 3 or latency.size == 0:
            print(f"| {rate:g} | no samples ({t.size}) | | | | | | | | |")
            continue
        lat_ms = latency * 1e3
        gaps = np.diff(t) * 1e3
        measured = (t.size - 1) / (t[-1] - t[0])
        print(f"| {rate:g} | {measured:.2f} | {100 * (measured / rate - 1):+.2f} % | {gaps.mean():.2f} | "
              f"{gaps.std():.2f} | {np.percentile(gaps, 1):.2f} | {np.percentile(gaps, 99):.2f} | "
              f"{gaps.max():.2f} | {np.median(lat_ms):.2f} | {np.percentile(lat_ms, 99):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
