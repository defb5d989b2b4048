"""`gcs-bridge run` start → first HEARTBEAT on the GCS link, against `python -c pass`, and where the
start-up goes (``-X importtime``: the top-level imports by cumulative time).

    python tools/bench_startup.py [--runs 5] [--instructions 1]

The bridge starts as a person starts it, through the `gcs-bridge` console script of the checkout's
virtual environment (``python -m gcs_bridge.cli`` where there is none), with the BlueROV2 Heavy vehicle
file and a udpout GCS link to a socket this script listens on; the clock runs from just before the
process is spawned to the first datagram that holds a HEARTBEAT. Medians of ``--runs``, interleaved with
the floor. ``--instructions N`` also counts, under valgrind's callgrind, the instructions from the
process start to its first ``sendto`` (the first HEARTBEAT) and those of ``python -c pass``, median of N
runs (~1.5 min each): a measure that does not move with the load of a shared machine. Target (issue 12):
≤ 1 s. 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_targets import report_target  # noqa: E402
from process_group import cpu_s, free_port  # noqa: E402

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402

VEHICLE = "configs/vehicles/bluerov2_heavy.toml"


def bridge_command(gcs_port: int, vehicle_port: int, *python_flags: str, root: Path = ROOT) -> list[str]:
    """`gcs-bridge run` of the checkout ``root``: its console script, run by this interpreter (so that
    ``python_flags`` apply), or ``-m gcs_bridge.cli`` where the checkout has no virtual environment."""
    script = root / ".venv" / "bin" / "gcs-bridge"
    start = [str(script)] if script.exists() else ["-m", "gcs_bridge.cli"]
    return [sys.executable, *python_flags, *start, "run", "--vehicle", VEHICLE,
            "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}"]


def first_heartbeat_s(root: Path = ROOT) -> tuple[float, float]:
    """Seconds from spawning `gcs-bridge run` to its first HEARTBEAT on the GCS link, and the CPU seconds
    the bridge used until then (what a machine to itself would take, about)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(30.0)   # a loaded shared machine starts Python slowly
    codec = MavlinkCodec(255, 190)
    t0 = time.perf_counter()
    bridge = subprocess.Popen(bridge_command(sock.getsockname()[1], free_port(), root=root), cwd=root,
                              stderr=subprocess.DEVNULL)
    try:
        while True:
            data = sock.recv(65536)
            if any(isinstance(e, ev.Heartbeat) for e in codec.feed(data, 0.0)):
                return time.perf_counter() - t0, cpu_s(bridge.pid)
    finally:
        bridge.terminate()
        bridge.wait(10)
        sock.close()


def python_pass_s() -> tuple[float, float]:
    """Wall and CPU seconds of `python -c pass`."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    _, _, usage = os.wait4(proc.pid, 0)
    proc.returncode = 0
    return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime


def import_times(root: Path = ROOT) -> tuple[list[tuple[str, float, float]], float]:
    """The imports of a bridge start (``-X importtime``) as (module, cumulative ms, self ms), largest
    cumulative first, and the sum of all self times, ms."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    bridge = subprocess.Popen([*bridge_command(sock.getsockname()[1], free_port(), "-X", "importtime", root=root),
                               "--duration", "0.5"], cwd=root, stderr=subprocess.PIPE, text=True)
    _, err = bridge.communicate(timeout=60)
    sock.close()
    rows: dict[str, tuple[float, float]] = {}
    total_self = 0.0
    for line in err.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| *(\S.*)$", line)
        if m:
            self_ms, cumulative_ms = int(m.group(1)) / 1e3, int(m.group(2)) / 1e3
            total_self += self_ms
            seen_cumulative, seen_self = rows.get(m.group(3), (0.0, 0.0))
            rows[m.group(3)] = (seen_cumulative + cumulative_ms, seen_self + self_ms)
    largest = sorted(rows.items(), key=lambda kv: -kv[1][0])
    return [(name, cumulative, self_ms) for name, (cumulative, self_ms) in largest], total_self


def instructions_to_first_send(command: list[str], root: Path, gcs: socket.socket | None) -> int:
    """Instructions (callgrind) from the start of ``command`` to its first ``sendto``, or to its exit when
    ``gcs`` is None (the floor)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        proc = subprocess.Popen(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                                 "--dump-before=sendto", "--dump-instr=no", *command], cwd=root,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if gcs is not None:
                gcs.settimeout(600.0)
                gcs.recv(65536)
                time.sleep(1.0)           # the dump of the first part is written by then
        finally:
            if gcs is not None:
                proc.terminate()
            proc.wait(600)
        parts = sorted(Path(tmp).glob("callgrind.out*"), key=lambda p: int(p.suffix[1:]) if p.suffix[1:].isdigit()
                       else 0)
        for line in parts[1 if gcs is not None and len(parts) > 1 else 0].read_text().splitlines():
            if line.startswith("summary:"):
                return int(line.split()[1])
    raise RuntimeError("callgrind wrote no summary")


def startup_instructions(runs: int, root: Path) -> tuple[int, int]:
    """Median instructions of a bridge start to its first datagram, and of ``python -c pass``."""
    starts, floors = [], []
    for _ in range(runs):
        floors.append(instructions_to_first_send([sys.executable, "-c", "pass"], root, None))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
            gcs.bind(("127.0.0.1", 0))
            starts.append(instructions_to_first_send(bridge_command(gcs.getsockname()[1], free_port(), root=root),
                                                     root, gcs))
    return int(statistics.median(starts)), int(statistics.median(floors))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--instructions", type=int, default=0, metavar="N",
                        help="also count instructions under callgrind, median of N runs")
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="the checkout whose bridge starts (another one gives a 'before')")
    args = parser.parse_args()
    root = args.root.resolve()
    print(f"load average {os.getloadavg()[0]:.1f}\n")
    floors, starts = [], []
    for _ in range(args.runs):     # interleaved: the machine's load moves both alike
        floors.append(python_pass_s())
        starts.append(first_heartbeat_s(root))
    floor, floor_cpu = (statistics.median(x) for x in zip(*floors, strict=True))
    start, start_cpu = (statistics.median(x) for x in zip(*starts, strict=True))
    print("| what | median wall s | median CPU s |\n|---|---|---|")
    print(f"| `python -c pass` (floor) | {floor:.3f} | {floor_cpu:.3f} |")
    print(f"| `gcs-bridge run` start → first HEARTBEAT | {start:.3f} | {start_cpu:.3f} |")
    print(f"\n{start / floor:.1f}x the floor by wall clock, {start_cpu / floor_cpu:.1f}x by CPU; target ≤ 1 s")
    if args.instructions and shutil.which("valgrind"):
        instr, instr_floor = startup_instructions(args.instructions, root)
        print(f"\ninstructions (callgrind, median of {args.instructions}): {instr / 1e6:.0f} M to the first "
              f"HEARTBEAT, `python -c pass` {instr_floor / 1e6:.0f} M ({instr / instr_floor:.1f}x)")
    imports, total_self = import_times(root=root)
    print(f"\nimports (`-X importtime`, one start; all self times together {total_self:.0f} ms), the largest "
          "by cumulative time:\n\n| import | cumulative ms | self ms |\n|---|---|---|")
    for name, cumulative, self_ms in imports[:12]:
        print(f"| {name} | {cumulative:.0f} | {self_ms:.0f} |")
    print("\nand by self time (the module's own body):\n\n| import | self ms | share of all |\n|---|---|---|")
    for name, _, self_ms in sorted(imports, key=lambda row: -row[2])[:8]:
        print(f"| {name} | {self_ms:.0f} | {100 * self_ms / total_self:.0f} % |")
    report_target("start-up: gcs-bridge run to first HEARTBEAT", f"{start:.2f} s wall ({start_cpu:.2f} s CPU)",
                  f"{floor:.2f} s (python -c pass)", "≤ 1 s", met=start <= 1.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
