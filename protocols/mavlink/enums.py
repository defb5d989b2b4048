"""MAVLink enum values the bridge and the simulator use (common.xml; checked against pymavlink in the
tests). Every MAVLink number in the packages comes from here: no module redefines one."""

from __future__ import annotations

from enum import IntEnum, IntFlag


class MavFrame(IntEnum):
    """MAV_FRAME values that can appear in SET_POSITION_TARGET_LOCAL_NED (84)."""

    LOCAL_NED = 1
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8  #: deprecated; velocity/acceleration "same as BODY_FRD"
    BODY_OFFSET_NED = 9  #: deprecated; "same as BODY_FRD"
    BODY_FRD = 12
    LOCAL_FRD = 20


class PositionTargetTypemask(IntFlag):
    """POSITION_TARGET_TYPEMASK: a set bit means *ignore* that field (FORCE_SET: af* are forces)."""

    X_IGNORE = 1
    Y_IGNORE = 2
    Z_IGNORE = 4
    VX_IGNORE = 8
    VY_IGNORE = 16
    VZ_IGNORE = 32
    AX_IGNORE = 64
    AY_IGNORE = 128
    AZ_IGNORE = 256
    FORCE_SET = 512
    YAW_IGNORE = 1024
    YAW_RATE_IGNORE = 2048


class AttitudeTargetTypemask(IntFlag):
    """ATTITUDE_TARGET_TYPEMASK: a set bit means *ignore* that field."""

    BODY_ROLL_RATE_IGNORE = 1
    BODY_PITCH_RATE_IGNORE = 2
    BODY_YAW_RATE_IGNORE = 4
    THROTTLE_IGNORE = 64
    ATTITUDE_IGNORE = 128


class ManualControlExtension(IntFlag):
    """MANUAL_CONTROL.enabled_extensions: a set bit means the extension field holds valid data."""

    PITCH_S = 1  #: field ``s``, pitch-only axis
    ROLL_T = 2  #: field ``t``, roll-only axis
    AUX1 = 4
    AUX2 = 8
    AUX3 = 16
    AUX4 = 32
    AUX5 = 64
    AUX6 = 128


class FtpOpcode(IntEnum):
    """MAVLink-FTP opcodes (https://mavlink.io/en/services/ftp.html)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(IntEnum):
    """MAVLink-FTP NAK error codes, sent in ``data[0]`` of a NAK."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


class MavType(IntEnum):
    """MAV_TYPE of a HEARTBEAT: what kind of vehicle speaks."""

    GCS = 6
    AIRSHIP = 7
    GROUND_ROVER = 10
    SURFACE_BOAT = 11
    SUBMARINE = 12


#: the vehicle file's ``kind`` → the MAV_TYPE a GCS sees (a hovercraft is closest to a ground rover)
MAV_TYPE_BY_KIND = {"rov": MavType.SUBMARINE, "surface_vessel": MavType.SURFACE_BOAT,
                    "airship": MavType.AIRSHIP, "hovercraft": MavType.GROUND_ROVER}


class MavComponent(IntEnum):
    """MAV_COMPONENT ids the project speaks from or to."""

    AUTOPILOT1 = 1        # what a GCS expects a vehicle to speak from (MAVSDK finds only this one)
    MISSIONPLANNER = 190  # the usual component of a GCS


class MavAutopilot(IntEnum):
    GENERIC = 0
    ARDUPILOTMEGA = 3
    INVALID = 8
    PX4 = 12


class MavModeFlag(IntFlag):
    """HEARTBEAT.base_mode bits (also HIL_ACTUATOR_CONTROLS.mode)."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavState(IntEnum):
    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class MavResult(IntEnum):
    """COMMAND_ACK.result."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    NOT_IN_CONTROL = 10   # development.xml: the sender is not the GCS in control


class MavCmd(IntEnum):
    """MAV_CMD values the bridge answers or sends."""

    DO_SET_MODE = 176
    DO_SET_ACTUATOR = 187
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_PROTOCOL_VERSION = 519
    REQUEST_AUTOPILOT_CAPABILITIES = 520
    REQUEST_OPERATOR_CONTROL = 32100   # development.xml


class MavSeverity(IntEnum):
    """STATUSTEXT.severity (RFC 5424)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class MavMissionType(IntEnum):
    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255


class MavMissionResult(IntEnum):
    """MISSION_ACK.type."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED = 3
    NO_SPACE = 4


class MavLandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2


class GcsControlStatusFlags(IntFlag):
    SYSTEM_MANAGER = 1
    TAKEOVER_ALLOWED = 2


class MavEstimatorType(IntEnum):
    UNKNOWN = 0
    AUTOPILOT = 8


class MavParamType(IntEnum):
    REAL32 = 9


class MavSysStatusSensor(IntFlag):
    """SYS_STATUS onboard_control_sensors_* bits the bridge reports (present / enabled / health)."""

    SENSOR_MOTOR_OUTPUTS = 1 << 15
    GEOFENCE = 1 << 20
    PREARM_CHECK = 1 << 28   # healthy exactly when an arm request would be accepted (MAVSDK's is_armable)


class MavProtocolCapability(IntFlag):
    PARAM_FLOAT = 1 << 1
    COMMAND_INT = 1 << 3
    SET_ATTITUDE_TARGET = 1 << 6
    SET_POSITION_TARGET_LOCAL_NED = 1 << 7
    MAVLINK2 = 1 << 13


class MessageId(IntEnum):
    """Message ids that COMMANDs name (MAV_CMD_REQUEST_MESSAGE param 1, SET_MESSAGE_INTERVAL param 1)."""

    HEARTBEAT = 0
    SYS_STATUS = 1
    ATTITUDE = 30
    ATTITUDE_QUATERNION = 31
    LOCAL_POSITION_NED = 32
    GLOBAL_POSITION_INT = 33
    TIMESYNC = 111
    BATTERY_STATUS = 147
    AUTOPILOT_VERSION = 148
    HOME_POSITION = 242
    EXTENDED_SYS_STATE = 245
    PROTOCOL_VERSION = 300
    CONTROL_STATUS = 512
    ODOMETRY = 331
    ACTUATOR_OUTPUT_STATUS = 375


class MavDataStream(IntEnum):
    """MAV_DATA_STREAM groups of REQUEST_DATA_STREAM (ArduPilot's SRx_* stream groups)."""

    ALL = 0
    RAW_SENSORS = 1
    EXTENDED_STATUS = 2
    RC_CHANNELS = 3
    RAW_CONTROLLER = 4
    POSITION = 6
    EXTRA1 = 10
    EXTRA2 = 11
    EXTRA3 = 12


#: HIL_ACTUATOR_CONTROLS carries this many normalised channels (the PX4 simulator convention)
HIL_CHANNELS = 16
