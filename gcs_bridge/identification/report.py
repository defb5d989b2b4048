"""The identification report: Markdown tables and measured-vs-predicted figures (writes files; the
estimate itself is computed elsewhere, purely)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from gcs_bridge.identification.estimator import Identification
from gcs_bridge.identification.validation import SimulatedStretch, fit_summary


def _num(x: float, digits: int = 4) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}g}"


def estimate_table(result: Identification) -> list[str]:
    lines = ["| term | group | unit | base | estimate | ± 95 % | ± % | change | identified |",
             "|---|---|---|---:|---:|---:|---:|---:|---|"]
    for e in result.estimates:
        rel = 100 * e.ci95 / abs(e.estimate) if e.identified and e.estimate else math.nan
        change = f"{e.change_pct:+.1f} %" if math.isfinite(e.change_pct) and e.identified else "—"
        status = "yes" + (f" ({e.note})" if e.note else "") if e.identified else f"no: {e.note}"
        lines.append(f"| `{e.term.key}` | {e.term.group} | {e.term.unit} | {_num(e.term.base)} | "
                     f"{_num(e.estimate)} | {_num(e.ci95, 2)} | {_num(rel, 2)} | {change} | {status} |")
    return lines


def fit_table(dofs: Sequence[str], fits: Mapping[str, Sequence[SimulatedStretch]]) -> list[str]:
    lines = ["| model | " + " | ".join(f"fit {d} %" for d in dofs) + " | "
             + " | ".join(f"NRMSE {d}" for d in dofs) + " |",
             "|---|" + "---:|" * (2 * len(dofs))]
    for name, stretches in fits.items():
        nrmse, fit = fit_summary(stretches)
        lines.append(f"| {name} | " + " | ".join(f"{v:.1f}" for v in fit) + " | "
                     + " | ".join(f"{v:.3f}" for v in nrmse) + " |")
    return lines


def plot_validation(path: Path, dofs: Sequence[str], fits: Mapping[str, Sequence[SimulatedStretch]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next(iter(fits.values()))
    n = len(dofs)
    fig, axes = plt.subplots(n, 1, figsize=(10, 1.7 * n + 1), sharex=True, squeeze=False)
    t0 = first[0].t_s[0]
    for i, d in enumerate(dofs):
        ax = axes[i, 0]
        for k, stretch in enumerate(first):
            ax.plot(stretch.t_s - t0, stretch.measured[:, i], color="0.3", lw=0.8, label="measured" if k == 0 else None)
        for (name, stretches), style in zip(fits.items(), ("--", "-"), strict=False):
            for k, stretch in enumerate(stretches):
                ax.plot(stretch.t_s - t0, stretch.predicted[:, i], ls=style, lw=1.1, label=name if k == 0 else None)
        ax.set_ylabel(f"{d} [{'m/s' if d in 'uvw' else 'rad/s'}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1, 0].set_xlabel("time in the held-out data [s]")
    fig.suptitle("held-out data: measured ν and the models simulated under the logged wrench")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_lag(path: Path, result: Identification) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    delays = sorted({d for _, d in result.lag_residuals})
    for d in delays:
        lags = sorted(lag for lag, dd in result.lag_residuals if dd == d)
        ax.plot(lags, [result.lag_residuals[(lag, d)] for lag in lags], marker=".", label=f"delay {d:g} samples")
    ax.axvline(result.actuator.lag_s, color="k", lw=0.8, ls=":")
    ax.set_xlabel("thruster lag time constant [s]")
    ax.set_ylabel("weighted residual sum of squares")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(out_dir: Path, result: Identification, fits: Mapping[str, Sequence[SimulatedStretch]],
                 vehicle_out: str, validation_source: str, figures: bool = True) -> Path:
    """README-style Markdown report in ``out_dir`` (created), with PNG figures beside it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    dofs = result.params.dofs
    lines = [f"# Identification of {result.params.name}", "",
             f"Logs: {', '.join(result.log_names)} — {result.samples} samples at "
             f"{1 / result.sample_period_s:g} Hz used for the estimate. Base file: `{result.params.path}`; "
             f"new file: `{vehicle_out}`.", "",
             "## Actuator model", "",
             f"Thruster lag {result.actuator.lag_s:g} s and delay {result.actuator.delay_samples:g} samples, "
             "the pair with the smallest weighted residual over the grid (`lag.png`).", "",
             "## Estimates", "", *estimate_table(result), "",
             "Residual RMS per DOF equation: " + ", ".join(
                 f"{d} {v:.3g}" for d, v in zip(dofs, result.residual_rms, strict=True)) + " (N or N m).", "",
             "## Condition numbers (column-scaled regressor)", "",
             "| group | condition number |", "|---|---:|",
             *[f"| {g} | {_num(c, 3)} |" for g, c in result.condition_numbers.items()], ""]
    if fits:
        lines += ["## Validation on held-out data", "", f"Held-out data: {validation_source}.", "",
                  *fit_table(dofs, fits), "", "![measured vs predicted](validation.png)", ""]
    if figures:
        plot_lag(out_dir / "lag.png", result)
        if fits:
            plot_validation(out_dir / "validation.png", dofs, fits)
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


__all__ = ["estimate_table", "fit_table", "plot_validation", "write_report"]
