"""`make demo`: the whole chain on loopback — `sim-vehicle` (AS500 airship) + `gcs-bridge run` + the
scripted GCS streaming the paper's profile (27) — then a plot of ν_d vs ν, τ and the actuator commands.

    python tools/demo.py [--duration 60] [--out out/demo] [--vehicle as500]

The AS500 runs with T_max,z raised from the printed 27 to 60 N·m on both sides: with 27 N·m profile (27)
cannot be tracked in yaw by any controller (docs/paper-reproduction.md). Every process started here is
stopped here, by its PID, also on Ctrl-C.

The summary line quantifies the actuator commands' smoothness from the bridge's log: total variation
per second (mean over the channels in use and the worst channel, full scales per second) and the 99th
percentile of the sample-to-sample step, against the stated bound (gcs_bridge/tuning/chatter.py), and the
rate at which the bridge actually sent commands. The AS500 flies the vehicle file's gains (from
`gcs-bridge tune`, docs/tuning.md).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from plot_log import plot_bridge_log  # noqa: E402
from process_group import free_port, stop_all  # noqa: E402

from gcs_bridge.tuning.chatter import DEMO_CHATTER_BOUND_PER_S, step_band, total_variation_per_s  # noqa: E402

PY = sys.executable
YAW_FEASIBLE = "wrench_box.max_abs=[107.0, 13.0, 40.0, 27.0, 267.0, 60.0]"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--out", default="out/demo")
    parser.add_argument("--vehicle", default="as500")
    parser.add_argument("--rate", type=float, default=500.0, help="simulation and control rate, Hz")
    args = parser.parse_args()
    out = (ROOT / args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    vehicle = f"configs/vehicles/{args.vehicle}.toml"
    extra = ["--set", YAW_FEASIBLE] if args.vehicle == "as500" else []
    gcs_port, vehicle_port = free_port(), free_port()
    procs: list[subprocess.Popen[bytes]] = []
    status = 1
    try:
        procs.append(subprocess.Popen([PY, "-m", "gcs_bridge.cli", "run", "--vehicle", vehicle, *extra,
                                       "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                                       "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}",
                                       "--log", str(out / "bridge.csv")], cwd=ROOT))
        procs.append(subprocess.Popen([PY, "-m", "sim_vehicle.cli", "--vehicle", vehicle, *extra,
                                       "--link", f"udpout:127.0.0.1:{vehicle_port}", "--rate", str(args.rate),
                                       "--thruster-time-constant", "0" if args.vehicle == "as500" else "0.05",
                                       "--truth-log", str(out / "truth.csv")], cwd=ROOT))
        time.sleep(1.0)
        status = subprocess.call([PY, str(ROOT / "tools" / "scripted_gcs.py"), "--link",
                                  f"udpin:127.0.0.1:{gcs_port}", "--profile", "paper",
                                  "--duration", str(args.duration), "--log", str(out / "gcs.csv")], cwd=ROOT)
    except KeyboardInterrupt:
        status = 130
    finally:
        stop_all(procs)
    if status == 0:
        print(f"demo: wrote {plot_bridge_log(out / 'bridge.csv', out / 'demo.png')} and the logs in {out}/")
        print(chatter_summary(out / "bridge.csv", args.rate))
    return status


def chatter_summary(bridge_log: Path, rate_hz: float | None = None) -> str:
    """One line: how smooth the actuator commands of the armed part of the run were, and at what rate the
    bridge sent them (a loaded machine that cannot hold ``rate_hz`` in real time lengthens the loop's delay,
    and that shows as chatter the gains are not to blame for)."""
    import numpy as np

    with open(bridge_log) as f:
        rows = [r for r in csv.DictReader(f) if r["armed"] == "1"]
    if len(rows) < 2:
        return "demo: actuator chatter: no armed steps logged"
    t = np.array([float(r["t_s"]) for r in rows])
    commands = np.array([[float(r[k]) for k in rows[0] if k.startswith("cmd_")] for r in rows])
    used = np.flatnonzero(np.abs(commands).max(axis=0) > 0)
    commands = commands[:, used]
    tv = total_variation_per_s(commands, float(t[-1] - t[0]))
    band = step_band(commands)
    worst = int(np.argmax(tv))
    verdict = "within" if tv.max() <= DEMO_CHATTER_BOUND_PER_S else "ABOVE"
    achieved = (len(rows) - 1) / float(t[-1] - t[0])
    rate = f" ({achieved:.0f} Hz of the {rate_hz:g} Hz asked)" if rate_hz else ""
    return (f"demo: actuator chatter over {t[-1] - t[0]:.0f} s, {len(rows)} commands{rate}: total variation "
            f"{tv.mean():.2f} /s mean, {tv.max():.2f} /s worst (channel {used[worst]}), {verdict} the bound "
            f"{DEMO_CHATTER_BOUND_PER_S:g} /s; sample-to-sample step p99 {band.max():.4f} of full scale")


if __name__ == "__main__":
    sys.exit(main())
