"""The chain as processes: real `sim-vehicle` and `gcs-bridge run`, real UDP on 127.0.0.1 (free ports),
driven by a test GCS. Only what needs a process is here — the command line, UDP and lockstep over it,
signals, MAVSDK (which speaks UDP only). The protocol and behaviour tests run in memory on
`gcs_bridge.testing.SystemPair` (tests/test_chain_in_memory.py). Each test starts and stops its own processes."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import time

import numpy as np
import pytest

from protocols.mavlink import events as ev
from tests.sitl import PY, ROOT, TestGcs, arm, bridge_args, free_udp_port, processes, sim_args

pytestmark = [pytest.mark.slow]
# real-time processes on loopback with timing claims run one at a time (one xdist group), so they do not
# fight each other for the cores; lockstep and the command line make no timing claim and run anywhere
REAL_TIME = pytest.mark.xdist_group("processes")

BODY_FRD = 12


def velocity(gcs: TestGcs, u: float, v: float, w: float, r: float = 0.0) -> None:
    gcs.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=BODY_FRD, type_mask=1479,
                                          velocity_m_s=(u, v, w), yaw_rate_rad_s=r, target_system=1,
                                          target_component=1))


def stream(gcs: TestGcs, seconds: float, send) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        send()
        gcs.pump(0.05)


def body_twist(o: ev.Odometry) -> np.ndarray:
    return np.array([*o.velocity_m_s, *o.angular_velocity_rad_s])


def texts(gcs: TestGcs) -> list[tuple[float, str]]:
    return [(t, e.text) for t, e in gcs.events if isinstance(e, ev.StatusText)]


@pytest.fixture
def ports():
    return free_udp_port(), free_udp_port()


CONVERGENCE = [
    # vehicle, sim flags, setpoint (u, v, w, yaw rate); every vehicle converges in memory
    # (test_chain_in_memory.py), this one checks the processes in lockstep over UDP
    ("bluerov2_heavy", ["--lockstep", "--rate", "100"], (0.3, -0.15, 0.1, 0.2)),
]


@pytest.mark.parametrize("vehicle,sim_flags,setpoint", CONVERGENCE, ids=[c[0] for c in CONVERGENCE])
def test_velocity_tracking_converges_over_mavlink(vehicle, sim_flags, setpoint, ports, tmp_path):
    gcs_port, vehicle_port = ports
    with TestGcs(gcs_port) as gcs, processes(("bridge", bridge_args(vehicle, gcs_port, vehicle_port)),
                   ("sim", sim_args(vehicle, vehicle_port, *sim_flags)), tmp=tmp_path) as procs:
        arm(gcs)
        start = time.monotonic()
        target = np.zeros(6)
        target[[0, 1, 2, 5]] = setpoint
        last: ev.Odometry | None = None
        t0_usec = None
        while time.monotonic() - start < 60:
            velocity(gcs, *setpoint)
            gcs.pump(0.05)
            odo = gcs.of_type(ev.Odometry)
            if odo:
                last = odo[-1]
                t0_usec = t0_usec if t0_usec is not None else last.time_usec
                if last.time_usec - t0_usec > 15e6:       # 15 s of simulated time
                    break
        assert last is not None, procs[0].stderr + procs[1].stderr
        late = [body_twist(o) for o in gcs.of_type(ev.Odometry) if o.time_usec > last.time_usec - 3e6]
        err = np.abs(np.mean(late, axis=0) - target)
        scale = np.maximum(np.abs(target), 0.05)
        assert np.all(err < 0.05 * scale + 0.005), f"{vehicle}: mean error {err} for target {target}"


@REAL_TIME
def test_sigterm_sends_zero_thrust_before_exit(ports, tmp_path):
    gcs_port, vehicle_port = ports
    with TestGcs(gcs_port) as gcs:
        truth = tmp_path / "truth.csv"
        # the simulator's own command timeout is long here, so only the bridge's zero command can stop it
        with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port)),
                       ("sim", sim_args("bluerov2_heavy", vehicle_port, "--actuator-timeout", "5",
                                        "--truth-log", str(truth))), tmp=tmp_path) as procs:
            arm(gcs)
            stream(gcs, 1.0, lambda: velocity(gcs, 0.3, 0.0, 0.0))
            procs[0].stop(signal.SIGTERM)
            stopped = time.monotonic()
            gcs.pump(0.5)
            assert procs[0].popen.returncode == 0
            assert "bridge stopping" in " ".join(t for _, t in texts(gcs))
        with open(truth) as f:
            rows = list(csv.DictReader(f))
        force_cols = [k for k in rows[0] if k.startswith("f_")] or [k for k in rows[0] if k.startswith("tau_")]
        assert any(any(float(r[c]) != 0 for c in force_cols) for r in rows), "thrust was on"
        assert all(float(rows[-1][c]) == pytest.approx(0.0, abs=1e-6) for c in force_cols)
        del stopped


def test_bad_command_lines_exit_2_with_one_sentence(tmp_path):
    profile = tmp_path / "fast.toml"
    profile.write_text('[bridge]\nvehicle = "configs/vehicles/bluerov2_heavy.toml"\nfloor_rate = "fast"\n')
    cases = [
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--origin", "95,8,400"], "latitude"),
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--origin", "47.4"], "LAT,LON,ALT"),
        (["run", "--profile", str(profile)], "floor_rate must be a number"),
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--gcs", "tcp:1.2.3.4:5"], "udpin:HOST:PORT"),
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--vehicle-link", "udpin:localhost:99"],
         "not an IP address"),
        (["run", "--vehicle", "configs/vehicles/nope.toml"], "no such vehicle file"),
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--floor-rate", "0"], "--floor-rate"),
        (["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--profile", "nope.toml"], "no such profile"),
        (["run"], "--vehicle is required"),
    ]
    for argv, words in cases:
        proc = subprocess.run([PY, "-m", "gcs_bridge.cli", *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 2, (argv, proc.stderr)
        assert words in proc.stderr and "Traceback" not in proc.stderr, (argv, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1


@REAL_TIME
def test_mavsdk_drives_the_vehicle_in_offboard(ports, tmp_path):
    pytest.importorskip("mavsdk")
    gcs_port, vehicle_port = ports
    with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port)),
                   ("sim", sim_args("bluerov2_heavy", vehicle_port)), tmp=tmp_path) as procs:
        client = subprocess.run([PY, str(ROOT / "tests" / "mavsdk_client.py"), str(gcs_port), "4.5"], cwd=ROOT,
                                capture_output=True, text=True, timeout=90)
        lines = [line for line in client.stdout.splitlines() if line.startswith("{")]
        assert lines, client.stdout + client.stderr + procs[0].stderr
        report = json.loads(lines[-1])
    print(f"MAVSDK report: {report}")
    assert report.get("armed") is True, report
    assert report["offboard_start"] == "ok" and report["offboard_stop"] == "ok", report
    assert report["TR_KD_U"] > 0 and report["MAX_U_after_set"] == pytest.approx(0.9)
    assert report["forward_m_s_last_2s"] == pytest.approx(0.4, abs=0.04), report
    assert not math.isnan(report["forward_m_s_last_2s"])
    assert report["is_armable_before_arm"] is True, report          # SYS_STATUS PREARM_CHECK health
    assert report["set_rate_odometry"] == "ok", report
    assert report["odometry_hz_after_set_rate"] == pytest.approx(5.0, rel=0.1), report
    armed = report["while_armed"]                     # GLOBAL_POSITION_INT, EXTENDED_SYS_STATE decoded by MAVSDK
    lat, lon, alt = armed["position"]                 # about the default origin, PX4 SITL's
    assert lat == pytest.approx(47.397742, abs=1e-3) and lon == pytest.approx(8.545594, abs=1e-3), armed
    assert alt == pytest.approx(488.0, abs=1.0), armed
    assert armed["velocity_ned"][0] == pytest.approx(0.4, abs=0.1), armed    # heading north at the start
    assert 0.0 <= armed["heading_deg"] < 360.0 and armed["in_air"] is True, armed
    assert armed["landed_state"] == "2", armed        # MAVSDK's LandedState.IN_AIR: under way while armed


def mavproxy_session(recipe: list[str], bridge_extra: tuple[str, ...], gcs_port: int, vehicle_port: int,
                     tmp_path) -> tuple[str, list[dict[str, str]]]:
    """MAVProxy 1.8.75, unchanged and headless, typed at line by line (1 s apart) against a real bridge and
    simulator (BlueROV2 Heavy); returns what MAVProxy printed and the bridge's armed log rows."""
    import os
    import shutil
    import sys

    pytest.importorskip("MAVProxy")
    mavproxy = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable))
    if mavproxy is None:
        pytest.skip("mavproxy.py is not installed next to this Python")
    log = tmp_path / "bridge.csv"
    with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--log", str(log),
                                          *bridge_extra)),
                   ("sim", sim_args("bluerov2_heavy", vehicle_port)), tmp=tmp_path) as procs, \
            open(tmp_path / "mavproxy.out", "wb") as out:
        proc = subprocess.Popen([mavproxy, f"--master=udpin:127.0.0.1:{gcs_port}", "--no-state"], cwd=tmp_path,
                                stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})    # its output read while it runs
        assert proc.stdin is not None
        try:
            deadline = time.monotonic() + 30.0               # MAVProxy finds the vehicle and its parameters
            while "Received" not in (tmp_path / "mavproxy.out").read_text(errors="replace") and \
                    time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.2)
            for line in recipe:
                proc.stdin.write((line + "\n").encode())
                proc.stdin.flush()
                time.sleep(1.0)
            time.sleep(5.0)                                  # streaming the velocity
        finally:
            proc.stdin.close()                               # MAVProxy ends at the end of its input
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        said = (tmp_path / "mavproxy.out").read_text(errors="replace")
        procs[0].stop()
    with open(log, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["armed"] == "1"]
    return said, rows


def settled_surge(rows: list[dict[str, str]], commanded: float) -> float:
    late = [r for r in rows if float(r["nu_d_u"]) > commanded - 0.01][-100:]
    assert len(late) == 100, f"{len(rows)} armed rows"
    return float(np.mean([float(r["nu_u"]) for r in late]))


@REAL_TIME
def test_the_readme_mavproxy_recipe_flies_the_vehicle(ports, tmp_path):
    """The README's PX4 recipe: a setpoint stream, OFFBOARD, arm, then 0.3 m/s forward — the bridge
    accepts each step and the vehicle reaches the velocity."""
    recipe = ["repeat add 0.2 velocity 0 0 0", "long DO_SET_MODE 1 6 0", "arm throttle", "repeat remove 0",
              "repeat add 0.2 velocity 0.3 0 0"]
    said, rows = mavproxy_session(recipe, (), *ports, tmp_path)
    assert "DO_SET_MODE: ACCEPTED" in said and "COMPONENT_ARM_DISARM: ACCEPTED" in said, said[-800:]
    assert settled_surge(rows, 0.3) == pytest.approx(0.3, abs=0.02)


@REAL_TIME
def test_mavproxy_flies_the_ardusub_personality_with_its_own_commands(ports, tmp_path):
    """--personality ardusub: MAVProxy's own `mode GUIDED` (its ArduSub mode table), `param set`, `arm
    throttle` and `velocity`, unchanged. MAX_U set to 0.25 caps the 0.3 m/s asked, so the vehicle settling
    at 0.25 m/s shows the parameter took effect."""
    recipe = ["mode GUIDED", "param set MAX_U 0.25", "arm throttle", "repeat add 0.2 velocity 0.3 0 0"]
    said, rows = mavproxy_session(recipe, ("--personality", "ardusub"), *ports, tmp_path)
    assert "DO_SET_MODE: ACCEPTED" in said and "COMPONENT_ARM_DISARM: ACCEPTED" in said, said[-800:]
    assert "GUIDED>" in said, said[-800:]                 # MAVProxy's prompt names the mode it decoded
    assert settled_surge(rows, 0.25) == pytest.approx(0.25, abs=0.02)


@REAL_TIME
@pytest.mark.parametrize("personality,mode", [("px4", "OFFBOARD"), ("ardusub", "GUIDED")])
def test_the_pymavlink_recipe_flies_either_personality(ports, tmp_path, personality, mode):
    """tools/pymavlink_recipe.py, as docs/sitl.md gives it: pymavlink's own set_mode by name, arm, a body
    velocity stream — under both personalities."""
    gcs_port, vehicle_port = ports
    with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--personality", personality)),
                   ("sim", sim_args("bluerov2_heavy", vehicle_port)), tmp=tmp_path) as procs:
        client = subprocess.run([PY, str(ROOT / "tools" / "pymavlink_recipe.py"), "--link",
                                 f"udpin:127.0.0.1:{gcs_port}", "--surge", "0.3", "--seconds", "7"], cwd=ROOT,
                                capture_output=True, text=True, timeout=60)
        lines = [line for line in client.stdout.splitlines() if line.startswith("{")]
        assert lines, client.stdout + client.stderr + procs[0].stderr
        report = json.loads(lines[-1])
    print(f"pymavlink report: {report}")
    assert report["mode_at_connect"] == ("POSCTL" if personality == "px4" else "MANUAL"), report
    assert report["mode_after_switch"] == mode and report["armed"] is True, report
    assert report["acks"] == {"176": 0, "400": 0}, report            # DO_SET_MODE, ARM_DISARM (both): ACCEPTED
    assert report["forward_m_s_last_2s"] == pytest.approx(0.3, abs=0.04), report
