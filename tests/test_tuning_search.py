"""`gcs-bridge tune`: the search improves its objective on profiles it never saw, the shipped AS500 gains
keep the simulation of `make demo`'s loop below the stated chatter bound (also behind a busy computer's
delay, not behind a full receive buffer's), the tuned vehicle files name the tune
command of their gains, and the command's files."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from gcs_bridge.cli import main
from gcs_bridge.core.parameters import ParameterTable, Settings
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.paper.runs import PRINTED_GAIN_OVERRIDES
from gcs_bridge.tuning.chatter import DEMO_CHATTER_BOUND_PER_S, total_variation_per_s
from gcs_bridge.tuning.objective import CASES, TuningProblem, training_profiles
from gcs_bridge.tuning.profiles import PaperProfile
from gcs_bridge.tuning.sampled_loop import LoopTiming, batched_law_controller, simulate_loop
from gcs_bridge.tuning.search import tune
from tests.conftest import ROOT

VEHICLES = ROOT / "configs" / "vehicles"
#: `make demo`: sim-vehicle and the bridge at 500 Hz in real time (one sample of delay), no thruster lag
#: on the airship, the scripted GCS at 20 Hz, T_max,z raised to 60 N·m (tools/demo.py)
DEMO_TIMING = LoopTiming(control_rate_hz=500.0, plant_substeps=1, delay_samples=1, thruster_time_constant_s=0.0,
                         setpoint_rate_hz=20.0)
DEMO_BOX = {"wrench_box.max_abs": [107.0, 13.0, 40.0, 27.0, 267.0, 60.0]}


def test_tuning_improves_the_objective_on_held_out_profiles():
    """From the gains designed by hand (cybership2.toml's comments), a few generations find gains that do
    better on profiles the search never saw."""
    params = load_vehicle(VEHICLES / "cybership2.toml")
    timing = LoopTiming(control_rate_hz=25.0, plant_substeps=1, setpoint_rate_hz=5.0)
    problem = TuningProblem(params, "transformed", (CASES["nominal"], CASES["inertia0.5"]),
                            training_profiles(params, 1, duration_s=4.0), 4.0, timing)
    start = GainSet(np.array([2.0, 2.0, 2.0]), np.array([6.45, 8.45, 0.69]), np.array([0.5, 0.5, 0.5]))  # by hand
    result = tune(problem, start, generations=4, popsize=2, seed=0)
    assert result.convergence[-1] <= result.convergence[0]
    held_out = problem.with_profiles(training_profiles(params, 2, first_seed=100, duration_s=4.0))
    before = held_out.terms(start.k_D[None], start.k_I[None], start.Lambda[None])
    after = held_out.terms(result.gains.k_D[None], result.gains.k_I[None], result.gains.Lambda[None])
    assert after.finite.all()
    assert after.total[0] < 0.9 * before.total[0]


def _demo_chatter(params, gain_sets: list[GainSet], duration_s: float = 3.5, after_s: float = 1.0,
                  timing: LoopTiming = DEMO_TIMING) -> np.ndarray:
    """Worst channel's total variation per second of `make demo`'s loop after the first second, for each
    gain set (flown side by side)."""
    model = params.model()
    k_D, k_I, lam = (np.stack([getattr(g, key) for g in gain_sets]) for key in ("k_D", "k_I", "Lambda"))
    controller = batched_law_controller("transformed", params, model, k_D, k_I, lam)
    trace = simulate_loop(params, controller, model, PaperProfile(), duration_s=duration_s, timing=timing,
                          record=True).trace
    late = trace.t >= after_s
    return np.array([total_variation_per_s(trace.commands[late, j], duration_s - after_s).max()
                     for j in range(len(gain_sets))])


#: what `gcs-bridge tune` found for the AS500's transformed law with one sample of delay at 100 Hz and the 5 Hz
#: derivative cutoff (docs/tuning.md, "Measured", chatter weight 0.1): smooth on the demo's loop, unstable
#: behind the full receive buffer a bridge slower than its telemetry used to answer from
TUNED_AS500_DELAY1 = GainSet(np.array([1.69, 0.935, 1.35, 2.07, 6.4, 5.42]),
                             np.array([8.12, 70.2, 6.39, 10.4, 64.2, 813.0]),
                             np.array([0.752, 0.16, 0.565, 1.66, 1.29, 0.311]))
#: `make demo`'s telemetry that a full default receive buffer (212992 bytes) holds: 166 ODOMETRY datagrams,
#: 0.33 s at 500 Hz (tests/test_telemetry_backlog.py checks the bridge no longer answers from its far end)
FULL_RECEIVE_BUFFER_SAMPLES = 166
#: a busy computer's delay on the demo's loop: 25 samples, 50 ms (the bridge's p99 gap at load 6-10 was 20-30 ms)
BUSY_DELAY_SAMPLES = 25


def test_shipped_as500_gains_keep_the_demo_loop_below_the_chatter_bound():
    """The shipped gains on the sampled-loop simulation of `make demo`'s loop are below the bound the demo
    states, with one sample of delay and with a busy computer's 50 ms; the paper's printed gains on the
    same loop are far above it (the metric sees them)."""
    shipped = load_vehicle(VEHICLES / "as500.toml", DEMO_BOX)
    printed = load_vehicle(VEHICLES / "as500.toml", {**DEMO_BOX, **PRINTED_GAIN_OVERRIDES})
    for delay in (1, BUSY_DELAY_SAMPLES):
        timing = replace(DEMO_TIMING, delay_samples=delay)
        (shipped_chatter,) = _demo_chatter(shipped, [shipped.gains["transformed"]], timing=timing)
        (printed_chatter,) = _demo_chatter(printed, [printed.gains["transformed"]], timing=timing)
        assert shipped_chatter < DEMO_CHATTER_BOUND_PER_S, delay
        assert printed_chatter > 3 * DEMO_CHATTER_BOUND_PER_S, delay


def test_a_receive_buffer_of_delay_makes_tuned_gains_chatter_where_a_busy_computers_delay_does_not():
    """Why `make demo` went unstable under load with gains that are smooth here: a bridge answering every
    queued sample in order answers each a full receive buffer late."""
    params = load_vehicle(VEHICLES / "as500.toml", {**DEMO_BOX, "controller.setpoint_derivative_cutoff_hz": 5.0})
    busy, backlog = (_demo_chatter(params, [TUNED_AS500_DELAY1], timing=replace(DEMO_TIMING, delay_samples=d))[0]
                     for d in (BUSY_DELAY_SAMPLES, FULL_RECEIVE_BUFFER_SAMPLES))
    assert busy < DEMO_CHATTER_BOUND_PER_S
    assert backlog > 10 * DEMO_CHATTER_BOUND_PER_S


@pytest.mark.parametrize("name", ["bluerov2_heavy", "cybership2", "as500"])
def test_the_vehicle_file_says_which_tune_command_gave_its_gains(name):
    text = (VEHICLES / f"{name}.toml").read_text()
    assert "gcs-bridge tune --vehicle configs/vehicles/" + f"{name}.toml" in text
    assert "INITIAL CHOICES TO BE TUNED" not in text


def test_cli_writes_a_fragment_the_vehicle_file_takes_and_params_the_bridge_knows(tmp_path, capsys):
    out = tmp_path / "tune"
    vehicle = VEHICLES / "cybership2.toml"
    assert main(["tune", "--vehicle", str(vehicle), "--law", "classical", "--budget", "1", "--popsize", "1",
                 "--duration", "1", "--rate", "20", "--setpoint-rate", "10", "--cases", "nominal",
                 "--out", str(out), "--quiet", "--no-figures", "--jobs", "1"]) == 0
    assert "classical: J" in capsys.readouterr().out
    fragment = tomllib.loads((out / "gains.toml").read_text())
    tuned = fragment["controller"]["classical"]
    params = load_vehicle(vehicle, {f"controller.classical.{k}": v for k, v in tuned.items()})
    assert np.allclose(params.gains["classical"].k_D, tuned["k_D"])
    names = [line.split()[0] for line in (out / "gains.parm").read_text().splitlines()]
    settings = Settings(controller="classical", gains={"classical": {k: getattr(params.gains["classical"], k)
                                                                     for k in ("k_D", "k_I", "Lambda")}},
                        max_twist=params.max_twist, setpoint_timeout_s=1.0, setpoint_ramp_s=1.0,
                        telemetry_timeout_s=0.3, anti_windup=True)
    table = ParameterTable(settings, params.dofs, lambda law, gains: None)
    assert len(names) == 9 and all(table.index_of(n) is not None for n in names)
    assert "convergence" in (out / "report.md").read_text() or (out / "convergence.csv").exists()


@pytest.mark.parametrize("argv,words", [
    (["--cases", "nominal,sunny"], "--cases: sunny"),
    (["--budget", "0"], "--budget must be between"),
    (["--vehicle", "nowhere.toml"], "no such vehicle file"),
    (["--profile", "paper", "--vehicle", "configs/vehicles/cybership2.toml"], "6-DOF"),
])
def test_cli_bad_input_is_one_sentence_and_exit_2(argv, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    base = ["--vehicle", "configs/vehicles/bluerov2_heavy.toml"]
    assert main(["tune", *base, *argv, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert words in err
    assert len(err.strip().splitlines()) == 1
