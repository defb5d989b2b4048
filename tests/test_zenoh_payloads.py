"""gcs_bridge.core.zenoh_payloads: the five payloads built from a real BridgeCore (no network)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.core import BridgeCore
from gcs_bridge.core.arbitration import SetpointArbiter
from gcs_bridge.core.zenoh_payloads import (
    Snapshotter,
    config_document,
    euler_zyx_from_rotation,
    quaternion_from_rotation,
)
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.kinematics import quaternion_from_euler, rotation_zyx
from gcs_bridge.testing import armed_offboard_core
from protocols import zenoh_schema as zs
from protocols.mavlink import events as ev
from tests.conftest import VEHICLES


def odometry(k: int, q=(1.0, 0.0, 0.0, 0.0)) -> ev.Odometry:
    return ev.Odometry(time_usec=10_000 * (k + 1), frame_id=1, child_frame_id=12, position_m=(0.0, 0.0, 0.0),
                       q=q, velocity_m_s=(0.2, 0.05, 0.0), angular_velocity_rad_s=(0.0, 0.0, 0.03))


def running_core(vehicle: str) -> BridgeCore:
    core = armed_offboard_core(vehicle, odometry(0))
    core.accept_twist((0.5, 0.0, None, None, None, 0.1), 0.005)
    core.on_vehicle(odometry(1), 0.01)
    return core


@pytest.mark.parametrize("vehicle", ["bluerov2_heavy", "cybership2", "as500"])
def test_snapshot_of_every_vehicle(vehicle):
    core = running_core(vehicle)
    snap = Snapshotter(core.params).snapshot(core.view(), 0.012)
    dofs = core.params.dof_indices
    mask = sum(1 << i for i in dofs)
    for p in (snap.state, snap.setpoint, snap.wrench):
        assert p.dof_mask == mask and p.seq == 0 and p.time_usec == 20_000
    for i in range(6):
        controlled = i in dofs
        assert math.isfinite(snap.state.nu[i]) == controlled
        assert math.isfinite(snap.setpoint.nu_d[i]) == controlled
    np.testing.assert_allclose([snap.setpoint.nu_d[i] for i in dofs], core.view().nu_d)
    np.testing.assert_allclose([snap.wrench.tau_commanded[i] for i in dofs], core.view().tau_cmd)
    np.testing.assert_allclose([snap.wrench.tau_achieved[i] for i in dofs], core.view().tau_achieved)
    n = len(core.params.thrusters)
    assert len(snap.actuators.commands) == n == snap.status.n_thrusters
    for t, c in zip(core.params.thrusters, snap.actuators.commands, strict=True):
        assert c == core.view().channels[t.esc_index]
    if n:
        allocation = core.view().allocation
        assert allocation is not None
        np.testing.assert_allclose(snap.actuators.forces_N, allocation.forces_N)
    s = snap.status
    assert s.armed and s.mode is zs.Mode.OFFBOARD and s.failsafe == 0 and s.link == zs.LinkFlags.VEHICLE
    assert s.active_source is zs.SetpointSource.OTHER
    assert s.telemetry_age_s == pytest.approx(0.002) and s.setpoint_age_s == pytest.approx(0.007)
    assert s.counters[zs.COUNTER_NAMES.index("control_steps")] == 1
    assert math.isnan(snap.state.eta[0])                                 # no position observed


def test_before_any_telemetry():
    core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    snap = Snapshotter(core.params).snapshot(core.view(), 0.0)
    assert snap.state.time_usec == 0 and all(math.isnan(v) for v in snap.state.nu + snap.state.q_NB)
    assert snap.status.failsafe == zs.Failsafe.NO_TELEMETRY_YET and snap.status.link == 0
    assert math.isnan(snap.status.telemetry_age_s) and math.isnan(snap.status.setpoint_age_s)
    assert snap.status.active_source is zs.SetpointSource.NONE
    assert snap.wrench.tau_commanded == (0.0,) * 6 and snap.actuators.forces_N == (0.0,) * 8


def test_failsafes_and_failed_thrusters():
    core = running_core("bluerov2_heavy")
    snapper = Snapshotter(core.params)
    healthy = np.ones(8, dtype=bool)
    healthy[[2, 5]] = False
    core.set_thruster_health(healthy, 0.011)
    s = snapper.snapshot(core.view(), 0.012)
    assert s.actuators.failed_mask == s.status.failed_mask == 0b100100
    assert s.status.failsafe & zs.Failsafe.THRUSTER_FAILED
    core.tick(5.0)                                                       # telemetry and setpoint time out
    s = snapper.snapshot(core.view(), 5.0)
    assert s.status.failsafe & zs.Failsafe.TELEMETRY_LOST and s.status.failsafe & zs.Failsafe.SETPOINT_LOST
    assert not s.status.link & zs.LinkFlags.VEHICLE
    assert s.setpoint.flags == zs.SetpointFlags.STREAM_LOST and s.setpoint.source is zs.SetpointSource.NONE
    assert s.wrench.tau_achieved == (0.0,) * 6 and s.actuators.forces_N == (0.0,) * 8   # nothing delivered
    assert s.status.seq == 1


def test_arbiter_source_in_setpoint_and_status():
    core = running_core("bluerov2_heavy")
    arbiter = SetpointArbiter(timeout_s=1.0)
    assert arbiter.offer_zenoh("planner-7", 0.01).accepted
    s = Snapshotter(core.params).snapshot(core.view(), 0.02, arbiter)
    assert (s.setpoint.source, s.setpoint.source_id) == (zs.SetpointSource.ZENOH, "planner-7")
    assert s.status.active_source is zs.SetpointSource.ZENOH
    assert s.status.link == zs.LinkFlags.VEHICLE | zs.LinkFlags.ZENOH_SETPOINTS


def test_position_and_attitude_in_state():
    core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    q = tuple(quaternion_from_euler(0.1, -0.2, 2.5).tolist())
    core.on_vehicle(odometry(0, q), 0.0)
    s = Snapshotter(core.params).snapshot(core.view(), 0.0, position_m_N=(4.0, -1.0, 2.0))
    assert s.state.eta[:3] == (4.0, -1.0, 2.0)
    np.testing.assert_allclose(s.state.eta[3:], [0.1, -0.2, 2.5], atol=1e-6)
    np.testing.assert_allclose(s.state.q_NB, q, atol=1e-6)


@pytest.mark.parametrize("euler", [(0, 0, 0), (0.3, -0.4, 3.0), (-2.9, 0.2, -1.0), (0.1, 1.2, 0.5),
                                   (3.1, 0.0, 3.1)])
def test_rotation_helpers(euler):
    R = rotation_zyx(*euler)
    np.testing.assert_allclose(euler_zyx_from_rotation(R), euler, atol=1e-9)
    q = quaternion_from_rotation(R)
    ref = quaternion_from_euler(*euler)
    ref = ref if ref[0] >= 0 else -ref
    np.testing.assert_allclose(q, ref, atol=1e-9)


def test_config_document_is_json_ready():
    core = running_core("cybership2")
    doc = zs.decode_config(zs.encode_config(config_document(core, "boat")))
    assert doc["dofs"] == ["u", "v", "r"] and set(doc["max_twist"]) == {"u", "v", "r"}
    assert set(doc["gains"]) == set(core.settings.gains)
    assert doc["parameters"]["SP_TIMEOUT"] == core.settings.setpoint_timeout_s


@pytest.mark.parametrize("vehicle", ["bluerov2_heavy", "cybership2"])
def test_truth_payload_of_a_simulated_step(vehicle):
    from sim_vehicle.config import SimConfig
    from sim_vehicle.simulator import SimulatedVehicle
    from sim_vehicle.truth_zenoh import truth_payload

    params = load_vehicle(VEHICLES / f"{vehicle}.toml")
    sim = SimulatedVehicle(params, SimConfig(rate_hz=300.0))
    for _ in range(7):
        record = sim.step(sim.t_s)
    odometry_time = [e for e in sim.telemetry() if isinstance(e, ev.Odometry)]
    t = zs.decode(zs.encode(truth_payload(record, params.dof_indices, 3, rate_hz=300.0)))
    assert isinstance(t, zs.Truth) and t.seq == 3
    assert t.time_usec == round(6 * 1e6 / 300.0)                     # step k = 6, as ODOMETRY stamps it
    assert odometry_time[0].time_usec == round(7 * 1e6 / 300.0)      # (the next step's telemetry)
    assert len(t.forces_N) == len(params.thrusters)
    np.testing.assert_allclose(np.linalg.norm(t.q_NB), 1.0)
    for i in range(6):
        if i not in params.dof_indices:
            assert t.tau[i] == 0.0


def test_status_carries_the_signing_refusals_the_shell_gives():
    core = running_core("bluerov2_heavy")
    status = zs.decode(Snapshotter(core.params).encoded(core.view(), 0.01, signing_counters=(3, 2, 1))[4])
    assert isinstance(status, zs.Status) and status.signing_counters == (3, 2, 1)
    unsigned_link = zs.decode(Snapshotter(core.params).encoded(core.view(), 0.01)[4])
    assert isinstance(unsigned_link, zs.Status) and unsigned_link.signing_counters == (0, 0, 0)
