"""The 1 kHz deadline: does the bridge answer every telemetry sample before the next one, and what makes it
late — its garbage collector, or the machine's scheduling (which stalls a bare echo just the same)?

    python tools/bench_deadline.py [--samples 3000] [--rates 1000,2000]

The bridge runs `gcs_bridge.service.run_service` (what `gcs-bridge run` runs) in a child process that
records every garbage collection while the loop runs (`gc.callbacks`: generation, pause); once with the
collector as it comes and once with ``gc.freeze()`` once started (start-up's objects out of its sight). ODOMETRY is
sent at each rate from a busy-waiting sender; a reply that comes after the next sample is late. A bare
asyncio UDP echo, paced the same way in the same run, counts the stalls that are the machine's, not the
bridge's. 127.0.0.1 only.

The machine's stalls are counted apart: the bridge's late replies *in excess of* the echo's stalls in the
same run, at the same pacing, are its own (``max(0, late - echo stalls)``); the target rows are the
collector-as-it-comes rows (what `gcs-bridge run` does). The bridge runs disarmed (no GCS arms it).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_latency import ECHO_SERVER, free_port, odometry_probe, probe_socket, round_trips  # noqa: E402
from bench_targets import report_target  # noqa: E402

BRIDGE = """
import asyncio, gc, sys, time
from pathlib import Path
from gcs_bridge.model import load_vehicle
from gcs_bridge.service import ServiceConfig, run_service
from gcs_bridge.transports.udp import parse_link
vehicle_port, gcs_port, freeze = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1"
pauses, started = [], {}
def on_gc(phase, info):
    if phase == "start":
        started["t"] = time.perf_counter()
    else:
        pauses.append((info["generation"], time.perf_counter() - started["t"]))
gc.callbacks.append(on_gc)
params = load_vehicle(Path("configs/vehicles/bluerov2_heavy.toml"))
config = ServiceConfig(gcs_links=(parse_link(f"udpout:127.0.0.1:{gcs_port}"),),
                       vehicle_link=parse_link(f"udpin:127.0.0.1:{vehicle_port}"), duration_s=float(sys.argv[4]))
async def main():
    ready = asyncio.Event()
    async def freeze_when_ready():
        await ready.wait()
        if freeze:
            gc.freeze()
        pauses.clear()          # what happened while the loop ran, not at start-up
    task = asyncio.create_task(freeze_when_ready())
    await run_service(params, config, ready=ready)
    await task
asyncio.run(main())
counts = [sum(1 for g, _ in pauses if g == k) for k in range(3)]
longest = [max([p for g, p in pauses if g == k], default=0.0) * 1e6 for k in range(3)]
print(f"{counts[0]} {counts[1]} {counts[2]} {longest[0]:.0f} {longest[1]:.0f} {longest[2]:.0f}", flush=True)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--rates", default="1000,2000")
    args = parser.parse_args()
    rates = [int(r) for r in args.rates.split(",")]
    n = args.samples
    payloads, is_answer = odometry_probe(n)

    echo_port = free_port()
    echo = subprocess.Popen([sys.executable, "-c", ECHO_SERVER, str(echo_port)])
    echo_sock = probe_socket()
    targets: dict[int, tuple[int, int]] = {}
    print("| bridge | rate | late replies (after the next sample) | p50 / p99 / max µs | echo floor stalls "
          "(same pacing) | GC runs gen0/1/2 | longest GC pause gen0/1/2 µs |\n|---|---|---|---|---|---|---|")
    try:
        time.sleep(1.0)
        for label, freeze in (("gc as it comes", False), ("gc.freeze() after start-up", True)):
            vehicle_port, gcs_port = free_port(), free_port()
            duration = 10.0 + sum(4 * n / r + 4.0 for r in rates)     # warm-up, bridge and echo rounds
            bridge = subprocess.Popen([sys.executable, "-c", BRIDGE, str(vehicle_port), str(gcs_port),
                                       "1" if freeze else "0", str(duration)], cwd=ROOT, stdout=subprocess.PIPE,
                                      stderr=subprocess.DEVNULL, text=True)
            time.sleep(2.5)
            rows = []
            bridge_sock = probe_socket()     # one vehicle address, as a real vehicle has
            for rate in rates:
                round_trips(vehicle_port, payloads[:200], 1.0 / rate, is_answer, sock=bridge_sock)   # warm-up
                lat, late = round_trips(vehicle_port, payloads, 1.0 / rate, is_answer, sock=bridge_sock)
                _, echo_late = round_trips(echo_port, payloads, 1.0 / rate, lambda d, k: True, sock=echo_sock)
                rows.append((rate, late, lat, echo_late))
                if not freeze:
                    targets[rate] = (late, echo_late)
            bridge_sock.close()
            out, _ = bridge.communicate(timeout=duration + 30)
            gc_counts = out.split()
            for rate, late, lat, echo_late in rows:
                pct = np.percentile(lat, [50, 99]) if len(lat) else [float("nan")] * 2
                print(f"| {label} | {rate} Hz | {late} of {n} | {pct[0]:.0f} / {pct[1]:.0f} / "
                      f"{lat.max() if len(lat) else float('nan'):.0f} | {echo_late} of {n} | "
                      f"{'/'.join(gc_counts[:3])} | {'/'.join(gc_counts[3:6])} |", flush=True)
    finally:
        echo_sock.close()
        echo.terminate()
        echo.wait(5)
    for rate, allowed, target in ((1000, 0, "0 (echo stalls counted apart)"), (2000, n // 100, "≤ 1 %")):
        if rate not in targets:
            continue
        late, echo_late = targets[rate]
        own = max(0, late - echo_late)
        report_target(f"sustained {rate // 1000} kHz, late replies", f"{late} of {n} ({own} beyond the echo's)",
                      f"echo floor {echo_late} stalls, same pacing", target, met=own <= allowed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
