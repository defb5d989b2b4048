"""`gcs-bridge` command line: argparse -> validated configuration -> library call.

Bad input from a person gets one sentence on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gcs_bridge.can_link import CanLinkConfig
    from gcs_bridge.model import VehicleParams
    from gcs_bridge.model.geodesy import GeodeticOrigin
    from gcs_bridge.service import SigningOptions, ZenohOptions

Pick = Callable[[str, object], object]   # a flag's value, else the profile's, else the default

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_PAPER_VEHICLE = CONFIG_DIR / "vehicles" / "as500.toml"


class UsageError(Exception):
    """A person's mistake on the command line; the message is one sentence."""


def _progress_bar(label: str) -> Callable[[float], None]:
    def show(fraction: float) -> None:
        width = 30
        filled = round(width * fraction)
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {fraction * 100:5.1f}%")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    from gcs_bridge.model.vehicle_file import parse_override

    overrides: dict[str, object] = {}
    if getattr(args, "as_printed", False):
        from gcs_bridge.paper.runs import AS_PRINTED_OVERRIDES

        overrides.update(AS_PRINTED_OVERRIDES)
    for text in args.set or []:
        key, value = parse_override(text)
        overrides[key] = value
    return overrides


def cmd_paper(args: argparse.Namespace) -> int:
    from gcs_bridge.model import load_vehicle
    from gcs_bridge.paper.report import metrics_table, write_report
    from gcs_bridge.paper.runs import PAPER_RUNS, PRINTED_GAIN_OVERRIDES, simulate

    if args.dt <= 0 or args.duration <= 0:
        raise UsageError("--dt and --duration must be positive")
    gains = {} if args.file_gains else PRINTED_GAIN_OVERRIDES
    params = load_vehicle(args.vehicle, {**gains, **_overrides(args)})
    if params.wrench_box_max_abs is None or len(params.dofs) != 6:
        raise UsageError(f"{args.vehicle}: the paper's runs need a 6-DOF vehicle with a [wrench_box]")
    started = time.perf_counter()
    results = simulate(params, PAPER_RUNS, duration_s=args.duration, dt=args.dt,
                       record_every=max(1, round(0.01 / args.dt)),
                       case2_scales_weight=args.case2_scales_weight,
                       progress=None if args.quiet else _progress_bar("simulating 8 runs"))
    sim_s = time.perf_counter() - started
    out = Path(args.out)
    rows = write_report(results, out, figures=not args.no_figures, tau_max=params.wrench_box_max_abs)
    print(metrics_table(rows))
    print(f"simulated {len(results)} runs x {args.duration:g} s at dt = {args.dt:g} s in {sim_s:.1f} s; "
          f"wrote {out}/ (metrics.md, metrics.csv, series/*.csv{'' if args.no_figures else ', fig*.png'})")
    if args.check_step:
        fine = simulate(params, PAPER_RUNS, duration_s=args.duration, dt=args.dt / 2,
                        record_every=2 * max(1, round(0.01 / args.dt)),
                        case2_scales_weight=args.case2_scales_weight,
                        progress=None if args.quiet else _progress_bar("same at dt/2"))
        print("step check: max |ν(dt) − ν(dt/2)| over the samples of each run (all; after the first second)")
        for a, b in zip(results, fine, strict=True):
            diff = abs(a.nu - b.nu).max(axis=1)
            print(f"  {a.spec.name:28s} {float(diff.max()):.3g}  {float(diff[a.t >= 1.0].max()):.3g}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    import asyncio

    from gcs_bridge.core import BridgeConfig
    from gcs_bridge.model import load_vehicle
    from gcs_bridge.model.geodesy import PX4_SITL_ORIGIN
    from gcs_bridge.service import ServiceConfig, run_service
    from gcs_bridge.transports.udp import parse_link

    profile = _load_profile(args.profile) if args.profile else {}

    def pick(name: str, default: object) -> object:
        value = getattr(args, name)
        return value if value is not None else profile.get(name, default)

    gcs_texts = args.gcs or profile.get("gcs", ["udpout:127.0.0.1:14550"])
    if not isinstance(gcs_texts, list):
        raise UsageError(f"gcs must be a list of links, got {gcs_texts!r}")
    gcs = [parse_link(_text("gcs", text)) for text in gcs_texts]
    vehicle_link = parse_link(_text("vehicle_link", pick("vehicle_link", "udpin:127.0.0.1:14560")))
    floor_rate = _number("floor_rate", pick("floor_rate", 50.0))
    sp_timeout_given = pick("setpoint_timeout", None)
    sp_timeout = _number("setpoint_timeout", sp_timeout_given) if sp_timeout_given is not None else None
    tlm_timeout = _number("telemetry_timeout", pick("telemetry_timeout", 0.3))
    system_id = _integer("system_id", pick("system_id", 1))
    for name, value, low, high in (("--floor-rate", floor_rate, 1.0, 2000.0),
                                   ("--setpoint-timeout", sp_timeout, 0.05, 10.0),
                                   ("--telemetry-timeout", tlm_timeout, 0.02, 5.0), ("--system-id", system_id, 1, 255)):
        if value is not None and not low <= value <= high:
            raise UsageError(f"{name} must be between {low:g} and {high:g}, got {value:g}")
    personality = _text("personality", pick("personality", "px4"))
    if personality not in ("px4", "ardusub"):
        raise UsageError(f"--personality must be px4 or ardusub, got {personality!r}")
    output = _text("output", pick("output", "hil"))
    if output not in ("hil", "do_set_actuator", "dronecan"):
        raise UsageError(f"--output must be hil, do_set_actuator or dronecan, got {output!r}")
    vehicle_path = args.vehicle or profile.get("vehicle")
    if not vehicle_path:
        raise UsageError("--vehicle is required (a file in configs/vehicles/)")
    params = load_vehicle(_text("vehicle", vehicle_path), _overrides(args))
    from gcs_bridge.core.assembly import build_vehicle

    build_vehicle(params)  # cross-section checks: one clear sentence before any socket opens
    can = _can_config(params, pick) if output == "dronecan" else None
    allowed = _allow_list(args.gcs_allow)
    origin = _origin(_text("origin", pick("origin", ",".join(map(str, PX4_SITL_ORIGIN)))))
    bridge = BridgeConfig(system_id=system_id, output=output, floor_rate_hz=floor_rate, origin=origin,
                          setpoint_timeout_s=sp_timeout, telemetry_timeout_s=tlm_timeout, gcs_allowed_systems=allowed,
                          personality=personality)
    config = ServiceConfig(gcs_links=tuple(gcs), vehicle_link=vehicle_link, bridge=bridge,
                           duration_s=args.duration, log_path=Path(args.log) if args.log else None, can=can,
                           zenoh=_zenoh_options(args, params), signing=_signing_options(args))
    _start_up_done()
    try:
        return asyncio.run(run_service(params, config))
    except OSError as exc:
        raise UsageError(f"cannot open a link: {exc.strerror or exc}") from None
    except Exception as exc:  # a zenoh link that cannot start says why in one sentence
        if type(exc).__name__ == "ZenohLinkError":
            raise UsageError(str(exc)) from None
        raise


def cmd_tune(args: argparse.Namespace) -> int:
    from gcs_bridge.tuning.command import TuneUsageError, run_tune

    try:
        return run_tune(args)
    except TuneUsageError as exc:
        raise UsageError(str(exc)) from None


SIGNING_KEY_ENV = "GCS_BRIDGE_SIGNING_KEY"


def _text(name: str, value: object) -> str:
    if not isinstance(value, str):
        raise UsageError(f"{name} must be a string, got {value!r}")
    return value


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UsageError(f"{name} must be a number, got {value!r}")
    return float(value)


def _integer(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise UsageError(f"{name} must be an integer, got {value!r}")
    return value


def _signing_options(args: argparse.Namespace) -> SigningOptions | None:
    """The GCS-link signing key from a file or the environment, never from the command line itself."""
    import os

    from gcs_bridge.service import SigningOptions
    from protocols.mavlink.signing import RAW_KEY_PREFIX, SignatureChecker, key_from_text, looks_like_raw_key

    text = None
    if args.signing_key_file:
        try:
            text = Path(args.signing_key_file).read_text()
        except OSError as exc:
            raise UsageError(f"{args.signing_key_file}: cannot read the signing key ({exc.strerror})") from None
    elif os.environ.get(SIGNING_KEY_ENV):
        text = os.environ[SIGNING_KEY_ENV]
    if text is None:
        if args.signing_state:
            raise UsageError("--signing-state needs a key (--signing-key-file or $" + SIGNING_KEY_ENV + ")")
        return None
    where = args.signing_key_file or "$" + SIGNING_KEY_ENV
    try:
        key = key_from_text(text)
    except ValueError as exc:
        raise UsageError(f"{where}: {exc}") from None
    if looks_like_raw_key(text):
        print(f"gcs-bridge: note: {where} holds 64 hex digits; they are a passphrase (hashed, as MAVProxy "
              f"does); write {RAW_KEY_PREFIX}<64 hex digits> for a raw key", file=sys.stderr)
    state_path = Path(args.signing_state) if args.signing_state else None
    state = None
    if state_path is not None and state_path.exists():
        import json

        try:
            state = json.loads(state_path.read_text())
            SignatureChecker.from_state(key, state)
        except (OSError, ValueError) as exc:
            raise UsageError(f"{state_path}: not a signing state file ({exc}); move it away to start "
                             "afresh") from None
    return SigningOptions(key=key, state_path=state_path, state=state)


def _origin(text: str) -> GeodeticOrigin:
    from gcs_bridge.model.geodesy import GeodeticOrigin

    try:
        latitude, longitude, altitude = (float(x) for x in text.split(","))
        return GeodeticOrigin(latitude, longitude, altitude)
    except ValueError as exc:
        detail = str(exc) if "origin" in str(exc) else f"expected LAT,LON,ALT in degrees and metres, got {text!r}"
        raise UsageError(f"--origin: {detail}") from None


def _allow_list(text: str | None) -> frozenset[int] | None:
    if not text:
        return None
    try:
        ids = frozenset(int(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--gcs-allow must be a comma-separated list of system ids, got {text!r}") from None
    if not ids or any(not 1 <= i <= 255 for i in ids):
        raise UsageError(f"--gcs-allow system ids must be 1..255, got {text!r}")
    return ids


def _zenoh_options(args: argparse.Namespace, params: VehicleParams) -> ZenohOptions | None:
    if not args.zenoh:
        return None
    from gcs_bridge.service import ZenohOptions
    from gcs_bridge.transports.zenoh_session import ZenohSessionError, settings_from_args
    from protocols.zenoh_schema import vehicle_name_from

    try:
        settings = settings_from_args(args)
        name = args.zenoh_name or vehicle_name_from(params.name)
    except (ZenohSessionError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if not 0.1 <= args.zenoh_rate <= 1000:
        raise UsageError(f"--zenoh-rate must be between 0.1 and 1000 Hz, got {args.zenoh_rate:g}")
    return ZenohOptions(vehicle_name=name, settings=settings, publish_rate_hz=args.zenoh_rate)


PROFILE_KEYS = {"vehicle", "gcs", "vehicle_link", "output", "personality", "origin", "floor_rate", "setpoint_timeout",
                "telemetry_timeout", "system_id", "can_interface", "can_channel", "can_bitrate", "can_node_id",
                "can_rate", "can_esc_timeout", "can_esc_nodes", "can_esc_periods"}


def _can_config(params: VehicleParams, pick: Pick) -> CanLinkConfig:
    """--output dronecan: the CAN bus and the ESC slots of the vehicle's thrusters."""
    from gcs_bridge.can_link import CanConfigError, CanLinkConfig, parse_can_bus
    from gcs_bridge.core.esc_health import EscHealthConfig

    if not params.thrusters:
        raise UsageError(f"--output dronecan needs a vehicle with [[thrusters]]; {params.name} has a wrench box")
    slots = tuple(t.esc_index for t in params.thrusters)
    bitrate = pick("can_bitrate", None)
    channel = pick("can_channel", None)
    esc_timeout = _number("can_esc_timeout", pick("can_esc_timeout", 1.2))
    esc_periods = _number("can_esc_periods", pick("can_esc_periods", 3.0))
    try:
        bus = parse_can_bus(_text("can_interface", pick("can_interface", "socketcan")),
                            None if channel is None else _text("can_channel", channel),
                            None if bitrate is None else _integer("can_bitrate", bitrate))
        if not (esc_timeout == 0 or 0.05 <= esc_timeout <= 60):
            raise CanConfigError(f"--can-esc-timeout must be 0 (no ESC feedback) or 0.05..60 s, got {esc_timeout:g}")
        if not (esc_periods == 0 or 1.5 <= esc_periods <= 100):
            raise CanConfigError(f"--can-esc-periods must be 0 (the timeout alone) or 1.5..100, got {esc_periods:g}")
        n_esc = max(slots) + 1
        nodes: list[int | None] = [None] * n_esc
        for t in params.thrusters:
            nodes[t.esc_index] = t.esc_node_id
        given = pick("can_esc_nodes", None)
        if given is not None:
            for slot, node in _esc_nodes(_text("can_esc_nodes", given), n_esc):
                nodes[slot] = node
        return CanLinkConfig(bus=bus, n_esc=n_esc, esc_of_thruster=slots, esc_node_ids=tuple(nodes),
                             node_id=_integer("can_node_id", pick("can_node_id", 10)),
                             max_rate_hz=_number("can_rate", pick("can_rate", 200.0)),
                             esc_feedback=esc_timeout > 0,
                             health=EscHealthConfig(silence_timeout_s=esc_timeout or 1.2,
                                                    silence_periods=esc_periods))
    except CanConfigError as exc:
        raise UsageError(str(exc)) from None


def _esc_nodes(text: str, n_esc: int) -> list[tuple[int, int]]:
    """``SLOT:NODE,...`` (e.g. ``0:20,1:21``) -> [(slot, node)]; raises CanConfigError naming the flag."""
    from gcs_bridge.can_link import CanConfigError

    pairs = []
    for item in text.split(","):
        slot_text, colon, node_text = item.strip().partition(":")
        try:
            slot, node = int(slot_text), int(node_text)
        except ValueError:
            slot = node = -1
        if not colon or not 0 <= slot < n_esc or not 1 <= node <= 127:
            raise CanConfigError(f"--can-esc-nodes {text!r} must be SLOT:NODE,... with ESC slots 0..{n_esc - 1} "
                                 "and DroneCAN node ids 1..127, e.g. 0:20,1:21")
        pairs.append((slot, node))
    return pairs


def _load_profile(path: str) -> dict[str, object]:
    import tomllib

    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise UsageError(f"{path}: no such profile") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: is not valid TOML ({exc})") from None
    table = data.get("bridge", {})
    unknown = sorted(set(data) - {"bridge"}) + sorted(set(table) - PROFILE_KEYS)
    if unknown:
        raise UsageError(f"{path}: {unknown[0]}: is not a known key of a bridge profile")
    return dict(table)


#: subcommands whose parsers live in their own (heavier) modules: loaded only when named, or for the full help
LAZY_SUBCOMMANDS = ("excite", "identify", "tune")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``command`` (the subcommand about to run) the subcommands of
    `LAZY_SUBCOMMANDS` other than it are left out, so that `gcs-bridge run` does not import the tuner."""
    parser = argparse.ArgumentParser(prog="gcs-bridge", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    paper = sub.add_parser("paper", help="reproduce the paper's simulations (Case 1/2, proposed/classical)")
    paper.add_argument("--out", default="out/paper", help="output directory (default: out/paper)")
    paper.add_argument("--vehicle", default=str(DEFAULT_PAPER_VEHICLE), help="vehicle file (default: AS500)")
    paper.add_argument("--file-gains", action="store_true",
                       help="the vehicle file's gains instead of the paper's printed (28)-(33)")
    paper.add_argument("--as-printed", action="store_true",
                       help="use the paper's printed buoyancy and r_B instead of assumptions A2/A3")
    paper.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a vehicle-file key, e.g. --set restoring.buoyancy_N=120.17")
    paper.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    paper.add_argument("--dt", type=float, default=1e-3, help="integration and control step, s (default 0.001)")
    paper.add_argument("--case2-scales-weight", action="store_true",
                       help="in Case 2 also halve the weight W (the buoyancy stays)")
    paper.add_argument("--check-step", action="store_true", help="rerun at dt/2 and report the difference")
    paper.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    paper.add_argument("--quiet", action="store_true", help="no progress bar")
    paper.set_defaults(func=cmd_paper)

    run = sub.add_parser("run", help="run the bridge: MAVLink GCS link(s) <-> controller <-> vehicle link")
    run.add_argument("--vehicle", help="vehicle file, e.g. configs/vehicles/bluerov2_heavy.toml")
    run.add_argument("--profile", help="TOML profile with a [bridge] table (configs/bridge/*.toml)")
    run.add_argument("--gcs", action="append", metavar="LINK",
                     help="GCS link, repeatable (default udpout:127.0.0.1:14550)")
    run.add_argument("--vehicle-link", metavar="LINK", help="vehicle link (default udpin:127.0.0.1:14560)")
    run.add_argument("--output", help="hil (HIL_ACTUATOR_CONTROLS, default), do_set_actuator (PX4 >= 1.14) or "
                     "dronecan (esc.RawCommand on a CAN bus)")
    run.add_argument("--can-interface", help="--output dronecan: python-can interface: socketcan (default), slcan, "
                     "socketcand, virtual, ...")
    run.add_argument("--can-channel", help="CAN channel: can0, vcan0, /dev/ttyACM0; socketcand HOST:PORT[:CHANNEL]")
    run.add_argument("--can-bitrate", type=int, help="CAN bitrate, bit/s, where the interface sets it (slcan)")
    run.add_argument("--can-node-id", type=int, help="the bridge's DroneCAN node id (10)")
    run.add_argument("--can-rate", type=float, help="RawCommand rate cap, Hz (200)")
    run.add_argument("--can-esc-timeout", type=float,
                     help="an ESC silent this long is failed whatever its Status period, and before its period "
                     "is known, s (1.2; 0 = ESCs send no esc.Status)")
    run.add_argument("--can-esc-periods", type=float,
                     help="an ESC that missed this many of its own esc.Status periods is failed (3; at least "
                     "0.15 s; 0 = --can-esc-timeout alone)")
    run.add_argument("--can-esc-nodes", metavar="SLOT:NODE,...",
                     help="bind ESC slots to DroneCAN node ids (e.g. 0:20,1:21; overrides the vehicle file's "
                     "esc_node_id); esc.Status from any other node is ignored. Unbound slots learn their node "
                     "from the first esc.Status")
    run.add_argument("--floor-rate", type=float, help="re-send actuator commands at least this often, Hz (50)")
    run.add_argument("--personality", help="the autopilot the bridge presents itself as to ground stations: px4 "
                     "(default; PX4 modes, OFFBOARD) or ardusub (ArduPilot modes by vehicle kind: ArduSub GUIDED "
                     "for an ROV, Rover for boats and hovercraft, Blimp for airships)")
    run.add_argument("--setpoint-timeout", type=float,
                     help="setpoint stream timeout, s (px4 1.0, ardusub 3.0 as ArduSub's GUIDED)")
    run.add_argument("--telemetry-timeout", type=float, help="vehicle telemetry timeout, s (0.3)")
    run.add_argument("--system-id", type=int, help="MAVLink system id (1)")
    run.add_argument("--origin", metavar="LAT,LON,ALT", help="geodetic origin of the vehicle's local frame: "
                     "GLOBAL_POSITION_INT and HOME_POSITION (default PX4 SITL's 47.397742,8.545594,488)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a vehicle-file key")
    run.add_argument("--duration", type=float, help="stop after this many seconds")
    run.add_argument("--log", help="write every control step to this CSV file")
    run.add_argument("--gcs-allow", metavar="IDS", help="accept setpoints, commands and PARAM_SET only from these "
                     "GCS system ids, e.g. 255,245")
    run.add_argument("--signing-key-file", metavar="FILE", help="MAVLink 2 signing on the GCS link with the key "
                     "in FILE: a passphrase, hashed as MAVProxy does (make one with tools/signing_key.py), or "
                     f"hex:<64 hex digits> for a raw key; or set ${SIGNING_KEY_ENV}")
    run.add_argument("--signing-state", metavar="FILE",
                     help="keep the replay-protection timestamps here across restarts and crashes "
                     "(written every few seconds and on every new stream)")
    run.add_argument("--zenoh", action="store_true", help="publish state and take setpoints on zenoh (docs/zenoh.md)")
    run.add_argument("--zenoh-name", help="vehicle name in the zenoh key space (default: from the vehicle file)")
    run.add_argument("--zenoh-rate", type=float, default=50.0, help="zenoh publish rate, Hz (50)")
    from gcs_bridge.transports.zenoh_session import add_zenoh_arguments

    add_zenoh_arguments(run)
    run.set_defaults(func=cmd_run, as_printed=False)

    if command in LAZY_SUBCOMMANDS:
        wanted: tuple[str, ...] = (command,)
    elif command is not None and command in sub.choices:
        wanted = ()
    else:                   # no subcommand or an unknown one: argparse's message lists them all
        wanted = LAZY_SUBCOMMANDS
    if "excite" in wanted:
        from gcs_bridge.excite import add_excite_parser

        add_excite_parser(sub)
    if "identify" in wanted:
        from gcs_bridge.identify import add_identify_parser

        add_identify_parser(sub)
    if "tune" in wanted:
        from gcs_bridge.tuning.command import add_tune_arguments

        tune = sub.add_parser("tune", help="tune the gains by differential evolution over the sampled loop "
                              "(docs/tuning.md)")
        add_tune_arguments(tune)
        tune.set_defaults(func=cmd_tune)
    return parser


def _subcommand(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


#: whether the garbage collector was on when `main` began (it is off for the start-up, then back as found)
_collect_after_start_up = True


def _start_up_done() -> None:
    """The collector back on, as `main` found it: the start-up is over (from here on objects die)."""
    if _collect_after_start_up:
        gc.enable()


def main(argv: Sequence[str] | None = None) -> int:
    global _collect_after_start_up
    # the start-up (imports, parser, vehicle set-up) builds ~10^5 objects that all stay alive: the ~100
    # collections they would trigger find nothing to free
    _collect_after_start_up = gc.isenabled()
    gc.disable()
    try:
        from gcs_bridge.model import VehicleFileError
        from gcs_bridge.transports.udp import LinkError

        words = sys.argv[1:] if argv is None else list(argv)
        parser = build_parser(_subcommand(words))
        args = parser.parse_args(words)
        if args.func is not cmd_run:        # `run` turns it on once its set-up is done, before its loop
            _start_up_done()
        try:
            return int(args.func(args))
        except (UsageError, VehicleFileError, LinkError) as exc:
            print(f"gcs-bridge: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("gcs-bridge: interrupted", file=sys.stderr)
            return 130
    finally:
        _start_up_done()


if __name__ == "__main__":
    sys.exit(main())
