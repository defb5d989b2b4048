"""`gcs-bridge tune`: the shell around the search — arguments, clock, progress bar, output files.

    gcs-bridge tune --vehicle configs/vehicles/bluerov2_heavy.toml --law both --seed 0 --out out/tune

Writes into ``--out``: ``gains.toml`` (a vehicle-file fragment: the ``[controller.<law>]`` tables),
``gains.parm`` (the PARAMs a GCS sets live, ``NAME VALUE`` per line as MAVProxy's ``param load`` reads),
``report.md`` with ``convergence.png`` / ``convergence.csv`` and ``heldout.png``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from gcs_bridge.model import VehicleParams, load_vehicle
from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.tuning.objective import CASES, SettlingTarget, TuningProblem, Weights, training_profiles
from gcs_bridge.tuning.profiles import MixedProfile, PaperProfile
from gcs_bridge.tuning.sampled_loop import LoopTiming

if TYPE_CHECKING:   # scipy.optimize loads in a second: not on every `gcs-bridge run`, which builds this parser
    from gcs_bridge.tuning.search import Progress, TuningResult

LAWS = ("transformed", "classical")
#: seeds of the held-out profiles in the report (the search trains on seeds from 0)
HELD_OUT_SEEDS = (100, 101)


class TuneUsageError(ValueError):
    """A person's mistake on the tune command line; the message is one sentence."""


def add_tune_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicle", required=True, help="vehicle file whose gains are tuned")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a vehicle-file key for the tuning, e.g. the wrench box the vehicle runs with")
    parser.add_argument("--law", default="both", choices=(*LAWS, "both"), help="which law to tune (both)")
    parser.add_argument("--cases", default=",".join(CASES),
                        help=f"truth plants the objective averages over, comma-separated from {', '.join(CASES)} "
                        "(default: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the search (0)")
    parser.add_argument("--budget", type=int, default=20, help="generations of differential evolution (20)")
    parser.add_argument("--popsize", type=int, default=3, help="gain sets per generation = popsize x 3n (3)")
    parser.add_argument("--profiles", type=int, default=1, help="training profiles, seeds 0.. (1)")
    parser.add_argument("--profile", default="mixed", choices=("mixed", "paper", "both"),
                        help="mixed: random held twists then a multisine; paper: eq. (27), 6-DOF vehicles; "
                        "both: eq. (27) and the mixed ones")
    parser.add_argument("--duration", type=float, default=12.0, help="seconds per training profile (12)")
    parser.add_argument("--amplitude", type=float, default=0.5,
                        help="mixed profiles: steps and sines up to this fraction of max_twist (0.5); lower it "
                        "for a vehicle whose thrusters saturate there, or the search tunes for saturation")
    parser.add_argument("--rate", type=float, default=100.0, help="the bridge's control rate, Hz (100)")
    parser.add_argument("--delay", type=_delay_samples, default=1, metavar="SAMPLES",
                        help="command delay, samples: 1 a real-time link, 0 lockstep, more a busy computer (1)")
    parser.add_argument("--thruster-time-constant", type=float, default=0.05, help="thruster lag, s (0.05)")
    parser.add_argument("--setpoint-rate", type=float, default=20.0, help="GCS setpoint rate, Hz (20)")
    parser.add_argument("--substeps", type=int, default=2, help="RK4 plant steps per control period (2)")
    parser.add_argument("--w-error", type=float, default=Weights.error, help="weight of the tracking term")
    parser.add_argument("--w-effort", type=float, default=Weights.effort, help="weight of the effort term")
    parser.add_argument("--w-chatter", type=float, default=Weights.chatter, help="weight of the chatter term")
    parser.add_argument("--w-saturation", type=float, default=Weights.saturation,
                        help="weight of the time-in-saturation term")
    parser.add_argument("--w-settling", type=float, default=Weights.settling,
                        help="weight of the settling term (linearised sampled loop: settling time and damping)")
    parser.add_argument("--settling-time", type=float, default=SettlingTarget.time_s,
                        help="settling term: 2 %% settling time the slowest mode should reach, s "
                        f"({SettlingTarget.time_s:g})")
    parser.add_argument("--min-damping", type=float, default=SettlingTarget.damping_ratio,
                        help="settling term: damping ratio every mode should reach "
                        f"({SettlingTarget.damping_ratio:g})")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--jobs", type=int, default=2, help="with --law both: tune the laws in this many "
                        "processes at once (2: one per core)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")



def _delay_samples(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 100:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of samples from 0 to 100")
    return value

def _problem(params: VehicleParams, law: str, args: argparse.Namespace) -> TuningProblem:
    names = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in names if c not in CASES]
    if unknown or not names:
        raise TuneUsageError(f"--cases: {', '.join(unknown) or 'none given'}: choose from {', '.join(CASES)}")
    for flag, value, low, high in (("--budget", args.budget, 1, 10_000), ("--popsize", args.popsize, 1, 100),
                                   ("--profiles", args.profiles, 1, 20), ("--substeps", args.substeps, 1, 50)):
        if not low <= value <= high:
            raise TuneUsageError(f"{flag} must be between {low} and {high}, got {value}")
    for flag, value in (("--rate", args.rate), ("--setpoint-rate", args.setpoint_rate), ("--duration", args.duration)):
        if not (np.isfinite(value) and value > 0):
            raise TuneUsageError(f"{flag} must be a positive number, got {value:g}")
    if not 0 < args.amplitude <= 1:
        raise TuneUsageError(f"--amplitude must be in (0, 1], got {args.amplitude:g}")
    if args.setpoint_rate > args.rate:
        raise TuneUsageError("--setpoint-rate cannot be above --rate")
    if not args.thruster_time_constant >= 0:
        raise TuneUsageError("--thruster-time-constant must be >= 0")
    weights = Weights(args.w_error, args.w_effort, args.w_chatter, args.w_saturation, args.w_settling)
    if min(vars(weights).values()) < 0:
        raise TuneUsageError("the --w-* weights must be >= 0")
    if not (np.isfinite(args.settling_time) and args.settling_time > 0):
        raise TuneUsageError(f"--settling-time must be a positive number, got {args.settling_time:g}")
    if not 0 < args.min_damping <= 1:
        raise TuneUsageError(f"--min-damping must be in (0, 1], got {args.min_damping:g}")
    target = SettlingTarget(args.settling_time, args.min_damping)
    profiles: tuple[PaperProfile | MixedProfile, ...] = ()
    if args.profile in ("paper", "both"):
        if len(params.dofs) != 6:
            raise TuneUsageError(f"--profile {args.profile} needs a 6-DOF vehicle; {params.name} has "
                                 f"{len(params.dofs)}")
        profiles = (PaperProfile(args.duration),)
    if args.profile in ("mixed", "both"):
        profiles += training_profiles(params, args.profiles, duration_s=args.duration, fraction=args.amplitude)
    timing = LoopTiming(control_rate_hz=args.rate, plant_substeps=args.substeps, delay_samples=args.delay,
                        thruster_time_constant_s=args.thruster_time_constant, setpoint_rate_hz=args.setpoint_rate)
    return TuningProblem(params, law, tuple(CASES[c] for c in names), profiles, args.duration, timing, weights,
                         target)


def _start_gains(params: VehicleParams, law: str) -> GainSet:
    """The file's gains for ``law``, else the other law's converted (k_D through M_ii)."""
    if law in params.gains:
        return params.gains[law]
    other = next(iter(params.gains.values()))
    m_ii = np.diag(params.model().M)
    k_D = other.k_D * m_ii if law == "classical" else other.k_D / m_ii
    return GainSet(k_D, other.k_I.copy(), other.Lambda.copy())


def progress_bar(label: str, started: float, stream: TextIO | None = None, *, lines: bool = False) -> Progress:
    """Generation counter, best J and ETA on stderr; ``started`` is a time.monotonic() reading.
    ``lines``: one line per generation (several processes share the terminal) instead of one bar."""
    out = stream or sys.stderr

    def show(generation: int, generations: int, best: float) -> None:
        elapsed = time.monotonic() - started
        fraction = generation / max(generations, 1)
        eta = elapsed / fraction * (1 - fraction) if fraction > 0 else float("nan")
        width = 24
        filled = round(width * min(fraction, 1.0))
        eta_text = "--:--" if not np.isfinite(eta) else f"{int(eta // 60)}:{int(eta % 60):02d}"
        start = "" if lines else "\r"
        bar = "#" * filled + "." * (width - filled)
        out.write(f"{start}{label} [{bar}] gen {generation}/{generations} best J {best:.5g}  "
                  f"elapsed {int(elapsed // 60)}:{int(elapsed % 60):02d}  ETA {eta_text} ")
        if generation >= generations or lines:
            out.write("\n")
        out.flush()
    return show


def _tune_one(task: tuple[TuningProblem, GainSet, int, int, int, bool, bool]) -> tuple[TuningResult, float]:
    """One law's search (in this process or a worker): the result and its wall time."""
    from threadpoolctl import threadpool_limits

    from gcs_bridge.tuning.search import tune

    problem, start, generations, popsize, seed, quiet, lines = task
    started = time.monotonic()
    show = None if quiet else progress_bar(f"tune {problem.law}", started, lines=lines)
    # small matrices: BLAS threads would only contend with each other (and with whatever else runs here)
    with threadpool_limits(limits=1, user_api="blas"):
        result = tune(problem, start, generations=generations, popsize=popsize, seed=seed, progress=show)
    return result, time.monotonic() - started


def run_tune(args: argparse.Namespace, argv: Sequence[str] | None = None) -> int:
    from threadpoolctl import threadpool_limits

    from gcs_bridge.model.vehicle_file import parse_override
    from gcs_bridge.tuning.report import write_tuning_report
    from gcs_bridge.tuning.search import rounded

    overrides = dict(parse_override(text) for text in args.set or [])
    params = load_vehicle(args.vehicle, overrides)
    laws = LAWS if args.law == "both" else (args.law,)
    problems = {law: _problem(params, law, args) for law in laws}
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TuneUsageError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    command = "gcs-bridge " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if not 1 <= args.jobs <= 8:
        raise TuneUsageError(f"--jobs must be between 1 and 8, got {args.jobs}")
    jobs = min(args.jobs, len(laws))
    tasks = [(problem, _start_gains(params, law), args.budget, args.popsize, args.seed, args.quiet, jobs > 1)
             for law, problem in problems.items()]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            done = list(pool.map(_tune_one, tasks))
    else:
        done = [_tune_one(task) for task in tasks]
    results = {law: r for law, (r, _) in zip(problems, done, strict=True)}
    wall = {law: w for law, (_, w) in zip(problems, done, strict=True)}
    with threadpool_limits(limits=1, user_api="blas"):
        paths = write_tuning_report(params, problems, results, out, command=command, wall_s=wall,
                                    held_out_seeds=HELD_OUT_SEEDS, figures=not args.no_figures)
    for law, r in results.items():
        tuned = rounded(r.gains)
        print(f"{law}: J {r.start_terms.total[0]:.5g} -> {r.best_terms.total[0]:.5g} over {r.generations} "
              f"generations, {r.evaluations} gain sets, {wall[law]:.0f} s")
        print(f"  k_D = {tuned.k_D.tolist()}\n  k_I = {tuned.k_I.tolist()}\n  Lambda = {tuned.Lambda.tolist()}")
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


__all__ = ["HELD_OUT_SEEDS", "LAWS", "TuneUsageError", "add_tune_arguments", "progress_bar", "run_tune"]
