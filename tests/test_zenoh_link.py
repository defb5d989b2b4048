"""The zenoh data plane end to end on loopback: tools/zenoh_router.py as a subprocess on a free TCP port of
127.0.0.1, sessions in client mode (so everything passes through the router; no multicast), a real
BridgeCore (BlueROV2 Heavy) fed ODOMETRY events behind a ZenohLink."""

from __future__ import annotations

import asyncio
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from gcs_bridge.core.arbitration import SetpointArbiter
from gcs_bridge.core.bridge import BridgeCore
from gcs_bridge.model import load_vehicle
from gcs_bridge.testing import armed_offboard_core
from gcs_bridge.transports.zenoh_session import ZenohSettings, open_session
from gcs_bridge.zenoh_link import ZenohLink, ZenohLinkError
from protocols import zenoh_schema as zs
from protocols.mavlink import events as ev
from tests.conftest import ROOT, VEHICLES

# the router-restart test times a reconnection: it runs on the worker that keeps the real-time tests
REAL_TIME = pytest.mark.xdist_group("processes")


ROUTER = str(ROOT / "tools" / "zenoh_router.py")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Router:
    """tools/zenoh_router.py in a subprocess; stopped by its own PID only."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.popen: subprocess.Popen[str] | None = None
        self.ready_s = 0.0

    def start(self, timeout: float = 15.0) -> Router:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen([sys.executable, ROUTER, "--listen", self.endpoint], cwd=ROOT, env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.popen.stdout is not None
        ready, _, _ = select.select([self.popen.stdout], [], [], timeout)
        line = self.popen.stdout.readline() if ready else ""
        if "listening on" not in line:
            self.stop()
            raise AssertionError(f"router did not come up: {line!r}")
        self.ready_s = time.monotonic()
        return self

    def stop(self) -> None:
        p = self.popen
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        self.popen = None


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    r = Router(f"tcp/127.0.0.1:{free_tcp_port()}").start()
    yield r
    r.stop()


def client(endpoint: str) -> zenoh.Session:
    return open_session(ZenohSettings("client", (endpoint,)))


def odometry(k: int, u: float = 0.1) -> ev.Odometry:
    return ev.Odometry(time_usec=10_000 * (k + 1), frame_id=1, child_frame_id=12, position_m=(1.0, 2.0, 3.0 + k),
                       q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(u, 0.0, 0.0), angular_velocity_rad_s=(0.0, 0.0, 0.01))


def armed_core() -> BridgeCore:
    return armed_offboard_core("bluerov2_heavy", odometry(0))     # zenoh setpoints act in OFFBOARD


def wait_until(predicate, timeout: float = 10.0, every: float = 0.005) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return bool(predicate())


class Collector:
    def __init__(self) -> None:
        self.samples: list[tuple[float, str, bytes]] = []
        self.stamps: list[tuple[float, str]] = []   # zenoh timestamps of the samples: Unix s, source id
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))
            if sample.timestamp is not None:
                self.stamps.append((sample.timestamp.get_time().timestamp(), str(sample.timestamp.get_id())))

    def decoded(self, key: str | None = None) -> list[zs.Payload]:
        with self.lock:
            return [zs.decode(d) for _, k, d in self.samples if key is None or k == key]


def warm_up(link: ZenohLink, core: BridgeCore, collector: Collector, key: str) -> None:
    """Publish until the subscriber's declaration has reached the publisher through the router."""
    assert wait_until(lambda: link.publish(core, time.monotonic()) and bool(collector.decoded(key)), 10.0, 0.02), \
        "no sample arrived through the router"


# ---------------------------------------------------------------------------------------------- tests

def test_every_state_message_arrives_with_the_core_values(router):
    core = armed_core()
    link = ZenohLink("rov1", mode="client", connect=[router.endpoint])
    link.start(core)
    sub = client(router.endpoint)
    got = Collector()
    subs = [sub.declare_subscriber(zs.bridge_key("rov1", t), got) for t in ("state", "wrench", "status")]
    try:
        warm_up(link, core, got, link.keys["state"])
        first_seq = link.next_seq
        core.accept_twist((0.4, None, None, None, None, 0.1), 0.0)
        n = 300
        for k in range(1, n + 1):
            event = odometry(k)
            link.observe_vehicle(event)
            core.on_vehicle(event, k * 0.002)
            assert link.publish(core, k * 0.002)
            time.sleep(0.001)                            # ~500 Hz, faster than any control rate here
        assert wait_until(lambda: sum(1 for p in got.decoded(link.keys["state"]) if p.seq >= first_seq) >= n)
        states = [p for p in got.decoded(link.keys["state"]) if p.seq >= first_seq]
        assert [p.seq for p in states] == list(range(first_seq, first_seq + n))      # none lost, in order
        last = states[-1]
        assert isinstance(last, zs.State)
        assert last.time_usec == odometry(n).time_usec
        np.testing.assert_allclose(last.nu, [0.1, 0, 0, 0, 0, 0.01], atol=1e-6)
        assert last.eta[:3] == (1.0, 2.0, 3.0 + n) and last.q_NB == (1.0, 0.0, 0.0, 0.0)
        wrench = next(p for p in got.decoded(link.keys["wrench"]) if p.seq == last.seq)
        np.testing.assert_allclose(wrench.tau_commanded, core.view().tau_cmd)
        status = next(p for p in got.decoded(link.keys["status"]) if p.seq == last.seq)
        assert isinstance(status, zs.Status) and status.armed and status.n_thrusters == 8
        assert status.counters[zs.COUNTER_NAMES.index("control_steps")] == core.counters.control_steps
        assert link.stats.publish_errors == 0
    finally:
        for s in subs:
            s.undeclare()
        sub.close()
        link.close()


def test_commands_reach_the_right_vehicle_only(router):
    received: dict[str, list[tuple[tuple, str]]] = {"rov1": [], "rov2": []}
    links = [ZenohLink(name, mode="client", connect=[router.endpoint],
                       on_twist=lambda twist, source, now, name=name: received[name].append((twist, source)))
             for name in ("rov1", "rov2")]
    for link in links:
        link.start(armed_core())
    sender = client(router.endpoint)
    try:
        key = zs.bridge_key("rov2", zs.CMD_VELOCITY_TOPIC)
        seq = 0

        def send(twist: tuple) -> None:
            nonlocal seq
            sender.put(key, zs.pack_cmd_velocity(seq, 0, "planner", twist))
            seq += 1

        assert wait_until(lambda: send((0.3, None, None, None, None, 0.1)) or bool(received["rov2"]), 10.0, 0.05)
        twist, source = received["rov2"][-1]
        assert twist == (0.3, None, None, None, None, 0.1) and source == "planner"
        sender.put(key, b"GB\x01\x06garbage")                    # malformed: dropped and counted
        sender.put(key, zs.pack_cmd_velocity(0, 0, "planner", (9.0,) * 6))   # stale sequence: dropped
        assert wait_until(lambda: links[1].stats.commands_malformed == 1 and links[1].stats.commands_stale >= 1)
        time.sleep(0.2)
        assert received["rov1"] == []
        assert all(t == (0.3, None, None, None, None, 0.1) for t, _ in received["rov2"])
    finally:
        sender.close()
        for link in links:
            link.close()


def test_command_on_the_event_loop_moves_the_core(router):
    """The service wiring: callbacks on the asyncio loop thread, arbitration, core.accept_twist."""
    core = armed_core()
    arbiter = SetpointArbiter(timeout_s=core.settings.setpoint_timeout_s)
    sender = client(router.endpoint)
    threads: list[int] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        arrived = asyncio.Event()

        def on_twist(twist, source, now):
            threads.append(threading.get_ident())
            if arbiter.offer_zenoh(source, now).accepted:
                core.accept_twist(twist, now)
                arrived.set()

        link = ZenohLink("rov3", mode="client", connect=[router.endpoint], on_twist=on_twist, loop=loop)
        link.start(core)
        try:
            for seq in range(200):
                sender.put(link.cmd_key, zs.pack_cmd_velocity(seq, 0, "joy", (0.25, -0.1, None, None, None, None)))
                try:
                    await asyncio.wait_for(arrived.wait(), 0.05)
                    break
                except TimeoutError:
                    pass
        finally:
            link.close()

    try:
        asyncio.run(main())
    finally:
        sender.close()
    assert threads and set(threads) == {threading.get_ident()}
    np.testing.assert_allclose(core.view().twist_setpoint_B, [0.25, -0.1, 0, 0, 0, 0])
    received_s = core.view().setpoint_received_s
    assert received_s is not None and arbiter.active(received_s)[1] == "joy"


def test_status_tells_a_zenoh_sender_what_became_of_its_commands(router):
    """Accepted, rejected (with the reason), malformed and stale commands are counted in the published
    Status, so a sender sees them without reading the bridge's stderr."""
    core = armed_core()
    arbiter = SetpointArbiter(timeout_s=core.settings.setpoint_timeout_s)
    now = [0.0]

    def on_twist(twist, source, t):
        decision = arbiter.offer_zenoh(source, now[0])
        if not decision.accepted:
            return decision.reason
        core.accept_twist(twist, now[0])
        return None

    link = ZenohLink("rov6", mode="client", connect=[router.endpoint], on_twist=on_twist)
    link.start(core)
    sender, listener = client(router.endpoint), client(router.endpoint)
    collector = Collector()
    status_key = zs.bridge_key("rov6", "status")
    sub = listener.declare_subscriber(status_key, collector)
    try:
        warm_up(link, core, collector, status_key)
        good = [zs.pack_cmd_velocity(seq, 0, "planner", (0.2, None, None, None, None, None)) for seq in range(3)]
        assert wait_until(lambda: sender.put(link.cmd_key, good[0]) or link.stats.commands_accepted >= 1, 10, 0.05)
        for payload in good[1:]:
            sender.put(link.cmd_key, payload)
        # seq 0 may have been put several times (the repeats are stale): wait for seq 1 and 2 themselves,
        # or one of them could land after the takeover below and be counted rejected
        assert wait_until(lambda: link.stats.commands_accepted >= 3)
        accepted_before = link.stats.commands_accepted
        stale_before = link.stats.commands_stale
        arbiter.mavlink_setpoint(now[0])                       # a MAVLink GCS takes over
        sender.put(link.cmd_key, zs.pack_cmd_velocity(10, 0, "planner", (0.5,) * 6))
        assert wait_until(lambda: link.stats.commands_rejected == 1)
        for _ in range(95):
            sender.put(link.cmd_key, b"GB\x03\x06not a command")
        assert wait_until(lambda: link.stats.commands_malformed == 95)
        sender.put(link.cmd_key, zs.pack_cmd_velocity(10, 0, "planner", (0.5,) * 6))   # a repeat: stale
        assert wait_until(lambda: link.stats.commands_stale == stale_before + 1)
        collector.samples.clear()
        assert wait_until(lambda: link.publish(core, time.monotonic()) and bool(collector.decoded(status_key)),
                          10.0, 0.02)
        status = collector.decoded(status_key)[-1]
        assert isinstance(status, zs.Status)
        # every sample carries the bridge's own zenoh timestamp (not the router's), close to the wall clock:
        # what a subscriber measures latency against (docs/zenoh.md)
        assert link.session is not None
        bridge_id = str(link.session.zid())
        assert collector.stamps and all(abs(t - time.time()) < 5.0 and zid == bridge_id for t, zid in collector.stamps)
        assert status.zenoh_command_counters == (accepted_before, 1, 95, stale_before + 1)
        assert status.last_rejection.startswith("duplicate or out-of-order seq 10 from 'planner'")
        assert link.stats.last_rejection == status.last_rejection
    finally:
        sub.undeclare()
        sender.close()
        listener.close()
        link.close()


def test_config_query_answers(router):
    core = armed_core()
    link = ZenohLink("rov4", mode="client", connect=[router.endpoint])
    link.start(core)
    asker = client(router.endpoint)
    try:
        def ask() -> dict | None:
            for reply in asker.get(link.config_key, timeout=2.0):
                if reply.ok is not None:
                    return zs.decode_config(reply.ok.payload.to_bytes())
            return None

        assert wait_until(lambda: ask() is not None, 10.0, 0.1)
        doc = ask()
        assert doc is not None
        assert doc["vehicle"] == "rov4" and doc["vehicle_file_name"] == "bluerov2_heavy"
        assert doc["vehicle_file"].endswith("bluerov2_heavy.toml")
        assert doc["dofs"] == ["u", "v", "w", "p", "q", "r"]
        assert doc["gains"]["transformed"]["k_D"]["u"] == pytest.approx(core.settings.gains["transformed"]["k_D"][0])
        assert doc["max_twist"]["u"] == pytest.approx(core.settings.max_twist[0])
        assert doc["setpoint_timeout_s"] == core.settings.setpoint_timeout_s
        assert len(doc["thrusters"]) == 8 and "MAX_U" in doc["parameters"]
        fleet = [zs.decode_config(r.ok.payload.to_bytes())["vehicle"]
                 for r in asker.get(zs.bridge_key("*", zs.CONFIG_TOPIC), timeout=2.0) if r.ok is not None]
        assert "rov4" in fleet                                       # one query asks every bridge
        assert link.stats.queries >= 2
    finally:
        asker.close()
        link.close()


@REAL_TIME
def test_a_restarted_router_is_reconnected_to(capsys):
    """Stop the router for 3.5 s, start it again on the same port: both clients reconnect by themselves
    (zenoh's default back-off would find it only at its 7 s attempt; ZenohSettings retries every
    ≤ 0.5 s); state flows again, commands reach the bridge and the config query answers."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = Router(endpoint).start()
    core = armed_core()
    twists: list[tuple] = []
    link = ZenohLink("rov5", mode="client", connect=[endpoint], on_twist=lambda t, s, n: twists.append(t))
    link.start(core)
    peer = client(endpoint)
    got = Collector()
    sub = peer.declare_subscriber(link.keys["state"], got)
    try:
        warm_up(link, core, got, link.keys["state"])
        router.stop()
        stopped_s = time.monotonic()
        assert wait_until(lambda: link.routers() == 0, 5.0)
        end = stopped_s + 3.5
        while time.monotonic() < end:                    # publishing into a dead router never raises
            link.publish(core, time.monotonic())
            time.sleep(0.01)
        router.start()
        before = len(got.samples)
        assert wait_until(lambda: link.publish(core, time.monotonic()) and len(got.samples) > before, 20.0, 0.005)
        back_s = got.samples[-1][0]
        seq = 0

        def send() -> bool:
            nonlocal seq
            peer.put(link.cmd_key, zs.pack_cmd_velocity(seq, 0, "after", (0.1,) * 6))
            seq += 1
            return bool(twists)

        assert wait_until(send, 10.0, 0.02)
        replies = [r for r in peer.get(link.config_key, timeout=3.0) if r.ok is not None]
        assert replies
        with capsys.disabled():
            print(f"\n[zenoh] router down {router.ready_s - stopped_s:.2f} s: state flows again "
                  f"{back_s - router.ready_s:.3f} s after the new router was up")
        assert back_s - router.ready_s < 1.5
    finally:
        sub.undeclare()
        peer.close()
        link.close()
        router.stop()


def test_client_without_router_is_one_sentence():
    link = ZenohLink("rov6", mode="client", connect=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    with pytest.raises(ZenohLinkError, match=r"cannot open a zenoh client session on tcp/127\.0\.0\.1") as info:
        link.start()
    assert ".rs" not in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"vehicle_name": "a/b"}, "vehicle name"),
    ({"vehicle_name": "v", "mode": "bogus"}, "mode must be"),
    ({"vehicle_name": "v", "mode": "client"}, "needs a --zenoh-connect"),
    ({"vehicle_name": "v", "mode": "router"}, "needs a --zenoh-listen"),
    ({"vehicle_name": "v", "connect": ["127.0.0.1:7447"]}, "must look like tcp/HOST:PORT"),
    ({"vehicle_name": "v", "publish_every_n": 0}, "positive integer"),
])
def test_bad_settings_are_one_sentence(kwargs, words):
    with pytest.raises(ZenohLinkError, match=words):
        ZenohLink(**kwargs)


def test_peer_mode_and_decimation_without_router():
    """Peer to peer on loopback (no router): the bridge and the consumer listen, the consumer connects to
    the bridge and the simulator's truth publisher to the consumer (peers do not route for each other);
    every 3rd call publishes."""
    from sim_vehicle.config import SimConfig
    from sim_vehicle.simulator import SimulatedVehicle
    from sim_vehicle.truth_zenoh import TruthPublisher

    endpoint, consumer_endpoint = (f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(2))
    core = armed_core()
    link = ZenohLink("rov7", mode="peer", listen=[endpoint], publish_every_n=3)
    link.start(core)
    consumer = open_session(ZenohSettings("peer", (endpoint,), (consumer_endpoint,)))
    params = load_vehicle(VEHICLES / "bluerov2_heavy.toml")
    truth = TruthPublisher("rov7", params.dof_indices, mode="peer", connect=[consumer_endpoint])
    truth.start()
    got = Collector()
    subs = [consumer.declare_subscriber(link.keys["state"], got),
            consumer.declare_subscriber(zs.truth_key("rov7"), got)]
    try:
        assert wait_until(lambda: link.publish(core, 0.0) and bool(got.decoded(link.keys["state"])), 10.0, 0.02)
        published = [link.publish(core, 0.0) for _ in range(9)]
        assert sum(published) == 3
        vehicle = SimulatedVehicle(params, SimConfig(rate_hz=100.0))
        assert wait_until(lambda: truth.publish(vehicle.step(vehicle.t_s)) and
                          bool(got.decoded(zs.truth_key("rov7"))), 10.0, 0.02)
        t = got.decoded(zs.truth_key("rov7"))[-1]
        assert isinstance(t, zs.Truth) and len(t.forces_N) == 8 and t.q_NB[0] == pytest.approx(1.0)
    finally:
        for s in subs:
            s.undeclare()
        consumer.close()
        truth.close()
        link.close()


def test_recorder_writes_what_flows(router, tmp_path: Path):
    sys.path.insert(0, str(ROOT / "tools"))
    from zenoh_record import RecordingWriter, read_recording, record
    from zenoh_replay import series, summary

    core = armed_core()
    link = ZenohLink("rov8", mode="client", connect=[router.endpoint])
    link.start(core)
    session = client(router.endpoint)
    path = tmp_path / "run.zrec"
    stop = threading.Event()
    with open(path, "w") as f:
        writer = RecordingWriter(f, ["gcs_bridge/rov8/**"])
        thread = threading.Thread(target=record, args=(session, ["gcs_bridge/rov8/**"], writer, stop))
        thread.start()
        try:
            assert wait_until(lambda: link.publish(core, 0.0) and writer.count >= 50, 10.0, 0.005)
        finally:
            stop.set()
            thread.join(5)
            session.close()
            link.close()
    header, records = read_recording(path)
    records = list(records)
    assert header["keys"] == ["gcs_bridge/rov8/**"] and len(records) >= 50
    assert {r.key for r in records} == {f"gcs_bridge/rov8/{t}" for t in zs.BRIDGE_TOPICS}
    lines = summary(records)
    assert all(line.split()[-1] == "0" for line in lines[1:])            # every payload decodes
    assert series(records)["rov8"].nu


def test_fleet_and_cmd_tools_through_the_router(router, tmp_path: Path):
    """tools/fleet.py --once and tools/zenoh_cmd.py as subprocesses against a publishing bridge."""
    core = armed_core()
    twists: list[tuple] = []
    link = ZenohLink("rov9", mode="client", connect=[router.endpoint], on_twist=lambda t, s, n: twists.append((t, s)))
    link.start(core)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    zenoh_args = ["--zenoh-mode", "client", "--zenoh-connect", router.endpoint]
    fleet = subprocess.Popen([sys.executable, str(ROOT / "tools" / "fleet.py"), *zenoh_args, "--once", "1.5"],
                             cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cmd = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_cmd.py"), *zenoh_args, "--vehicle", "rov9",
                            "--twist", "0.2", "-", "-", "-", "-", "0.05", "--rate", "50", "--duration", "1.5",
                            "--source", "cli"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        end = time.monotonic() + 20
        while (fleet.poll() is None or cmd.poll() is None) and time.monotonic() < end:
            link.publish(core, time.monotonic())
            time.sleep(0.01)
        out, err = fleet.communicate(timeout=5)
        assert fleet.returncode == 0, err
        rows = [line for line in out.splitlines() if line.startswith("rov9")]
        assert rows and "ARMED" in rows[0] and "offboard" in rows[0], out
        cmd.communicate(timeout=5)
        assert cmd.returncode == 0
        assert twists and twists[-1] == ((0.2, None, None, None, None, 0.05), "cli")
    finally:
        for p in (fleet, cmd):
            if p.poll() is None:
                p.kill()
                p.wait(5)
        link.close()
