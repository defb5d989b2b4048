"""Live fleet view: every bridge on the zenoh network, one row each, refreshed in place.

    python tools/fleet.py --zenoh-connect tcp/127.0.0.1:7447            # peer through a router
    python tools/fleet.py --zenoh-mode client --zenoh-connect tcp/10.0.0.1:7447 --rate 5
    python tools/fleet.py --zenoh-connect tcp/127.0.0.1:7447 --once 2   # collect 2 s, print once, exit

Subscribes to ``gcs_bridge/*/status``, ``gcs_bridge/*/state`` and ``gcs_bridge/*/setpoint``. Columns:
armed, mode, setpoint source, tracking error |ν_d − ν| (2-norm over the DOFs both carry; m/s and rad/s
mixed, as a quick health number), link health (vehicle telemetry, live setpoint streams, telemetry
age), failsafes, failed thrusters (vehicle-file indices), and the age of the last message. A vehicle
silent for ``--stale`` s is marked STALE; after ``--remove`` s it leaves the table.

The table is built by pure functions (`FleetModel`, `build_table`) that the tests call directly.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocols import zenoh_schema as zs  # noqa: E402

TOPICS = ("status", "state", "setpoint")
CLEAR = "\x1b[H\x1b[2J"         # cursor home, clear screen: the table is redrawn in place
HEADER = ("VEHICLE", "ARMED", "MODE", "SOURCE", "|nu_d-nu|", "LINK", "FAILSAFE", "FAILED", "AGE")


@dataclass
class VehicleView:
    """What the fleet view knows about one vehicle (latest payload per topic)."""

    name: str
    last_seen_s: float
    status: zs.Status | None = None
    state: zs.State | None = None
    setpoint: zs.Setpoint | None = None


@dataclass
class FleetModel:
    """Latest status/state/setpoint per vehicle; `ingest` takes raw samples, never raises."""

    stale_after_s: float = 3.0
    remove_after_s: float = 10.0
    vehicles: dict[str, VehicleView] = field(default_factory=dict)
    malformed: int = 0
    last_error: str = ""

    def ingest(self, key: str, payload: bytes, now: float) -> bool:
        """One sample from zenoh; False (counted) if it is not a valid payload of the key space."""
        try:
            root, vehicle, topic = zs.parse_key(key)
            if root != zs.BRIDGE_ROOT or topic not in TOPICS:
                raise zs.SchemaError(f"{key} is not a fleet topic")
            decoded = zs.decode(payload, zs.TOPIC_PAYLOAD[topic])
        except zs.SchemaError as exc:
            self.malformed += 1
            self.last_error = f"{key}: {exc}"
            return False
        self.update(vehicle, decoded, now)
        return True

    def update(self, vehicle: str, payload: zs.Payload, now: float) -> None:
        view = self.vehicles.get(vehicle)
        if view is None:
            view = self.vehicles[vehicle] = VehicleView(vehicle, now)
        view.last_seen_s = now
        if isinstance(payload, zs.Status):
            view.status = payload
        elif isinstance(payload, zs.State):
            view.state = payload
        elif isinstance(payload, zs.Setpoint):
            view.setpoint = payload

    def prune(self, now: float) -> list[str]:
        """Forget vehicles silent for longer than ``remove_after_s``; returns their names."""
        gone = [n for n, v in self.vehicles.items() if now - v.last_seen_s > self.remove_after_s]
        for name in gone:
            del self.vehicles[name]
        return gone

    def table(self, now: float) -> list[str]:
        self.prune(now)
        return build_table(self.vehicles.values(), now, self.stale_after_s)


def tracking_error(state: zs.State | None, setpoint: zs.Setpoint | None) -> float | None:
    """|ν_d − ν| over the DOFs both messages carry (finite in both); None if there are none."""
    if state is None or setpoint is None:
        return None
    mask = state.dof_mask & setpoint.dof_mask
    terms = [(d - v) ** 2 for i, (d, v) in enumerate(zip(setpoint.nu_d, state.nu, strict=False))
             if mask >> i & 1 and math.isfinite(d) and math.isfinite(v)]
    return math.sqrt(sum(terms)) if terms else None


def _bits(mask: int) -> list[int]:
    return [i for i in range(zs.MAX_THRUSTERS) if mask >> i & 1]


def _failsafe_text(failsafe: int) -> str:
    names = [(zs.Failsafe.NO_TELEMETRY_YET, "no-tlm"), (zs.Failsafe.TELEMETRY_LOST, "TLM-LOST"),
             (zs.Failsafe.SETPOINT_LOST, "sp-lost"), (zs.Failsafe.THRUSTER_FAILED, "thr-fail"),
             (zs.Failsafe.DOF_UNREACHABLE, "DOF-LOST")]
    return ",".join(text for bit, text in names if failsafe & bit) or "-"


def _link_text(status: zs.Status) -> str:
    parts = ["veh" if status.link & zs.LinkFlags.VEHICLE else "VEH-DOWN"]
    if status.link & zs.LinkFlags.MAVLINK_SETPOINTS:
        parts.append("mav")
    if status.link & zs.LinkFlags.ZENOH_SETPOINTS:
        parts.append("zen")
    age = status.telemetry_age_s
    if math.isfinite(age):
        parts.append(f"{age * 1e3:.0f}ms")
    return " ".join(parts)


def vehicle_row(view: VehicleView, now: float, stale_after_s: float) -> tuple[str, ...]:
    """The cells of one vehicle's row (strings, HEADER order)."""
    s = view.status
    age = now - view.last_seen_s
    age_text = f"{age:.1f}s" + (" STALE" if age > stale_after_s else "")
    err = tracking_error(view.state, view.setpoint)
    err_text = "-" if err is None else f"{err:.3f}"
    if s is None:
        return (view.name, "?", "?", "?", err_text, "?", "?", "?", age_text)
    source = s.active_source.name.lower()
    if view.setpoint is not None and view.setpoint.source_id and s.active_source is zs.SetpointSource.ZENOH:
        source = f"zenoh:{view.setpoint.source_id}"
    failed = ",".join(str(i) for i in _bits(s.failed_mask)) or "-"
    return (view.name, "ARMED" if s.armed else "disarmed", s.mode.name.lower(), source, err_text, _link_text(s),
            _failsafe_text(s.failsafe), failed, age_text)


def build_table(views: Iterable[VehicleView], now: float, stale_after_s: float = 3.0) -> list[str]:
    """Aligned text lines: a header and one row per vehicle, sorted by name."""
    rows = [HEADER, *(vehicle_row(v, now, stale_after_s) for v in sorted(views, key=lambda v: v.name))]
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    if len(rows) == 1:
        lines.append("(no vehicles yet)")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    from gcs_bridge.transports.zenoh_session import (
        ZenohSessionError,
        add_zenoh_arguments,
        open_session,
        settings_from_args,
    )

    parser = argparse.ArgumentParser(prog="fleet", description=__doc__.splitlines()[0])
    add_zenoh_arguments(parser)
    parser.add_argument("--rate", type=float, default=2.0, help="table refreshes per second (2)")
    parser.add_argument("--stale", type=float, default=3.0, help="mark a vehicle STALE after this many s (3)")
    parser.add_argument("--remove", type=float, default=10.0, help="drop a vehicle after this many s (10)")
    parser.add_argument("--once", type=float, metavar="S", help="collect for S seconds, print the table once, exit")
    parser.add_argument("--no-ansi", action="store_true", help="print tables one after another, no redraw")
    args = parser.parse_args(argv)
    if args.rate <= 0 or args.stale <= 0 or args.remove < args.stale:
        print("fleet: --rate and --stale must be positive and --remove at least --stale", file=sys.stderr)
        return 2
    try:
        session = open_session(settings_from_args(args))
    except ZenohSessionError as exc:
        print(f"fleet: {exc}", file=sys.stderr)
        return 2
    model = FleetModel(args.stale, args.remove)
    lock = threading.Lock()

    def on_sample(sample) -> None:  # type: ignore[no-untyped-def]
        data = sample.payload.to_bytes()
        with lock:
            model.ingest(str(sample.key_expr), data, time.monotonic())

    subscribers = [session.declare_subscriber(zs.bridge_key("*", topic), on_sample) for topic in TOPICS]
    stop = threading.Event()
    try:
        if args.once is not None:
            stop.wait(args.once)
            with lock:
                print("\n".join(model.table(time.monotonic())))
            return 0
        while not stop.wait(1.0 / args.rate):
            with lock:
                lines = model.table(time.monotonic())
                note = f"malformed samples: {model.malformed} (last: {model.last_error})" if model.malformed else ""
            text = "\n".join([*lines, "", note] if note else lines)
            sys.stdout.write(text + "\n\n" if args.no_ansi else CLEAR + text + "\n")
            sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    finally:
        for sub in subscribers:
            sub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
