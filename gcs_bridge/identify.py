"""`gcs-bridge identify`: step logs + base vehicle file -> identified vehicle file and report (the shell:
files in and out; the estimate is `gcs_bridge.identification`).

Bad input (a missing or malformed log, a log of another vehicle, a base file error, logs that identify
nothing) gets one sentence and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from gcs_bridge.model import VehicleFileError, load_vehicle

PROG = "gcs-bridge identify"


class _Refused(Exception):
    """One sentence for the person at the keyboard."""


def add_identify_parser(sub: Any) -> None:
    p = sub.add_parser("identify", help="identify added mass, damping and restoring terms from step logs "
                       "(docs/identification.md)")
    p.add_argument("--log", nargs="+", required=True, metavar="FILE",
                   help="step logs written by `gcs-bridge run --log` while `gcs-bridge excite` flew")
    p.add_argument("--vehicle", required=True, metavar="BASE.toml", help="the base vehicle file (geometry, "
                   "rigid body, thrusters; its model terms are the starting values)")
    p.add_argument("--out", required=True, metavar="NEW.toml", help="the identified vehicle file to write")
    p.add_argument("--validate", nargs="+", metavar="FILE", help="held-out logs for the validation (default: the "
                   "last --holdout of each --log)")
    p.add_argument("--holdout", type=float, default=None, metavar="FRACTION",
                   help="fraction of each log's duration held out for validation, from its end (default 0.15 "
                   "without --validate, 0 with it): excite flies its all-DOF validation manoeuvre last")
    p.add_argument("--report", metavar="DIR", help="report directory (default: NEW's name + _identification/)")
    p.add_argument("--cutoff", type=float, default=2.0, metavar="HZ", help="low-pass cutoff of the filtered "
                   "regressor, Hz (default 2)")
    p.add_argument("--max-uncertainty", type=float, default=0.05, metavar="F",
                   help="a term whose 95 %% interval leaves more than this share of its DOF's wrench uncertain "
                   "stays at its base value (default 0.05)")
    p.add_argument("--thruster-lag", type=float, metavar="S", help="the thrusters' first-order lag, s, when known "
                   "(default: fitted from the logs over 0..0.2 s)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=cmd_identify)


def _read_logs(paths: list[str], dofs: tuple[str, ...]) -> list[Any]:
    from gcs_bridge.identification.flight_log import parse_flight_log

    logs = []
    for path in paths:
        try:
            with open(path, newline="") as f:
                logs.append(parse_flight_log(f, path, dofs))
        except FileNotFoundError:
            raise _Refused(f"{path}: no such log") from None
        except OSError as exc:
            raise _Refused(f"{path}: cannot be read ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise _Refused(f"{path}: is not a text (CSV) log") from None
    return logs


def cmd_identify(args: argparse.Namespace) -> int:
    try:
        return _identify(args)
    except (_Refused, VehicleFileError) as exc:
        print(f"gcs-bridge: {exc}", file=sys.stderr)
        return 2


def _identify(args: argparse.Namespace) -> int:
    from gcs_bridge.identification.estimator import IdentificationError, IdentificationOptions, identify
    from gcs_bridge.identification.flight_log import FlightLogError
    from gcs_bridge.identification.report import estimate_table, fit_table, write_report
    from gcs_bridge.identification.terms import overrides_for
    from gcs_bridge.identification.validation import split_holdout, validate
    from gcs_bridge.identification.vehicle_toml import identified_vehicle_text
    from gcs_bridge.model.vehicle_file import parse_vehicle

    holdout = args.holdout if args.holdout is not None else (0.0 if args.validate else 0.15)
    if not 0.0 <= holdout < 0.9:
        raise _Refused(f"--holdout must be in [0, 0.9), got {holdout:g}")
    if not args.cutoff > 0:
        raise _Refused(f"--cutoff must be a positive frequency, got {args.cutoff:g}")
    if not 0 < args.max_uncertainty < 1:
        raise _Refused(f"--max-uncertainty must be in (0, 1), got {args.max_uncertainty:g}")
    if args.thruster_lag is not None and not 0 <= args.thruster_lag <= 2:
        raise _Refused(f"--thruster-lag must be in 0..2 s, got {args.thruster_lag:g}")
    base = load_vehicle(args.vehicle)
    try:
        base_text = Path(args.vehicle).read_text()
        logs = _read_logs(args.log, base.dofs)
        held_out = _read_logs(args.validate, base.dofs) if args.validate else []
        estimation = []
        for log in logs:
            part, rest = split_holdout(log, holdout)
            estimation.append(part)
            if rest is not None:
                held_out.append(rest)
        options = IdentificationOptions(cutoff_hz=args.cutoff, max_uncertainty=args.max_uncertainty)
        if args.thruster_lag is not None:
            options = dataclasses.replace(options, lag_grid_s=(args.thruster_lag,))
        result = identify(base, estimation, options)
        try:
            text = identified_vehicle_text(base_text, result, [Path(p).name for p in args.log])
        except (ValueError, VehicleFileError) as exc:
            raise _Refused(f"the identified values make no valid vehicle ({exc}); fly the excitation again") from None
        import tomllib

        identified = parse_vehicle(tomllib.loads(text), args.out)
        fits = {}
        if held_out:
            base_model, new_model = base.model(), identified.model()
            fits = {"base file": validate(base_model, held_out, result.actuator, 2.0),
                    "identified": validate(new_model, held_out, result.actuator, 2.0)}
    except (FlightLogError, IdentificationError) as exc:
        raise _Refused(str(exc)) from None
    out = Path(args.out)
    report_dir = Path(args.report) if args.report else out.with_name(out.stem + "_identification")
    try:
        out.write_text(text)
        source = (", ".join(args.validate) if args.validate else
                  f"the last {100 * holdout:.0f} % of each log" if holdout > 0 else "none")
        report = write_report(report_dir, result, fits, str(out), source, figures=not args.no_figures)
    except OSError as exc:
        raise _Refused(f"cannot write {exc.filename} ({exc.strerror})") from None
    print("\n".join(estimate_table(result)))
    if fits:
        print()
        print("\n".join(fit_table(base.dofs, fits)))
    changed = overrides_for(base, result.values())
    print(f"\n{PROG}: {sum(e.identified for e in result.estimates)} of {len(result.estimates)} terms identified "
          f"({len(changed)} keys written) from {result.samples} samples; actuator lag {result.actuator.lag_s:g} s, "
          f"delay {result.actuator.delay_samples:g} samples; wrote {out} and {report}", file=sys.stderr)
    return 0


__all__ = ["add_identify_parser", "cmd_identify"]
