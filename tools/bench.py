"""`make bench`: speed of the control path, reported as medians and as ratios to a floor measured in
the same run (the machine is shared and noisy; ratios travel better than absolute numbers).

    python tools/bench.py [--quick] [--skip-paper] [--instructions]

Sections: the bench scripts of `BENCH_SCRIPTS` (each prints its own markdown: one control step part by
part, one simulator step, the in-process closed loop, loopback latency, the fleet), then allocation
cases (tools/bench_allocation.py), DroneCAN encoding, the wire benches and the wall time of the paper
reproduction (8 runs x 60 s at 1 kHz). ``--instructions`` adds callgrind instruction counts where a
script offers them (minutes under valgrind; a measure the load of a shared machine does not move).
Targets: DESIGN.md §6 and issue 12.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import bench_targets  # noqa: E402

from gcs_bridge.model import load_vehicle  # noqa: E402

VEHICLES = ROOT / "configs" / "vehicles"
#: the wire side's benches (issue 12), one line each: (section title, script in tools/, its arguments, its
#: arguments with --quick); each prints its own markdown
WIRE_BENCHES: list[tuple[str, str, list[str], list[str]]] = [
    ("one telemetry datagram through the bridge", "bench_datagram.py", ["--n", "5000"], ["--n", "1000"]),
    ("lockstep, armed, against a UDP ping-pong", "bench_lockstep.py", ["--sim-seconds", "60"], ["--sim-seconds", "10"]),
    ("1 kHz deadline and the collector", "bench_deadline.py", ["--samples", "3000"], ["--samples", "1000"]),
    ("start-up: gcs-bridge run to the first HEARTBEAT", "bench_startup.py", ["--runs", "5"], ["--runs", "3"]),
    ("one bridge process, idle and at 50 Hz", "bench_idle.py", ["--seconds", "10"], ["--seconds", "5"]),
    ("fleet of separate bridge processes, simulators 50 to a process", "bench_fleet.py",
     ["--processes", "--counts", "10,25,50,100", "--batch", "50", "--seconds", "20"],
     ["--processes", "--counts", "5", "--batch", "5", "--seconds", "10"]),
]


# One line per bench script: (section title, script in tools/, its arguments, its arguments with --quick).
# A script prints markdown to stdout; the scripts that take --instructions CALLS also count instructions.
BENCH_SCRIPTS: list[tuple[str, str, list[str], list[str]]] = [
    ("control step (BlueROV2 Heavy, 6 DOF x 8 thrusters)", "bench_control.py", [], ["--calls", "2000"]),
    ("one simulator step (BlueROV2 Heavy, 100 Hz)", "bench_simulator.py", [], ["--calls", "1000"]),
    ("in-process closed loop (gcs_bridge.testing.SystemPair)", "bench_pair.py", [], ["--seconds", "5"]),
    ("batched simulation (gcs_bridge.tuning.sampled_loop, N vehicles vectorised)", "bench_batched.py", [],
     ["--counts", "1,100,1000", "--steps", "100", "--rounds", "2", "--paper-seconds", "2"]),
    ("loopback latency (tools/bench_latency.py)", "bench_latency.py", ["--samples", "3000"], ["--samples", "1000"]),
    ("fleet through one zenoh router (tools/bench_fleet.py)", "bench_fleet.py",
     ["--counts", "1,10,25,50,100", "--seconds", "4"], ["--counts", "1,10,50", "--seconds", "2"]),
]
BENCH_SCRIPTS += WIRE_BENCHES
INSTRUCTION_CALLS = {"bench_control.py": "300", "bench_simulator.py": "300", "bench_pair.py": "20",
                     "bench_startup.py": "1", "bench_datagram.py": "300"}


def run_script(title: str, script: str, args: list[str]) -> list[tuple[str, ...]]:
    """Runs one bench script, prints its markdown; returns its target lines (tools/bench_targets.py)."""
    import subprocess

    print(f"\n## {title}\n")
    out = subprocess.run([sys.executable, str(ROOT / "tools" / script), *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=3600)
    text = "\n".join(line for line in out.stdout.splitlines() if not line.startswith(bench_targets.PREFIX))
    print(text.strip() or out.stderr.strip()[-800:])
    if out.returncode != 0 and text.strip():
        print(f"\n{script} exited with status {out.returncode}:\n\n```\n{out.stderr.strip()[-800:]}\n```")
    return bench_targets.collect_targets(out.stdout)


def _median_us(fn, n: int, rounds: int = 5) -> tuple[float, float]:
    """Best-round median and p90 of single calls, µs."""
    best = (np.inf, np.inf)
    for _ in range(rounds):
        samples = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter_ns()
            fn()
            samples[i] = time.perf_counter_ns() - t0
        med = float(np.median(samples)) / 1e3
        if med < best[0]:
            best = (med, float(np.percentile(samples, 90)) / 1e3)
    return best


def paper_wall_time() -> float:
    from gcs_bridge.paper.runs import PAPER_RUNS, simulate

    params = load_vehicle(VEHICLES / "as500.toml")
    t0 = time.perf_counter()
    simulate(params, PAPER_RUNS, duration_s=60.0, dt=1e-3)
    return time.perf_counter() - t0


def dronecan_rawcommand(n: int) -> list[tuple[str, float, float, float]]:
    """One 8-ESC esc.RawCommand (3 frames): encode, encode + send on a python-can virtual bus, the
    dronecan package's encoder, and CanLink.send_commands (the control loop's share of the work).
    Floor: the 3 bare bus.send calls of ready-made frames."""
    import asyncio

    import can
    import dronecan
    from dronecan.transport import Transfer

    from gcs_bridge.can_link import CanBusSpec, CanLink, CanLinkConfig
    from protocols.dronecan import DronecanPublisher, raw_command_values

    channel = f"bench-{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=channel)
    sink = can.Bus(interface="virtual", channel=channel)     # one receiver (the virtual bus copies to each)

    def drain() -> None:
        while sink.recv(0.0) is not None:
            pass
    commands = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8] + [0.0] * 8
    publisher = DronecanPublisher(10)
    ready = [can.Message(arbitration_id=f.id, is_extended_id=True, data=f.data)
             for f in publisher.raw_command(raw_command_values(commands, 8))]

    def floor() -> None:
        for m in ready:
            bus.send(m)

    def encode() -> None:
        publisher.raw_command(raw_command_values(commands, 8))

    def encode_send() -> None:
        for f in publisher.raw_command(raw_command_values(commands, 8)):
            bus.send(can.Message(arbitration_id=f.id, is_extended_id=f.extended, data=f.data))

    values = list(raw_command_values(commands, 8))

    def dronecan_encode() -> None:
        Transfer(transfer_id=0, source_node_id=10, payload=dronecan.uavcan.equipment.esc.RawCommand(cmd=values),
                 transfer_priority=8).to_frames()

    floor_us, _ = _median_us(floor, n)
    drain()
    rows = [("floor: 3 x bus.send of ready frames (virtual)", floor_us, floor_us, floor_us)]
    for label, fn in (("encode (protocols.dronecan)", encode), ("encode + send (virtual bus)", encode_send),
                      ("encode, dronecan package Transfer.to_frames", dronecan_encode)):
        med, p90 = _median_us(fn, n)
        drain()
        rows.append((label, med, p90, floor_us))

    async def link_share() -> tuple[float, float]:
        link = CanLink(CanLinkConfig(bus=CanBusSpec("virtual", channel), n_esc=8, esc_of_thruster=tuple(range(8)),
                                     esc_feedback=False), on_report=lambda s, t: None)
        await link.start()
        await asyncio.sleep(0.05)
        samples = np.empty(min(n, 2000))
        for i in range(samples.size):          # at ~1 kHz: the sender thread runs between the calls
            t0 = time.perf_counter_ns()
            link.send_commands(commands, True, 0.0)
            samples[i] = time.perf_counter_ns() - t0
            await asyncio.sleep(0.001)
        await link.close()
        return float(np.median(samples)) / 1e3, float(np.percentile(samples, 90)) / 1e3

    med, p90 = asyncio.run(link_share())
    rows.append(("CanLink.send_commands (control loop side, 1 kHz)", med, p90, floor_us))
    bus.shutdown()
    sink.shutdown()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--skip-paper", action="store_true")
    parser.add_argument("--instructions", action="store_true", help="add callgrind instruction counts")
    args = parser.parse_args()
    n = 2000 if args.quick else 10000
    targets: list[tuple[str, ...]] = []
    for title, script, full, quick in BENCH_SCRIPTS:
        extra = ["--instructions", INSTRUCTION_CALLS[script]] if args.instructions and script in INSTRUCTION_CALLS \
            else []
        targets += run_script(title, script, (quick if args.quick else full) + extra)
    import bench_allocation

    print("\n## allocation (tools/bench_allocation.py)\n")
    print("| case | median µs | p90 µs | × floor |\n|---|---|---|---|")
    for row in bench_allocation.measure(repeats=n * 2 if not args.quick else n):
        print(f"| {row['name']} | {row['median_us']:.1f} | {row['p90_us']:.1f} | {row['ratio']:.1f} |")
    print("\n## DroneCAN RawCommand, 8 ESCs (3 frames)\n")
    print("| case | median µs | p90 µs | × floor |\n|---|---|---|---|")
    for name, med, p90, floor in dronecan_rawcommand(n):
        print(f"| {name} | {med:.1f} | {p90:.1f} | {med / floor:.1f} |")
    if not args.skip_paper:
        wall = paper_wall_time()
        print(f"\n## paper reproduction\n\n8 runs x 60 s at 1 kHz (RK4, batched): {wall:.1f} s wall "
              f"({wall / 60000 * 1e6:.0f} µs per step of all 8 runs); target ≤ 10 s")
        targets.append(("paper reproduction, 8 runs x 60 s at 1 kHz", f"{wall:.1f} s", "—", "≤ 10 s",
                        "met" if wall <= 10.0 else "missed"))
    print("\n## the speed targets, this run (each measured by the section named in its row)\n")
    print(bench_targets.targets_table(targets))


if __name__ == "__main__":
    main()
