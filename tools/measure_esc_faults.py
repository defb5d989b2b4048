"""ESC fault detection on the real DroneCAN chain (sim-vehicle's emulated ESCs on socketcand, gcs-bridge
--output dronecan, a scripted GCS streaming a velocity setpoint): for each fault kind, the time from the
fault to the bridge's "ESC 0 failed" STATUSTEXT (sim time), the reason it names, and the peak yaw-rate and
velocity error after the fault; and false alarms in a long fault-free run, optionally with CPU burners.

    python tools/measure_esc_faults.py faults [--repeats 3] [--periods 3]
    python tools/measure_esc_faults.py clean --seconds 300 [--burners 2] [--periods 3]

Only processes this script starts are stopped (by their own handles). Loopback only.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.enums import MavFrame  # noqa: E402
from tests.sitl import TestGcs, arm, bridge_args, free_udp_port, processes, sim_args  # noqa: E402

SETPOINT = (0.3, -0.15, 0.1, 0.2)          # u, v, w, r
TARGET = np.array([0.3, -0.15, 0.1, 0.0, 0.0, 0.2])
FAIL_AT = 6.0
# the fault on ESC 0 for each kind; "foreign" is the case: silent, then another node speaks for it
FAULTS = {"silent": ["0@6:silent"], "freeze": ["0@6:freeze"], "errors": ["0@6:errors"], "stuck": ["0@6:stuck"],
          "foreign": ["0@6-7:silent", "0@7:impostor"], "duplicate": ["0@6:duplicate"], "step only": []}
# a stuck ESC holding a steady command does no harm and cannot be told from a healthy one: the yaw-rate
# setpoint reverses STEP_S after the fault, and its detection time and errors count from the step
# ("step only": the same step without a fault, the baseline for its errors)
STEP_S = 1.0
STEPPED = {"stuck", "step only"}


def free_tcp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def velocity(gcs: TestGcs, reversed_yaw: bool = False) -> None:
    u, v, w, r = SETPOINT
    r = -r if reversed_yaw else r
    gcs.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.BODY_FRD, type_mask=1479,
                                          velocity_m_s=(u, v, w), yaw_rate_rad_s=r, target_system=1,
                                          target_component=1))


def drive_until(gcs: TestGcs, sim_time_s: float, wall_limit_s: float, step_at_s: float | None = None) -> None:
    end = time.monotonic() + wall_limit_s
    while time.monotonic() < end:
        odo = gcs.of_type(ev.Odometry)
        velocity(gcs, step_at_s is not None and bool(odo) and odo[-1].time_usec >= step_at_s * 1e6)
        gcs.pump(0.05)
        odo = gcs.of_type(ev.Odometry)
        if odo and odo[-1].time_usec >= sim_time_s * 1e6:
            return
    raise SystemExit(f"sim time {sim_time_s} s not reached in {wall_limit_s} s")


def run_chain(fail: list[str], until_s: float, periods: float, step_at_s: float | None = None) -> TestGcs:
    gcs_port, vehicle_port, can_port = free_udp_port(), free_udp_port(), free_tcp_port()
    gcs = TestGcs(gcs_port)
    fail_args = [a for f in fail for a in ("--fail-esc", f)]
    sim = sim_args("bluerov2_heavy", vehicle_port, "--can", f"socketcand:127.0.0.1:{can_port}", *fail_args,
                   "--actuator-timeout", "5")
    bridge = bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--output", "dronecan", "--can-interface",
                         "socketcand", "--can-channel", f"127.0.0.1:{can_port}", "--can-esc-periods", f"{periods:g}")
    with tempfile.TemporaryDirectory() as tmp, processes(("sim", sim), ("bridge", bridge), tmp=Path(tmp)):
        arm(gcs)
        drive_until(gcs, until_s, wall_limit_s=until_s * 3 + 30, step_at_s=step_at_s)
    gcs.close()
    return gcs


def texts_at_sim_time(gcs: TestGcs) -> list[tuple[float, str]]:
    t_usec, out = 0, []
    for _, e in gcs.events:
        if isinstance(e, ev.Odometry):
            t_usec = e.time_usec
        elif isinstance(e, ev.StatusText):
            out.append((t_usec * 1e-6, e.text))
    return out


def errors_after(gcs: TestGcs, t0_s: float, t1_s: float, target: np.ndarray) -> tuple[float, float]:
    twists = np.array([[*o.velocity_m_s, *o.angular_velocity_rad_s] for o in gcs.of_type(ev.Odometry)
                       if t0_s * 1e6 <= o.time_usec < t1_s * 1e6])
    err = twists - target
    return float(np.max(np.abs(err[:, 5]))), float(np.max(np.linalg.norm(err[:, :3], axis=1)))


def faults(repeats: int, periods: float, kinds: list[str]) -> None:
    print(f"| fault | detected as | time to detect, s (median of {repeats}) | peak yaw-rate error, rad/s | "
          "peak velocity error, m/s | back? |")
    print("|---|---|---|---|---|---|")
    for kind in kinds:
        detect, yaw, vel, reasons, back = [], [], [], set(), 0
        t0 = FAIL_AT + STEP_S if kind in STEPPED else FAIL_AT
        target = TARGET * np.array([1, 1, 1, 1, 1, -1]) if kind in STEPPED else TARGET
        for _ in range(repeats):
            gcs = run_chain(FAULTS[kind], t0 + 4.0, periods, t0 if kind in STEPPED else None)
            texts = texts_at_sim_time(gcs)
            failed = [(t, x) for t, x in texts if x.startswith("ESC 0 failed") and t >= FAIL_AT - 0.5]
            back += any(x.startswith("ESC 0 back") for t, x in texts if t >= FAIL_AT)
            if failed:
                detect.append(failed[0][0] - t0)
                reasons.add(failed[0][1].removeprefix("ESC 0 failed: "))
            y, v = errors_after(gcs, t0, t0 + 4.0, target)
            yaw.append(y)
            vel.append(v)
        shown = f"{statistics.median(detect):.2f} ({min(detect):.2f}–{max(detect):.2f})" if detect else "never"
        print(f"| {kind} | {'; '.join(sorted(reasons)) or '—'} | {shown} | {statistics.median(yaw):.3f} | "
              f"{statistics.median(vel):.3f} | {back} of {repeats} |", flush=True)


def clean(seconds: float, burners: int, periods: float) -> None:
    burn = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(burners)]
    try:
        gcs = run_chain([], seconds, periods)
    finally:
        for p in burn:              # only the burners started above, by their own handles
            p.kill()
            p.wait()
    texts = texts_at_sim_time(gcs)
    alarms = [x for _, x in texts if " failed: " in x and x.startswith("ESC ")]
    can = [x for _, x in texts if x.startswith("CAN")]
    print(f"clean run {seconds:g} s sim, {burners} CPU burners, --can-esc-periods {periods:g}: "
          f"{len(alarms)} ESC false alarms {alarms[:5]}; CAN summaries {can[:5]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    f = sub.add_parser("faults")
    f.add_argument("--repeats", type=int, default=3)
    f.add_argument("--periods", type=float, default=3.0)
    f.add_argument("--kinds", default=",".join(FAULTS))
    c = sub.add_parser("clean")
    c.add_argument("--seconds", type=float, default=300.0)
    c.add_argument("--burners", type=int, default=2)
    c.add_argument("--periods", type=float, default=3.0)
    args = parser.parse_args()
    if args.what == "faults":
        faults(args.repeats, args.periods, args.kinds.split(","))
    else:
        clean(args.seconds, args.burners, args.periods)


if __name__ == "__main__":
    main()
