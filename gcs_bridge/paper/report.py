"""Files of the paper reproduction: PNG figures in the paper's layout, a Markdown + CSV table per run,
and the raw time series as CSV. The only module of `gcs_bridge.paper` that writes files."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gcs_bridge.model import DOF_NAMES, WRENCH_NAMES
from gcs_bridge.paper.runs import ERROR_THRESHOLD, METRICS_AFTER_S, RunMetrics, RunResult, metrics

LINEAR, ANGULAR = (0, 1, 2), (3, 4, 5)


def write_time_series(result: RunResult, path: Path) -> None:
    """t, ν_d, ν, ν̃, τ (applied), τ_cmd, z, φ θ ψ, x y z — one row per recorded sample."""
    header = (["t_s"] + [f"{d}_d" for d in DOF_NAMES] + list(DOF_NAMES) + [f"err_{d}" for d in DOF_NAMES]
              + [f"tau_{w}" for w in WRENCH_NAMES] + [f"tau_cmd_{w}" for w in WRENCH_NAMES]
              + [f"z_{d}" for d in DOF_NAMES] + ["phi_rad", "theta_rad", "psi_rad", "x_m", "y_m", "z_m"])
    data = np.column_stack([result.t, result.nu_d, result.nu, result.nu_error, result.tau, result.tau_cmd,
                            result.z, result.euler, result.p_N])
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows([f"{v:.6g}" for v in row] for row in data)


def _fmt(v: float, digits: int = 4) -> str:
    return "never" if math.isnan(v) else f"{v:.{digits}g}"


def metrics_table(rows: Sequence[RunMetrics]) -> str:
    """Markdown: one block per run with RMS/max error after 20 s, settling time, peak/RMS wrench."""
    start = rows[0].window_start_s if rows else METRICS_AFTER_S
    lines = [f"Errors after {start:g} s; settling time = last time |ν̃_i| ≥ {ERROR_THRESHOLD} "
             "(m/s, rad/s); wrench in N and N·m; chatter = total variation of the actuator channel "
             "τ_i/τ_max,i per second, over every control step.", ""]
    head = "| run | quantity | " + " | ".join(DOF_NAMES) + " |"
    lines += [head, "|" + "---|" * (len(DOF_NAMES) + 2)]
    for m in rows:
        for label, values, digits in (("RMS ν̃", m.rms_error, 3), ("max ν̃", m.max_error, 3),
                                      ("settle s", m.settle_time_s, 3), ("peak τ", m.peak_tau, 4),
                                      ("RMS τ", m.rms_tau, 3), ("chatter /s", m.chatter_per_s, 3)):
            lines.append(f"| {m.name} | {label} | " + " | ".join(_fmt(v, digits) for v in values) + " |")
    return "\n".join(lines) + "\n"


def write_metrics_csv(rows: Sequence[RunMetrics], path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "quantity", *DOF_NAMES])
        for m in rows:
            for label, values in (("rms_error", m.rms_error), ("max_error", m.max_error),
                                  ("settle_time_s", m.settle_time_s), ("peak_tau", m.peak_tau),
                                  ("rms_tau", m.rms_tau), ("chatter_per_s", m.chatter_per_s)):
                writer.writerow([m.name, label, *(f"{v:.6g}" for v in values)])


def _plot_quad(results: dict[str, RunResult], key: str, title: str, path: Path, what: str,
               log: bool = False) -> None:
    """Panels a–d in the paper's layout; ``log``: |ν̃| on a logarithmic axis (the 1e-4-vs-1e-3
    differences the robustness claim rests on are invisible on the linear axes after the t = 0 spike)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = [("proposed", LINEAR), ("proposed", ANGULAR), ("classical", LINEAR), ("classical", ANGULAR)]
    for ax, letter, (who, dofs) in zip(axes.flat, "abcd", panels, strict=True):
        r = results[who]
        series = r.nu_error if what == "error" else r.tau
        if log:
            series = np.abs(series)
        for i in dofs:
            label = f"Δ{DOF_NAMES[i]}" if what == "error" else ("F" if i < 3 else "T") + "xyz"[i % 3]
            ax.plot(r.t, series[:, i], label=f"|{label}|" if log else label, lw=1.0)
        if log:
            ax.set_yscale("log")
            ax.set_ylim(1e-9, 10.0)
        unit = ("m/s" if dofs == LINEAR else "rad/s") if what == "error" else ("N" if dofs == LINEAR else "N·m")
        ax.set_title(f"{letter}) {who}", fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title + f"  [{key}]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(results: Sequence[RunResult], out: Path) -> list[Path]:
    """Fig. 2 (desired velocities) and Figs. 3–6 (errors, control signals) per limit setting; the error
    figures also with |ν̃| on log axes (``*_log.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    r0 = results[0]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
    for ax, dofs, unit in ((axes[0], LINEAR, "m/s"), (axes[1], ANGULAR, "rad/s")):
        for i in dofs:
            ax.plot(r0.t, r0.nu_d[:, i], label=f"{DOF_NAMES[i]}_d")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("a) desired linear velocities", fontsize=10)
    axes[1].set_title("b) desired angular velocities", fontsize=10)
    fig.tight_layout()
    path = out / "fig2_desired_velocity.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    by = {(r.spec.case, r.spec.limited, "proposed" if r.spec.controller == "transformed" else "classical"): r
          for r in results}
    for limited in (False, True):
        tag = "limited" if limited else "unlimited"
        for case, fig_err, fig_tau in ((1, 3, 4), (2, 5, 6)):
            group = {who: by[(case, limited, who)] for who in ("proposed", "classical")
                     if (case, limited, who) in by}
            if len(group) < 2:
                continue
            label = f"Case {case}, {'printed wrench limits' if limited else 'no actuator limits'}"
            for fig_no, what, name in ((fig_err, "error", "errors"), (fig_tau, "tau", "control")):
                path = out / f"fig{fig_no}_case{case}_{name}_{tag}.png"
                _plot_quad(group, tag, f"Fig. {fig_no} — {label}: "
                           + ("velocity errors ν̃" if what == "error" else "control signals τ"), path, what)
                written.append(path)
            path = out / f"fig{fig_err}_case{case}_errors_{tag}_log.png"
            _plot_quad(group, tag, f"Fig. {fig_err} — {label}: |ν̃| on a log axis", path, "error", log=True)
            written.append(path)
    return written


def write_report(results: Sequence[RunResult], out: Path, *, figures: bool = True,
                 tau_max: np.ndarray | None = None) -> list[RunMetrics]:
    """Everything into ``out``: series/<run>.csv, metrics.csv, metrics.md and the figures. ``tau_max``
    (the wrench box) normalises the chatter to actuator channels."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "series").mkdir(exist_ok=True)
    rows = [metrics(r, tau_max=tau_max) for r in results]
    for r in results:
        write_time_series(r, out / "series" / f"{r.spec.name}.csv")
    write_metrics_csv(rows, out / "metrics.csv")
    (out / "metrics.md").write_text(metrics_table(rows))
    if figures:
        write_figures(results, out)
    return rows
