"""Files of `gcs-bridge tune`: the vehicle-file fragment, the PARAM file, the report and its figures.
The only module of `gcs_bridge.tuning` that writes files."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from gcs_bridge.core.parameters import GAIN_KEYS, LAW_PREFIX
from gcs_bridge.model import VehicleParams
from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.tuning.objective import Terms, TuningProblem, training_profiles
from gcs_bridge.tuning.profiles import MixedProfile
from gcs_bridge.tuning.sampled_loop import batched_law_controller, simulate_loop, truth_plants
from gcs_bridge.tuning.search import TuningResult, rounded


def _vector(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def gains_fragment(params: VehicleParams, results: Mapping[str, TuningResult], command: str) -> str:
    """``[controller.<law>]`` tables for the vehicle file, each headed by the command that produced them."""
    lines = [f"# Tuned by `{command}`",
             "# (docs/tuning.md: objective, cases, search). Paste over the vehicle file's tables.", ""]
    for law, r in results.items():
        g = rounded(r.gains)
        lines += [f"[controller.{law}]   # J {r.start_terms.total[0]:.4g} -> {r.best_terms.total[0]:.4g} (training)",
                  f"k_D = {_vector(g.k_D)}", f"k_I = {_vector(g.k_I)}", f"Lambda = {_vector(g.Lambda)}", ""]
    return "\n".join(lines)


def parameter_lines(params: VehicleParams, law: str, gains: GainSet) -> list[str]:
    """``NAME VALUE`` for each gain PARAM of ``law`` (gcs_bridge/core/parameters.py names)."""
    g = rounded(gains)
    out = []
    for short, key in GAIN_KEYS:
        for dof, value in zip(params.dofs, getattr(g, key), strict=True):
            out.append(f"{LAW_PREFIX[law]}_{short}_{dof.upper()} {value:.4g}")
    return out


def _terms_row(label: str, t: Terms) -> str:
    return (f"| {label} | {t.total[0]:.4g} | {t.error[0]:.3g} | {t.effort[0]:.3g} | {t.chatter[0]:.3g} | "
            f"{t.saturation[0]:.3g} | {t.settling[0]:.3g} | {t.settling_time_s[0]:.3g} | {t.damping_ratio[0]:.3g} |")


def _evaluate(problem: TuningProblem, gains: GainSet) -> Terms:
    return problem.terms(gains.k_D[None], gains.k_I[None], gains.Lambda[None])


def write_tuning_report(params: VehicleParams, problems: Mapping[str, TuningProblem],
                        results: Mapping[str, TuningResult], out: Path, *, command: str,
                        wall_s: Mapping[str, float], held_out_seeds: Sequence[int],
                        figures: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    fragment = out / "gains.toml"
    fragment.write_text(gains_fragment(params, results, command))
    written.append(fragment)
    parm = out / "gains.parm"
    parm.write_text("\n".join(line for law, r in results.items() for line in parameter_lines(params, law, r.gains))
                    + "\n")
    written.append(parm)
    conv = out / "convergence.csv"
    with open(conv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["generation", *results])
        longest = max(len(r.convergence) for r in results.values())
        for i in range(longest):
            w.writerow([i, *(f"{r.convergence[i]:.6g}" if i < len(r.convergence) else "" for r in results.values())])
    written.append(conv)
    flown = out / "evaluations.csv"
    with open(flown, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["law", "case", "J", "error", "effort", "chatter_per_s"])
        for law, r in results.items():
            cases = [c.name for c in problems[law].cases]
            C = len(cases)
            for row in r.history:
                for i, case in enumerate(cases):
                    w.writerow([law, case, f"{row[0]:.6g}", f"{row[1 + i]:.6g}", f"{row[1 + C + i]:.6g}",
                                f"{row[1 + 2 * C + i]:.6g}"])
    written.append(flown)

    any_problem = next(iter(problems.values()))
    lines = [f"# Tuning report: {params.name}", "", f"Command: `{command}`", "",
             f"Sampled loop: {any_problem.timing.control_rate_hz:g} Hz control, {any_problem.timing.delay_samples} "
             f"sample delay, thruster lag {any_problem.timing.thruster_time_constant_s:g} s, setpoints at "
             f"{any_problem.timing.setpoint_rate_hz:g} Hz, plant RK4 at {any_problem.timing.plant_substeps}× the "
             f"control rate. Cases: {', '.join(c.name for c in any_problem.cases)}. Weights: "
             + ", ".join(f"{k} {v:g}" for k, v in vars(any_problem.weights).items()) + ".", "",
             f"Settling targets: t_s {any_problem.settling_target.time_s:g} s, ζ "
             f"{any_problem.settling_target.damping_ratio:g}.", "",
             "J = w_e·E + w_u·U + w_tv·V + w_s·S + w_st·Q, mean over cases and profiles (docs/tuning.md): E mean "
             "squared ν̃/ν_max, U mean squared actuator command, V actuator total variation per second "
             "(chatter, mean over channels), S fraction of time at an actuator limit, Q the settling term "
             "(shortfall of the linearised sampled loop against the targets); t_s the worst case's 2 % settling "
             "time of its slowest mode, ζ the worst damping ratio.", ""]
    for law, r in results.items():
        problem = problems[law]
        fraction = next((p.fraction for p in problem.profiles if isinstance(p, MixedProfile)), 0.5)
        held = problem.with_profiles(training_profiles(params, len(held_out_seeds), first_seed=held_out_seeds[0],
                                                       duration_s=problem.duration_s, fraction=fraction))
        tuned = rounded(r.gains)
        lines += [f"## {law}", "",
                  f"{r.generations} generations, {r.evaluations} gain sets flown, {wall_s[law]:.0f} s.", "",
                  "| gains | J | E | U | V (1/s) | S | Q | t_s (s) | ζ |", "|---|---|---|---|---|---|---|---|---|",
                  _terms_row("start, training", r.start_terms), _terms_row("tuned, training", r.best_terms),
                  _terms_row(f"start, held-out (seeds {', '.join(map(str, held_out_seeds))})",
                             _evaluate(held, r.start)),
                  _terms_row("tuned, held-out", _evaluate(held, tuned)), "",
                  "| gain | " + " | ".join(params.dofs) + " |", "|---|" + "---|" * len(params.dofs),
                  f"| start k_D | {' | '.join(f'{v:.4g}' for v in r.start.k_D)} |",
                  f"| tuned k_D | {' | '.join(f'{v:.4g}' for v in tuned.k_D)} |",
                  f"| start k_I | {' | '.join(f'{v:.4g}' for v in r.start.k_I)} |",
                  f"| tuned k_I | {' | '.join(f'{v:.4g}' for v in tuned.k_I)} |",
                  f"| start Λ | {' | '.join(f'{v:.4g}' for v in r.start.Lambda)} |",
                  f"| tuned Λ | {' | '.join(f'{v:.4g}' for v in tuned.Lambda)} |", "",
                  "PARAMs (set live from a GCS, or `param load gains.parm` in MAVProxy):", "", "```",
                  *parameter_lines(params, law, r.gains), "```", ""]
    if figures:
        written += _figures(params, problems, results, out, held_out_seeds[0])
        lines += ["![convergence](convergence.png)", "", "![held-out profile](heldout.png)", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    written.insert(0, report)
    return written


def _figures(params: VehicleParams, problems: Mapping[str, TuningProblem], results: Mapping[str, TuningResult],
             out: Path, seed: int) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for law, r in results.items():
        ax.plot(np.arange(len(r.convergence)), r.convergence, marker=".", label=law)
    ax.set_xlabel("generation")
    ax.set_ylabel("best J (training)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    conv = out / "convergence.png"
    fig.savefig(conv, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, len(results), figsize=(6 * len(results), 7), squeeze=False, sharex=True)
    for col, (law, r) in enumerate(results.items()):
        problem = problems[law]
        fraction = next((p.fraction for p in problem.profiles if isinstance(p, MixedProfile)), 0.5)
        profile = training_profiles(params, 1, first_seed=seed, duration_s=problem.duration_s, fraction=fraction)
        model = problem.model
        for label, gains, style in (("start", r.start, "--"), ("tuned", rounded(r.gains), "-")):
            controller = batched_law_controller(law, params, model, gains.k_D[None], gains.k_I[None],
                                                gains.Lambda[None])
            trace = simulate_loop(params, controller, truth_plants(model, [problem.cases[0]]), profile[0],
                                  duration_s=problem.duration_s, timing=problem.timing, record=True).trace
            assert trace is not None
            for i, dof in enumerate(params.dofs):
                axes[0, col].plot(trace.t, np.abs(trace.nu_error[:, 0, i]) + 1e-9, style, lw=0.8,
                                  label=f"{dof} {label}", color=f"C{i}")
            for j in range(trace.commands.shape[2]):
                axes[1, col].plot(trace.t, trace.commands[:, 0, j], style, lw=0.6, color=f"C{j}")
        axes[0, col].set_yscale("log")
        axes[0, col].set_ylabel("|ν̃| (m/s, rad/s)")
        axes[0, col].set_title(f"{law}: held-out profile (seed {seed}), {problem.cases[0].name} plant", fontsize=10)
        axes[0, col].legend(fontsize=6, ncol=2)
        axes[1, col].set_ylabel("actuator commands (dashed: start)")
        axes[1, col].set_xlabel("t (s)")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    fig.tight_layout()
    held = out / "heldout.png"
    fig.savefig(held, dpi=110)
    plt.close(fig)
    return [conv, held]


__all__ = ["gains_fragment", "parameter_lines", "write_tuning_report"]
