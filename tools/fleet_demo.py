"""`make fleet-demo`: a zenoh router, three `sim-vehicle` + `gcs-bridge run` pairs (BlueROV2 Heavy,
CyberShip II, AS500), each armed by a MAVLink GCS that sends no setpoints, velocity setpoints streamed
to each over zenoh, and the live fleet view. Everything on loopback, on free ports; every process
started here is stopped here by its PID.

    python tools/fleet_demo.py [--duration 30] [--secure [--mtls]]

``--secure`` (``make fleet-demo SECURE=1``): the router listens on a tls/ endpoint with user/password
authentication and access control (tools/zenoh_dev_security.py writes a development CA, certificates and
passwords into a temporary directory): each bridge logs in as ``bridge-<vehicle>``, the setpoint streams
as the controller ``demo-planner`` and the fleet view as the dashboard ``demo-view``. ``--mtls``: every
member also shows its certificate. docs/zenoh.md, "Security".
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from process_group import free_port, stop_all  # noqa: E402
from zenoh_dev_security import write_setup  # noqa: E402

from gcs_bridge.transports.zenoh_security import ALL_VEHICLES, FleetRoles  # noqa: E402

PY = sys.executable
FLEET = [  # name, vehicle file, simulator flags, zenoh setpoint (u v w p q r; '-' = not set)
    ("rov1", "bluerov2_heavy", [], ["0.3", "0", "0", "0", "0", "0.2"]),
    ("ship1", "cybership2", [], ["0.1", "0", "-", "-", "-", "0.03"]),
    ("air1", "as500", ["--rate", "200", "--thruster-time-constant", "0"], ["1.0", "0", "0.2", "0", "0", "0.02"]),
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--secure", action="store_true", help="TLS, user/password and access control")
    parser.add_argument("--mtls", action="store_true", help="with --secure: mutual TLS")
    args = parser.parse_args()
    zport = free_port(socket.SOCK_STREAM)
    endpoint = f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{zport}"
    plain = ["--zenoh-mode", "client", "--zenoh-connect", endpoint]
    secrets_dir = Path(tempfile.mkdtemp(prefix="fleet-demo-zenoh-")) if args.secure else None
    member_flags: dict[str, list[str]] = {}
    router_flags: list[str] = []
    if secrets_dir is not None:
        roles = FleetRoles(tuple(name for name, *_ in FLEET), {"demo-planner": (ALL_VEHICLES,)}, ("demo-view",))
        member_flags = write_setup(secrets_dir, roles, endpoint, mutual_tls=args.mtls)
        router_flags = ["--config", str(secrets_dir / "router.json5")]
        print(f"fleet_demo: secured zenoh on {endpoint} ({'mutual TLS' if args.mtls else 'TLS'}, passwords, "
              f"access control); credentials in {secrets_dir}", flush=True)

    def zflags(member: str) -> list[str]:
        return member_flags.get(member, plain)

    procs: list[subprocess.Popen[bytes]] = []

    def start(argv: list[str], quiet: bool = True) -> subprocess.Popen[bytes]:
        p = subprocess.Popen([PY, *argv], cwd=ROOT, stdout=subprocess.DEVNULL if quiet else None,
                             stderr=subprocess.DEVNULL if quiet else None)
        procs.append(p)
        return p

    try:
        start(["tools/zenoh_router.py", "--listen", endpoint, *router_flags])
        time.sleep(1.5)
        for name, vehicle, sim_flags, _ in FLEET:
            gcs, veh = free_port(), free_port()
            path = f"configs/vehicles/{vehicle}.toml"
            start(["-m", "gcs_bridge.cli", "run", "--vehicle", path, "--gcs", f"udpout:127.0.0.1:{gcs}",
                   "--vehicle-link", f"udpin:127.0.0.1:{veh}", "--zenoh", "--zenoh-name", name,
                   *zflags(f"bridge-{name}")])
            start(["-m", "sim_vehicle.cli", "--vehicle", path, "--link", f"udpout:127.0.0.1:{veh}", *sim_flags])
            start(["tools/scripted_gcs.py", "--link", f"udpin:127.0.0.1:{gcs}", "--profile", "none",
                   "--duration", str(args.duration + 10)])
        time.sleep(4.0)                              # bridges up, simulators streaming, GCSs armed
        for name, _, _, twist in FLEET:
            start(["tools/zenoh_cmd.py", "--vehicle", name, "--twist", *twist, "--duration", str(args.duration),
                   *zflags("demo-planner")])
        fleet = start(["tools/fleet.py", *zflags("demo-view"), "--rate", "1"], quiet=False)
        time.sleep(args.duration)
        del fleet
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        stop_all(procs)
        if secrets_dir is not None:
            shutil.rmtree(secrets_dir, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
