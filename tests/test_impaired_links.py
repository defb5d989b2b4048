"""Velocity tracking over impaired links (tools/udp_impair.py on both links, real processes): with 30 %
loss plus duplication, reordering and 50 ms jitter, the RMS tracking error stays within 2x the clean
run's. The clean run is the in-memory pair's (tests/test_impaired_links_in_memory.py, same vehicle and
profile: on the simulator's clock, so it is the best the chain can do); the in-memory file also makes the
clean-vs-impaired comparison exactly, with the same impairments."""

from __future__ import annotations

import bisect
import csv
import time

import numpy as np
import pytest

from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame
from tests.sitl import ROOT, TestGcs, arm, free_udp_port, processes, sim_args
from tests.test_impaired_links_in_memory import DURATION_S, PROFILE
from tests.test_impaired_links_in_memory import _run as run_in_memory

# real processes on loopback: one at a time, so their timing claims do not fight each other for the cores
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("processes")]

IMPAIRED = ["--loss", "0.3", "--duplicate", "0.05", "--reorder", "0.05", "--jitter", "0.05", "--seed", "3"]


def _run(tmp_path, name: str, impair: list[str]) -> tuple[float, str]:
    vehicle_bridge, vehicle_proxy = free_udp_port(), free_udp_port()
    gcs_proxy, gcs_port = free_udp_port(), free_udp_port()
    log, truth = tmp_path / f"{name}-bridge.csv", tmp_path / f"{name}-truth.csv"
    gcs = TestGcs(gcs_port)
    proxy = [str(ROOT / "tools" / "udp_impair.py")]
    with processes(
        (f"{name}-proxy-vehicle", [*proxy, "--listen", f"127.0.0.1:{vehicle_proxy}", "--target",
                                    f"127.0.0.1:{vehicle_bridge}", *impair]),
        (f"{name}-proxy-gcs", [*proxy, "--listen", f"127.0.0.1:{gcs_proxy}", "--target", f"127.0.0.1:{gcs_port}",
                                *impair]),
        (f"{name}-bridge", ["-m", "gcs_bridge.cli", "run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml",
                             "--gcs", f"udpout:127.0.0.1:{gcs_proxy}", "--vehicle-link",
                             f"udpin:127.0.0.1:{vehicle_bridge}", "--log", str(log)]),
        (f"{name}-sim", sim_args("bluerov2_heavy", vehicle_proxy, "--truth-log", str(truth))),
        tmp=tmp_path,
    ) as procs:
        arm(gcs, timeout=20)
        start = time.monotonic()
        while (t := time.monotonic() - start) < DURATION_S:
            u, v, w, r = next(sp for t0, sp in reversed(PROFILE) if t >= t0)
            gcs.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.BODY_FRD, type_mask=1479,
                                                  velocity_m_s=(u, v, w), yaw_rate_rad_s=r, target_system=1,
                                                  target_component=1))
            gcs.pump(0.05)
    gcs.close()
    proxy_report = procs[0].stderr
    # ν_d as the bridge held it, by simulation time, against the true velocity
    with open(log, newline="") as f:
        bridge_rows = [r for r in csv.DictReader(f) if r["armed"] == "1"]
    times = [int(r["time_usec"]) / 1e6 for r in bridge_rows]
    with open(truth, newline="") as f:
        truth_rows = list(csv.DictReader(f))
    errors = []
    for row in truth_rows:
        t = float(row["t_s"])
        i = bisect.bisect_right(times, t) - 1
        if i < 0 or t > times[-1]:
            continue
        nu_d = [float(bridge_rows[i][f"nu_d_{d}"]) for d in ("u", "v", "w", "r")]
        nu = [float(row[k]) for k in ("u_m_s", "v_m_s", "w_m_s", "r_rad_s")]
        errors.append(np.subtract(nu_d, nu))
    assert len(errors) > 500, f"{name}: only {len(errors)} aligned samples"
    return float(np.sqrt(np.mean(np.square(errors)))), proxy_report


def test_tracking_over_lossy_jittery_links_stays_within_twice_the_clean_error(tmp_path):
    clean, _ = run_in_memory(None)
    impaired, report = _run(tmp_path, "impaired", IMPAIRED)
    dropped = int(report.split("dropped=")[1].split(",")[0])
    received = int(report.split("received=")[1].split(",")[0])
    assert 0.2 < dropped / received < 0.4, report        # the vehicle link really lost ~30 %
    assert clean > 0.0
    print(f"RMS tracking error: clean {clean:.4f}, impaired {impaired:.4f} ({impaired / clean:.2f}x)")
    assert impaired <= 2.0 * clean, f"RMS error clean {clean:.4f}, impaired {impaired:.4f}"
