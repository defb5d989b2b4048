"""``sim-vehicle``: the SITL vehicle on a MAVLink/UDP link (argparse -> scenario -> node).

Bad input from a person (flags, vehicle file, link string, an unwritable truth log) gets one sentence on
stderr and exit status 2, never a traceback. A run that ends (duration reached, SIGINT, SIGTERM) exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NoReturn, TextIO

from gcs_bridge.model import VehicleFileError, VehicleParams, load_vehicle
from gcs_bridge.model.vehicle_file import parse_override
from gcs_bridge.transports.udp import LinkError, LinkSpec, parse_link
from sim_vehicle.config import ScenarioError, SensorNoise, SimConfig, ThrusterFailure
from sim_vehicle.node import RunSummary, VehicleNode
from sim_vehicle.simulator import PlantDiverged, SimulatedVehicle

if TYPE_CHECKING:
    from sim_vehicle.can_host import EscCanNode
    from sim_vehicle.truth_zenoh import TruthPublisher

PROG = "sim-vehicle"
DEFAULT_LINK = "udpout:127.0.0.1:14560"
EXIT_USAGE = 2


class UsageError(Exception):
    """One sentence for the person at the keyboard."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:   # argparse prints usage + error; we print one line
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Software-in-the-loop vehicle: integrates the plant with truth "
                "parameters and speaks MAVLink like the real vehicle (HEARTBEAT, ODOMETRY, ATTITUDE, "
                "LOCAL_POSITION_NED out; HIL_ACTUATOR_CONTROLS in).")
    p.add_argument("--vehicle", required=True, metavar="FILE", help="vehicle file (configs/vehicles/*.toml)")
    p.add_argument("--link", default=DEFAULT_LINK,
                   help=f"MAVLink link to the bridge (default {DEFAULT_LINK})")
    p.add_argument("--system-id", type=int, default=1, help="MAVLink system id (component is 1; default 1)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                   help="integration step rate (default 100)")
    p.add_argument("--telemetry-rate", type=float, default=None, metavar="HZ",
                   help="ODOMETRY rate (default: the step rate); ATTITUDE and LOCAL_POSITION_NED "
                        "at min(this, 50)")
    p.add_argument("--start-when-armed", action="store_true",
                   help="with --lockstep: hold at t = 0 until the first armed command (runs reproduce "
                        "byte for byte whenever the GCS arms)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only on the HIL_ACTUATOR_CONTROLS answering each ODOMETRY (deterministic)")
    p.add_argument("--max-real-time-factor", type=float, default=None, metavar="X",
                   help="with --lockstep: run no faster than X times real time (1 = real time), so that a "
                        "ground station's setpoints meet the step they belong to (default: as fast as the "
                        "bridge answers)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds to run, then exit 0 (default: until SIGINT/SIGTERM)")
    p.add_argument("--mass-scale", type=float, default=1.0, metavar="S",
                   help="multiply rigid-body mass and inertia (0.5 = the paper's Case 2)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a vehicle-file key (TOML value), e.g. --set restoring.buoyancy_N=131")
    p.add_argument("--thruster-time-constant", type=float, default=0.05, metavar="S",
                   help="first-order lag of each thruster's force, s (default 0.05; 0 = none)")
    p.add_argument("--actuator-timeout", type=float, default=0.2, metavar="S",
                   help="zero thrust when no command arrived for this long, s (default 0.2)")
    p.add_argument("--noise", default=None, metavar="POS,ATT,VEL,RATE",
                   help="telemetry noise std devs (m, rad, m/s, rad/s), or one number for all")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--fail-thruster", action="append", default=[], metavar="IDX@T",
                   help="thruster IDX (vehicle-file order) gives zero thrust from sim time T s (repeatable)")
    p.add_argument("--can", default=None, metavar="SPEC",
                   help="thrusters take DroneCAN esc.RawCommand from emulated ESCs on this bus instead of "
                        "HIL_ACTUATOR_CONTROLS: socketcand:HOST:PORT (serve it over TCP) or INTERFACE:CHANNEL "
                        "(a python-can bus, e.g. socketcan:vcan0); real time only; --actuator-timeout is each "
                        "ESC's command timeout")
    p.add_argument("--fail-esc", action="append", default=[], metavar="IDX@T[-T2]:MODE",
                   help="with --can: ESC IDX (its RawCommand slot) fails from sim time T (until T2): "
                        "silent (off the bus, motor off), freeze (hangs: no frames, motor holds its command), "
                        "errors (motor stalls, Status reports rising error_count), stuck (motor holds its command, "
                        "Status goes on with that rpm), impostor (off the bus; node id + 50 sends Status for its "
                        "slot) or duplicate (a second ESC, node id + 50, reports the same slot); repeatable")
    p.add_argument("--zenoh-truth", action="store_true",
                   help="publish ground truth on zenoh key sim_vehicle/<name>/truth (never read by the bridge)")
    p.add_argument("--zenoh-name", help="vehicle name in the zenoh key space (default: from the vehicle file)")
    from gcs_bridge.transports.zenoh_session import add_zenoh_arguments

    add_zenoh_arguments(p)
    p.add_argument("--truth-log", default=None, metavar="FILE",
                   help="ground-truth CSV (never sent to the bridge)")
    p.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="simulate N vehicles in this one process, vehicle i on the --link port + i (each its "
                        "own plant, link and bridge; a fleet on few cores); not with --can, --truth-log or "
                        "--zenoh-truth (default 1)")
    return p


MAX_VEHICLES = 1000


def fleet_links(link: LinkSpec, n: int) -> list[LinkSpec]:
    """The links of ``n`` vehicles: ``link`` and the next ``n - 1`` ports (one sentence if they run out)."""
    if not 1 <= n <= MAX_VEHICLES:
        raise UsageError(f"--vehicles must be between 1 and {MAX_VEHICLES}, got {n}")
    if link.port == 0 and n > 1:
        raise UsageError("--vehicles needs a link with a port number (vehicle i uses port + i)")
    if link.port + n - 1 > 65535:
        raise UsageError(f"--vehicles {n} from port {link.port} runs past port 65535")
    return [LinkSpec(link.mode, link.host, link.port + i) for i in range(n)]


async def run_fleet(nodes: Sequence[VehicleNode], on_open: Callable[[], None]) -> list[RunSummary]:
    """Run several nodes in one event loop until each ends; SIGINT/SIGTERM stop them all."""
    loop = asyncio.get_running_loop()

    def stop_all() -> None:
        for node in nodes:
            node.stop(by_signal=True)

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop_all)
    try:
        opened = 0

        def one_open() -> None:
            nonlocal opened
            opened += 1
            if opened == len(nodes):
                on_open()

        return list(await asyncio.gather(*(node.run(on_open=one_open) for node in nodes)))
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def scenario_from_args(args: argparse.Namespace) -> SimConfig:
    return SimConfig(
        rate_hz=args.rate, telemetry_rate_hz=args.telemetry_rate, mass_scale=args.mass_scale,
        thruster_time_constant_s=args.thruster_time_constant, actuator_timeout_s=args.actuator_timeout,
        noise=SensorNoise.parse(args.noise) if args.noise is not None else SensorNoise(), seed=args.seed,
        system_id=args.system_id, lockstep=args.lockstep, start_when_armed=args.start_when_armed,
        duration_s=args.duration, max_real_time_factor=args.max_real_time_factor,
        failures=tuple(ThrusterFailure.parse(f) for f in args.fail_thruster))


def vehicle_from_args(args: argparse.Namespace) -> VehicleParams:
    overrides = dict(parse_override(text) for text in args.set)
    return load_vehicle(args.vehicle, overrides)


def can_from_args(args: argparse.Namespace, params: VehicleParams, config: SimConfig) -> EscCanNode | None:
    """The emulated ESCs on their CAN host, or None without --can."""
    if args.can is None:
        if args.fail_esc:
            raise ScenarioError("--fail-esc needs --can (the ESCs are emulated on the CAN bus)")
        return None
    from sim_vehicle.can_host import EscCanNode, parse_can_host
    from sim_vehicle.esc_emulation import EscBank, EscFailure

    if config.lockstep:
        raise ScenarioError("--can runs in real time only (a RawCommand has no timestamp to lock step on)")
    if not params.thrusters:
        raise ScenarioError(f"--can needs a vehicle with thrusters; {params.name} has a wrench box")
    spec = parse_can_host(args.can)
    failures = tuple(EscFailure.parse(f) for f in args.fail_esc)
    bank = EscBank((t.esc_index for t in params.thrusters), cmd_ttl_s=config.actuator_timeout_s, failures=failures)
    return EscCanNode(bank, spec)


def _banner(vehicle: SimulatedVehicle, link: LinkSpec) -> str:
    params, config = vehicle.params, vehicle.config
    n = vehicle.actuation.n_thrusters
    actuation = f"{n} thrusters" if n else "wrench box"
    mode = "lockstep" if config.lockstep else "real time"
    if config.max_real_time_factor is not None:
        mode += f" at most {config.max_real_time_factor:g}x real time"
    return f"{PROG}: {params.name} ({params.kind}, {actuation}) on {link}, {config.rate_hz:g} Hz, {mode}"


def _summary_line(s: RunSummary) -> str:
    parts = [f"{s.steps} steps ({s.sim_time_s:.3f} s simulated) in {s.wall_s:.3f} s",
             f"{s.steps_per_s:.0f} steps/s ({s.busy_us_per_step:.0f} us/step in the simulator)"]
    if s.lockstep is not None:
        ls = s.lockstep
        parts.append(f"lockstep: {ls.stale} stale, {ls.early} early, {ls.resends} resends")
    c = s.commands
    parts.append(f"{c.received} commands ({c.clamped_channels} channels clamped, "
                 f"{c.non_finite_channels} non-finite, {c.timeouts} timeouts)")
    if s.codec is not None and s.codec.non_finite:
        parts.append(f"{s.codec.non_finite} frames with NaN dropped by the codec")
    if s.overruns:
        parts.append(f"{s.overruns} real-time overruns")
    if s.can is not None:
        parts.append(s.can.summary())
    return f"{PROG}: " + "; ".join(parts)


def _fail(message: str) -> int:
    print(f"{PROG}: {message.rstrip('.')}.", file=sys.stderr)
    return EXIT_USAGE


def _truth_publisher(args: argparse.Namespace, vehicle: SimulatedVehicle,
                     params: VehicleParams) -> TruthPublisher | None:
    """The zenoh ground-truth publisher when --zenoh-truth is given (started), else None."""
    if not args.zenoh_truth:
        return None
    from protocols.zenoh_schema import vehicle_name_from
    from sim_vehicle.truth_zenoh import TruthPublisher, TruthPublisherError

    try:
        publisher = TruthPublisher(args.zenoh_name or vehicle_name_from(params.name), params.dof_indices,
                                   mode=args.zenoh_mode, connect=tuple(args.zenoh_connect),
                                   listen=tuple(args.zenoh_listen), multicast_scouting=args.zenoh_multicast,
                                   rate_hz=vehicle.config.rate_hz)
        publisher.start()
    except (TruthPublisherError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    return publisher


def main_fleet(args: argparse.Namespace) -> int:
    """``--vehicles N``: N vehicles, each with its own plant and link, in one process and one event loop."""
    try:
        if args.can is not None or args.truth_log is not None or args.zenoh_truth or args.fail_esc:
            raise UsageError("--vehicles runs plain MAVLink vehicles: not with --can, --fail-esc, --truth-log "
                             "or --zenoh-truth")
        config = scenario_from_args(args)
        params = vehicle_from_args(args)
        links = fleet_links(parse_link(args.link), args.vehicles)
        nodes = [VehicleNode(SimulatedVehicle(params, config), link, install_signal_handlers=False)
                 for link in links]
    except (UsageError, ScenarioError, VehicleFileError, LinkError) as exc:
        return _fail(str(exc))

    def banner() -> None:
        print(_banner(nodes[0].vehicle, links[0]) + f"; {len(nodes)} vehicles on ports {links[0].port}.."
              f"{links[-1].port}", file=sys.stderr)

    try:
        summaries = asyncio.run(run_fleet(nodes, banner))
    except LinkError as exc:
        return _fail(str(exc))
    except PlantDiverged as exc:
        print(f"{PROG}: stopped: {exc}.", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    for link, summary in zip(links, summaries, strict=True):
        print(f"{_summary_line(summary)} [{link}]", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.vehicles != 1:
            return main_fleet(args)
        config = scenario_from_args(args)
        params = vehicle_from_args(args)
        link = parse_link(args.link)
        vehicle = SimulatedVehicle(params, config)
        can = can_from_args(args, params, config)
    except (UsageError, ScenarioError, VehicleFileError, LinkError) as exc:
        return _fail(str(exc))
    truth_log: TextIO | None = None
    truth_zenoh: TruthPublisher | None = None
    try:
        if args.truth_log is not None:
            try:
                # kept open for the whole run, closed in the finally below
                truth_log = open(args.truth_log, "w", encoding="ascii", newline="\n")  # noqa: SIM115
            except OSError as exc:
                return _fail(f"cannot write the truth log {args.truth_log} ({exc.strerror})")
        try:
            truth_zenoh = _truth_publisher(args, vehicle, params)
        except UsageError as exc:
            return _fail(str(exc))
        node = VehicleNode(vehicle, link, truth_log, can, truth_zenoh)

        def banner() -> None:
            where = "" if can is None else f"; ESCs on CAN {can.where}"
            print(_banner(vehicle, link) + where, file=sys.stderr)

        try:
            summary = asyncio.run(node.run(on_open=banner))
        except LinkError as exc:
            return _fail(str(exc))
        except PlantDiverged as exc:
            print(f"{PROG}: stopped: {exc}.", file=sys.stderr)
            return 1
        except OSError as exc:      # the machine, not the person: e.g. the truth log's disk is full
            print(f"{PROG}: stopped: {exc.strerror or exc}.", file=sys.stderr)
            return 1
        except KeyboardInterrupt:   # a SIGINT before the handlers were installed
            return 0
        print(_summary_line(summary), file=sys.stderr)
        return 0
    finally:
        if truth_log is not None:
            truth_log.close()
        if truth_zenoh is not None:
            truth_zenoh.close()


if __name__ == "__main__":
    sys.exit(main())
