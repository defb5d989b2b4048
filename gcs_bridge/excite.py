"""`gcs-bridge excite`: fly the identification manoeuvres as a ground station on a MAVLink UDP link.

The sequence is the one every GCS follows with a PX4-like vehicle (tools/scripted_gcs.py, tests/sitl.py):
HEARTBEAT at 1 Hz, a zero setpoint stream, OFFBOARD (GUIDED when the bridge's HEARTBEAT is ArduPilot's),
ARM; then the programme of identification.manoeuvres, its clock the vehicle's telemetry time (ODOMETRY time_usec
forwarded by the bridge, asked for at the vehicle's rate), so the programme is flown in simulated time
under ``sim-vehicle --lockstep`` and in real time on a real vehicle. It stops — zero setpoint, DISARM,
exit status 1 — on any STATUSTEXT of severity WARNING or worse (setpoint loss, telemetry loss, a
failsafe, a refused setpoint), on a HEARTBEAT that shows the vehicle disarmed or out of the mode it
was flying in, on telemetry silence, and on SIGINT/SIGTERM. The step log that identification reads is
the bridge's own (``gcs-bridge run --log``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.identification.manoeuvres import ExcitationPlan, Programme, ProgrammeError, build_programme
from gcs_bridge.model import VehicleFileError, load_vehicle
from gcs_bridge.transports.udp import LinkError, UdpLink, parse_link

if TYPE_CHECKING:
    from protocols.mavlink import events as ev
# protocols.mavlink (the generated dialect) is imported where it is used, so registering this command
# costs `gcs-bridge run` and the other commands nothing at start-up

Array = NDArray[np.float64]
GCS_SYSTEM, GCS_COMPONENT = 255, 190
MASK_VELOCITY_YAW_RATE = 1479          # velocities and yaw rate used (MAVSDK's set_velocity_body)
MASK_ROLL_PITCH_RATES = 128 | 64 | 4   # attitude, thrust and yaw rate ignored: body roll and pitch rates
FRAME_BODY_FRD = 12
PX4_OFFBOARD = (1.0, 6.0)              # DO_SET_MODE params: custom mode, PX4 main mode OFFBOARD
AUTOPILOT_ARDUPILOT = 3                # MAV_AUTOPILOT_ARDUPILOTMEGA: the bridge's ardusub personality
MAV_TYPE_SUBMARINE = 12
ARDUSUB_GUIDED, ARDUROVER_GUIDED = 4.0, 15.0


def setpoint_mode(autopilot: int, mav_type: int) -> tuple[float, float]:
    """DO_SET_MODE params of the mode that flies setpoints, from the vehicle's HEARTBEAT: PX4 OFFBOARD,
    or ArduPilot's GUIDED (ArduSub 4 for a submarine, Rover 15 for the others; docs/sitl.md, Personalities)."""
    if autopilot != AUTOPILOT_ARDUPILOT:
        return PX4_OFFBOARD
    return (1.0, ARDUSUB_GUIDED if mav_type == MAV_TYPE_SUBMARINE else ARDUROVER_GUIDED)
TELEMETRY_SILENCE_S = 2.0
ARMING_TIMEOUT_S = 30.0


@dataclass
class FlightMonitor:
    """What the GCS knows of the vehicle, and whether the flight must stop (pure: events in, verdict out).

    ``vehicle_time_s``: the latest telemetry time; ``stop_reason``: set once, by the first event that
    ends the flight.
    """

    target_system: int = 1
    armed_ack: bool = False
    heartbeat: ev.Heartbeat | None = None
    flying_mode: tuple[int, int] | None = None      # (base_mode armed bit, custom_mode) while flying
    vehicle_time_s: float | None = None
    telemetry_at_s: float | None = None             # wall clock of the latest telemetry
    stop_reason: str | None = None
    interval_acked: bool = False
    texts: list[str] = field(default_factory=list)
    silence_s: float = TELEMETRY_SILENCE_S          # wall-clock seconds without telemetry that end the flight

    def observe(self, event: ev.MavlinkEvent, wall_s: float) -> None:
        from protocols.mavlink import events as ev
        from protocols.mavlink.enums import MavCmd, MavModeFlag, MavSeverity

        if isinstance(event, ev.Heartbeat) and (event.source_system, event.source_component) == (self.target_system, 1):
            self.heartbeat = event
            if self.flying_mode is not None:
                armed = bool(event.base_mode & MavModeFlag.SAFETY_ARMED)
                if not armed:
                    self.stop("the vehicle disarmed")
                elif event.custom_mode != self.flying_mode[1]:
                    self.stop(f"the vehicle changed mode (custom_mode {self.flying_mode[1]} -> {event.custom_mode})")
        elif isinstance(event, ev.CommandAck):
            if event.command == MavCmd.COMPONENT_ARM_DISARM and event.result == 0:
                self.armed_ack = True
            elif event.command == MavCmd.SET_MESSAGE_INTERVAL and event.result == 0:
                self.interval_acked = True
        elif isinstance(event, ev.StatusText):
            self.texts.append(event.text)
            if self.flying_mode is not None and event.severity <= MavSeverity.WARNING:
                self.stop(f"the bridge reported: {event.text}")
        elif isinstance(event, ev.Odometry):
            self._clock(event.time_usec * 1e-6, wall_s)
        elif isinstance(event, ev.Attitude):
            self._clock(event.time_boot_ms * 1e-3, wall_s)

    def _clock(self, t_s: float, wall_s: float) -> None:
        if self.vehicle_time_s is None or t_s > self.vehicle_time_s:
            self.vehicle_time_s = t_s
            self.telemetry_at_s = wall_s

    @property
    def armed(self) -> bool:
        from protocols.mavlink.enums import MavModeFlag

        return self.heartbeat is not None and bool(self.heartbeat.base_mode & MavModeFlag.SAFETY_ARMED)

    def start_flying(self) -> None:
        """Remember the mode the flight runs in; from now on any change of it stops the flight."""
        from protocols.mavlink.enums import MavModeFlag

        assert self.heartbeat is not None
        self.flying_mode = (MavModeFlag.SAFETY_ARMED, self.heartbeat.custom_mode)

    def end_flying(self) -> None:
        """The flight is over and the GCS disarms: the disarmed HEARTBEAT that answers it is no failsafe."""
        self.flying_mode = None

    def check_silence(self, wall_s: float) -> None:
        if self.flying_mode is not None and self.telemetry_at_s is not None and \
                wall_s - self.telemetry_at_s > self.silence_s:
            self.stop(f"no telemetry from the bridge for {self.silence_s:g} s")

    def stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason


class ExcitationGcs:
    """The GCS end: a codec and a UDP link; sends, and feeds what arrives to the monitor."""

    def __init__(self, programme: Programme, target_system: int, setpoint_rate_hz: float,
                 telemetry_silence_s: float = TELEMETRY_SILENCE_S) -> None:
        from protocols.mavlink.codec import MavlinkCodec

        self.programme = programme
        self.codec = MavlinkCodec(GCS_SYSTEM, GCS_COMPONENT)
        self.monitor = FlightMonitor(target_system=target_system, silence_s=telemetry_silence_s)
        self.target = target_system
        self.setpoint_period_s = 1.0 / setpoint_rate_hz
        self.link: UdpLink | None = None
        self.new_telemetry = asyncio.Event()

    def on_datagram(self, data: bytes) -> None:
        now = time.monotonic()
        latest = self.monitor.vehicle_time_s
        for event in self.codec.feed(data, now):
            self.monitor.observe(event, now)
        if self.monitor.vehicle_time_s != latest:
            self.new_telemetry.set()

    def send(self, event: ev.MavlinkEvent) -> None:
        assert self.link is not None
        self.link.send(self.codec.encode(event))

    def command(self, cmd: int, *params: float) -> None:
        from protocols.mavlink import events as ev

        p = (*params, *(0.0,) * (7 - len(params)))
        self.send(ev.CommandLong(command=cmd, params=(p[0], p[1], p[2], p[3], p[4], p[5], p[6]),
                                 target_system=self.target, target_component=1))

    def heartbeat(self) -> None:
        from protocols.mavlink import events as ev

        self.send(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))  # a GCS

    def twist(self, nu: Array, t_ms: int) -> None:
        """The six components as a velocity and a body-rate setpoint in one datagram: the bridge then
        takes both halves at one instant, whatever the machine's load."""
        from protocols.mavlink import events as ev

        assert self.link is not None
        velocity = self.codec.encode(ev.SetPositionTargetLocalNed(
            time_boot_ms=t_ms % 2**32, coordinate_frame=FRAME_BODY_FRD, type_mask=MASK_VELOCITY_YAW_RATE,
            velocity_m_s=(float(nu[0]), float(nu[1]), float(nu[2])), yaw_rate_rad_s=float(nu[5]),
            target_system=self.target, target_component=1))
        rates = self.codec.encode(ev.SetAttitudeTarget(
            time_boot_ms=t_ms % 2**32, type_mask=MASK_ROLL_PITCH_RATES, q=(0.0, 0.0, 0.0, 0.0),
            body_rates_rad_s=(float(nu[3]), float(nu[4]), 0.0), thrust=0.0, target_system=self.target,
            target_component=1))
        self.link.send(velocity + rates)

    async def run(self, link_text: str, stop: asyncio.Event) -> int:
        self.link = await UdpLink.open(parse_link(link_text), self.on_datagram)
        try:
            return await self._fly(stop)
        finally:
            self.link.close()

    async def _arm(self, stop: asyncio.Event) -> bool:
        from protocols.mavlink.enums import MavCmd, MessageId

        mon = self.monitor
        deadline = time.monotonic() + ARMING_TIMEOUT_S
        while not (mon.armed_ack and mon.armed and mon.vehicle_time_s is not None):
            if stop.is_set() or time.monotonic() > deadline:
                return False
            self.heartbeat()
            if mon.heartbeat is not None:
                if not mon.interval_acked:   # the vehicle's clock at the vehicle's rate
                    self.command(MavCmd.SET_MESSAGE_INTERVAL, float(MessageId.ODOMETRY), 1000.0)
                self.twist(np.zeros(6), 0)   # the stream PX4 wants alive before OFFBOARD
                self.command(MavCmd.DO_SET_MODE, *setpoint_mode(mon.heartbeat.autopilot, mon.heartbeat.type))
                self.command(MavCmd.COMPONENT_ARM_DISARM, 1.0)
            await _wait(stop, 0.2)
        return True

    async def _fly(self, stop: asyncio.Event) -> int:
        mon = self.monitor
        if not await self._arm(stop):
            reason = "interrupted" if stop.is_set() else f"the bridge did not arm within {ARMING_TIMEOUT_S:g} s"
            print(f"gcs-bridge excite: {reason}" + (f" (it said: {mon.texts[-1]})" if mon.texts else ""),
                  file=sys.stderr)
            self._disarm()
            return 1
        mon.start_flying()
        assert mon.vehicle_time_s is not None
        t0 = mon.vehicle_time_s
        duration = self.programme.duration_s
        print(f"gcs-bridge excite: armed; flying {len(self.programme.segments)} segments, {duration:g} s of "
              "vehicle time", file=sys.stderr)
        last_sent_tick = -1
        last_sent_wall = last_heartbeat = time.monotonic()
        segment_shown = None
        while True:
            now = time.monotonic()
            mon.check_silence(now)
            if stop.is_set():
                mon.stop("interrupted")
            if mon.stop_reason is not None:
                break
            t = (mon.vehicle_time_s or t0) - t0
            if t >= duration:
                break
            if now - last_heartbeat >= 1.0:
                last_heartbeat = now
                self.heartbeat()
            # setpoints on a fixed grid of vehicle time: a telemetry sample this GCS did not get to see in
            # time delays a setpoint, it does not move the grid and change every value after it
            tick = math.floor(t / self.setpoint_period_s + 1e-6)
            if tick > last_sent_tick or now - last_sent_wall >= 0.1:
                t_tick = tick * self.setpoint_period_s
                self.twist(self.programme.twist(t_tick), round(1000 * t_tick))
                last_sent_tick, last_sent_wall = tick, now
                segment = next((s.label for s in self.programme.segments if s.start_s <= t < s.end_s), None)
                if segment != segment_shown and segment is not None:
                    segment_shown = segment
                    print(f"gcs-bridge excite: t = {t:6.1f} s  {segment}", file=sys.stderr)
            # answer each telemetry sample as it arrives (the next step may follow it within milliseconds)
            self.new_telemetry.clear()
            await _wait(self.new_telemetry, 0.02)
        stopped_by = mon.stop_reason
        mon.end_flying()
        for _ in range(5):
            self.twist(np.zeros(6), 0)
            await asyncio.sleep(0.02)
        self._disarm()
        await asyncio.sleep(0.05)
        if stopped_by is not None:
            print(f"gcs-bridge excite: stopped: {stopped_by}; disarmed", file=sys.stderr)
            return 1
        print("gcs-bridge excite: programme complete; disarmed", file=sys.stderr)
        return 0

    def _disarm(self) -> None:
        from protocols.mavlink.enums import MavCmd

        if self.link is not None and self.monitor.heartbeat is not None:
            self.command(MavCmd.COMPONENT_ARM_DISARM, 0.0)


async def _wait(event: asyncio.Event, seconds: float) -> None:
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(event.wait(), seconds)


def add_excite_parser(sub: Any) -> None:
    p = sub.add_parser("excite", help="fly identification manoeuvres as a GCS (docs/identification.md)")
    p.add_argument("--vehicle", required=True, metavar="FILE", help="vehicle file: its DOFs and max_twist size "
                   "the manoeuvres")
    p.add_argument("--link", default="udpin:127.0.0.1:14550", help="MAVLink link to the bridge (default "
                   "udpin:127.0.0.1:14550, where the bridge's default --gcs sends)")
    p.add_argument("--target-system", type=int, default=1, help="the vehicle's MAVLink system id (1)")
    p.add_argument("--dofs", help="comma-separated DOFs to excite (default: all the vehicle controls)")
    p.add_argument("--amplitude", type=float, default=0.8, help="highest step level as a fraction of max_twist (0.8)")
    p.add_argument("--levels", default="0.35,0.7,1.0", help="step levels as fractions of the amplitude")
    p.add_argument("--hold", type=float, default=2.5, help="seconds each step level is held (2.5)")
    p.add_argument("--chirp", type=float, default=8.0, help="seconds of chirp per DOF (8)")
    p.add_argument("--validation", type=float, default=30.0, help="seconds of the all-DOF validation "
                   "manoeuvre flown last (30; 0 = none)")
    p.add_argument("--validation-only", action="store_true", help="fly only the all-DOF multisine (with "
                   "another --seed: a held-out profile to compare the tracking of two vehicle files)")
    p.add_argument("--seed", type=int, default=0, help="phases of the validation multisine (0)")
    p.add_argument("--setpoint-rate", type=float, default=25.0, help="setpoints per second of vehicle time (25)")
    p.add_argument("--telemetry-silence", type=float, default=TELEMETRY_SILENCE_S, metavar="S",
                   help=f"end the flight after this many seconds without telemetry ({TELEMETRY_SILENCE_S:g}; raise "
                   "it with the bridge's --telemetry-timeout for a lockstep SITL on a busy machine)")
    p.set_defaults(func=cmd_excite)


def _plan(args: argparse.Namespace) -> ExcitationPlan:
    try:
        levels = tuple(float(x) for x in args.levels.split(","))
    except ValueError:
        raise ProgrammeError(f"--levels must be comma-separated fractions, got {args.levels!r}") from None
    dofs = tuple(d.strip() for d in args.dofs.split(",")) if args.dofs else None
    return ExcitationPlan(amplitude=args.amplitude, levels=levels, hold_s=args.hold, chirp_s=args.chirp,
                          validation_s=args.validation, seed=args.seed, dofs=dofs,
                          validation_only=args.validation_only)


def cmd_excite(args: argparse.Namespace) -> int:
    try:
        params = load_vehicle(args.vehicle)
        programme = build_programme(params, _plan(args))
        parse_link(args.link)
        if not 1 <= args.setpoint_rate <= 1000:
            raise ProgrammeError(f"--setpoint-rate must be 1..1000 per second, got {args.setpoint_rate:g}")
        if not 0.1 <= args.telemetry_silence <= 60:
            raise ProgrammeError(f"--telemetry-silence must be 0.1..60 s, got {args.telemetry_silence:g}")
    except (VehicleFileError, ProgrammeError, LinkError) as exc:
        print(f"gcs-bridge: {exc}", file=sys.stderr)
        return 2
    if programme.validation_start_s is not None:
        share = (programme.duration_s - programme.validation_start_s) / programme.duration_s
        print(f"gcs-bridge excite: the validation manoeuvre is the last {100 * share:.0f} % of the programme "
              f"(identify holds out the last 15 % of each log unless told otherwise)", file=sys.stderr)
    gcs = ExcitationGcs(programme, args.target_system, args.setpoint_rate, args.telemetry_silence)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            return await gcs.run(args.link, stop)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    try:
        return asyncio.run(main())
    except OSError as exc:
        print(f"gcs-bridge: cannot open the link {args.link} ({exc.strerror or exc})", file=sys.stderr)
        return 2


__all__ = ["ExcitationGcs", "FlightMonitor", "add_excite_parser", "cmd_excite", "setpoint_mode"]
