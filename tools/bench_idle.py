"""What one `gcs-bridge run` process costs when it has nothing or little to do: CPU (% of one core, from
/proc utime + stime) and RSS of a bridge with no vehicle, and of one fed ODOMETRY at 50 Hz (answered, not
armed) from this script — the per-process floor of a fleet of separate bridges.

    python tools/bench_idle.py [--seconds 10] [--root CHECKOUT]

127.0.0.1 only; the bridge started here is ended here, by its PID.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from process_group import cpu_s, rss_mb  # noqa: E402

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402
from protocols.mavlink.enums import MavFrame  # noqa: E402

BRIDGE_VEHICLE = "configs/vehicles/bluerov2_heavy.toml"


def measure(root: Path, seconds: float, rate_hz: float) -> tuple[float, float]:
    """(CPU % of a core, RSS MB) of one bridge over ``seconds``, fed ODOMETRY at ``rate_hz`` (0: none)."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.setblocking(False)
    gcs.setblocking(False)
    port = vehicle.getsockname()[1]
    vehicle.close()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.setblocking(False)
    bridge = subprocess.Popen([sys.executable, "-m", "gcs_bridge.cli", "run", "--vehicle", BRIDGE_VEHICLE,
                               "--gcs", f"udpout:127.0.0.1:{gcs.getsockname()[1]}",
                               "--vehicle-link", f"udpin:127.0.0.1:{port}"], cwd=root, stderr=subprocess.DEVNULL)
    codec = MavlinkCodec(1, 1)
    try:
        def run_for(duration: float) -> None:
            end = time.monotonic() + duration
            k = 0
            while time.monotonic() < end:
                if rate_hz > 0:
                    k += 1
                    odo = ev.Odometry(time_usec=k * 20_000, frame_id=MavFrame.LOCAL_NED,
                                      child_frame_id=MavFrame.BODY_FRD, position_m=(0.0, 0.0, 1.0),
                                      q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.0, 0.0, 0.0),
                                      angular_velocity_rad_s=(0.0, 0.0, 0.0))
                    with contextlib.suppress(OSError):
                        vehicle.sendto(codec.encode(odo), ("127.0.0.1", port))
                for sock in (gcs, vehicle):
                    try:
                        while sock.recv(65536):
                            pass
                    except OSError:
                        pass
                time.sleep(1.0 / rate_hz if rate_hz > 0 else 0.1)

        gcs.settimeout(60.0)              # start-up (slow on a loaded machine): until the first datagram ...
        gcs.recv(65536)
        gcs.setblocking(False)
        run_for(3.0)                      # ... and a little more: first telemetry, its answers
        cpu0, t0 = cpu_s(bridge.pid), time.monotonic()
        run_for(seconds)
        cpu = (cpu_s(bridge.pid) - cpu0) / (time.monotonic() - t0) * 100
        return cpu, rss_mb(bridge.pid)
    finally:
        bridge.terminate()
        bridge.wait(10)
        gcs.close()
        vehicle.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkout whose bridge runs")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}\n\n| bridge | CPU % of a core | RSS MB |\n|---|---|---|")
    for label, rate in (("no vehicle", 0.0), ("ODOMETRY at 50 Hz", 50.0)):
        cpu, rss = measure(args.root.resolve(), args.seconds, rate)
        print(f"| {label} | {cpu:.2f} | {rss:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
