"""The messages the bridge streams to the GCS and their rates (pure): MAV_CMD_SET_MESSAGE_INTERVAL.

Each stream has a default period; SET_MESSAGE_INTERVAL (param 1 the message id, param 2 the interval in
µs) sets it per message as the MAVLink spec says and PX4 answers: −1 stops the stream, 0 restores the
default, a positive interval sets it. HEARTBEAT keeps its 1 Hz (DENIED), a message the bridge does not
stream is FAILED, a non-finite or other negative interval DENIED. Forwarded vehicle telemetry cannot go
faster than the vehicle sends it: a shorter interval gives the vehicle's rate.

REQUEST_DATA_STREAM (ArduPilot's older per-group request; the ArduPilot personality honours it, PX4
ignores it as PX4 does) sets every message of a MAV_DATA_STREAM group at once: the bridge's messages
sit in the group where ArduPilot streams the same kind of data (`DATA_STREAM_GROUPS`); a rate of 0 or
``start_stop`` 0 stops the group.

Each stream is a `PublishSchedule` (the zenoh publisher's too): its deadline advances by one period per
message sent, not from the send time, so the mean rate is the asked one even when the vehicle's samples
arrive with jitter (a "period since the last send" rule loses half a sample interval per message). A
stream more than a period behind starts afresh instead of bursting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs_bridge.core.publish_schedule import PublishSchedule
from protocols.mavlink.enums import MavDataStream, MavResult, MessageId

#: a period of "never": the stream is stopped
STOPPED = math.inf

#: REQUEST_DATA_STREAM groups → the bridge's messages in them (ArduPilot: SYS_STATUS in EXTENDED_STATUS,
#: servo outputs in RC_CHANNELS, positions in POSITION, attitude in EXTRA1, BATTERY_STATUS in EXTRA3)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    MavDataStream.EXTENDED_STATUS: (MessageId.SYS_STATUS, MessageId.EXTENDED_SYS_STATE, MessageId.CONTROL_STATUS),
    MavDataStream.RC_CHANNELS: (MessageId.ACTUATOR_OUTPUT_STATUS,),
    MavDataStream.POSITION: (MessageId.GLOBAL_POSITION_INT, MessageId.LOCAL_POSITION_NED, MessageId.ODOMETRY),
    MavDataStream.EXTRA1: (MessageId.ATTITUDE, MessageId.ATTITUDE_QUATERNION),
    MavDataStream.EXTRA3: (MessageId.BATTERY_STATUS,),
}
DATA_STREAM_GROUPS[MavDataStream.ALL] = tuple(m for group in DATA_STREAM_GROUPS.values() for m in group)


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
                MessageId.BATTERY_STATUS: self.telemetry_period_s,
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

    def next_due_s(self, message_id: int) -> float:
        """The time at which `due` says yes at the latest (it may say yes a little earlier, by the
        schedule's early allowance): the deadline; -inf before the first message, inf when stopped."""
        if self.periods_s[message_id] == STOPPED:
            return math.inf
        schedule = self._schedules.get(message_id)
        if schedule is None or schedule.deadline_s is None:
            return -math.inf
        return schedule.deadline_s

    def earliest_due_s(self, message_ids: tuple[int, ...]) -> float:
        """The earliest `next_due_s` of ``message_ids``."""
        periods, schedules = self.periods_s, self._schedules
        earliest = math.inf
        for message_id in message_ids:
            if periods[message_id] == STOPPED:
                continue
            schedule = schedules.get(message_id)
            deadline = None if schedule is None else schedule.deadline_s
            if deadline is None:
                return -math.inf
            if deadline < earliest:
                earliest = deadline
        return earliest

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

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> bool:
        """REQUEST_DATA_STREAM: every message of group ``stream_id`` at ``rate_hz`` (0 or not ``start``:
        stopped). False for a group the bridge streams nothing in (nothing changes)."""
        group = DATA_STREAM_GROUPS.get(stream_id)
        if group is None:
            return False
        interval_us = 1e6 / rate_hz if start and rate_hz > 0 else -1
        for message_id in group:
            self.set_interval(message_id, interval_us)
        return True


__all__ = ["DATA_STREAM_GROUPS", "STOPPED", "MessageStreams", "StreamDefaults"]
