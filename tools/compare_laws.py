"""The fair comparison the paper asks for: both laws tuned by the same search, compared at equal effort.

Reads the ``evaluations.csv`` that `gcs-bridge tune --law both` writes (every gain set the search flew,
with its tracking error E and effort U per case), keeps for each law the Pareto front of E against U,
and compares the fronts where both exist: at effort levels spread over their common range, the lowest
error each law reached with at most that effort. Prints one Markdown table and writes a figure.

    python tools/compare_laws.py out/tune/as500:nominal out/tune/as500:inertia0.5 \\
        out/tune/bluerov2_heavy:nominal out/tune/cybership2:nominal --out docs/figures/pareto.png
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

LAWS = ("transformed", "classical")
LEVELS = (0.25, 0.5, 0.75)   # where in the common effort range the fronts are compared


def load(directory: Path, case: str) -> dict[str, np.ndarray]:
    """law -> (k, 2) array of (effort U, error E) for every finite gain set on ``case``."""
    points: dict[str, list[tuple[float, float]]] = {law: [] for law in LAWS}
    with open(directory / "evaluations.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["case"] == case and row["law"] in points:
                u, e = float(row["effort"]), float(row["error"])
                if np.isfinite(u) and np.isfinite(e):
                    points[row["law"]].append((u, e))
    return {law: np.array(p) for law, p in points.items() if p}


def front(points: np.ndarray) -> np.ndarray:
    """The Pareto front (lower effort and lower error are better), sorted by effort."""
    order = np.argsort(points[:, 0], kind="stable")
    best = np.inf
    keep = []
    for i in order:
        if points[i, 1] < best:
            best = points[i, 1]
            keep.append(i)
    return points[keep]


def best_error_within(front_points: np.ndarray, effort: float) -> float:
    """Lowest error on the front with effort ≤ ``effort`` (nan if none)."""
    ok = front_points[:, 0] <= effort
    return float(front_points[ok, 1].min()) if ok.any() else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="DIR:CASE", help="a tune output directory and one of its cases")
    parser.add_argument("--out", default="out/pareto.png", help="figure path")
    args = parser.parse_args()
    rows = []
    fronts = []
    for spec in args.runs:
        directory, _, case = spec.rpartition(":")
        data = load(Path(directory), case)
        if set(data) != set(LAWS):
            print(f"compare_laws: {spec}: needs evaluations of both laws", file=sys.stderr)
            return 2
        f = {law: front(p) for law, p in data.items()}
        low = max(fr[:, 0].min() for fr in f.values())
        high = min(fr[:, 0].max() for fr in f.values())
        name = f"{Path(directory).name} {case}"
        fronts.append((name, data, f, low, high))
        for level in LEVELS:
            u = low + level * (high - low)
            e = {law: best_error_within(f[law], u) for law in LAWS}
            rows.append(f"| {name} | {u:.4g} | {e['transformed']:.4g} | {e['classical']:.4g} | "
                        f"{e['classical'] / e['transformed']:.3g} |")
    print("| vehicle, case | effort U ≤ | best E, transformed | best E, classical | classical / transformed |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    _figure(fronts, Path(args.out))
    print(f"\nwrote {args.out}")
    return 0


def _figure(fronts, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(fronts), figsize=(4.2 * len(fronts), 4), squeeze=False)
    for ax, (name, data, f, low, high) in zip(axes[0], fronts, strict=True):
        for law, color in zip(LAWS, ("C0", "C3"), strict=True):
            ax.scatter(data[law][:, 0], data[law][:, 1], s=4, alpha=0.25, color=color)
            ax.step(f[law][:, 0], f[law][:, 1], where="post", color=color, lw=1.5, label=f"{law} front")
        ax.axvspan(low, high, color="0.9", zorder=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("effort U (mean squared actuator command)")
        ax.set_ylabel("tracking error E")
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
