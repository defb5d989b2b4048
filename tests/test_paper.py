"""The paper reproduction: its claims that our simulation confirms, its metrics, files and CLI."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from gcs_bridge.cli import main
from gcs_bridge.paper.runs import PAPER_RUNS, RunResult, RunSpec, desired_velocity, metrics, simulate


@pytest.fixture(scope="module")
def short_runs(as500):
    return {r.spec.name: r for r in simulate(as500, PAPER_RUNS, duration_s=8.0, dt=1e-3)}


def test_desired_velocity_is_eq_27_with_its_derivative():
    nu_d, nu_d_dot = desired_velocity(5.0)
    assert np.allclose(nu_d, [np.sin(np.pi / 4) + 2, 0, np.sin(np.pi / 5), 0, 0, 0.1 * np.cos(np.pi / 3)])
    h = 1e-6
    numeric = (desired_velocity(5.0 + h)[0] - desired_velocity(5.0 - h)[0]) / (2 * h)
    assert np.allclose(nu_d_dot, numeric, atol=1e-8)


def test_case1_without_limits_both_laws_converge(short_runs):
    for who, bound in (("proposed", 1e-4), ("classical", 1e-2)):
        err = np.abs(short_runs[f"case1_{who}_unlimited"].nu_error)
        assert err[-1].max() < bound, who
        assert err[-1].max() < 0.01 * err[0].max(), who


def test_case2_proposed_is_more_robust_than_classical(short_runs):
    """The paper's robustness claim (Case 2, plant inertia halved): the proposed law's errors stay smaller."""
    late = slice(400, None)  # after 4 s
    prop = np.sqrt(np.mean(short_runs["case2_proposed_unlimited"].nu_error[late] ** 2, axis=0))
    clas = np.sqrt(np.mean(short_runs["case2_classical_unlimited"].nu_error[late] ** 2, axis=0))
    assert np.all(prop < clas)


def test_printed_limits_bind_and_are_never_exceeded(short_runs, as500):
    box = as500.wrench_box_max_abs
    for name, r in short_runs.items():
        if r.spec.limited:
            assert np.all(np.abs(r.tau) <= box + 1e-12), name
            assert np.any(np.isclose(np.abs(r.tau), box)), name
        else:
            assert np.any(np.abs(r.tau) > box), name  # the unlimited runs do ask for more


def test_halving_the_step_changes_nothing_that_matters(as500):
    runs = [RunSpec("transformed", 1, False), RunSpec("classical", 2, True)]
    coarse = simulate(as500, runs, duration_s=4.0, dt=1e-3, record_every=10)
    fine = simulate(as500, runs, duration_s=4.0, dt=5e-4, record_every=20)
    for a, b in zip(coarse, fine, strict=True):
        assert np.allclose(a.t, b.t)
        assert np.abs(a.nu - b.nu).max() < 5e-3


def test_metrics_known_answer():
    t = np.arange(0, 30.01, 0.01)
    nu = np.zeros((len(t), 6))
    nu_d = np.zeros((len(t), 6))
    nu_d[:, 0] = np.where(t < 10, 1.0, 0.01)      # error 1 until 10 s, then 0.01
    nu_d[:, 1] = 0.2                               # never inside the band
    tau = np.zeros((len(t), 6))
    tau[:, 2] = 3.0
    r = RunResult(RunSpec("transformed", 1, False), t, nu_d, nu, tau, tau, np.zeros_like(nu),
                  np.zeros((len(t), 3)), np.zeros((len(t), 3)))
    m = metrics(r, after_s=20.0)
    assert m.settle_time_s[0] == pytest.approx(10.0)
    assert np.isnan(m.settle_time_s[1])
    assert m.settle_time_s[2] == 0.0
    assert m.rms_error[0] == pytest.approx(0.01)
    assert m.max_error[1] == pytest.approx(0.2)
    assert m.peak_tau[2] == 3.0 and m.rms_tau[2] == pytest.approx(3.0)


def test_cli_writes_tables_series_and_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--duration", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "case2_classical_limited" in printed
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["run", "quantity", "u", "v", "w", "p", "q", "r"]
    assert len(rows) == 1 + 8 * 6
    assert {r[1] for r in rows[1:]} >= {"rms_error", "chatter_per_s"}
    series = sorted(p.name for p in (out / "series").glob("*.csv"))
    assert len(series) == 8
    with open(out / "series" / series[0], newline="") as f:
        header = next(csv.reader(f))
    assert header[:3] == ["t_s", "u_d", "v_d"] and "tau_cmd_N" in header
    figures = sorted(p.name for p in out.glob("fig*.png"))
    assert "fig2_desired_velocity.png" in figures and len(figures) == 9 + 4   # + the error figures on log axes
    assert "fig5_case2_errors_unlimited_log.png" in figures
    assert (out / "fig3_case1_errors_unlimited.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv,words", [
    (["paper", "--dt", "0"], "--dt and --duration must be positive"),
    (["paper", "--vehicle", "nowhere.toml"], "no such vehicle file"),
    (["paper", "--set", "restoring.buoyancy_N"], "KEY=VALUE"),
    (["paper", "--set", "restoring.nonsense=1"], "restoring.nonsense"),
    (["paper", "--vehicle", "configs/vehicles/bluerov2_heavy.toml"], "wrench_box"),
])
def test_cli_bad_input_is_one_sentence_and_exit_2(argv, words, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "gcs_bridge.cli", *argv, "--out", str(tmp_path), "--quiet"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert words in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
