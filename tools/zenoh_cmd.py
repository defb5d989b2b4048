"""Stream a body-twist setpoint to one bridge over zenoh (``gcs_bridge/<vehicle>/cmd/velocity``).

    python tools/zenoh_cmd.py --vehicle rov1 --twist 0.3 0 0 0 0 0.1 --rate 20 --duration 10 \
        --zenoh-connect tcp/127.0.0.1:7447
    python tools/zenoh_cmd.py --vehicle rov1 --twist 0.3 - - - - 0.1 ...   # '-': component not set (held)

Components in m/s and rad/s, body FRD, Fossen order u v w p q r. The bridge applies its MAVLink
validation, MAX_* clamps and setpoint timeout; a MAVLink GCS that is streaming has priority
(docs/zenoh.md "Arbitration"). Stops after ``--duration`` or at Ctrl-C; the bridge then ramps to zero
after its setpoint timeout.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocols import zenoh_schema as zs  # noqa: E402


class VelocityCommander:
    """Puts CmdVelocity samples for one vehicle from one source, numbering them."""

    def __init__(self, session, vehicle: str, source_id: str) -> None:  # type: ignore[no-untyped-def]
        import zenoh

        zs.pack_cmd_velocity(0, 0, source_id, (None,) * 6)          # validate the source id now
        self.key = zs.bridge_key(vehicle, zs.CMD_VELOCITY_TOPIC)
        self.source_id = source_id
        self.seq = 0
        self._publisher = session.declare_publisher(self.key, priority=zenoh.Priority.INTERACTIVE_HIGH,
                                                    express=True)

    def send(self, twist: Sequence[float | None], time_usec: int = 0) -> None:
        self._publisher.put(zs.pack_cmd_velocity(self.seq, time_usec, self.source_id, tuple(twist)))
        self.seq = (self.seq + 1) & 0xFFFFFFFF

    def close(self) -> None:
        self._publisher.undeclare()


def _component(text: str) -> float | None:
    return None if text in ("-", "none", "None") else float(text)


def main(argv: Sequence[str] | None = None) -> int:
    from gcs_bridge.transports.zenoh_session import (
        ZenohSessionError,
        add_zenoh_arguments,
        open_session,
        settings_from_args,
    )

    parser = argparse.ArgumentParser(prog="zenoh_cmd", description=__doc__.splitlines()[0])
    add_zenoh_arguments(parser)
    parser.add_argument("--vehicle", required=True, help="the bridge's zenoh vehicle name")
    parser.add_argument("--twist", nargs=6, required=True, metavar=("U", "V", "W", "P", "Q", "R"),
                        help="m/s and rad/s; '-' leaves a component unset")
    parser.add_argument("--rate", type=float, default=20.0, help="Hz (20)")
    parser.add_argument("--duration", type=float, default=10.0, help="s (10)")
    parser.add_argument("--source", default="zenoh_cmd", help="source id, at most 16 of A-Z a-z 0-9 _ . : -")
    args = parser.parse_args(argv)
    try:
        twist = tuple(_component(t) for t in args.twist)
    except ValueError:
        print("zenoh_cmd: --twist takes six numbers or '-'", file=sys.stderr)
        return 2
    if args.rate <= 0:
        print("zenoh_cmd: --rate must be positive", file=sys.stderr)
        return 2
    try:
        session = open_session(settings_from_args(args))
        commander = VelocityCommander(session, args.vehicle, args.source)
    except (ZenohSessionError, zs.SchemaError) as exc:
        print(f"zenoh_cmd: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    end = time.monotonic() + args.duration
    try:
        while time.monotonic() < end and not stop.wait(1.0 / args.rate):
            commander.send(twist, time_usec=int(time.time() * 1e6))
    except KeyboardInterrupt:
        pass
    finally:
        commander.close()
        session.close()
    print(f"zenoh_cmd: sent {commander.seq} commands to {commander.key}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
