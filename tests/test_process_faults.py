"""Process faults: kill -9 of the bridge or of the simulator mid-run, and the restarts."""

from __future__ import annotations

import csv
import signal
import time

import pytest

from protocols.mavlink import events as ev
from tests.sitl import TestGcs, arm, bridge_args, free_udp_port, processes, sim_args

# real processes on loopback: one at a time, so their timing claims do not fight each other for the cores
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("processes")]


def _velocity(gcs: TestGcs) -> None:
    gcs.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=12, type_mask=1479,
                                          velocity_m_s=(0.3, 0.0, 0.1), yaw_rate_rad_s=0.0, target_system=1,
                                          target_component=1))


def _stream(gcs: TestGcs, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        _velocity(gcs)
        gcs.pump(0.05)


def _rows(path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _forces(row: dict[str, str]) -> list[float]:
    return [float(v) for k, v in row.items() if k.startswith("f_")]


def test_kill_9_of_the_bridge_stops_the_thrusters_and_a_restart_needs_an_explicit_arm(tmp_path):
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    with TestGcs(gcs_port) as gcs:
        truth = tmp_path / "truth.csv"
        with processes(("sim", sim_args("bluerov2_heavy", vehicle_port, "--truth-log", str(truth),
                                        "--actuator-timeout", "0.2")), tmp=tmp_path):
            with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port)), tmp=tmp_path) as procs:
                arm(gcs)
                _stream(gcs, 1.0)
                procs[0].stop(signal.SIGKILL)          # no zero command can be sent: the ESC timeout must act
            time.sleep(0.8)
            rows = _rows(truth)
            on = [i for i, r in enumerate(rows) if any(abs(f) > 1e-9 for f in _forces(r))]
            assert on, "thrust was on before the kill"
            last_on = float(rows[on[-1]]["t_s"])
            end_t = float(rows[-1]["t_s"])
            assert end_t - last_on > 0.4                 # thrust stayed off from then on
            # the restarted bridge is disarmed and gives no thrust until it is armed again
            since = time.monotonic()
            with processes(("bridge2", bridge_args("bluerov2_heavy", gcs_port, vehicle_port)), tmp=tmp_path):
                gcs.wait_for(lambda e: isinstance(e, ev.Heartbeat) and gcs.events[-1][0] > since)
                _stream(gcs, 0.6)
                beats = [e for t, e in gcs.events if isinstance(e, ev.Heartbeat) and t > since]
                assert beats and not any(b.base_mode & 128 for b in beats)
                outputs = [e for t, e in gcs.events if isinstance(e, ev.ActuatorOutputStatus) and t > since]
                assert outputs and not any(any(e.actuator[:8]) for e in outputs)     # no thrust before arming
                armed_at = time.monotonic()
                arm(gcs)
                _stream(gcs, 0.6)
                outputs = [e for t, e in gcs.events if isinstance(e, ev.ActuatorOutputStatus) and t > armed_at]
                assert any(any(e.actuator[:8]) for e in outputs)                      # thrust after arming


def test_kill_9_of_the_simulator_zeroes_outputs_and_the_bridge_resumes_after_re_arm(tmp_path):
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    with TestGcs(gcs_port) as gcs:
        log = tmp_path / "bridge.csv"
        with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--log", str(log))),
                       tmp=tmp_path):
            with processes(("sim", sim_args("bluerov2_heavy", vehicle_port)), tmp=tmp_path) as sims:
                arm(gcs)
                _stream(gcs, 0.8)
                sims[0].stop(signal.SIGKILL)
            killed = time.monotonic()
            lost = gcs.wait_for(lambda e: isinstance(e, ev.StatusText) and "telemetry lost" in e.text, 2.0)
            assert "disarmed" in lost.text
            t_lost = next(t for t, e in gcs.events if e is lost)
            assert t_lost - killed < 0.3 + 0.02 + 0.15
            rows = _rows(log)
            assert all(float(rows[-1][f"cmd_{i}"]) == 0.0 for i in range(8))
            with processes(("sim2", sim_args("bluerov2_heavy", vehicle_port)), tmp=tmp_path):
                gcs.wait_for(lambda e: isinstance(e, ev.StatusText) and "telemetry back" in e.text, 5.0)
                _stream(gcs, 0.5)
                rows = _rows(log)
                assert rows[-1]["armed"] == "0"          # no thrust on its own after the vehicle came back
                arm(gcs)
                _stream(gcs, 0.6)
                rows = _rows(log)
                assert rows[-1]["armed"] == "1" and any(float(rows[-1][f"cmd_{i}"]) != 0.0 for i in range(8))
