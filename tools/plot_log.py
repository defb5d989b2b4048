"""Plot a recorded run: the bridge's `--log` CSV (ν vs ν_d, τ delivered, actuator commands) or the
simulator's `--truth-log` CSV (every column against time).

    python tools/plot_log.py LOG.csv [--out plot.png] [--title TEXT]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path


def plot_bridge_log(bridge_log: Path, path: Path, title: str = "gcs-bridge run") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(bridge_log) as f:
        rows = list(csv.DictReader(f))
    rows = [r for r in rows if r["armed"] == "1"]
    if not rows:
        raise SystemExit(f"plot-log: {bridge_log} has no armed steps")
    t = [float(r["t_s"]) for r in rows]
    t = [x - t[0] for x in t]
    dofs = [k[3:] for k in rows[0] if k.startswith("nu_") and not k.startswith("nu_d_")]
    fig, axes = plt.subplots(3, 1, figsize=(11, 10), sharex=True)
    for d in dofs:
        line, = axes[0].plot(t, [float(r[f"nu_{d}"]) for r in rows], label=d, lw=1)
        axes[0].plot(t, [float(r[f"nu_d_{d}"]) for r in rows], ls="--", color=line.get_color(), lw=1)
        axes[1].plot(t, [float(r[f"tau_{d}"]) for r in rows], label=d, lw=1)
    for i in range(16):
        series = [float(r[f"cmd_{i}"]) for r in rows]
        if any(series):
            axes[2].plot(t, series, label=f"ch {i}", lw=1)
    axes[0].set_ylabel("ν (solid), ν_d (dashed)")
    axes[1].set_ylabel("τ delivered (N, N·m)")
    axes[2].set_ylabel("actuator command (−1..1)")
    axes[2].set_xlabel("t since arming (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=8, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_columns(log: Path, path: Path, title: str) -> Path:
    """Any CSV whose first column is time: one panel per group of columns sharing a prefix."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(log) as f:
        rows = list(csv.reader(f))
    header, data = rows[0], [[float(x) for x in r] for r in rows[1:] if r]
    if not data:
        raise SystemExit(f"plot-log: {log} has no rows")
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(header[1:], start=1):
        groups.setdefault(name.split("_")[0], []).append(i)
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 2.2 * len(groups)), sharex=True, squeeze=False)
    t = [r[0] for r in data]
    for ax, (prefix, cols) in zip(axes[:, 0], groups.items(), strict=True):
        for i in cols:
            ax.plot(t, [r[i] for r in data], label=header[i], lw=1)
        ax.set_ylabel(prefix)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=8, loc="upper right")
    axes[-1, 0].set_xlabel(header[0])
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("--out")
    parser.add_argument("--title")
    args = parser.parse_args()
    log = Path(args.log)
    if not log.is_file():
        print(f"plot-log: {log}: no such file", file=sys.stderr)
        return 2
    with open(log) as f:
        header = f.readline()
    out = Path(args.out) if args.out else log.with_suffix(".png")
    title = args.title or log.name
    if header.startswith("t_s,time_usec,armed"):
        path = plot_bridge_log(log, out, title)
    else:
        path = plot_columns(log, out, title)
    print(f"plot-log: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
