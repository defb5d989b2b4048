"""What zenoh publishing costs the control loop (a benchmark, not a test).

    python tools/bench_zenoh.py [--n 5000]

Starts tools/zenoh_router.py on a free port of 127.0.0.1 and a subscriber process on ``gcs_bridge/**``
(so every put has a remote consumer through the router), then times, per call, on a BlueROV2 Heavy
BridgeCore fed ODOMETRY:

- control step: ``core.on_vehicle(odometry)`` (law + 6x8 allocation + HIL event), the floor;
- snapshot: building and encoding the five payloads (`Snapshotter.encoded`);
- publish: `ZenohLink.publish` (snapshot + five puts), with the subscriber attached;
- step + publish: both, as the service would run them per telemetry.

The calls are paced at ``--rate`` (as in the service, caches go cold between periods) and the cases
alternate period by period. Prints median / p99 in µs and the ratio of step + publish to step alone.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.core.zenoh_payloads import Snapshotter  # noqa: E402
from gcs_bridge.testing import armed_offboard_core  # noqa: E402
from gcs_bridge.zenoh_link import ZenohLink  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402

SUBSCRIBER = """
import sys, time, signal, threading, zenoh, json
conf = zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [sys.argv[1]]},
                                            "scouting": {"multicast": {"enabled": False}}}))
s = zenoh.open(conf)
n = [0]
sub = s.declare_subscriber("gcs_bridge/**", lambda x: n.__setitem__(0, n[0] + 1))
print("ready", flush=True)
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
stop.wait()
print(n[0], flush=True)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_line(p: subprocess.Popen[str], timeout: float = 15.0) -> str:
    ready, _, _ = select.select([p.stdout], [], [], timeout)
    return p.stdout.readline() if ready else ""  # type: ignore[union-attr]


def _odometry(k: int) -> ev.Odometry:
    return ev.Odometry(time_usec=1000 * (k + 1), frame_id=1, child_frame_id=12, position_m=(0.0, 0.0, 1.0),
                       q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.1 + 1e-5 * (k % 100), 0.0, 0.0),
                       angular_velocity_rad_s=(0.0, 0.0, 0.01))


def _stats(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=4000, help="control periods per case (4000)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (1000)")
    parser.add_argument("--every", type=int, default=20, help="decimated case: publish every n-th step (20)")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    router = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_router.py"), "--listen", endpoint],
                              stdout=subprocess.PIPE, text=True, env=env)
    subscriber = None
    link = None
    try:
        if "listening" not in _wait_line(router):
            print("bench_zenoh: the router did not start", file=sys.stderr)
            return 1
        subscriber = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, endpoint], stdout=subprocess.PIPE,
                                      text=True, env=env)
        if "ready" not in _wait_line(subscriber):
            print("bench_zenoh: the subscriber did not start", file=sys.stderr)
            return 1
        k = 0
        core = armed_offboard_core("bluerov2_heavy", _odometry(k))
        core.accept_twist((0.3, 0.1, None, None, None, 0.1), 0.0)
        snap = Snapshotter(core.params)
        period_ns = int(1e9 / args.rate)

        def paced(n: int, body) -> None:  # type: ignore[no-untyped-def]
            """``body()`` once per control period, as the service's loop runs (caches go cold between)."""
            next_ns = time.perf_counter_ns()
            for _ in range(n):
                next_ns += period_ns
                while time.perf_counter_ns() < next_ns - 200_000:
                    time.sleep(0.0001)
                while time.perf_counter_ns() < next_ns:
                    pass
                body()

        def step() -> int:
            nonlocal k
            k += 1
            if k % 20 == 0:                          # a 50 Hz setpoint stream at 1 kHz control
                core.accept_twist((0.3, 0.1, None, None, None, 0.1), k * 1e-3)
            t0 = time.perf_counter_ns()
            core.on_vehicle(_odometry(k), k * 1e-3)
            return time.perf_counter_ns() - t0

        samples: dict[str, list[int]] = {}

        def run(name: str, link: ZenohLink | None) -> None:
            steps: list[int] = []
            publishes: list[int] = []
            periods: list[int] = []

            def body() -> None:
                dt_step = step()
                if link is None:
                    steps.append(dt_step)
                    return
                t1 = time.perf_counter_ns()
                did = link.publish(core, k * 1e-3)
                dt_pub = time.perf_counter_ns() - t1
                steps.append(dt_step)
                periods.append(dt_step + dt_pub)
                if did:
                    publishes.append(dt_pub)

            paced(300, lambda: (step(), link.publish(core, k * 1e-3) if link else None))   # warm-up
            paced(args.n, body)
            samples[f"{name}: control step"] = steps
            if link is not None:
                samples[f"{name}: one publish (snapshot + 5 puts)"] = publishes
                samples[f"{name}: step + publish per period"] = periods

        def snapshot_only() -> None:
            t0 = time.perf_counter_ns()
            snap.encoded(core.view(), k * 1e-3)
            samples.setdefault("snapshot + encode only (5 payloads)", []).append(time.perf_counter_ns() - t0)

        run("no zenoh", None)
        paced(args.n // 4, lambda: (step(), snapshot_only()))
        links = []
        for every in (1, args.every):
            link = ZenohLink(f"bench{every}", mode="client", connect=[endpoint], publish_every_n=every)
            link.start(core)
            links.append(link)
            time.sleep(0.5)                          # let the subscription reach the publisher
            run(f"publish {args.rate / every:g} Hz", link)
            link.close()
        results = {name: _stats(v) for name, v in samples.items()}
        link = links[0]
        published = sum(x.stats.publishes for x in links)
        link = None
        subscriber.send_signal(signal.SIGTERM)
        received = int(_wait_line(subscriber, 10.0) or -1)
        print(f"zenoh publish cost, paced at {args.rate:g} Hz, BlueROV2 Heavy, client -> router -> subscriber process")
        print(f"{'case':52s} {'median µs':>10s} {'p99 µs':>10s}")
        for name, (med, p99) in results.items():
            print(f"{name:52s} {med:10.1f} {p99:10.1f}")
        print(f"{published} snapshots published, subscriber received {received} samples (expected {5 * published}; "
              "fewer = dropped under load, CongestionControl.DROP)")
        return 0
    finally:
        if link is not None:
            link.close()
        for p in (subscriber, router):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)


if __name__ == "__main__":
    sys.exit(main())
