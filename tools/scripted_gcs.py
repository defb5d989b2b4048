"""A scripted ground station: arms the bridge, streams a velocity profile over MAVLink, prints the live
tracking error from the telemetry the bridge forwards, and writes a CSV log.

    python tools/scripted_gcs.py --link udpin:127.0.0.1:14550 --profile paper --duration 60

Profiles: ``paper`` (eq. 27), ``constant`` (``--twist u v w p q r``), ``steps`` (the ``--twist`` vector
switched on and off every 5 s). Linear velocity and yaw rate go as SET_POSITION_TARGET_LOCAL_NED in
MAV_FRAME_BODY_FRD, roll and pitch rates as SET_ATTITUDE_TARGET body rates (attitude ignored), both at
``--rate`` Hz. Exit status 0 when the run completed, 1 when the bridge never answered.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.transports.udp import LinkError, UdpLink, parse_link  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402

GCS_SYSTEM, GCS_COMPONENT = 255, 190
ARM, SET_MODE = 400, 176
MASK_VELOCITY_YAW_RATE = 1479      # the same mask MAVSDK's set_velocity_body sends
MASK_RATES_ONLY = 128 | 64 | 4     # attitude, throttle and yaw rate ignored: roll and pitch rates used
FRAME_BODY_FRD = 12


def paper_profile(t: float) -> list[float]:
    return [math.sin(math.pi / 20 * t) + 2.0, 0.0, math.sin(math.pi / 25 * t), 0.0, 0.0,
            0.1 * math.cos(math.pi / 15 * t)]


class ScriptedGcs:
    def __init__(self, profile, duration_s: float, rate_hz: float, target_system: int = 1) -> None:
        """``profile``: t -> ν_d (6 values), or None to arm and send no setpoints."""
        self.profile = profile
        self.duration_s = duration_s
        self.rate_hz = rate_hz
        self.target = target_system
        self.codec = MavlinkCodec(GCS_SYSTEM, GCS_COMPONENT)
        self.link: UdpLink | None = None
        self.heartbeat: ev.Heartbeat | None = None
        self.acks: dict[int, int] = {}
        self.nu: list[float] | None = None
        self.rows: list[list[float]] = []
        self.texts: list[str] = []
        self.keep_armed = False

    def on_datagram(self, data: bytes) -> None:
        for e in self.codec.feed(data, time.monotonic()):
            if isinstance(e, ev.Heartbeat) and e.source_component == 1:
                self.heartbeat = e
            elif isinstance(e, ev.CommandAck):
                self.acks[e.command] = e.result
            elif isinstance(e, ev.Odometry):
                self.nu = [*e.velocity_m_s, *e.angular_velocity_rad_s]
            elif isinstance(e, ev.StatusText):
                self.texts.append(e.text)
                print(f"[bridge] {e.text}", file=sys.stderr)

    def send(self, event: ev.MavlinkEvent) -> None:
        assert self.link is not None
        self.link.send(self.codec.encode(event))

    def command(self, cmd: int, *p: float) -> None:
        self.send(ev.CommandLong(command=cmd, params=tuple(p) + (0.0,) * (7 - len(p)),
                                 target_system=self.target, target_component=1))

    async def run(self, link_text: str) -> int:
        self.link = await UdpLink.open(parse_link(link_text), self.on_datagram)
        hb = ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)  # GCS, INVALID
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and (self.acks.get(ARM) != 0):
            self.send(hb)
            if self.heartbeat is not None:
                # PX4 enters OFFBOARD only with setpoints streaming: a zero one first, as MAVSDK does
                self.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=FRAME_BODY_FRD,
                                                       type_mask=MASK_VELOCITY_YAW_RATE, target_system=self.target,
                                                       target_component=1))
                self.command(SET_MODE, 1.0, 6.0)     # PX4 OFFBOARD, as MAVSDK's offboard.start()
                self.command(ARM, 1.0)
            await asyncio.sleep(0.2)
        if self.acks.get(ARM) != 0:
            print("scripted-gcs: the bridge did not accept arming within 30 s", file=sys.stderr)
            return 1
        print("scripted-gcs: armed, streaming", file=sys.stderr)
        start = time.monotonic()
        period = 1.0 / self.rate_hz
        next_print = 1.0
        k = 0
        while (t := time.monotonic() - start) < self.duration_s:
            if self.profile is None:          # arm only: keep the link alive, leave setpoints to others
                self.send(hb)
                await asyncio.sleep(0.5)
                continue
            nu_d = self.profile(t)
            self.send(ev.SetPositionTargetLocalNed(time_boot_ms=int(t * 1000), coordinate_frame=FRAME_BODY_FRD,
                                                   type_mask=MASK_VELOCITY_YAW_RATE, velocity_m_s=tuple(nu_d[:3]),
                                                   yaw_rate_rad_s=nu_d[5], target_system=self.target,
                                                   target_component=1))
            self.send(ev.SetAttitudeTarget(time_boot_ms=int(t * 1000), type_mask=MASK_RATES_ONLY,
                                           q=(0.0, 0.0, 0.0, 0.0), body_rates_rad_s=(nu_d[3], nu_d[4], 0.0),
                                           thrust=0.0, target_system=self.target, target_component=1))
            if k % max(1, int(self.rate_hz)) == 0:
                self.send(hb)
                if self.keep_armed and self.heartbeat is not None and not self.heartbeat.base_mode & 128:
                    self.command(ARM, 1.0)          # a failsafe disarmed it: the operator re-arms
            if self.nu is not None:
                self.rows.append([t, *nu_d, *self.nu])
                if t >= next_print:
                    err = [a - b for a, b in zip(nu_d, self.nu, strict=True)]
                    print(f"t={t:5.1f}s  |ν̃| lin {math.hypot(*err[:3]):.3f} m/s  ang {math.hypot(*err[3:]):.3f} rad/s"
                          f"  (u {err[0]:+.3f} w {err[2]:+.3f} r {err[5]:+.3f})", file=sys.stderr)
                    next_print += 1.0
            k += 1
            await asyncio.sleep(max(0.0, start + k * period - time.monotonic()))
        self.command(ARM, 0.0)
        await asyncio.sleep(0.1)
        self.link.close()
        return 0

    def write_log(self, path: Path) -> None:
        names = ("u", "v", "w", "p", "q", "r")
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["t_s", *[f"{n}_d" for n in names], *names])
            writer.writerows([[f"{v:.6g}" for v in row] for row in self.rows])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--link", default="udpin:127.0.0.1:14550")
    parser.add_argument("--profile", choices=("paper", "constant", "steps", "none"), default="paper",
                        help="none: arm and keep the link alive, send no setpoints (zenoh drives)")
    parser.add_argument("--twist", type=float, nargs=6, default=[0.3, 0, 0, 0, 0, 0],
                        metavar=("U", "V", "W", "P", "Q", "R"))
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=20.0)
    parser.add_argument("--target-system", type=int, default=1)
    parser.add_argument("--log", help="CSV log of ν_d and ν")
    parser.add_argument("--keep-armed", action="store_true", help="re-arm whenever the bridge reports disarmed")
    args = parser.parse_args()
    twist = list(args.twist)
    profiles = {"paper": paper_profile, "constant": lambda t: twist,
                "steps": lambda t: twist if int(t // 5) % 2 == 0 else [0.0] * 6, "none": None}
    gcs = ScriptedGcs(profiles[args.profile], args.duration, args.rate, args.target_system)
    gcs.keep_armed = args.keep_armed
    try:
        status = asyncio.run(gcs.run(args.link))
    except LinkError as exc:
        print(f"scripted-gcs: {exc}", file=sys.stderr)
        return 2
    if args.log:
        gcs.write_log(Path(args.log))
    return status


if __name__ == "__main__":
    sys.exit(main())
