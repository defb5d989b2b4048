"""`gcs-bridge run` start → first HEARTBEAT on the GCS link, against `python -c pass`, and where the
start-up goes (``-X importtime``: the top-level imports by cumulative time).

    python tools/bench_startup.py [--runs 5]

The bridge starts with the BlueROV2 Heavy vehicle file and a udpout GCS link to a socket this script
listens on; the clock runs from just before the process is spawned to the first datagram that holds a
HEARTBEAT. Medians of ``--runs``. Target (issue 12): ≤ 1 s. 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from process_group import cpu_s, free_port  # noqa: E402

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402

VEHICLE = "configs/vehicles/bluerov2_heavy.toml"


def bridge_command(gcs_port: int, vehicle_port: int, *python_flags: str) -> list[str]:
    return [sys.executable, *python_flags, "-m", "gcs_bridge.cli", "run", "--vehicle", VEHICLE,
            "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}"]


def first_heartbeat_s(root: Path = ROOT) -> tuple[float, float]:
    """Seconds from spawning `gcs-bridge run` to its first HEARTBEAT on the GCS link, and the CPU seconds
    the bridge used until then (what a machine to itself would take, about)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(30.0)   # a loaded shared machine starts Python slowly
    codec = MavlinkCodec(255, 190)
    t0 = time.perf_counter()
    bridge = subprocess.Popen(bridge_command(sock.getsockname()[1], free_port()), cwd=root,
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


def import_times(top: int = 8, root: Path = ROOT) -> list[tuple[str, float]]:
    """The top-level imports of a bridge start (``-X importtime``), cumulative ms, largest first."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    bridge = subprocess.Popen([*bridge_command(sock.getsockname()[1], free_port(), "-X", "importtime"),
                               "--duration", "0.5"], cwd=root, stderr=subprocess.PIPE, text=True)
    _, err = bridge.communicate(timeout=60)
    sock.close()
    rows: dict[str, float] = {}
    for line in err.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S.*)$", line)   # no indent: imported at top level
        if m:
            rows[m.group(2)] = rows.get(m.group(2), 0.0) + int(m.group(1)) / 1e3
    return sorted(rows.items(), key=lambda kv: -kv[1])[:top]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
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
    print(f"\n{start / floor:.1f}x the floor by wall clock, {start_cpu / floor_cpu:.1f}x by CPU; target ≤ 1 s"
          "\n\n| top-level import | cumulative ms |\n|---|---|")
    for name, ms in import_times(root=root):
        print(f"| {name} | {ms:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
