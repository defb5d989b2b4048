"""The vehicle state table (gcs_bridge.core.vehicle_state), row by row, and its drawing in docs/."""

from __future__ import annotations

import itertools

import pytest

from gcs_bridge.core import vehicle_state as vs
from tests.conftest import ROOT

ALL_STATES = [vs.VehicleState(a, m, t, s) for a, m, t, s in
              itertools.product(vs.Arming, vs.Mode, vs.TelemetryLink, vs.SetpointStream)]


def _guard_holds(guard: vs.Guard | None, state: vs.VehicleState) -> bool:
    """The guards, written out independently of the module's own evaluation."""
    return {
        None: True,
        vs.Guard.TELEMETRY_LIVE: state.telemetry == vs.TelemetryLink.LIVE,
        vs.Guard.TELEMETRY_NOT_LIVE: state.telemetry != vs.TelemetryLink.LIVE,
        vs.Guard.OFFBOARD: state.mode == vs.Mode.OFFBOARD,
        vs.Guard.NOT_OFFBOARD: state.mode != vs.Mode.OFFBOARD,
        vs.Guard.PILOTED: state.mode in (vs.Mode.MANUAL, vs.Mode.POSITION),
        vs.Guard.NOT_PILOTED: state.mode not in (vs.Mode.MANUAL, vs.Mode.POSITION),
        vs.Guard.RAMPING: state.setpoint == vs.SetpointStream.RAMPING,
    }[guard]


@pytest.mark.parametrize("row", vs.TRANSITIONS, ids=lambda row: row.name)
def test_each_row_fires_from_each_of_its_sources_and_only_changes_its_part(row):
    matching = [s for s in ALL_STATES if s.part(row.part) in row.sources and _guard_holds(row.guard, s)]
    assert matching, f"{row.name} can never fire"
    for state in matching:
        step = vs.apply(state, row.trigger)
        assert row.name in step.fired
        expected = state.part(row.part) if row.refused else row.target
        assert step.state.part(row.part) == expected
        assert (step.refused == row.name) == row.refused
        # every other part changes only by another row of the same trigger
        others = {r.part for r in vs.TRANSITIONS if r.trigger is row.trigger and r.name in step.fired}
        for part in vs.Part:
            if part not in others:
                assert step.state.part(part) == state.part(part)


def test_only_the_parts_of_rows_that_fired_change():
    for state, trigger in itertools.product(ALL_STATES, vs.Trigger):
        step = vs.apply(state, trigger)
        changed = {p for p in vs.Part if step.state.part(p) != state.part(p)}
        moved = {r.part for r in vs.TRANSITIONS if r.name in step.fired and not r.refused}
        assert changed <= moved
        if not step.fired:
            assert step.state == state


def test_at_most_one_row_per_part_can_match():
    """The table is deterministic: for any state and trigger, no two rows of one part both match."""
    for state, trigger in itertools.product(ALL_STATES, vs.Trigger):
        for part in vs.Part:
            rows = [r for r in vs.TRANSITIONS if r.trigger is trigger and r.part is part
                    and state.part(part) in r.sources and _guard_holds(r.guard, state)]
            assert len(rows) <= 1, (state, trigger, [r.name for r in rows])


def test_row_names_are_unique_and_targets_belong_to_their_part():
    names = [r.name for r in vs.TRANSITIONS]
    assert len(names) == len(set(names))
    kinds = {vs.Part.ARMING: vs.Arming, vs.Part.MODE: vs.Mode, vs.Part.TELEMETRY: vs.TelemetryLink,
             vs.Part.SETPOINT: vs.SetpointStream}
    for row in vs.TRANSITIONS:
        assert isinstance(row.target, kinds[row.part]), row.name
        assert all(isinstance(s, kinds[row.part]) for s in row.sources), row.name


def _reachable() -> set[vs.VehicleState]:
    seen, todo = {vs.VehicleState()}, [vs.VehicleState()]
    while todo:
        state = todo.pop()
        for trigger in vs.Trigger:
            nxt = vs.apply(state, trigger).state
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_safety_properties_of_the_table():
    start = vs.VehicleState()
    assert not start.armed and start.telemetry is vs.TelemetryLink.WAITING     # a restart comes up disarmed
    reachable = _reachable()
    assert len(reachable) > 20
    for state in reachable:
        assert not state.armed or state.telemetry is vs.TelemetryLink.LIVE      # armed only with live telemetry
        if state.mode is vs.Mode.HOLD:
            assert state.setpoint in (vs.SetpointStream.NONE, vs.SetpointStream.STOPPED)   # hold follows none
        step = vs.apply(state, vs.Trigger.SETPOINT)
        if state.mode is not vs.Mode.OFFBOARD:                                   # setpoints act only in OFFBOARD
            assert step.refused and step.state == state
        step = vs.apply(state, vs.Trigger.MANUAL_INPUT)
        if state.mode not in (vs.Mode.MANUAL, vs.Mode.POSITION):                 # the pilot only in those
            assert step.refused and step.state == state
        if state.mode is not vs.Mode.OFFBOARD:                                   # no OFFBOARD without a stream
            assert vs.apply(state, vs.Trigger.MODE_OFFBOARD_NO_STREAM).state == state
        assert not vs.apply(state, vs.Trigger.TELEMETRY_TIMEOUT).state.armed   # telemetry loss disarms
        assert not vs.apply(state, vs.Trigger.SHUTDOWN).state.armed
        held = vs.apply(state, vs.Trigger.MODE_HOLD).state
        assert held.mode is vs.Mode.HOLD and held.setpoint is vs.SetpointStream.NONE
        assert vs.apply(held, vs.Trigger.SETPOINT).refused == "setpoint_refused_outside_offboard"


def test_a_typical_session_walks_through_the_table():
    names: list[str] = []
    state = vs.VehicleState()
    for trigger in (vs.Trigger.ARM, vs.Trigger.TELEMETRY, vs.Trigger.ARM, vs.Trigger.MODE_OFFBOARD_NO_STREAM,
                    vs.Trigger.SETPOINT, vs.Trigger.MODE_OFFBOARD, vs.Trigger.SETPOINT, vs.Trigger.SETPOINT_TIMEOUT,
                    vs.Trigger.RAMP_END, vs.Trigger.SETPOINT, vs.Trigger.MODE_POSITION, vs.Trigger.MANUAL_INPUT,
                    vs.Trigger.TELEMETRY_TIMEOUT, vs.Trigger.TELEMETRY, vs.Trigger.MODE_HOLD, vs.Trigger.MANUAL_INPUT):
        step = vs.apply(state, trigger)
        names += step.fired
        state = step.state
    assert names == ["arm_refused_no_telemetry", "telemetry_first", "armed", "offboard_refused_no_stream",
                     "setpoint_refused_outside_offboard", "mode_offboard", "setpoint_cleared_for_offboard",
                     "setpoint_first", "setpoint_lost", "offboard_lost_hold", "ramp_ended",
                     "setpoint_refused_outside_offboard", "mode_position", "manual_back",
                     "disarmed_telemetry_lost", "telemetry_lost", "telemetry_back", "mode_hold",
                     "setpoint_cleared_for_hold", "manual_refused_outside_piloted_modes"]
    assert state == vs.VehicleState(vs.Arming.DISARMED, vs.Mode.HOLD, vs.TelemetryLink.LIVE, vs.SetpointStream.NONE)


def test_a_lost_offboard_stream_disarms_when_the_loss_action_says_so():
    state = vs.VehicleState(vs.Arming.ARMED, vs.Mode.OFFBOARD, vs.TelemetryLink.LIVE, vs.SetpointStream.RAMPING)
    step = vs.apply(state, vs.Trigger.RAMP_END_DISARM)
    assert step.fired == ("disarmed_offboard_lost", "ramp_ended_disarming")
    assert step.state == vs.VehicleState(vs.Arming.DISARMED, vs.Mode.OFFBOARD, vs.TelemetryLink.LIVE,
                                         vs.SetpointStream.STOPPED)


def test_the_documented_table_is_the_code():
    doc = (ROOT / "docs" / "vehicle-state.md").read_text()
    assert vs.markdown_table() in doc, "regenerate with: .venv/bin/python tools/state_table.py"


def test_every_reaction_of_the_bridge_names_a_row_of_the_table():
    """A reaction keyed by a misspelt or removed row would never run."""
    from gcs_bridge.core.bridge import BridgeCore

    names = {row.name for row in vs.TRANSITIONS}
    assert set(BridgeCore.REACTIONS) <= names
    # the rows that change what the thrusters do all have a reaction
    assert {"armed", "disarmed", "disarmed_shutdown", "disarmed_telemetry_lost", "telemetry_lost",
            "telemetry_back", "setpoint_lost", "setpoint_cleared_for_hold"} <= set(BridgeCore.REACTIONS)
