"""Sans-I/O MAVLink 2 layer: :class:`MavlinkCodec` (bytes ⇄ events), setpoint interpretation, FTP NAK.

Built on pymavlink's generated ``common`` dialect class only (never ``mavutil``); no sockets, clocks
or threads. See DESIGN.md §3–§5.
"""

from protocols.mavlink.codec import MavlinkCodec, MavlinkStats, addressed_to_us, non_finite_fields
from protocols.mavlink.enums import (
    AttitudeTargetTypemask,
    FtpError,
    FtpOpcode,
    ManualControlExtension,
    MavFrame,
    PositionTargetTypemask,
)
from protocols.mavlink.events import (
    ActuatorOutputStatus,
    Attitude,
    AttitudeQuaternion,
    AutopilotVersion,
    CommandAck,
    CommandInt,
    CommandLong,
    Event,
    ExtendedSysState,
    FileTransferProtocol,
    Heartbeat,
    HilActuatorControls,
    HomePosition,
    LocalPositionNed,
    ManualControl,
    MavlinkEvent,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionRequestList,
    Odometry,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    Ping,
    SetAttitudeTarget,
    SetPositionTargetLocalNed,
    StatusText,
    SysStatus,
    Timesync,
    UnknownMessage,
    statustext_chunks,
)
from protocols.mavlink.ftp import FtpPacket, ftp_is_request, ftp_nak
from protocols.mavlink.setpoints import (
    ManualTwist,
    RatesCommand,
    SetpointRejected,
    TwistCommand,
    body_rates_from_attitude_target,
    body_twist_from_position_target,
    twist_from_manual_control,
)

__all__ = [
    "ActuatorOutputStatus", "Attitude", "AttitudeQuaternion", "AttitudeTargetTypemask", "AutopilotVersion",
    "CommandAck", "CommandInt", "CommandLong", "Event", "ExtendedSysState", "FileTransferProtocol", "FtpError",
    "FtpOpcode",
    "FtpPacket", "Heartbeat", "HilActuatorControls", "HomePosition", "LocalPositionNed", "ManualControl",
    "ManualControlExtension", "ManualTwist", "MavFrame", "MavlinkCodec", "MavlinkEvent", "MavlinkStats",
    "MissionAck", "MissionClearAll", "MissionCount", "MissionRequestList",
    "Odometry", "ParamRequestList", "ParamRequestRead", "ParamSet", "ParamValue", "Ping",
    "PositionTargetTypemask", "RatesCommand", "SetAttitudeTarget", "SetPositionTargetLocalNed",
    "SetpointRejected", "StatusText", "SysStatus", "Timesync", "TwistCommand", "UnknownMessage",
    "addressed_to_us", "body_rates_from_attitude_target", "body_twist_from_position_target", "ftp_is_request",
    "ftp_nak", "non_finite_fields", "statustext_chunks", "twist_from_manual_control",
]
