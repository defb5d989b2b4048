"""The mission microservice (pure), answered as PX4 answers it with nothing stored.

The bridge flies velocities, not missions, geofences or rally points, so every list is empty: a
MISSION_REQUEST_LIST gets MISSION_COUNT 0 of the type asked for (QGC asks for missions, fences and rally
points on connect and retries each 1.5 s, five times, before it shows an error); an upload is accepted
only when it is empty (MISSION_COUNT 0), otherwise refused with MAV_MISSION_UNSUPPORTED; MISSION_CLEAR_ALL
is accepted. Every answer goes back to the system and component that asked.
"""

from __future__ import annotations

from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavMissionResult

MissionRequest = ev.MissionRequestList | ev.MissionCount | ev.MissionClearAll


def answer(request: MissionRequest) -> ev.MavlinkEvent:
    to = {"target_system": request.source_system, "target_component": request.source_component,
          "mission_type": request.mission_type}
    if isinstance(request, ev.MissionRequestList):
        return ev.MissionCount(count=0, **to)
    if isinstance(request, ev.MissionCount) and request.count > 0:
        return ev.MissionAck(type=MavMissionResult.UNSUPPORTED, **to)
    return ev.MissionAck(type=MavMissionResult.ACCEPTED, **to)


__all__ = ["MissionRequest", "answer"]
