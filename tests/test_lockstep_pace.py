"""sim-vehicle --lockstep --max-real-time-factor: steps released no faster than the factor allows, the
same run step for step as an unpaced one."""

from __future__ import annotations

import re

import pytest

from sim_vehicle.cli import main
from sim_vehicle.config import ScenarioError, SimConfig
from sim_vehicle.lockstep import LockstepGate
from tests.test_sim_vehicle import run_lockstep, surge_hold


def test_a_paced_gate_releases_a_step_no_sooner_than_a_pace_period_after_the_last():
    gate = LockstepGate(0.2, pace_period_s=0.01)
    assert gate.release_s(100.0) == 100.0                         # the first answer: at once
    assert gate.release_s(100.002) == pytest.approx(100.01)       # early: held to the pace
    assert gate.release_s(100.013) == pytest.approx(100.02)
    assert gate.release_s(100.5) == 100.5                         # after a stall: at once, not caught up
    assert gate.release_s(100.501) == pytest.approx(100.51)
    unpaced = LockstepGate(0.2)
    assert [unpaced.release_s(t) for t in (1.0, 1.0001, 1.0002)] == [1.0, 1.0001, 1.0002]


def test_the_real_time_factor_is_checked():
    assert SimConfig(rate_hz=50, lockstep=True, max_real_time_factor=2).lockstep_pace_s == pytest.approx(0.01)
    assert SimConfig(lockstep=True).lockstep_pace_s == 0.0
    with pytest.raises(ScenarioError, match="lockstep only"):
        SimConfig(max_real_time_factor=1)
    with pytest.raises(ScenarioError, match="positive"):
        SimConfig(lockstep=True, max_real_time_factor=0)
    assert main(["--vehicle", "configs/vehicles/cybership2.toml", "--max-real-time-factor", "1"]) == 2


def wall_of(stderr: str) -> float:
    steps, wall = re.search(r"(\d+) steps \([\d.]+ s simulated\) in ([\d.]+) s", stderr).groups()
    assert int(steps) == 150
    return float(wall)


@pytest.mark.xdist_group("processes")
def test_a_paced_lockstep_run_takes_at_least_its_share_of_real_time_and_flies_the_same_steps(tmp_path):
    extra = ("--duration", "1.5", "--noise", "0.01,0.002,0.01,0.002", "--seed", "3")
    paced, _, paced_err = run_lockstep(tmp_path, "paced", "cybership2", surge_hold, *extra,
                                       "--max-real-time-factor", "2")
    unpaced, _, _ = run_lockstep(tmp_path, "unpaced", "cybership2", surge_hold, *extra)
    # 150 steps of 10 ms at no more than twice real time: 149 paced intervals from the first answer
    assert wall_of(paced_err) >= 0.99 * 149 * 0.01 / 2, paced_err
    assert "at most 2x real time" in paced_err
    assert paced.read_bytes() == unpaced.read_bytes()
