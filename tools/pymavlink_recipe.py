"""Fly a gcs-bridge vehicle from a plain pymavlink script, as ArduSub and PX4 users script theirs.

    .venv/bin/python tools/pymavlink_recipe.py --link udpin:127.0.0.1:14550 --surge 0.3 --seconds 8

It waits for the vehicle's HEARTBEAT, sends its own at 1 Hz (the bridge's GCS-loss failsafe watches
it), streams a zero body-velocity setpoint for a second (PX4 enters OFFBOARD only with a live stream),
asks for the setpoint mode by name through pymavlink's own mode tables — OFFBOARD under
``--personality px4``, GUIDED under ``--personality ardusub`` — arms, streams ``--surge`` m/s forward
at 10 Hz, disarms, and prints one JSON line: the modes seen, the acknowledgements and the mean forward
velocity (ODOMETRY, body frame) over the last two seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")       # before pymavlink is imported: the bridge speaks MAVLink 2
from pymavlink import mavutil

VELOCITY_ONLY = 0b0000_1101_1100_0111          # ignore position, acceleration, yaw and yaw rate
BODY_FRD = 12


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--link", default="udpin:127.0.0.1:14550", help="pymavlink connection string")
    parser.add_argument("--surge", type=float, default=0.3, help="forward velocity to fly, m/s")
    parser.add_argument("--seconds", type=float, default=8.0, help="how long to fly it, s")
    args = parser.parse_args(argv)

    master = mavutil.mavlink_connection(args.link, source_system=255, source_component=190)
    if master.wait_heartbeat(timeout=15) is None:
        print("no HEARTBEAT from the vehicle", file=sys.stderr)
        return 1
    px4 = master.messages["HEARTBEAT"].autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
    setpoint_mode = "OFFBOARD" if px4 else "GUIDED"
    report: dict[str, object] = {"mode_at_connect": master.flightmode, "acks": {}}
    last_heartbeat = 0.0
    forward: list[tuple[float, float]] = []

    def pump(seconds: float, surge: float | None) -> None:
        """Send the GCS heartbeat and (if given) the velocity setpoint at 10 Hz; read what comes back."""
        nonlocal last_heartbeat
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic()
            if now - last_heartbeat >= 1.0:
                master.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_heartbeat = now
            if surge is not None:
                master.mav.set_position_target_local_ned_send(
                    0, master.target_system, master.target_component, BODY_FRD, VELOCITY_ONLY,
                    0, 0, 0, surge, 0, 0, 0, 0, 0, 0, 0)
            step_end = now + 0.1
            while (msg := master.recv_match(blocking=True, timeout=max(step_end - time.monotonic(), 0.0))):
                kind = msg.get_type()
                if kind == "COMMAND_ACK":
                    report["acks"][str(msg.command)] = int(msg.result)        # type: ignore[index]
                elif kind == "ODOMETRY":
                    forward.append((time.monotonic(), float(msg.vx)))
                if time.monotonic() >= step_end:
                    break

    pump(1.0, 0.0)                                   # a live stream before the mode switch
    master.set_mode(setpoint_mode)
    pump(0.5, 0.0)
    master.arducopter_arm()
    pump(0.5, 0.0)
    report["mode_after_switch"] = master.flightmode
    report["armed"] = bool(master.motors_armed())
    pump(args.seconds, args.surge)
    master.arducopter_disarm()
    pump(0.3, None)
    late = [u for t, u in forward if t >= forward[-1][0] - 2.0] if forward else []
    report["forward_m_s_last_2s"] = sum(late) / len(late) if late else float("nan")
    print(json.dumps(report))
    master.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
