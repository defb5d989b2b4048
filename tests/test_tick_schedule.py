"""`BridgeCore.next_tick_s`: the service ticks the core only when something is due, so the deadline it
gives must be exact — a tick before it does nothing (but a status stream a little early, by its
schedule's early allowance), a tick at it does what was due — and every failsafe, heartbeat and
command-floor re-send of an on-demand schedule happens at its deadline (to the last bit for the strict
timeouts, within a nanosecond otherwise)."""

from __future__ import annotations

import copy
import itertools
import math
import random
from collections.abc import Callable

import pytest

from gcs_bridge.core import BridgeCore, Outputs
from gcs_bridge.service import RETICK_GUARD_S
from gcs_bridge.testing import vehicle_params
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec
from protocols.mavlink.enums import MavCmd, MavFrame

#: what `tick` may send before `next_tick_s` (a status stream within its early allowance)
STATUS_STREAMS = (ev.SysStatus, ev.ControlStatus, ev.ExtendedSysState, ev.ActuatorOutputStatus)

Input = tuple[float, str, ev.MavlinkEvent]
#: "before the deadline" to within a clock's nanosecond: a deadline given as a sum rounds by an ulp or two
CLOCK_NS = 1e-9


def _from_gcs(event: ev.MavlinkEvent) -> ev.MavlinkEvent:
    """``event`` as the bridge receives it from a GCS (system 255): encoded and decoded."""
    [received] = MavlinkCodec(1, 1).feed(MavlinkCodec(255, 190).encode(event), 0.0)
    return received


def _odometry(t: float) -> ev.Odometry:
    return ev.Odometry(time_usec=round(t * 1e6), frame_id=MavFrame.LOCAL_NED, child_frame_id=MavFrame.BODY_FRD,
                       position_m=(0.0, 0.0, 1.0), q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.1, 0.0, 0.0),
                       angular_velocity_rad_s=(0.0, 0.0, 0.0))


GCS_HEARTBEAT = _from_gcs(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))
SETPOINT = _from_gcs(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.BODY_FRD,
                                                  type_mask=1479, velocity_m_s=(0.2, 0.0, 0.0),
                                                  target_system=1, target_component=1))
OFFBOARD = _from_gcs(ev.CommandLong(command=MavCmd.DO_SET_MODE, params=(1.0, 6.0, 0, 0, 0, 0, 0),
                                    target_system=1, target_component=1))
ARM = _from_gcs(ev.CommandLong(command=MavCmd.COMPONENT_ARM_DISARM, params=(1.0, 0, 0, 0, 0, 0, 0),
                               target_system=1, target_component=1))


def scenario(seed: int, t0: float) -> list[Input]:
    """Telemetry at 50-200 Hz with pauses longer than the telemetry timeout, a GCS that arms in OFFBOARD,
    streams setpoints with gaps longer than the setpoint timeout, and whose heartbeat stops for a while."""
    rng = random.Random(seed)
    inputs: list[Input] = []
    t = t0
    period = 1.0 / rng.choice((50, 100, 200))
    while t < t0 + 30.0:
        t += period * rng.uniform(0.5, 1.5)
        if rng.random() < 0.004:
            t += rng.uniform(0.2, 1.5)           # telemetry pauses: around the 0.3 s timeout
        inputs.append((t, "vehicle", _odometry(t - t0)))
    t = t0 + 0.3
    inputs += [(t, "gcs", SETPOINT), (t + 0.01, "gcs", OFFBOARD), (t + 0.02, "gcs", ARM)]
    while t < t0 + 30.0:
        t += 0.05 * rng.uniform(0.5, 1.5)
        if rng.random() < 0.02:
            t += rng.uniform(0.5, 2.5)           # the stream pauses: around the 1 s timeout
        inputs.append((t, "gcs", SETPOINT))
        if rng.random() < 0.03:
            inputs += [(t + 0.001, "gcs", OFFBOARD), (t + 0.002, "gcs", ARM)]
    t = t0
    while t < t0 + 30.0:
        t += 1.0
        if t0 + 12.0 < t < t0 + 17.0:            # the owner's heartbeat is silent for 5 s (loss after 3 s)
            continue
        inputs.append((t, "gcs", GCS_HEARTBEAT))
    return sorted(inputs, key=lambda x: x[0])


def _acted(out: Outputs) -> bool:
    return bool(out.to_gcs or out.to_vehicle or out.actuator_commands)


Check = Callable[[BridgeCore, float, float, float], None]


def run_on_demand(core: BridgeCore, inputs: list[Input], check: Check | None = None) -> list[tuple[float, Outputs]]:
    """Feed ``inputs`` and tick the core exactly at `next_tick_s` (as the service does); returns the ticks
    that did something. ``check(core, now, due, next_input_s)`` runs before each tick and each input."""
    now = inputs[0][0] - 0.5
    ticks: list[tuple[float, Outputs]] = []
    i = 0
    while i < len(inputs):
        due = core.next_tick_s()
        next_input_s = inputs[i][0]
        if check is not None:
            check(core, now, due, next_input_s)
        if due <= next_input_s:
            now = max(now, due)
            out = core.tick(now)
            if _acted(out):
                ticks.append((now, out))
            if core.next_tick_s() <= now:       # the service's guard against a deadline left in the past
                now += RETICK_GUARD_S
            continue
        now, source, event = inputs[i]
        (core.on_vehicle if source == "vehicle" else core.on_gcs)(event, now)
        i += 1
    return ticks


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("t0", [0.0, 12345.678])
def test_a_tick_before_next_tick_does_nothing_and_one_at_it_does_what_was_due(seed, t0):
    rng = random.Random(seed + 100)
    core = BridgeCore(vehicle_params("bluerov2_heavy"))
    stats = {"probed": 0, "acted_at_due": 0}

    def check(core: BridgeCore, now: float, due: float, next_input_s: float) -> None:
        if rng.random() > 0.2:
            return
        stats["probed"] += 1
        end = min(due, next_input_s)
        if end > now:                             # before the deadline: nothing but an early status stream
            for t in (rng.uniform(now, end), end - CLOCK_NS):
                if t < now:
                    continue
                probe = copy.deepcopy(core)
                before = copy.deepcopy(probe.state)
                out = probe.tick(t)
                assert probe.state == before, f"tick at {t} before next_tick_s {due} changed the state"
                assert not out.to_vehicle and not out.actuator_commands, f"tick at {t} < {due} sent a command"
                assert all(isinstance(e, STATUS_STREAMS) for e in out.to_gcs), \
                    f"tick at {t} < {due} sent {[type(e).__name__ for e in out.to_gcs]}"
        if now <= due <= next_input_s:            # at the deadline: something is done
            probe = copy.deepcopy(core)
            if _acted(probe.tick(due)) or probe.state != core.state:
                stats["acted_at_due"] += 1
            else:
                # a strict deadline can round onto the clock reading: the service re-ticks this much later
                assert _acted(probe.tick(due + RETICK_GUARD_S)), f"nothing was due at next_tick_s {due}"

    ticks = run_on_demand(core, scenario(seed, t0), check)
    assert stats["probed"] > 200 and stats["acted_at_due"] > 50, stats
    assert core.counters.telemetry_timeouts >= 1 and core.counters.setpoint_timeouts >= 1
    assert ticks


def first_reading(since: float, span_s: float, *, strict: bool) -> float:
    """The first float ``now`` with ``now - since > span_s`` (strict) or ``>=``, found by stepping ulps up from
    ``since + span_s - 1e-12`` (independent of the core's own search)."""
    now = since + span_s - 1e-12
    while not (now - since > span_s if strict else now - since >= span_s):
        now = math.nextafter(now, math.inf)
    return now


def _texts(out: Outputs) -> list[str]:
    return [e.text for e in out.to_gcs if isinstance(e, ev.StatusText)]


@pytest.mark.parametrize("t0", [0.0, 9876.5])
def test_failsafes_heartbeat_and_floor_fire_exactly_at_their_deadlines(t0):
    core = BridgeCore(vehicle_params("bluerov2_heavy"))
    inputs: list[Input] = [(t0 + k * 0.01, "vehicle", _odometry(k * 0.01)) for k in range(1, 801)]   # to 8 s
    inputs += [(t0 + 0.1, "gcs", GCS_HEARTBEAT), (t0 + 0.2, "gcs", SETPOINT), (t0 + 0.21, "gcs", OFFBOARD),
               (t0 + 0.22, "gcs", ARM), (t0 + 1.0, "gcs", SETPOINT), (t0 + 1.1, "gcs", GCS_HEARTBEAT)]
    inputs.append((t0 + 20.0, "vehicle", _odometry(20.0)))     # the end
    ticks = run_on_demand(core, sorted(inputs, key=lambda x: x[0]))

    def first(pred: Callable[[Outputs], bool]) -> float:
        return next(t for t, out in ticks if pred(out))

    setpoint_timeout = core.settings.setpoint_timeout_s
    lost = first(lambda out: any("setpoint stream lost" in x for x in _texts(out)))
    assert lost == first_reading(t0 + 1.0, setpoint_timeout, strict=True)
    last_odometry = t0 + 8.0
    floor = 1.0 / core.config.floor_rate_hz
    # the telemetry stops at 8 s: the floor re-sends the last command 20 ms later, then the timeout zeroes
    resend = first(lambda out: bool(out.actuator_commands))
    assert resend == first_reading(last_odometry, floor - 1e-6, strict=False)
    timeout = first(lambda out: any("telemetry lost" in x for x in _texts(out)))
    assert timeout == first_reading(last_odometry, core.settings.telemetry_timeout_s, strict=True)
    heartbeats = [t for t, out in ticks if any(isinstance(e, ev.Heartbeat) for e in out.to_gcs)]
    gaps = [b - a for a, b in itertools.pairwise(heartbeats)]
    assert len(heartbeats) >= 15 and all(g == pytest.approx(1.0 - 1e-6, abs=1e-9) for g in gaps), gaps
    # the owner's heartbeat was last heard at 1.1 s: control released (and HOLD) 3 s later
    released = first(lambda out: any("lost: holding" in x for x in _texts(out)))
    assert released == first_reading(t0 + 1.1, core.operator.loss_timeout_s, strict=True)


def test_nothing_pending_means_no_tick_until_the_next_event():
    core = BridgeCore(vehicle_params("bluerov2_heavy"))
    assert core.next_tick_s() == -math.inf         # the first tick: heartbeat and status at once
    core.tick(5.0)
    due = core.next_tick_s()
    assert 5.0 < due <= 5.0 + core.config.actuator_status_period_s
    core.on_vehicle(_odometry(0.0), 5.01)
    assert core.next_tick_s() <= math.nextafter(5.01 + core.settings.telemetry_timeout_s, math.inf)
