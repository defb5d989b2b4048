"""QGroundControl's initial connect, replayed message by message on the in-memory pair: the requests of
its InitialConnectStateMachine (autopilot version, protocol version, component information, parameters,
mission, geofence, rally points) each get their answer at once, so QGC needs no retry and shows no
error. (QGC retries an unanswered mission request every 1.5 s, five times, then shows "Mission request
list failed, maximum retries exceeded".)"""

from __future__ import annotations

import pytest

from gcs_bridge.core import BridgeConfig
from gcs_bridge.testing import SystemPair
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavCmd, MavMissionType, MavResult, MessageId

COMPONENT_INFORMATION = 395      # REQUEST_MESSAGE targets QGC asks for that the bridge does not provide
COMPONENT_METADATA = 397


@pytest.mark.parametrize("personality", ["px4", "ardusub"])
def test_every_initial_connect_request_is_answered_at_once(personality):
    """The same sequence for QGC's PX4 and ArduPilot plugins (both run InitialConnectStateMachine)."""
    pair = SystemPair("bluerov2_heavy", bridge=BridgeConfig(personality=personality))
    pair.run(1.05)                                           # QGC hears the vehicle's HEARTBEAT first
    assert pair.gcs.of_type(ev.Heartbeat)
    steps: list[tuple[str, float, type[ev.MavlinkEvent]]] = []

    def request(name: str, send, answer: type[ev.MavlinkEvent]) -> None:   # one step of the state machine
        t = pair.now
        send()
        pair.run(0.01)
        steps.append((name, t, answer))

    request("autopilot version", lambda: pair.gcs.command(MavCmd.REQUEST_MESSAGE, MessageId.AUTOPILOT_VERSION),
            ev.AutopilotVersion)
    request("protocol version", lambda: pair.gcs.command(MavCmd.REQUEST_PROTOCOL_VERSION, 1.0), ev.ProtocolVersion)
    request("component metadata", lambda: pair.gcs.command(MavCmd.REQUEST_MESSAGE, COMPONENT_METADATA),
            ev.CommandAck)
    request("component information", lambda: pair.gcs.command(MavCmd.REQUEST_MESSAGE, COMPONENT_INFORMATION),
            ev.CommandAck)
    request("parameters", lambda: pair.gcs.send(ev.ParamRequestList(target_system=1, target_component=1)),
            ev.ParamValue)
    for mission_type in (MavMissionType.MISSION, MavMissionType.FENCE, MavMissionType.RALLY):
        request(f"mission type {mission_type}", lambda m=mission_type: pair.gcs.send(
            ev.MissionRequestList(target_system=1, target_component=1, mission_type=m)), ev.MissionCount)

    assert pair.gcs.of_type(ev.AutopilotVersion) and pair.gcs.of_type(ev.ProtocolVersion)
    assert (MavCmd.REQUEST_PROTOCOL_VERSION, MavResult.ACCEPTED) in pair.gcs.acks()
    assert [r for c, r in pair.gcs.acks() if c == MavCmd.REQUEST_MESSAGE] == [
        MavResult.ACCEPTED, MavResult.UNSUPPORTED, MavResult.UNSUPPORTED]     # QGC moves on at an UNSUPPORTED
    values = pair.gcs.of_type(ev.ParamValue)
    assert values and len(values) == values[0].param_count
    counts = pair.gcs.of_type(ev.MissionCount)
    assert [(c.mission_type, c.count) for c in counts] == [(0, 0), (1, 0), (2, 0)]
    for (name, t, answer), (_, t_next, _) in zip(steps, [*steps[1:], ("end", pair.now + 1, ev.MavlinkEvent)],
                                                 strict=True):
        assert [e for when, e in pair.gcs.timed(answer, t) if when < t_next], f"{name}: no {answer.__name__} in time"
    texts = " ".join(pair.gcs.texts())
    assert "fail" not in texts.lower() and "error" not in texts.lower()
