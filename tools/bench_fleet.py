"""How many vehicles one machine carries at 50 Hz through one zenoh router, and how the per-vehicle cost
grows from 1 to 100 (a benchmark, not a test).

    python tools/bench_fleet.py [--counts 1,10,25,50,100] [--seconds 4]

In one process: N bridges (a BridgeCore fed ODOMETRY + a ZenohLink client session each, as
`gcs-bridge run --zenoh` does per telemetry sample) stepped every 20 ms; a subscriber session counts the
state messages that come back through the router. Reports per N: work per vehicle per cycle (median, µs),
the cycle's share of its 20 ms budget, cycles that overran, and the fraction of states delivered.
One process is a lower bound on cost (no per-process interpreter); N real bridges also pay N processes.
"""

from __future__ import annotations

import argparse
import json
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

from gcs_bridge.core.bridge import BridgeCore  # noqa: E402
from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.zenoh_link import ZenohLink  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402

PERIOD_S = 0.02


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(n: int, seconds: float, endpoint: str, params) -> dict[str, float]:  # type: ignore[no-untyped-def]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    sub_session = zenoh.open(conf)
    counts: dict[str, int] = {}
    lock = threading.Lock()

    def on_state(sample) -> None:  # type: ignore[no-untyped-def]
        name = str(sample.key_expr).split("/")[1]
        with lock:
            counts[name] = counts.get(name, 0) + 1

    sub = sub_session.declare_subscriber("gcs_bridge/*/state", on_state)
    fleet = []
    for i in range(n):
        core = BridgeCore(params)
        link = ZenohLink(f"v{i}", mode="client", connect=[endpoint])
        link.start(core)
        fleet.append((core, link))
    time.sleep(1.0)
    per_vehicle, shares, overruns, cycles = [], [], 0, 0
    next_t = time.perf_counter()
    end = next_t + seconds
    k = 0
    while next_t < end:
        k += 1
        t0 = time.perf_counter()
        for core, link in fleet:
            odo = ev.Odometry(time_usec=k * 20_000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0),
                              q=(1.0, 0, 0, 0), velocity_m_s=(0.0, 0, 0), angular_velocity_rad_s=(0, 0, 0))
            core.on_vehicle(odo, t0)
            link.publish(core, t0)
        work = time.perf_counter() - t0
        per_vehicle.append(work / n * 1e6)
        shares.append(work / PERIOD_S)
        cycles += 1
        next_t += PERIOD_S
        if time.perf_counter() > next_t:
            overruns += 1
            next_t = time.perf_counter()
        else:
            time.sleep(max(0.0, next_t - time.perf_counter()))
    time.sleep(0.5)
    with lock:
        delivered = sum(counts.get(f"v{i}", 0) for i in range(n)) / max(1, cycles * n)
    for _, link in fleet:
        link.close()
    del sub
    sub_session.close()
    return {"n": n, "per_vehicle_us": float(np.median(per_vehicle)), "budget_share": float(np.median(shares)),
            "overruns": overruns, "cycles": cycles, "delivered": delivered}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1,10,25,50,100")
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args()
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_router.py"), "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        router.stdout.readline()  # type: ignore[union-attr]
        params = load_vehicle(ROOT / "configs" / "vehicles" / "bluerov2_heavy.toml")
        print("| vehicles | work per vehicle per cycle, median µs | share of the 20 ms cycle | overrun cycles | "
              "states delivered |\n|---|---|---|---|---|")
        for n in (int(x) for x in args.counts.split(",")):
            r = run(n, args.seconds, endpoint, params)
            print(f"| {n} | {r['per_vehicle_us']:.0f} | {100 * r['budget_share']:.0f} % | {r['overruns']}/"
                  f"{r['cycles']} | {100 * r['delivered']:.1f} % |", flush=True)
    finally:
        router.terminate()
        router.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
