"""The DroneCAN chain at the protocol level: `sim-vehicle --can socketcand:…` hosts the CAN bus of its
emulated ESCs on 127.0.0.1 (free port), `gcs-bridge run --output dronecan` connects to it with python-can's
socketcand client, a test GCS drives the bridge over MAVLink/UDP. Real processes, real time."""

from __future__ import annotations

import csv
import signal
import socket
import time

import numpy as np
import pytest

from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame
from tests.sitl import TestGcs, arm, bridge_args, free_udp_port, processes, sim_args

# real processes on loopback: one at a time, so their timing claims do not fight each other for the cores
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("processes")]

SETPOINT = (0.3, -0.15, 0.1, 0.2)          # u, v, w, r
TARGET = np.array([0.3, -0.15, 0.1, 0.0, 0.0, 0.2])


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def can_bridge_args(gcs_port: int, vehicle_port: int, can_port: int) -> list[str]:
    return bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--output", "dronecan", "--can-interface",
                       "socketcand", "--can-channel", f"127.0.0.1:{can_port}")


def velocity(gcs: TestGcs) -> None:
    u, v, w, r = SETPOINT
    gcs.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.BODY_FRD, type_mask=1479,
                                          velocity_m_s=(u, v, w), yaw_rate_rad_s=r, target_system=1,
                                          target_component=1))


def drive_until(gcs: TestGcs, sim_time_s: float, wall_limit_s: float = 40.0) -> None:
    """Stream the setpoint until the forwarded ODOMETRY reaches ``sim_time_s``."""
    end = time.monotonic() + wall_limit_s
    while time.monotonic() < end:
        velocity(gcs)
        gcs.pump(0.05)
        odo = gcs.of_type(ev.Odometry)
        if odo and odo[-1].time_usec >= sim_time_s * 1e6:
            return
    raise AssertionError(f"sim time {sim_time_s} s not reached")


def tracking_error(gcs: TestGcs, t0_s: float, t1_s: float) -> np.ndarray:
    twists = [np.array([*o.velocity_m_s, *o.angular_velocity_rad_s]) for o in gcs.of_type(ev.Odometry)
              if t0_s * 1e6 <= o.time_usec < t1_s * 1e6]
    assert len(twists) > 50
    return np.abs(np.mean(twists, axis=0) - TARGET)


def received_at_sim_time(gcs: TestGcs, predicate) -> float:  # type: ignore[no-untyped-def]
    """Sim time (from the last ODOMETRY before it) at which the first event matching ``predicate`` came."""
    t_usec = 0
    for _, e in gcs.events:
        if isinstance(e, ev.Odometry):
            t_usec = e.time_usec
        elif predicate(e):
            return t_usec * 1e-6
    raise AssertionError("no such event")


def truth(path) -> list[dict[str, float]]:  # type: ignore[no-untyped-def]
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_dronecan_chain_tracks_detects_a_failed_esc_reallocates_and_stops_on_sigterm(tmp_path):
    """ESC 0 goes silent; a second later another node (70) sends Status for slot 0: ignored, reported, and
    the slot stays failed (before the node binding it came back 0.52 s later)."""
    gcs_port, vehicle_port, can_port = free_udp_port(), free_udp_port(), free_tcp_port()
    gcs = TestGcs(gcs_port)
    log = tmp_path / "truth.csv"
    fail_at = 6.0
    # --actuator-timeout (each ESC's command timeout) is long here: only the bridge's zero can stop them fast
    sim = sim_args("bluerov2_heavy", vehicle_port, "--can", f"socketcand:127.0.0.1:{can_port}",
                   "--fail-esc", f"0@{fail_at}-{fail_at + 1}:silent", "--fail-esc", f"0@{fail_at + 1}:impostor",
                   "--truth-log", str(log), "--actuator-timeout", "5")
    with processes(("sim", sim), ("bridge", can_bridge_args(gcs_port, vehicle_port, can_port)),
                   tmp=tmp_path) as procs:
        arm(gcs)
        drive_until(gcs, fail_at)
        before = tracking_error(gcs, fail_at - 3.0, fail_at)
        drive_until(gcs, fail_at + 8.0)
        after = tracking_error(gcs, fail_at + 5.0, fail_at + 8.0)
        t_detect = received_at_sim_time(gcs, lambda e: isinstance(e, ev.StatusText)
                                        and e.text.startswith("ESC 0 failed"))
        t_out = received_at_sim_time(gcs, lambda e: isinstance(e, ev.StatusText) and "thrusters out: M1" in e.text)
        velocity(gcs)
        procs[1].stop(signal.SIGTERM)
        t_stop = gcs.of_type(ev.Odometry)[-1].time_usec * 1e-6
        time.sleep(0.6)
        stderr = procs[1].stderr
    assert procs[1].popen.returncode == 0, stderr
    scale = np.maximum(np.abs(TARGET), 0.05)
    assert np.all(before < 0.05 * scale + 0.01), f"before the failure: error {before}"
    # the silent ESC is noticed after 3 of its 0.1 s Status periods (it last spoke up to 0.1 s before failing;
    # + the 20 ms health check, + loop slack); the old fixed 1.2 s timeout fails this
    assert fail_at + 0.15 < t_detect < fail_at + 0.3 + 0.3, t_detect
    assert t_out == pytest.approx(t_detect, abs=0.05)
    texts = [e.text for e in gcs.of_type(ev.StatusText)]
    assert "ESC 0: node 70 Status ignored (ESC is 20)" in texts, texts
    assert not any(t.startswith("ESC 0 back") for t in texts), texts
    assert np.all(after < 0.1 * scale + 0.01), f"after re-allocation: error {after}"
    assert "CAN: " in stderr and " 0 failed sends" in stderr
    rows = truth(log)
    # the motor is off from the failure on (its force decays with the thruster's 50 ms lag)
    m1 = [r for r in rows if fail_at + 0.5 < r["t_s"] < fail_at + 8.0]
    assert m1 and all(abs(r["f_M1_front_right_h_N"]) < 0.01 for r in m1)
    others = [k for k in rows[0] if k.startswith("f_M") and not k.startswith("f_M1_")]
    assert max(abs(r[k]) for r in m1 for k in others) > 1.0                   # the other seven carry on
    # SIGTERM: the bridge's last RawCommand is all zeros, so the ESCs stop at once, not after 5 s
    late = [r for r in rows if r["t_s"] > t_stop + 0.25]
    assert late and all(r["armed"] == 0.0 for r in late)


def test_the_escs_stop_within_their_timeout_when_the_bridge_is_killed(tmp_path):
    gcs_port, vehicle_port, can_port = free_udp_port(), free_udp_port(), free_tcp_port()
    gcs = TestGcs(gcs_port)
    log = tmp_path / "truth.csv"
    sim = sim_args("bluerov2_heavy", vehicle_port, "--can", f"socketcand:127.0.0.1:{can_port}",
                   "--truth-log", str(log))
    with processes(("sim", sim), ("bridge", can_bridge_args(gcs_port, vehicle_port, can_port)),
                   tmp=tmp_path) as procs:
        arm(gcs)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            velocity(gcs)
            gcs.pump(0.05)
        procs[1].stop(signal.SIGKILL)                 # no shutdown: the commands just stop
        t_kill = gcs.of_type(ev.Odometry)[-1].time_usec * 1e-6    # the bridge was alive then
        time.sleep(0.8)
    rows = truth(log)
    forces = [k for k in rows[0] if k.startswith("f_")]
    assert any(r["armed"] == 1.0 for r in rows if t_kill - 0.5 < r["t_s"] < t_kill)
    # the ESCs keep their last command for their 200 ms timeout, then stop
    assert all(r["armed"] == 1.0 for r in rows if t_kill - 0.5 < r["t_s"] < t_kill + 0.1)
    late = [r for r in rows if r["t_s"] > t_kill + 0.2 + 0.15]
    assert late and all(r["armed"] == 0.0 and all(r[k] == 0.0 for k in forces) for r in late)
