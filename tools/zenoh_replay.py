"""Look at, plot or re-publish a recording of `tools/zenoh_record.py`.

    python tools/zenoh_replay.py run.zrec                          # per key: samples, rate, decode errors
    python tools/zenoh_replay.py run.zrec --print                  # every sample, decoded
    python tools/zenoh_replay.py run.zrec --plot out/run.png       # ν and ν_d (and truth ν) per vehicle
    python tools/zenoh_replay.py run.zrec --republish --speed 2 --zenoh-connect tcp/127.0.0.1:7447

``--republish`` puts every sample back on its key with the recorded spacing (divided by ``--speed``),
so `tools/fleet.py` and other subscribers can be run against a past session. Samples whose key is a
bridge's ``cmd/velocity`` are skipped unless ``--include-commands`` (a replay must not drive a vehicle
by accident).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from zenoh_record import Record, RecordingError, read_recording  # noqa: E402

from protocols import zenoh_schema as zs  # noqa: E402


def summary(records: Iterable[Record]) -> list[str]:
    """One line per key: samples, mean rate over its span, payloads that do not decode."""
    stats: dict[str, list[float]] = defaultdict(lambda: [0, math.inf, -math.inf, 0])
    for r in records:
        s = stats[r.key]
        s[0] += 1
        s[1], s[2] = min(s[1], r.t_s), max(s[2], r.t_s)
        try:
            zs.decode(r.payload)
        except zs.SchemaError:
            s[3] += 1
    lines = [f"{'KEY':40s} {'SAMPLES':>8s} {'RATE_HZ':>8s} {'UNDECODED':>9s}"]
    for key in sorted(stats):
        n, t0, t1, bad = stats[key]
        rate = (n - 1) / (t1 - t0) if n > 1 and t1 > t0 else 0.0
        lines.append(f"{key:40s} {int(n):8d} {rate:8.1f} {int(bad):9d}")
    return lines


def describe(record: Record) -> str:
    try:
        payload = zs.decode(record.payload)
    except zs.SchemaError as exc:
        return f"{record.t_s:10.4f} {record.key}  <{len(record.payload)} bytes: {exc}>"
    return f"{record.t_s:10.4f} {record.key}  {payload}"


@dataclass
class VehicleSeries:
    """Time series of one vehicle from a recording (lists of (t, 6-vector))."""

    nu: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    nu_d: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    truth_nu: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)


def series(records: Iterable[Record]) -> dict[str, VehicleSeries]:
    out: dict[str, VehicleSeries] = defaultdict(VehicleSeries)
    for r in records:
        try:
            _, vehicle, _ = zs.parse_key(r.key)
            payload = zs.decode(r.payload)
        except zs.SchemaError:
            continue
        if isinstance(payload, zs.State):
            out[vehicle].nu.append((r.t_s, payload.nu))
        elif isinstance(payload, zs.Setpoint):
            out[vehicle].nu_d.append((r.t_s, payload.nu_d))
        elif isinstance(payload, zs.Truth):
            out[vehicle].truth_nu.append((r.t_s, payload.nu))
    return dict(out)


def plot(data: dict[str, VehicleSeries], path: str | Path) -> None:
    """ν (bridge), ν_d and, if recorded, truth ν, one column per vehicle, one row per DOF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted(data) or ["(none)"]
    fig, axes = plt.subplots(6, len(names), figsize=(4.5 * len(names), 11), sharex="col", squeeze=False)
    labels = ("u m/s", "v m/s", "w m/s", "p rad/s", "q rad/s", "r rad/s")
    for col, name in enumerate(names):
        s = data.get(name, VehicleSeries())
        for dof in range(6):
            ax = axes[dof][col]
            for points, style, label in ((s.nu_d, "--", "ν_d"), (s.nu, "-", "ν (bridge)"),
                                         (s.truth_nu, ":", "ν (truth)")):
                if points:
                    ax.plot([t for t, _ in points], [v[dof] for _, v in points], style, label=label, lw=1)
            ax.set_ylabel(labels[dof])
            ax.grid(alpha=0.3)
        axes[0][col].set_title(name)
        axes[0][col].legend(fontsize=7, loc="upper right")
        axes[5][col].set_xlabel("t since recording start, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def republish(session, records: Iterable[Record], speed: float = 1.0, include_commands: bool = False,  # type: ignore[no-untyped-def]
              stop: threading.Event | None = None) -> int:
    """Put each record back on its key, keeping the recorded spacing / speed; returns how many."""
    stop = stop or threading.Event()
    start, first, n = time.monotonic(), None, 0
    for r in records:
        if not include_commands and r.key.endswith("/" + zs.CMD_VELOCITY_TOPIC):
            continue
        first = r.t_s if first is None else first
        delay = start + (r.t_s - first) / speed - time.monotonic()
        if delay > 0 and stop.wait(delay):
            break
        if stop.is_set():
            break
        session.put(r.key, r.payload)
        n += 1
    return n


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="zenoh_replay", description=__doc__.splitlines()[0])
    parser.add_argument("recording")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--print", action="store_true", help="print every sample, decoded")
    mode.add_argument("--plot", metavar="PNG", help="plot ν, ν_d (and truth ν) per vehicle to this file")
    mode.add_argument("--republish", action="store_true", help="put the samples back on zenoh")
    parser.add_argument("--speed", type=float, default=1.0, help="replay speed factor for --republish (1)")
    parser.add_argument("--include-commands", action="store_true", help="also re-publish cmd/velocity samples")
    from gcs_bridge.transports.zenoh_session import (
        ZenohSessionError,
        add_zenoh_arguments,
        open_session,
        settings_from_args,
    )

    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    if args.speed <= 0:
        print("zenoh_replay: --speed must be positive", file=sys.stderr)
        return 2
    try:
        _, records = read_recording(args.recording)
    except RecordingError as exc:
        print(f"zenoh_replay: {exc}", file=sys.stderr)
        return 2
    if args.print:
        for r in records:
            print(describe(r))
    elif args.plot:
        plot(series(records), args.plot)
        print(f"zenoh_replay: wrote {args.plot}", file=sys.stderr)
    elif args.republish:
        try:
            session = open_session(settings_from_args(args))
        except ZenohSessionError as exc:
            print(f"zenoh_replay: {exc}", file=sys.stderr)
            return 2
        try:
            n = republish(session, records, args.speed, args.include_commands)
        except KeyboardInterrupt:
            n = -1
        finally:
            session.close()
        print(f"zenoh_replay: re-published {n} samples", file=sys.stderr)
    else:
        print("\n".join(summary(records)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
