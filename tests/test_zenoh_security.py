"""zenoh security with zenoh's own mechanisms (docs/zenoh.md, "Security"): a router on a tls/ endpoint of
127.0.0.1 with user/password authentication and access control, configured by
tools/zenoh_dev_security.py (certificates made at test time into tmp_path). A real BridgeCore sits
behind a ZenohLink that logs in as its bridge; the others are plain zenoh sessions."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import struct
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
from gcs_bridge.testing import armed_offboard_core
from gcs_bridge.transports.zenoh_security import FleetRoles, access_control
from gcs_bridge.transports.zenoh_session import (
    ZenohSessionError,
    ZenohSettings,
    open_session,
    read_password,
    settings_from_args,
)
from gcs_bridge.zenoh_link import ZenohLink
from protocols import zenoh_schema as zs
from protocols.mavlink import events as ev
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
from zenoh_dev_security import write_setup

ROLES = FleetRoles(vehicles=("rov1", "rov2"), controllers={"planner": ("rov1",)}, dashboards=("fleet",))
TWIST = (0.3, None, None, None, None, 0.1)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SecuredRouter:
    def __init__(self, directory: Path, mutual_tls: bool) -> None:
        self.dir = directory
        self.endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
        self.mutual_tls = mutual_tls
        write_setup(directory, ROLES, self.endpoint, mutual_tls)
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen([sys.executable, str(ROOT / "tools" / "zenoh_router.py"), "--listen",
                                       self.endpoint, "--config", str(directory / "router.json5")],
                                      cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.popen.stdout is not None
        ready, _, _ = select.select([self.popen.stdout], [], [], 15.0)
        line = self.popen.stdout.readline() if ready else ""
        if "listening on" not in line:
            self.stop()
            raise AssertionError(f"the secured router did not come up: {line!r}")

    def settings(self, name: str, password: str | None = None, certificate: bool = True) -> ZenohSettings:
        mtls = self.mutual_tls and certificate
        return ZenohSettings("client", (self.endpoint,), tls_root_ca=str(self.dir / "ca.pem"), user=name,
                             password=password if password is not None else read_password(
                                 str(self.dir / f"{name}.password")),
                             tls_certificate=str(self.dir / f"{name}.pem") if mtls else "",
                             tls_private_key=str(self.dir / f"{name}.key") if mtls else "")

    def session(self, name: str, **kwargs: object) -> zenoh.Session:
        return open_session(self.settings(name, **kwargs))

    def stop(self) -> None:
        p = self.popen
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


@pytest.fixture(scope="module", params=[False, True], ids=["tls+password", "mutual-tls+password"])
def router(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecuredRouter]:
    r = SecuredRouter(tmp_path_factory.mktemp("zenoh-security"), mutual_tls=request.param)
    yield r
    r.stop()


def odometry(k: int) -> ev.Odometry:
    return ev.Odometry(time_usec=10_000 * (k + 1), frame_id=1, child_frame_id=12, position_m=(1.0, 2.0, 3.0),
                       q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.0, 0.0, 0.0), angular_velocity_rad_s=(0.0, 0.0, 0.0))


def armed_core() -> BridgeCore:
    return armed_offboard_core("bluerov2_heavy", odometry(0))     # zenoh setpoints act in OFFBOARD


def wait_until(predicate, timeout: float = 10.0, every: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return bool(predicate())


class SecuredBridge:
    """rov1's bridge as the service wires it: ZenohLink logged in as bridge-rov1, arbiter, core."""

    def __init__(self, router: SecuredRouter) -> None:
        self.core = armed_core()
        self.arbiter = SetpointArbiter(timeout_s=60.0)
        self.lock = threading.Lock()
        self.link = ZenohLink("rov1", settings=router.settings("bridge-rov1"), on_twist=self.on_twist)
        self.link.start(self.core)

    def on_twist(self, twist, source, now):
        with self.lock:
            if not self.arbiter.offer_zenoh(source, 0.0).accepted:
                return "refused"
            self.core.accept_twist(twist, 0.0)
            return None

    def setpoint(self) -> list[float]:
        with self.lock:
            return list(self.core.view().twist_setpoint_B)

    def close(self) -> None:
        self.link.close()


def put_cmd(session: zenoh.Session, vehicle: str, seq: int, source: str = "planner") -> None:
    session.put(zs.bridge_key(vehicle, zs.CMD_VELOCITY_TOPIC), zs.pack_cmd_velocity(seq, 0, source, TWIST))


def test_only_the_named_controller_moves_the_vehicle(router: SecuredRouter) -> None:
    bridge = SecuredBridge(router)
    dashboard, planner, bridge2 = router.session("fleet"), router.session("planner"), router.session("bridge-rov2")
    try:
        seq = 0
        # an authorised put works (retried until the bridge's subscription has reached the router)
        def planner_put() -> bool:
            nonlocal seq
            put_cmd(planner, "rov1", seq)
            seq += 1
            return bridge.link.stats.commands >= 1

        assert wait_until(planner_put), "the named controller's command never arrived"
        np.testing.assert_allclose(bridge.setpoint(), [0.3, 0, 0, 0, 0, 0.1])
        time.sleep(0.3)                                # the planner's puts still in flight land
        with bridge.lock:
            bridge.core.accept_twist((0.0,) * 6, 0.0)  # back to rest, then the others try
        received = bridge.link.stats.commands
        for k in range(20):                            # a dashboard may not put
            put_cmd(dashboard, "rov1", 1000 + k, source="fleet")
        for k in range(20):                            # nor another vehicle's bridge
            put_cmd(bridge2, "rov1", 2000 + k, source="rov2")
        time.sleep(0.5)
        assert bridge.link.stats.commands == received, "an unauthorised put reached the bridge"
        np.testing.assert_allclose(bridge.setpoint(), [0.0] * 6)   # the vehicle does not move
    finally:
        bridge2.close()
        dashboard.close()
        planner.close()
        bridge.close()


def test_a_controller_named_for_one_vehicle_cannot_command_another(router: SecuredRouter) -> None:
    planner, rov2 = router.session("planner"), router.session("bridge-rov2")
    got: list[bytes] = []
    sub = rov2.declare_subscriber(zs.bridge_key("rov2", zs.CMD_VELOCITY_TOPIC),
                                  lambda s: got.append(s.payload.to_bytes()))
    own: list[bytes] = []
    sub_own = rov2.declare_subscriber(zs.bridge_key("rov1", zs.CMD_VELOCITY_TOPIC),   # not rov2's to read
                                      lambda s: own.append(s.payload.to_bytes()))
    try:
        time.sleep(0.5)
        for seq in range(20):
            put_cmd(planner, "rov2", seq)
            put_cmd(planner, "rov1", seq)
        time.sleep(0.5)
        assert got == [] and own == []
    finally:
        sub.undeclare()
        sub_own.undeclare()
        planner.close()
        rov2.close()


def test_a_subscriber_only_client_sees_state_and_config(router: SecuredRouter) -> None:
    bridge = SecuredBridge(router)
    dashboard = router.session("fleet")
    states: list[zs.Payload] = []
    sub = dashboard.declare_subscriber(zs.bridge_key("rov1", "state"),
                                       lambda s: states.append(zs.decode(s.payload.to_bytes())))
    bridge.link.observe_vehicle(odometry(1))
    try:
        assert wait_until(lambda: bridge.link.publish(bridge.core, time.monotonic()) and bool(states))
        assert isinstance(states[-1], zs.State) and states[-1].eta[:3] == (1.0, 2.0, 3.0)
        replies = list(dashboard.get(zs.bridge_key("rov1", zs.CONFIG_TOPIC), timeout=5.0))
        assert replies and replies[0].ok is not None
        assert zs.decode_config(replies[0].ok.payload.to_bytes())["vehicle"] == "rov1"
    finally:
        sub.undeclare()
        dashboard.close()
        bridge.close()


@pytest.mark.parametrize("who", ["wrong password", "unknown user", "no credentials", "plain tcp",
                                 "no client certificate"])
def test_nobody_else_gets_in(router: SecuredRouter, who: str) -> None:
    if who == "no client certificate" and not router.mutual_tls:
        pytest.skip("only mutual TLS asks for a client certificate")
    settings = {
        "wrong password": lambda: router.settings("planner", password="not-the-password"),
        "unknown user": lambda: ZenohSettings("client", (router.endpoint,), tls_root_ca=str(router.dir / "ca.pem"),
                                              user="eve", password="guess"),
        "no credentials": lambda: ZenohSettings("client", (router.endpoint,), tls_root_ca=str(router.dir / "ca.pem")),
        "plain tcp": lambda: ZenohSettings("client", (router.endpoint.replace("tls/", "tcp/"),)),
        "no client certificate": lambda: router.settings("planner", certificate=False),
    }[who]()
    with pytest.raises(ZenohSessionError, match="cannot open a zenoh client session"):
        open_session(settings)


def test_an_independent_client_written_from_the_docs(router: SecuredRouter) -> None:
    """Only zenoh and struct, with the session settings, keys, encoding and layouts docs/zenoh.md gives."""
    bridge = SecuredBridge(router)
    d = router.dir
    tls = {"root_ca_certificate": str(d / "ca.pem")}
    if router.mutual_tls:
        tls |= {"connect_certificate": str(d / "planner.pem"), "connect_private_key": str(d / "planner.key"),
                "enable_mtls": True}
    conf = {"mode": "client", "connect": {"endpoints": [router.endpoint]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": tls},
                          "auth": {"usrpwd": {"user": "planner",
                                              "password": (d / "planner.password").read_text().strip()}}}}
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    statuses: list[bytes] = []
    sub = session.declare_subscriber("gcs_bridge/rov1/status", lambda s: statuses.append(s.payload.to_bytes()))
    encoding = zenoh.Encoding("application/octet-stream;gcs_bridge/3")
    try:
        seq = 0

        def send() -> bool:
            nonlocal seq
            body = struct.pack("<IB3xQ6d16s", seq, 0b100001, 0, 0.3, 0, 0, 0, 0, 0.1, b"doc-client")
            session.put("gcs_bridge/rov1/cmd/velocity", b"GB" + bytes([3, 6]) + struct.pack("<I", len(body)) + body,
                        encoding=encoding)
            seq += 1
            return bridge.link.stats.commands_accepted >= 1

        assert wait_until(send)
        np.testing.assert_allclose(bridge.setpoint(), [0.3, 0, 0, 0, 0, 0.1])
        assert wait_until(lambda: bridge.link.publish(bridge.core, time.monotonic()) and bool(statuses))
        status = statuses[-1]
        assert status[:4] == b"GB\x03\x05" and len(status) == 188
        accepted, _rejected, malformed, _stale = struct.unpack_from("<4I", status, 124)
        assert accepted >= 1 and malformed == 0
    finally:
        sub.undeclare()
        session.close()
        bridge.close()


# ---------------------------------------------------------------------------------------------- no network

def test_the_access_control_denies_by_default_and_names_each_member() -> None:
    acl = access_control(ROLES, mutual_tls=True)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    names = {s["id"]: s for s in acl["subjects"]}
    assert names["user planner"] == {"id": "user planner", "usernames": ["planner"], "cert_common_names": ["planner"]}
    commanded = {p["id"]: p["subjects"] for p in acl["policies"] if p["id"].startswith("commanders")}
    assert commanded == {"commanders of rov1": ["user planner"]}           # nobody may command rov2
    puts = [r for r in acl["rules"] if "put" in r["messages"] and "ingress" in r["flows"]]
    assert all(k.startswith(("gcs_bridge/rov1/", "gcs_bridge/rov2/")) for r in puts for k in r["key_exprs"])


def test_a_controller_for_an_unknown_vehicle_is_refused() -> None:
    with pytest.raises(zs.SchemaError, match="not in the fleet"):
        FleetRoles(vehicles=("rov1",), controllers={"planner": ("rov9",)})


@pytest.mark.parametrize(("endpoint", "kwargs", "words"), [
    ("tls/127.0.0.1:7447", {"tls_root_ca": "/nonexistent/ca.pem"},
     "TLS CA certificate file /nonexistent/ca.pem does not exist"),
    ("tls/127.0.0.1:7447", {}, "a tls/ endpoint needs --zenoh-tls-ca"),
    ("tcp/127.0.0.1:7447", {"user": "planner"}, "needs both --zenoh-user and --zenoh-password-file"),
    ("tcp/127.0.0.1:7447", {"tls_root_ca": __file__}, "no endpoint is tls/HOST:PORT"),
])
def test_bad_security_settings_are_one_sentence(endpoint: str, kwargs: dict[str, str], words: str) -> None:
    with pytest.raises(ZenohSessionError, match=words):
        ZenohSettings("client", (endpoint,), **kwargs)


def test_a_missing_certificate_on_the_command_line_is_exit_2(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "zenoh_cmd.py"), "--vehicle", "rov1", "--twist",
                             "0", "0", "0", "0", "0", "0", "--zenoh-mode", "client", "--zenoh-connect",
                             "tls/127.0.0.1:7447", "--zenoh-tls-ca", str(tmp_path / "missing.pem")],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().endswith(f"the TLS CA certificate file {tmp_path / 'missing.pem'} does not exist")
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_password_file_that_cannot_be_read_is_one_sentence(tmp_path: Path) -> None:
    class Args:
        zenoh_mode, zenoh_connect, zenoh_listen, zenoh_multicast = "client", ["tcp/127.0.0.1:7447"], [], False
        zenoh_user, zenoh_password_file = "planner", str(tmp_path / "nope.password")

    with pytest.raises(ZenohSessionError, match="cannot read the zenoh password file"):
        settings_from_args(Args())
    (tmp_path / "empty.password").write_text("\n")
    Args.zenoh_password_file = str(tmp_path / "empty.password")
    with pytest.raises(ZenohSessionError, match="empty first line"):
        settings_from_args(Args())


# ---------------------------------------------------------------------------------------------- the docs

DOCS = (ROOT / "docs" / "zenoh.md").read_text()


def test_the_documented_router_configuration_is_what_the_tool_generates() -> None:
    from gcs_bridge.transports.zenoh_security import router_security

    block = DOCS.split("The router configuration, to copy", 1)[1].split("```json5\n", 1)[1].split("```", 1)[0]
    roles = FleetRoles(("rov1",), {"planner": ("rov1",)}, ("fleet",))
    expected = {"mode": "router", "listen": {"endpoints": ["tls/127.0.0.1:7447"]},
                "scouting": {"multicast": {"enabled": False}},
                **router_security(roles, root_ca="sec/ca.pem", certificate="sec/router.pem",
                                  private_key="sec/router.key", user_dictionary="sec/users.txt")}
    assert json.loads(block) == expected
    zenoh.Config.from_json5(block)          # and zenoh takes it


def test_the_documented_encoding_and_layout_version_are_the_codes() -> None:
    from gcs_bridge.zenoh_link import PAYLOAD_ENCODING

    assert str(PAYLOAD_ENCODING) == f"application/octet-stream;gcs_bridge/{zs.SCHEMA_VERSION}"
    assert f"`{PAYLOAD_ENCODING}`" in DOCS
    assert "Arming is MAVLink only" in DOCS and "multicast: { enabled: false }" in DOCS


def test_the_documented_client_session_parses_and_has_the_settings_a_client_needs() -> None:
    block = DOCS.split("## Writing a client", 1)[1].split("```json5\n", 1)[1].split("```", 1)[0]
    config = zenoh.Config.from_json5(block)
    assert json.loads(config.get_json("mode")) == "client"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
