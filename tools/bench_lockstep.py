"""Lockstep SITL at the wire's limit: `sim-vehicle --lockstep` + `gcs-bridge run` (BlueROV2 Heavy, 100 Hz),
armed in OFFBOARD with a scripted GCS streaming a velocity setpoint (the law is in the loop), against a bare
two-process asyncio UDP ping-pong measured beside it (the same datagram sizes, nothing done per datagram).

    python tools/bench_lockstep.py [--sim-seconds 60] [--pingpong-seconds 3]

Prints the ping-pong's round trips per second, the lockstep's closed-loop steps per second, their ratio
(target ≥ 0.5, DESIGN.md says 0.65) and the absolute target (≥ 5,000 steps/s), plus the simulator's own
share of each step and the bridge's control-step count (proof that the law ran, not the disarmed zero
path). 127.0.0.1 only; every process started here is ended here.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_targets import report_target
from process_group import cpu_s, free_port

ROOT = Path(__file__).resolve().parent.parent
VEHICLE = "configs/vehicles/bluerov2_heavy.toml"
#: datagram sizes of one lockstep step: ODOMETRY (+ ATTITUDE + LOCAL_POSITION_NED every other step) out,
#: HIL_ACTUATOR_CONTROLS back
PING_BYTES, PONG_BYTES = 282, 93
SIZES = (str(PING_BYTES), str(PONG_BYTES))
TARGET_STEPS_PER_S, TARGET_RATIO = 5_000, 0.5     # issue 12

PINGPONG = """
import asyncio, sys, time
role, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
PING, PONG = bytes(int(sys.argv[4])), bytes(int(sys.argv[5]))
class Pong(asyncio.DatagramProtocol):
    def __init__(self, done): self.done, self.n, self.cpu0 = done, 0, 0.0
    def connection_made(self, t): self.t = t
    def datagram_received(self, data, addr):
        if data == b"end":      # the end: CPU per round trip since the warm-up (asyncio sends no empty datagram)
            print((time.process_time() - self.cpu0) / max(1, self.n - 200) * 1e6, flush=True)
            self.done.set()
            return
        self.n += 1
        if self.n == 200:
            self.cpu0 = time.process_time()
        self.t.sendto(PONG, addr)
class Ping(asyncio.DatagramProtocol):
    def __init__(self, done): self.done, self.n, self.t0 = done, 0, None
    def connection_made(self, t):
        self.t = t
        t.sendto(PING)
    def datagram_received(self, data, addr):
        self.n += 1
        if self.n == 200:
            self.t0, self.cpu0 = time.perf_counter(), time.process_time()
        elif self.t0 is not None and time.perf_counter() - self.t0 >= seconds:
            trips = self.n - 200
            print(trips / (time.perf_counter() - self.t0), (time.process_time() - self.cpu0) / trips * 1e6, flush=True)
            self.t.sendto(b"end")
            self.done.set()
            return
        self.t.sendto(PING)
async def main():
    loop = asyncio.get_running_loop()
    done = asyncio.Event()
    if role == "pong":
        await loop.create_datagram_endpoint(lambda: Pong(done), local_addr=("127.0.0.1", port))
        print("ready", flush=True)
    else:
        await loop.create_datagram_endpoint(lambda: Ping(done), remote_addr=("127.0.0.1", port))
    await done.wait()
asyncio.run(main())
"""


def pingpong_rate(seconds: float) -> tuple[float, float]:
    """Round trips per second of a bare asyncio UDP ping-pong between two processes, and the CPU time
    both spend per round trip (µs; user + system, what a quiet machine's rate would be bounded by)."""
    port = free_port()
    pong = subprocess.Popen([sys.executable, "-c", PINGPONG, "pong", str(port), "0", *SIZES], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert pong.stdout is not None
        pong.stdout.readline()
        ping = subprocess.run([sys.executable, "-c", PINGPONG, "ping", str(port), str(seconds), *SIZES],
                              capture_output=True, text=True, timeout=60 + seconds)
        rate, ping_cpu_us = (float(x) for x in ping.stdout.split())
        pong_cpu_us = float(pong.stdout.readline())
        return rate, ping_cpu_us + pong_cpu_us
    finally:
        pong.terminate()
        pong.wait(10)


def _run_cpu_s(argv: list[str], cwd: Path) -> tuple[float, str]:
    """Run to the end; (user + system CPU s of the process, its stderr)."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err)
        _, _, usage = os.wait4(proc.pid, 0)
        proc.returncode = 0
        err.seek(0)
        return usage.ru_utime + usage.ru_stime, err.read().decode(errors="replace")


def lockstep(sim_seconds: float, root: Path = ROOT) -> dict[str, object]:
    """One armed, tracking lockstep run of the checkout at ``root``; the simulator's summary line and the
    bridge's control steps."""
    env_python = sys.executable
    gcs, veh = free_port(), free_port()
    bridge = subprocess.Popen([env_python, "-m", "gcs_bridge.cli", "run", "--vehicle", VEHICLE,
                               "--gcs", f"udpout:127.0.0.1:{gcs}", "--vehicle-link", f"udpin:127.0.0.1:{veh}"],
                              cwd=root, stderr=subprocess.PIPE, text=True)
    scripted = subprocess.Popen([env_python, str(ROOT / "tools" / "scripted_gcs.py"), "--link",
                                 f"udpin:127.0.0.1:{gcs}", "--profile", "constant", "--twist", "0.3", "0", "0.1", "0",
                                 "0", "0.1", "--rate", "20", "--duration", "600"],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sim_argv = [env_python, "-m", "sim_vehicle.cli", "--vehicle", VEHICLE, "--link", f"udpout:127.0.0.1:{veh}"]
    try:
        time.sleep(1.0)
        # the simulator's start-up CPU, to take off its total (a real-time run of one step, to a port
        # nobody listens on: the bridge must not see its telemetry)
        startup_cpu, _ = _run_cpu_s([*sim_argv[:-1], f"udpout:127.0.0.1:{free_port()}", "--duration", "0.01"], root)
        bridge_cpu0 = cpu_s(bridge.pid)
        sim_cpu, sim_err = _run_cpu_s([*sim_argv, "--lockstep", "--start-when-armed", "--duration", str(sim_seconds)],
                                      root)
        bridge_cpu = cpu_s(bridge.pid) - bridge_cpu0
    finally:
        scripted.terminate()
        scripted.wait(10)
        bridge.terminate()
        _, bridge_err = bridge.communicate(timeout=10)
    line = next((x for x in sim_err.splitlines() if "steps/s" in x), sim_err.strip()[-300:])
    rate = re.search(r"(\d+) steps .*?([\d.]+) steps/s \((\d+) us/step", line)
    control = re.search(r"control_steps=(\d+)", bridge_err)
    steps = int(rate.group(1)) if rate else 0
    return {"steps_per_s": float(rate.group(2)) if rate else float("nan"),
            "sim_us_per_step": float(rate.group(3)) if rate else float("nan"),
            "sim_cpu_us": (sim_cpu - startup_cpu) / steps * 1e6 if steps else float("nan"),
            "bridge_cpu_us": bridge_cpu / steps * 1e6 if steps else float("nan"),
            "control_steps": int(control.group(1)) if control else -1, "line": line}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=60.0)
    parser.add_argument("--pingpong-seconds", type=float, default=3.0)
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="the checkout whose bridge and simulator run (another one gives a 'before')")
    args = parser.parse_args()
    floor, floor_cpu = pingpong_rate(args.pingpong_seconds)
    run = lockstep(args.sim_seconds, args.root.resolve())
    rate = float(run["steps_per_s"])  # type: ignore[arg-type]
    floor_after, floor_cpu_after = pingpong_rate(args.pingpong_seconds)   # shared machine: before and after
    floor_mid, floor_cpu_mid = (floor + floor_after) / 2, (floor_cpu + floor_cpu_after) / 2
    step_cpu = float(run["sim_cpu_us"]) + float(run["bridge_cpu_us"])  # type: ignore[arg-type]
    print("| path | per second | µs per round trip (wall) | CPU µs per round trip, both processes |\n|---|---|---|---|")
    print(f"| bare asyncio UDP ping-pong, two processes ({PING_BYTES} B / {PONG_BYTES} B), before / after | "
          f"{floor:.0f} / {floor_after:.0f} | {1e6 / floor:.0f} / {1e6 / floor_after:.0f} | "
          f"{floor_cpu:.0f} / {floor_cpu_after:.0f} |")
    print(f"| lockstep, armed, GCS streaming, BlueROV2 Heavy at 100 Hz ({args.sim_seconds:g} s simulated) | "
          f"{rate:.0f} steps/s | {1e6 / rate:.0f} | {step_cpu:.0f} (simulator {run['sim_cpu_us']:.0f}, "
          f"bridge {run['bridge_cpu_us']:.0f}) |")
    print(f"\nratio to the ping-pong: {rate / floor_mid:.2f} by wall clock, {floor_cpu_mid / step_cpu:.2f} by CPU "
          f"time (target ≥ 0.5); {rate:.0f} steps/s (target ≥ 5000); bridge control steps (law ran): "
          f"{run['control_steps']}\n  ({run['line']})")
    ratio = rate / floor_mid
    measured = rate == rate and run["control_steps"] != -1          # NaN: the run did not report
    report_target("lockstep over UDP, armed and tracking", f"{rate:,.0f} steps/s = {ratio:.2f}× ping-pong",
                  f"{floor_mid:,.0f} round trips/s ping-pong", "≥ 5,000 steps/s and ≥ 0.5×",
                  met=(rate >= TARGET_STEPS_PER_S and ratio >= TARGET_RATIO) if measured else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
