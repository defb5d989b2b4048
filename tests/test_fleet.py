"""A fleet on loopback: one zenoh router, three bridge + simulator pairs (different vehicles), every
client connected only through the router (clients, no peer-to-peer). Every state stream arrives, a zenoh
setpoint moves the right vehicle and only it, the config query answers, a stopped bridge leaves the
fleet view, and a restarted router is reconnected to."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from protocols import zenoh_schema as zs
from protocols.mavlink import events as ev
from tests.sitl import PY, ROOT, TestGcs, arm, bridge_args, free_udp_port, processes, sim_args

sys.path.insert(0, str(ROOT / "tools"))
from fleet import FleetModel

# real processes on loopback: one at a time, so their timing claims do not fight each other for the cores
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("processes")]

FLEET = [("rov1", "bluerov2_heavy", []), ("ship1", "cybership2", []),
         ("air1", "as500", ["--rate", "200", "--thruster-time-constant", "0"])]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_router(port: int) -> subprocess.Popen[str]:
    router = subprocess.Popen([PY, str(ROOT / "tools" / "zenoh_router.py"), "--listen", f"tcp/127.0.0.1:{port}"],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "listening" in router.stdout.readline()
    return router


def client_session(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def test_fleet_through_one_router(tmp_path):
    zport = free_tcp_port()
    router = start_router(zport)
    zflags = ["--zenoh", "--zenoh-mode", "client", "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--zenoh-rate", "20"]
    specs, gcss = [], []
    for name, vehicle, sim_extra in FLEET:
        gport, vport = free_udp_port(), free_udp_port()
        gcss.append(TestGcs(gport))
        specs.append((f"bridge-{name}", bridge_args(vehicle, gport, vport, *zflags, "--zenoh-name", name)))
        specs.append((f"sim-{name}", sim_args(vehicle, vport, *sim_extra)))
    fleet = FleetModel(stale_after_s=1.0, remove_after_s=2.0)
    lock = threading.Lock()
    states: dict[str, list[zs.State]] = {}

    def on_sample(sample) -> None:
        key, data = str(sample.key_expr), bytes(sample.payload.to_bytes())
        with lock:
            fleet.ingest(key, data, time.monotonic())
            if key.endswith("/state"):
                states.setdefault(key.split("/")[1], []).append(zs.decode(data))

    try:
        with processes(*specs, tmp=tmp_path) as procs:
            session = client_session(zport)
            subs = [session.declare_subscriber(f"gcs_bridge/*/{topic}", on_sample) for topic in ("state", "status")]
            for gcs in gcss:
                arm(gcs, timeout=25)
            # 1. every state stream arrives
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and len(states) < 3:
                for gcs in gcss:
                    gcs.pump(0.05)
            assert set(states) == {"rov1", "ship1", "air1"}
            # 2. a zenoh setpoint moves rov1 and nothing else (the others hold zero twist)
            pub = session.declare_publisher("gcs_bridge/rov1/cmd/velocity")
            deadline = time.monotonic() + 20          # generous: seven processes share two cores
            k = 0
            while time.monotonic() < deadline:
                k += 1
                pub.put(zs.encode(zs.CmdVelocity(seq=k, time_usec=0, source_id="test",
                                                 twist=(0.3, None, None, None, None, None))))
                for gcs in gcss:
                    gcs.send(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))
                    gcs.pump(0.01)
                time.sleep(0.02)
                with lock:
                    u = {name: s[-1].nu[0] for name, s in states.items()}
                if k > 50 and abs(u["rov1"] - 0.3) < 0.02:
                    break
            assert u["rov1"] == pytest.approx(0.3, abs=0.05), u
            assert abs(u["ship1"]) < 0.02 and abs(u["air1"]) < 0.02, u
            # 3. the config query answers with the vehicle's file and gains
            replies = [r.ok for r in session.get("gcs_bridge/ship1/config", timeout=5.0) if r.ok is not None]
            assert replies
            config = json.loads(bytes(replies[0].payload.to_bytes()))
            assert "cybership2" in json.dumps(config)
            # 4. a stopped bridge disappears from the fleet view within remove_after_s (+ margin)
            procs[2].stop()                                   # bridge-ship1
            stopped = time.monotonic()
            while time.monotonic() - stopped < 6:
                with lock:
                    table = fleet.table(time.monotonic())
                if not any("ship1" in row for row in table):
                    break
                time.sleep(0.2)
            gone_after = time.monotonic() - stopped
            assert gone_after < 2.0 + 1.5, gone_after
            assert any("rov1" in row for row in table)
            # 5. the router restarts on the same port: the bridges reconnect and states flow again
            router.terminate()
            router.wait(10)
            time.sleep(1.0)
            router = start_router(zport)
            with lock:
                before = {n: len(s) for n, s in states.items()}
            session.close()
            session = client_session(zport)
            subs = [session.declare_subscriber("gcs_bridge/*/state", on_sample)]
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                with lock:
                    if all(len(states[n]) > before[n] + 5 for n in ("rov1", "air1")):
                        break
                time.sleep(0.1)
            with lock:
                assert all(len(states[n]) > before[n] + 5 for n in ("rov1", "air1")), (before, {
                    n: len(s) for n, s in states.items()})
            del subs
            session.close()
    finally:
        router.terminate()
        router.wait(10)
        for gcs in gcss:
            gcs.close()


def test_simulator_ground_truth_on_zenoh(tmp_path):
    """sim-vehicle --zenoh-truth publishes sim_vehicle/<name>/truth, one payload per step (the bridge never
    subscribes to it)."""
    zport = free_tcp_port()
    router = start_router(zport)
    got: list[zs.Truth] = []
    try:
        session = client_session(zport)
        sub = session.declare_subscriber("sim_vehicle/*/truth",
                                         lambda s: got.append(zs.decode(bytes(s.payload.to_bytes()))))
        vport = free_udp_port()
        with processes(("sim", sim_args("bluerov2_heavy", vport, "--zenoh-truth", "--zenoh-name", "rovT",
                                        "--zenoh-mode", "client", "--zenoh-connect", f"tcp/127.0.0.1:{zport}",
                                        "--duration", "3")), tmp=tmp_path) as procs:
            procs[0].popen.wait(20)
            assert procs[0].popen.returncode == 0, procs[0].stderr
        time.sleep(0.3)
        assert len(got) > 100 and isinstance(got[0], zs.Truth)
        steps = [t.time_usec for t in got]
        assert steps == sorted(steps) and steps[1] - steps[0] == 10_000     # 100 Hz, step times
        del sub
        session.close()
    finally:
        router.terminate()
        router.wait(10)


@pytest.mark.parametrize(("zenoh_rate", "telemetry_rate"), [(50, 100), (100, 200)])
def test_the_bridge_publishes_at_the_configured_zenoh_rate(tmp_path, zenoh_rate, telemetry_rate):
    """Deadline scheduling in the service: counted on the vehicle's clock (State.time_usec, the telemetry
    time of each published snapshot), so the check does not depend on when samples arrive here. The old
    rule (publish when now - last >= period) gave 38.6-42 Hz for 50 and 54-57 Hz for 100."""
    zport = free_tcp_port()
    router = start_router(zport)
    stamps: list[int] = []
    try:
        gport, vport = free_udp_port(), free_udp_port()
        with processes(("bridge", bridge_args("bluerov2_heavy", gport, vport, "--zenoh", "--zenoh-mode", "client",
                                              "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--zenoh-name", "rate1",
                                              "--zenoh-rate", str(zenoh_rate))),
                       ("sim", sim_args("bluerov2_heavy", vport, "--rate", str(telemetry_rate))), tmp=tmp_path):
            session = client_session(zport)
            sub = session.declare_subscriber(
                "gcs_bridge/rate1/state", lambda s: stamps.append(zs.decode(bytes(s.payload.to_bytes())).time_usec))
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and len(stamps) < 4 * zenoh_rate:     # 4 s of vehicle time
                time.sleep(0.1)
            del sub
            session.close()
        assert len(stamps) >= 4 * zenoh_rate, len(stamps)
        span_s = (stamps[-1] - stamps[0]) * 1e-6
        assert (len(stamps) - 1) / span_s == pytest.approx(zenoh_rate, rel=0.04)
    finally:
        router.terminate()
        router.wait(10)
