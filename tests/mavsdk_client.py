"""MAVSDK 4.x (the native `pip install mavsdk` binding) driving the bridge, run as a subprocess by
tests/test_sitl_chain.py so its native threads stay out of pytest. Prints one JSON line of findings.

    python tests/mavsdk_client.py PORT SECONDS
"""

from __future__ import annotations

import json
import sys
import time


def main() -> int:
    port, hold_s = int(sys.argv[1]), float(sys.argv[2])
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    report: dict[str, object] = {}
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    report["connection"] = str(m.add_any_connection(f"udpin://127.0.0.1:{port}"))
    system = m.first_autopilot(15.0)
    if system is None:
        print(json.dumps({"error": "no autopilot found", **report}))
        return 1
    telemetry = Telemetry(system)          # keep references: a collected plugin drops its subscriptions
    samples: list[tuple[float, float, float, float]] = []
    telemetry.subscribe_odometry(lambda o, _ud=None: samples.append(
        (time.monotonic(), o.velocity_body.x_m_s, o.velocity_body.y_m_s, o.velocity_body.z_m_s)))
    armable: list[bool] = []
    telemetry.subscribe_health(lambda h, _ud=None: armable.append(bool(h.is_armable)))
    seen: dict[str, object] = {}             # the last value of each subscription that fired
    telemetry.subscribe_position(lambda pos, _ud=None: seen.__setitem__(
        "position", (pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)))
    telemetry.subscribe_velocity_ned(lambda v, _ud=None: seen.__setitem__(
        "velocity_ned", (v.north_m_s, v.east_m_s, v.down_m_s)))
    telemetry.subscribe_heading(lambda h, _ud=None: seen.__setitem__("heading_deg", h.heading_deg))
    telemetry.subscribe_landed_state(lambda state, _ud=None: seen.__setitem__("landed_state", str(state)))
    telemetry.subscribe_in_air(lambda in_air, _ud=None: seen.__setitem__("in_air", bool(in_air)))
    param = Param(system)
    report["TR_KD_U"] = param.get_param_float("TR_KD_U")
    param.set_param_float("MAX_U", 0.9)
    report["MAX_U_after_set"] = param.get_param_float("MAX_U")
    action = Action(system)
    deadline = time.monotonic() + 10.0
    while not (armable and armable[-1]) and time.monotonic() < deadline:   # SYS_STATUS PREARM_CHECK health
        time.sleep(0.1)
    report["is_armable_before_arm"] = bool(armable and armable[-1])
    for _ in range(20):                     # the bridge refuses to arm until vehicle telemetry flows
        try:
            action.arm()
            report["armed"] = True
            break
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises ActionError; keep retrying briefly
            report["arm_error"] = str(exc)
            time.sleep(0.5)
    offboard = Offboard(system)
    offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 0.0))
    try:
        offboard.start()
        report["offboard_start"] = "ok"
    except Exception as exc:  # noqa: BLE001
        report["offboard_start"] = str(exc)
    t0 = time.monotonic()
    rate_set_at = None
    while time.monotonic() - t0 < hold_s:
        offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 0.0))
        time.sleep(0.05)
        if rate_set_at is None and time.monotonic() - t0 > hold_s - 3.0:
            try:                            # MAV_CMD_SET_MESSAGE_INTERVAL(ODOMETRY, 200 ms), then its ACK
                telemetry.set_rate_odometry(5.0)
                report["set_rate_odometry"] = "ok"
            except Exception as exc:  # noqa: BLE001 - MAVSDK raises TelemetryError
                report["set_rate_odometry"] = str(exc)
            rate_set_at = time.monotonic()
    if rate_set_at is not None:
        window = [s[0] for s in samples if s[0] > rate_set_at + 0.5]
        if len(window) >= 2:
            report["odometry_hz_after_set_rate"] = (len(window) - 1) / (window[-1] - window[0])
    report["while_armed"] = dict(seen)
    late = [s for s in samples if s[0] > t0 + hold_s - 2.0]
    report["forward_m_s_last_2s"] = sum(s[1] for s in late) / len(late) if late else None
    report["samples"] = len(samples)
    try:
        offboard.stop()
        report["offboard_stop"] = "ok"
    except Exception as exc:  # noqa: BLE001
        report["offboard_stop"] = str(exc)
    action.disarm()
    print(json.dumps(report))
    m.destroy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
