"""Soak benchmark (not CI): the SITL chain in real time at 200 Hz for a long run with random link
impairments, reporting the bridge's memory over time, missed control deadlines and the worst gap.

    python tools/soak.py --minutes 30 [--out out/soak]

A missed deadline is a gap between two consecutive control steps (the bridge log's wall-clock column)
longer than two telemetry periods; impairments (loss, jitter, duplication, reordering) change every
minute (uniform up to 20 % loss, 5 % duplication, 5 % reordering, 20 ms jitter; seeded) on the vehicle
link through one tools/udp_impair.py; the GCS re-arms whenever a telemetry gap disarmed the bridge.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from process_group import free_port, stop_all  # noqa: E402

PY = sys.executable


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="out/soak")
    args = parser.parse_args()
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    gcs_port, bridge_port, proxy_port = free_port(), free_port(), free_port()
    log = out / "bridge.csv"
    procs: list[subprocess.Popen[bytes]] = []

    def start(argv: list[str]) -> subprocess.Popen[bytes]:
        p = subprocess.Popen([PY, *argv], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(p)
        return p

    memory: list[tuple[float, int]] = []
    try:
        bridge = start(["-m", "gcs_bridge.cli", "run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml",
                        "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--vehicle-link", f"udpin:127.0.0.1:{bridge_port}",
                        "--log", str(log)])
        # one proxy for the whole run: impairments re-drawn every minute (no restart, no link gap)
        start(["tools/udp_impair.py", "--listen", f"127.0.0.1:{proxy_port}", "--target", f"127.0.0.1:{bridge_port}",
               "--loss", "0.2", "--duplicate", "0.05", "--reorder", "0.05", "--jitter", "0.02",
               "--vary-every", "60", "--seed", str(args.seed)])
        start(["-m", "sim_vehicle.cli", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--rate", str(args.rate),
               "--link", f"udpout:127.0.0.1:{proxy_port}"])
        start(["tools/scripted_gcs.py", "--link", f"udpin:127.0.0.1:{gcs_port}", "--profile", "steps",
               "--twist", "0.3", "0.1", "0", "0", "0", "0.2", "--keep-armed", "--duration", str(args.minutes * 60 + 5)])
        t0 = time.monotonic()
        time.sleep(10.0)                               # memory from after start-up (imports, first steps)
        while (elapsed := time.monotonic() - t0) < args.minutes * 60:
            memory.append((elapsed, rss_kib(bridge.pid)))
            time.sleep(10.0)
        memory.append((time.monotonic() - t0, rss_kib(bridge.pid)))
    finally:
        stop_all(procs)
    with open(log) as f:
        times = [float(r["t_s"]) for r in csv.DictReader(f) if r["armed"] == "1"]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    period = 1.0 / args.rate
    missed = sum(g > 2 * period for g in gaps)
    print(f"soak: {args.minutes:g} min at {args.rate:g} Hz, {len(times)} armed control steps")
    print(f"missed deadlines (gap > 2 periods): {missed} ({100 * missed / max(len(gaps), 1):.2f} %); "
          f"worst gap {max(gaps) * 1e3 if gaps else float('nan'):.1f} ms; "
          f"median {sorted(gaps)[len(gaps) // 2] * 1e3:.2f} ms")
    first, last = memory[0][1], memory[-1][1]
    print(f"bridge RSS: first {first} KiB, last {last} KiB, max {max(m for _, m in memory)} KiB "
          f"(growth {last - first:+d} KiB over {memory[-1][0] / 60:.1f} min)")
    sampled = memory[:: max(1, len(memory) // 12)]
    print("RSS over time (min: KiB): " + ", ".join(f"{t / 60:.1f}: {m}" for t, m in sampled))
    return 0


if __name__ == "__main__":
    sys.exit(main())
