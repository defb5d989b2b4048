"""The messages the bridge streams to the GCS and their rates (pure): MAV_CMD_SET_MESSAGE_INTERVAL.

Each stream has a default period; SET_MESSAGE_INTERVAL (param 1 the message id, param 2 the interval in
µs) sets it per message as the MAVLink spec says and PX4 answers: −1 stops the stream, 0 restores the
default, a positive interval sets it. HEARTBEAT keeps its 1 Hz (DENIED), a message the bridge does not
stream is FAILED, a non-finite or other negative interval DENIED. Forwarded vehicle telemetry cannot go
faster than the vehicle sends it: a shorter interval gives the vehicle's rate.

Each stream is a `PublishSchedule` (the zenoh publisher's too): its deadline advances by one period per
message sent, not from the send time, so the mean rate is the asked one even when the vehicle's samples
arrive with jitter (a "period since the last send" rule loses half a sample interval per message). A
stream more than a period behind starts afresh instead of bursting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs_bridge.core.publish_schedule import PublishSchedule
from protocols.mavlink.enums import MavResult, MessageId

#: a period of "never": the stream is stopped
STOPPED = math.inf


@dataclass(frozen=True, slots=True)
class StreamDefaults:
    telemetry_period_s: float         # ODOMETRY, ATTITUDE(_QUATERNION), LOCAL_POSITION_NED forwarded
    sys_status_period_s: float
    actuator_status_period_s: float
    global_position_period_s: float = 0.2    # 5 Hz, PX4's rate for GLOBAL_POSITION_INT on a normal link

    def periods(self) -> dict[int, float]:
        return {MessageId.ODOMETRY: self.telemetry_period_s, MessageId.ATTITUDE: self.telemetry_period_s,
                MessageId.ATTITUDE_QUATERNION: self.telemetry_period_s,
                MessageId.LOCAL_POSITION_NED: self.telemetry_period_s,
                MessageId.GLOBAL_POSITION_INT: self.global_position_period_s,
                MessageId.SYS_STATUS: self.sys_status_period_s,
                MessageId.EXTENDED_SYS_STATE: self.sys_status_period_s,
                MessageId.CONTROL_STATUS: self.sys_status_period_s,
                MessageId.ACTUATOR_OUTPUT_STATUS: self.actuator_status_period_s}


class MessageStreams:
    """Per-message periods and the deadline of each next message."""

    __slots__ = ("_defaults", "_schedules", "periods_s")

    def __init__(self, defaults: StreamDefaults) -> None:
        self._defaults = defaults.periods()
        self.periods_s: dict[int, float] = dict(self._defaults)
        self._schedules: dict[int, PublishSchedule] = {}

    def due(self, message_id: int, now: float) -> bool:
        """Whether ``message_id`` may go out at ``now``; if so, it is counted as sent."""
        period = self.periods_s[message_id]
        if period == STOPPED:
            return False
        schedule = self._schedules.get(message_id)
        if schedule is None:
            schedule = self._schedules[message_id] = PublishSchedule(period)
        return schedule.due(now)

    def set_interval(self, message_id: int, interval_us: float) -> MavResult:
        if message_id == MessageId.HEARTBEAT:
            return MavResult.DENIED
        if message_id not in self._defaults:
            return MavResult.FAILED
        if interval_us == -1:
            self.periods_s[message_id] = STOPPED
        elif interval_us == 0:
            self.periods_s[message_id] = self._defaults[message_id]
        elif math.isfinite(interval_us) and interval_us > 0:
            self.periods_s[message_id] = interval_us * 1e-6
        else:
            return MavResult.DENIED
        self._schedules.pop(message_id, None)      # the new rate starts with the next message
        return MavResult.ACCEPTED


__all__ = ["STOPPED", "MessageStreams", "StreamDefaults"]
