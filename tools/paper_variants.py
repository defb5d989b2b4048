"""What each assumption of the AS500 reproduction does to the result: reruns the 8 paper runs with one
assumption changed at a time and prints one Markdown table (the source of docs/paper-reproduction.md §4).

    python tools/paper_variants.py [--duration 60] [--variant N ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.control import Gains, TransformedVelocityLaw, make_law  # noqa: E402
from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.model.dynamics import coriolis_from_mass  # noqa: E402
from gcs_bridge.model.kinematics import skew  # noqa: E402
from gcs_bridge.model.vehicle_file import move_origin  # noqa: E402
from gcs_bridge.paper.runs import (  # noqa: E402
    AS_PRINTED_OVERRIDES,
    PAPER_RUNS,
    PRINTED_GAIN_OVERRIDES,
    desired_velocity,
    metrics,
    simulate,
)

VARIANTS = [
    ("baseline (A1–A5)", {}, False),
    ("as printed: B = 120.17 N, r_B = 0", dict(AS_PRINTED_OVERRIDES), False),
    ("Case 2 also halves W", {}, True),
    ("anti-windup off", {"controller.anti_windup": "none"}, False),
    ("T_max,z = 60 N·m (yaw feasible)", {"wrench_box.max_abs": [107, 13, 40, 27, 267, 60]}, False),
    ("T_max,z = 60 N·m, anti-windup off", {"wrench_box.max_abs": [107, 13, 40, 27, 267, 60],
                                           "controller.anti_windup": "none"}, False),
    ("J_xz tensor sign flipped", {"rigid_body.Ixz_kg_m2": 21.7069}, False),
    ("reference point at the CG (A9 off)", "cg", False),
    ("classical k_D = diag(Φᵀk_DΦ) (gain size matched)", "matched", False),
]


def _params(vehicle: Path, overrides):
    """The vehicle of one variant, with the paper's printed gains: overrides, or a named transformation
    of the baseline."""
    base = load_vehicle(vehicle, PRINTED_GAIN_OVERRIDES)
    if overrides == "cg":        # ν, profile (27) and the wrench limits all about the CG
        return move_origin(base, base.r_G_m)
    if overrides == "matched":   # the classical law with the proposed law's diagonal gain
        from dataclasses import replace

        from gcs_bridge.model.vehicle_file import GainSet

        g = base.gains["transformed"]
        K_D = TransformedVelocityLaw(model=base.model(), gains=Gains(g.k_D, g.k_I, g.Lambda)).K_D
        gains = dict(base.gains)
        gains["classical"] = GainSet(np.diag(K_D).copy(), g.k_I.copy(), g.Lambda.copy())
        return replace(base, gains=gains)
    return load_vehicle(vehicle, {**PRINTED_GAIN_OVERRIDES, **overrides})


def yaw_breakdown(vehicle: Path) -> str:
    """Where the yaw moment along (27) comes from: the exact feed-forward M ν̇_d + C(ν_d)ν_d, split."""
    p = load_vehicle(vehicle)
    m = p.model()
    worst = (0.0, 0.0, None)
    for t in np.arange(0.0, 60.0001, 0.001):
        nu_d, nu_d_dot = desired_velocity(t)
        n_total = (m.M @ nu_d_dot + m.coriolis(nu_d) @ nu_d)[5]
        if abs(n_total) > abs(worst[1]):
            worst = (t, n_total, (nu_d, nu_d_dot))
    t, n_total, (nu_d, nu_d_dot) = worst
    parts = ((m.M @ nu_d_dot)[5], (coriolis_from_mass(p.M_RB, nu_d) @ nu_d)[5],
             (coriolis_from_mass(p.M_A, nu_d) @ nu_d)[5])
    return (f"yaw feed-forward along (27): max |N| = {abs(n_total):.1f} N·m at t = {t:.2f} s "
            f"(T_max,z = {p.wrench_box_max_abs[5]:g}): M ν̇_d {parts[0]:.2f}, C_RB(ν_d)ν_d {parts[1]:.2f} "
            f"(m·x_G·u·r = {p.mass_kg * p.r_G_m[0] * nu_d[0] * nu_d[5]:.2f}), C_A(ν_d)ν_d {parts[2]:.2f} "
            f"(a26·u·r = {p.M_A[1, 5] * nu_d[0] * nu_d[5]:.2f}) N·m")


def linearised_poles(vehicle: Path) -> str:
    """The closed loop linearised about rest with the printed gains: the error dynamics
    ν̃̇ = −M_p⁻¹[(MΛ + K_D)ν̃ + (K_DΛ + k_I)z], ż = ν̃ (C and D vanish at ν = 0 here), M_p the plant's
    inertia (Case 2: M_RB halved). Returns the fastest and slowest pole of each law and case."""
    p = load_vehicle(vehicle, PRINTED_GAIN_OVERRIDES)
    model = p.model()
    lines = []
    for kind in ("transformed", "classical"):
        g = p.gains[kind]
        law = make_law(kind, model, Gains(g.k_D, g.k_I, g.Lambda))
        M, K_D, lam, k_I = model.M, law.K_D, np.diag(g.Lambda), np.diag(g.k_I)
        for case, plant in ((1, model), (2, model.with_rigid_body_scaled(0.5))):
            Mp_inv = np.linalg.inv(plant.M)
            A = np.block([[-Mp_inv @ (M @ lam + K_D), -Mp_inv @ (K_D @ lam + k_I)], [np.eye(6), np.zeros((6, 6))]])
            re = np.linalg.eigvals(A).real
            lines.append(f"{kind} Case {case}: fastest pole {re.min():.1f} 1/s, slowest {re.max():.3g} 1/s")
    return "linearised poles about rest (printed gains): " + "; ".join(lines)


def flipped_jxz_eigenvalue(vehicle: Path) -> str:
    """A4: the inertia about the CG, I_G = I_O + m S(r_G)², with J_xz's tensor sign flipped."""
    p = load_vehicle(vehicle)
    I_O = p.I_O.copy()
    I_O[0, 2] = I_O[2, 0] = -I_O[0, 2]
    S = skew(p.r_G_m)
    I_G = I_O + p.mass_kg * (S @ S)
    return (f"A4: with J_xz's sign flipped the inertia about the CG has eigenvalues "
            f"{', '.join(f'{v:.1f}' for v in np.linalg.eigvalsh(I_G))} kg m²")


def robustness_ratios(label: str, results) -> str:
    """Case 2 without limits: RMS ν̃ after 20 s of the classical law over the proposed law's, per DOF."""
    by = {r.spec.name: metrics(r) for r in results}
    prop = np.array(by["case2_proposed_unlimited"].rms_error)
    clas = np.array(by["case2_classical_unlimited"].rms_error)
    return f"| {label} | " + " | ".join(f"{v:.3g}" for v in clas / prop) + " |"


def _summary(values: tuple[float, ...]) -> str:
    return " ".join("–" if math.isnan(v) else f"{v:.2g}" for v in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--variant", type=int, action="append",
                        help="run only these variants (0-based rows of the table; repeatable), e.g. 0 and 7 "
                        "for the Case-2 ratios about the body origin and about the CG")
    args = parser.parse_args()
    vehicle = ROOT / "configs" / "vehicles" / "as500.toml"
    print(yaw_breakdown(vehicle) + "\n")
    print(linearised_poles(vehicle) + "\n")
    print(flipped_jxz_eigenvalue(vehicle) + "\n")
    ratios = []
    print("| variant | run | RMS ν̃ after 20 s (u v w p q r) | settle s (u v w p q r; – never) | peak τ |")
    print("|---|---|---|---|---|")
    chosen = [VARIANTS[i] for i in args.variant] if args.variant else VARIANTS
    for label, overrides, scale_w in chosen:
        started = time.perf_counter()
        try:
            params = _params(vehicle, overrides)
        except ValueError as exc:
            print(f"| {label} | – | not loadable: {str(exc).replace(str(ROOT) + '/', '')} | | |")
            continue
        results = simulate(params, PAPER_RUNS, duration_s=args.duration, case2_scales_weight=scale_w)
        ratios.append(robustness_ratios(label, results))
        for r in results:
            m = metrics(r)
            peak = np.array(m.peak_tau)
            print(f"| {label} | {m.name} | {_summary(m.rms_error)} | {_summary(m.settle_time_s)} | "
                  f"{_summary(tuple(peak))} |")
        print(f"<!-- {label}: {time.perf_counter() - started:.1f} s -->", file=sys.stderr)
    print("\nCase 2 without limits, RMS ν̃ after 20 s, classical / proposed:\n")
    print("| variant | u | v | w | p | q | r |\n|---|---|---|---|---|---|---|")
    print("\n".join(ratios))


if __name__ == "__main__":
    main()
