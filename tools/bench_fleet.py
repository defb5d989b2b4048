"""How many vehicles one machine carries at 50 Hz through one zenoh router, and how the per-vehicle cost
grows from 1 to 100 (a benchmark, not a test).

    python tools/bench_fleet.py [--counts 1,10,25,50,100] [--seconds 4]
    python tools/bench_fleet.py --processes [--counts 10,25,50,100] [--rate 50] [--seconds 20] [--batch 1]

In one process: N bridges (a BridgeCore fed ODOMETRY + a ZenohLink client session each, as
`gcs-bridge run --zenoh` does per telemetry sample) stepped every 20 ms; a subscriber session counts the
state messages that come back through the router. Reports per N: work per vehicle per cycle (median, µs),
the cycle's share of its 20 ms budget, cycles that overran, and the fraction of states delivered.
One process is a lower bound on cost (no per-process interpreter); N real bridges also pay N processes.

``--processes``: N separate `gcs-bridge run --zenoh` processes, each with its own simulated vehicle in real time
at ``--rate`` Hz, all through one router, armed in OFFBOARD and streaming a velocity setpoint at 20 Hz (one
GCS process holds the N MAVLink links). Over ``--seconds`` after every vehicle is armed: CPU (% of one core,
from /proc utime + stime) and RSS per bridge and per simulator, zenoh states delivered of those the bridges
publish at their 50 Hz, actuator commands received per simulator step, and the simulators' real-time
overruns and actuator timeouts. ``--batch K`` hosts K vehicles in each `sim-vehicle --vehicles K` process
(one UDP port each), so that the bridges, not N simulator interpreters, are what is measured; simulator CPU
and RSS are then per vehicle. 127.0.0.1 only; every process started here is ended here, by its PID.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_targets import report_target  # noqa: E402
from process_group import cpu_s, free_port, rss_mb  # noqa: E402

from gcs_bridge.core.bridge import BridgeCore  # noqa: E402
from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.zenoh_link import ZenohLink  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402

PERIOD_S = 0.02


def _client_session(endpoint: str) -> zenoh.Session:
    """A zenoh client of the router at ``endpoint`` (no multicast scouting)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def run(n: int, seconds: float, endpoint: str, params) -> dict[str, float]:  # type: ignore[no-untyped-def]
    sub_session = _client_session(endpoint)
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


def _gcs_thread(gcs_ports: list[int]) -> tuple[list[Any], threading.Thread]:
    """One GCS for every bridge, in a thread: arm each in OFFBOARD, then stream (0.3, 0, 0.1, 0, 0, 0.1) at
    20 Hz until its ``duration_s`` is set to 0."""
    sys.path.insert(0, str(ROOT / "tools"))
    from scripted_gcs import ScriptedGcs

    gcss = [ScriptedGcs(lambda t: [0.3, 0.0, 0.1, 0.0, 0.0, 0.1], 3600.0, 20.0) for _ in gcs_ports]

    async def run_all() -> None:
        with contextlib.redirect_stderr(io.StringIO()):     # N progress reports a second: not for this table
            await asyncio.gather(*(g.run(f"udpin:127.0.0.1:{port}") for g, port in zip(gcss, gcs_ports, strict=True)))

    thread = threading.Thread(target=lambda: asyncio.run(run_all()))
    thread.start()
    return gcss, thread


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.5)
    return condition()


def _free_udp_ports(count: int) -> int:
    """The first of ``count`` consecutive UDP ports on 127.0.0.1 that are free now, below Linux's ephemeral
    range (32768-60999), where the bridges' and simulators' own sockets land while the fleet starts."""
    import random

    for _ in range(200):
        base = random.randrange(10000, 32768 - count)
        socks = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {count} consecutive free UDP ports")


def processes(n: int, rate_hz: float, seconds: float, endpoint: str, batch: int = 1,
              bridge_root: Path = ROOT) -> dict[str, float]:
    """N bridge processes and their simulators (``batch`` vehicles per `sim-vehicle --vehicles` process)
    through the router; see the module docstring."""
    vehicle = "configs/vehicles/bluerov2_heavy.toml"
    session = _client_session(endpoint)
    counts: dict[str, int] = {}
    seen: set[str] = set()
    lock = threading.Lock()
    counting = threading.Event()

    def on_state(sample) -> None:  # type: ignore[no-untyped-def]
        name = str(sample.key_expr).split("/")[1]
        with lock:
            seen.add(name)
            if counting.is_set():
                counts[name] = counts.get(name, 0) + 1

    sub = session.declare_subscriber("gcs_bridge/*/state", on_state)
    logs = tempfile.TemporaryDirectory(prefix="bench-fleet-")
    bridges: list[subprocess.Popen[bytes]] = []
    sims: list[subprocess.Popen[bytes]] = []
    gcs_ports = []
    gcss: list[Any] = []
    gcs_thread: threading.Thread | None = None
    gcs_base = _free_udp_ports(n)
    try:
        for first in range(0, n, batch):
            count = min(batch, n - first)
            base = _free_udp_ports(count)
            for i in range(first, first + count):
                gcs = gcs_base + i
                gcs_ports.append(gcs)
                with open(Path(logs.name) / f"bridge{i}.err", "wb") as err:
                    bridges.append(subprocess.Popen(
                        [sys.executable, "-m", "gcs_bridge.cli", "run", "--vehicle", vehicle, "--gcs",
                         f"udpout:127.0.0.1:{gcs}", "--vehicle-link", f"udpin:127.0.0.1:{base + i - first}",
                         "--zenoh", "--zenoh-mode", "client", "--zenoh-connect", endpoint, "--zenoh-name", f"p{i}"],
                        cwd=bridge_root, stdout=subprocess.DEVNULL, stderr=err))
            with open(Path(logs.name) / f"sim{len(sims)}.err", "wb") as err:
                sims.append(subprocess.Popen(
                    [sys.executable, "-m", "sim_vehicle.cli", "--vehicle", vehicle, "--link",
                     f"udpout:127.0.0.1:{base}", "--rate", f"{rate_hz:g}", "--duration", "3600",
                     "--vehicles", str(count)],
                    cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err))
        t_start = time.monotonic()

        def all_publishing() -> bool:
            with lock:
                return len(seen) >= n

        publishing = _wait(all_publishing, 60.0 + 2.0 * n)
        started_s = time.monotonic() - t_start
        gcss, gcs_thread = _gcs_thread(gcs_ports)
        armed = lambda: sum(1 for g in gcss if g.acks.get(400) == 0)  # noqa: E731 - COMMAND_ACK of ARM accepted
        _wait(lambda: armed() >= n, 40.0)
        time.sleep(2.0)
        cpu0 = [cpu_s(p.pid) for p in (*bridges, *sims)]
        t0 = time.monotonic()
        counting.set()
        time.sleep(seconds)
        counting.clear()
        window = time.monotonic() - t0
        cpu1 = [cpu_s(p.pid) for p in (*bridges, *sims)]
        rss = [rss_mb(p.pid) for p in (*bridges, *sims)]
        n_armed = armed()
        with lock:
            delivered = sum(counts.get(f"p{i}", 0) for i in range(n)) / (n * min(rate_hz, 50.0) * window)
            publishing_in_window = sum(1 for i in range(n) if counts.get(f"p{i}", 0) > 0)
    finally:
        for g in gcss:
            g.duration_s = 0.0            # the streams end (and disarm) at their next period
        if gcs_thread is not None:
            gcs_thread.join(timeout=60)
        for p in sims:
            p.terminate()
        for p in sims:
            p.wait(60)
        for p in bridges:
            p.terminate()
        for p in bridges:
            p.wait(60)
        sim_lines = [x for i in range(len(sims)) for x in (Path(logs.name) / f"sim{i}.err").read_text().splitlines()
                     if "steps" in x]
        logs.cleanup()
        del sub
        session.close()
    cpu = [(b - a) / window * 100 for a, b in zip(cpu0, cpu1, strict=True)]
    steps = commands = timeouts = overruns = 0
    for line in sim_lines:
        m = re.search(r"(\d+) steps .*?(\d+) commands \(\d+ channels clamped, \d+ non-finite, (\d+) timeouts", line)
        if m:
            steps, commands, timeouts = steps + int(m.group(1)), commands + int(m.group(2)), timeouts + int(m.group(3))
        o = re.search(r"(\d+) real-time overruns", line)
        overruns += int(o.group(1)) if o else 0
    per_sim = [min(batch, n - first) for first in range(0, n, batch)]
    return {"n": n, "bridge_cpu_pct": float(np.median(cpu[:n])),
            "sim_cpu_pct": sum(cpu[n:]) / n,    # per vehicle
            "bridge_rss_mb": float(np.median(rss[:n])),
            "sim_rss_mb": sum(rss[n:]) / n, "sim_processes": len(per_sim),
            "bridge_cpu_sum_pct": sum(cpu[:n]),
            "delivered": delivered, "publishing": publishing_in_window, "armed": n_armed,
            "started_s": started_s if publishing else float("nan"),
            "commands_per_step": commands / steps if steps else float("nan"), "timeouts": timeouts,
            "overruns": overruns, "total_cpu_pct": sum(cpu)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default=None, help="vehicle counts (1,10,25,50,100; --processes 10,25,50,100)")
    parser.add_argument("--seconds", type=float, default=None, help="measured window (4; --processes 20)")
    parser.add_argument("--processes", action="store_true", help="separate gcs-bridge run + sim-vehicle processes")
    parser.add_argument("--rate", type=float, default=50.0, help="--processes: the simulators' rate, Hz")
    parser.add_argument("--batch", type=int, default=1,
                        help="--processes: vehicles per simulator process (sim-vehicle --vehicles; 1 = a "
                             "simulator process per bridge)")
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="--processes: the checkout whose gcs-bridge runs (another one gives a 'before')")
    args = parser.parse_args()
    if args.processes:
        return main_processes(args.counts or "10,25,50,100", args.seconds or 20.0, args.rate, args.batch,
                              args.root.resolve())
    args.counts = args.counts or "1,10,25,50,100"
    args.seconds = args.seconds or 4.0
    port = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_router.py"), "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        router.stdout.readline()  # type: ignore[union-attr]
        params = load_vehicle(ROOT / "configs" / "vehicles" / "bluerov2_heavy.toml")
        print("| vehicles | work per vehicle per cycle, median µs | share of the 20 ms cycle | overrun cycles | "
              "states delivered |\n|---|---|---|---|---|")
        per_vehicle: dict[int, float] = {}
        for n in (int(x) for x in args.counts.split(",")):
            r = run(n, args.seconds, endpoint, params)
            per_vehicle[n] = r["per_vehicle_us"]
            print(f"| {n} | {r['per_vehicle_us']:.0f} | {100 * r['budget_share']:.0f} % | {r['overruns']}/"
                  f"{r['cycles']} | {100 * r['delivered']:.1f} % |", flush=True)
        report_flat_cost(per_vehicle)
    finally:
        router.terminate()
        router.wait(10)
    return 0


def main_processes(counts: str, seconds: float, rate_hz: float, batch: int = 1, bridge_root: Path = ROOT) -> int:
    port = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_router.py"), "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        router.stdout.readline()  # type: ignore[union-attr]
        last: dict[str, float] | None = None
        print(f"| bridge processes (simulators at {rate_hz:g} Hz, {batch} per process) | load average at start "
              "| all up after s | armed | bridge CPU % of a core, median (sum) | simulator CPU % per vehicle "
              "| all, % of a core | bridge RSS MB | simulator RSS MB per vehicle | zenoh states received, % of 50 Hz "
              "| commands per sim step | sim overruns / actuator timeouts |\n" + "|---" * 12 + "|")
        for n in (int(x) for x in counts.split(",")):
            load = os.getloadavg()[0]
            r = processes(n, rate_hz, seconds, endpoint, batch, bridge_root)
            last = r
            print(f"| {n} ({r['sim_processes']:.0f} sim processes) | {load:.1f} | {r['started_s']:.0f} | "
                  f"{r['armed']}/{n} | {r['bridge_cpu_pct']:.1f} ({r['bridge_cpu_sum_pct']:.0f}) | "
                  f"{r['sim_cpu_pct']:.1f} | "
                  f"{r['total_cpu_pct']:.0f} | {r['bridge_rss_mb']:.0f} | {r['sim_rss_mb']:.0f} | "
                  f"{100 * r['delivered']:.1f} % ({r['publishing']}/{n} publishing) | {r['commands_per_step']:.2f} | "
                  f"{r['overruns']} / {r['timeouts']} |", flush=True)
        if last is not None:
            n = int(last["n"])
            report_target(f"fleet: {n} separate gcs-bridge run processes at {rate_hz:g} Hz, one router",
                          f"per vehicle {last['bridge_cpu_pct'] + last['sim_cpu_pct']:.1f} % of a core, "
                          f"{last['bridge_rss_mb'] + last['sim_rss_mb']:.0f} MB; {100 * last['delivered']:.1f} % "
                          f"delivered; {last['overruns']:.0f} overruns", "—",
                          "measured at 100: CPU, RSS, delivery, overruns", met=n >= 100)
    finally:
        router.terminate()
        router.wait(10)
    return 0


def report_flat_cost(per_vehicle: dict[int, float]) -> None:
    """DESIGN.md §6: the per-vehicle cost of the in-process fleet stays flat from 10 to 100 vehicles (one
    vehicle alone is not the reference: its caches go cold between cycles)."""
    if 100 not in per_vehicle or 10 not in per_vehicle:
        report_target("fleet in one process, per-vehicle cost 10 → 100", "—", "—", "flat (≤ 1.5× the cost at 10)",
                      met=None)
        return
    ratio = per_vehicle[100] / per_vehicle[10]
    report_target("fleet in one process, per-vehicle cost 10 → 100", f"{per_vehicle[100]:.0f} µs at 100 = "
                  f"{ratio:.2f}× at 10", f"{per_vehicle[10]:.0f} µs at 10", "flat (≤ 1.5× the cost at 10)",
                  met=ratio <= 1.5)


if __name__ == "__main__":
    sys.exit(main())
