"""MAVLink messages as frozen events, one class per message the bridge understands.

The same classes serve decoded input and outgoing messages. Every event has ``source_system`` /
``source_component``: filled from the frame header on decode, ignored on encode (the codec's own ids
are used). Fields keep MAVLink's meaning; vectors are tuples, units are SI unless the name says
otherwise. Floats that travel as float32 come back rounded to float32. ``q`` is always ``(w, x, y, z)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter
from reprlib import recursive_repr
from typing import Any, TypeVar, dataclass_transform

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

FTP_PAYLOAD_LEN = 251
STATUSTEXT_LEN = 50
PARAM_ID_LEN = 16
_NAN_COVARIANCE = (math.nan,) + (0.0,) * 20  # ODOMETRY: "if unknown, assign NaN to the first element"

_Class = TypeVar("_Class", bound=type)


@dataclass_transform(frozen_default=True, kw_only_default=True)
def event_class(cls: _Class) -> _Class:
    """``@dataclass(frozen=True, slots=True, kw_only=True)``: the same class with the same methods, built for
    less. `dataclasses` writes every method of every class as source and compiles it, most of this
    module's import time (a cost of every start). Here only ``__init__`` (kept in its generated form:
    events are built per datagram) and the frozen guards are compiled; ``__repr__``, ``__eq__`` and
    ``__hash__`` are closures over the field names that behave as the generated ones (the same text, the
    same tuples compared and hashed, ``NotImplemented`` for another class)."""
    made: Any = dataclass(frozen=True, slots=True, kw_only=True, repr=False, eq=False)(cls)
    names = tuple(f.name for f in dataclasses.fields(made))
    values: Callable[[Any], tuple[Any, ...]] = (
        attrgetter(*names) if len(names) > 1 else lambda event: tuple(getattr(event, n) for n in names))

    @recursive_repr()
    def __repr__(self: Any) -> str:
        shown = ", ".join(f"{n}={v!r}" for n, v in zip(names, values(self), strict=True))
        return f"{self.__class__.__qualname__}({shown})"

    def __eq__(self: Any, other: object) -> bool:
        if other.__class__ is self.__class__:
            return bool(values(self) == values(other))
        return NotImplemented

    def __hash__(self: Any) -> int:
        return hash(values(self))

    for method in (__repr__, __eq__, __hash__):
        method.__qualname__ = f"{made.__qualname__}.{method.__name__}"
        setattr(made, method.__name__, method)
    made.__dataclass_params__.repr = made.__dataclass_params__.eq = True   # what the class has, as dataclass says
    return made  # type: ignore[no-any-return]


@event_class
class MavlinkEvent:
    """Base of all events: the sender's ids (0 on events we build ourselves)."""

    source_system: int = 0
    source_component: int = 0


@event_class
class UnknownMessage(MavlinkEvent):
    """A CRC-valid message of the common dialect that has no event class (only emitted on request)."""

    msg_id: int
    name: str


@event_class
class Heartbeat(MavlinkEvent):
    """HEARTBEAT (0). ``type`` MAV_TYPE, ``autopilot`` MAV_AUTOPILOT, ``base_mode`` MAV_MODE_FLAG bits."""

    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mavlink_version: int = 3


@event_class
class SysStatus(MavlinkEvent):
    """SYS_STATUS (1). Battery fields are None for MAVLink's "not sent" values (UINT16_MAX mV, -1 cA, -1 %)."""

    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    load_permille: int = 0  #: main-loop load, MAVLink "d%" = 0.1 %
    battery_voltage_v: float | None = None  #: wire: uint16 mV
    battery_current_a: float | None = None  #: wire: int16 cA
    battery_remaining_pct: int | None = None
    drop_rate_comm_cpct: int = 0  #: "c%" = 0.01 %
    errors_comm: int = 0
    errors_count: tuple[int, int, int, int] = (0, 0, 0, 0)
    sensors_present_extended: int = 0
    sensors_enabled_extended: int = 0
    sensors_health_extended: int = 0


@event_class
class Ping(MavlinkEvent):
    """PING (4). A request has target 0/0; the reply echoes ``time_usec``/``seq`` to the requester."""

    time_usec: int
    seq: int
    target_system: int = 0
    target_component: int = 0


@event_class
class ParamRequestRead(MavlinkEvent):
    """PARAM_REQUEST_READ (20). ``param_index`` -1 means "look up by ``param_id``"."""

    param_id: str
    param_index: int = -1
    target_system: int = 0
    target_component: int = 0


@event_class
class ParamRequestList(MavlinkEvent):
    """PARAM_REQUEST_LIST (21): answer with every PARAM_VALUE, correct count and index."""

    target_system: int = 0
    target_component: int = 0


@event_class
class ParamValue(MavlinkEvent):
    """PARAM_VALUE (22). ``param_type`` MAV_PARAM_TYPE (9 = REAL32). ``value`` is float32 on the wire."""

    param_id: str
    value: float
    param_type: int
    param_count: int
    param_index: int


@event_class
class ParamSet(MavlinkEvent):
    """PARAM_SET (23); the vehicle must echo PARAM_VALUE. ``param_id`` ≤ 16 ASCII bytes."""

    param_id: str
    value: float
    param_type: int
    target_system: int = 0
    target_component: int = 0


@event_class
class Attitude(MavlinkEvent):
    """ATTITUDE (30): ZYX Euler angles of body w.r.t. NED and body angular rates (p, q, r)."""

    time_boot_ms: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    body_rates_rad_s: Vec3


@event_class
class AttitudeQuaternion(MavlinkEvent):
    """ATTITUDE_QUATERNION (31): q = (w, x, y, z) body→NED, body rates (p, q, r)."""

    time_boot_ms: int
    q: Quat
    body_rates_rad_s: Vec3
    repr_offset_q: Quat = (0.0, 0.0, 0.0, 0.0)  #: [0,0,0,0] = "not supported"


@event_class
class LocalPositionNed(MavlinkEvent):
    """LOCAL_POSITION_NED (32): position and velocity in the local NED frame."""

    time_boot_ms: int
    position_m: Vec3
    velocity_m_s: Vec3


@event_class
class ManualControl(MavlinkEvent):
    """MANUAL_CONTROL (69), raw joystick axes in -1000..1000 (INT16_MAX = axis invalid).

    ``x`` forward, ``y`` right, ``z`` thrust (up positive; ArduSub 0..1000 with 500 neutral), ``r`` yaw.
    Extension axes are valid only when their ``enabled_extensions`` bit is set: bit 0 ``s`` (pitch),
    bit 1 ``t`` (roll), bits 2..7 ``aux[0..5]``.
    """

    target: int
    x: int
    y: int
    z: int
    r: int
    buttons: int = 0
    buttons2: int = 0
    enabled_extensions: int = 0
    s: int = 0
    t: int = 0
    aux: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0)


@event_class
class CommandInt(MavlinkEvent):
    """COMMAND_INT (75). ``x``/``y`` are int32 (lat/lon degE7 or local ×1e4, per ``frame``); NaN params = unused."""

    command: int
    frame: int = 0
    current: int = 0
    autocontinue: int = 0
    params: tuple[float, float, float, float] = (math.nan,) * 4
    x: int = 0
    y: int = 0
    z: float = math.nan
    target_system: int = 0
    target_component: int = 0


@event_class
class CommandLong(MavlinkEvent):
    """COMMAND_LONG (76). ``params`` are param1..param7; unused params are NaN (MAVSDK) or 0."""

    command: int
    confirmation: int = 0
    params: tuple[float, float, float, float, float, float, float] = (0.0,) * 7
    target_system: int = 0
    target_component: int = 0


@event_class
class CommandAck(MavlinkEvent):
    """COMMAND_ACK (77). ``result`` MAV_RESULT (0 ACCEPTED); target = the commander."""

    command: int
    result: int
    progress: int = 0
    result_param2: int = 0
    target_system: int = 0
    target_component: int = 0


@event_class
class SetAttitudeTarget(MavlinkEvent):
    """SET_ATTITUDE_TARGET (82). ``type_mask`` ATTITUDE_TARGET_TYPEMASK (set bit = ignore).

    ``body_rates_rad_s`` = (roll, pitch, yaw) rate; ``thrust`` 0..1 (-1..1 if reversible).
    With bit 7 (attitude ignore) set, ``q`` is not validated: MAVSDK sends q = (0, 0, 0, 0).
    """

    time_boot_ms: int
    type_mask: int
    q: Quat
    body_rates_rad_s: Vec3
    thrust: float
    target_system: int = 0
    target_component: int = 0


@event_class
class SetPositionTargetLocalNed(MavlinkEvent):
    """SET_POSITION_TARGET_LOCAL_NED (84). ``type_mask`` POSITION_TARGET_TYPEMASK (set bit = ignore).

    Vectors are in ``coordinate_frame`` (MAV_FRAME). ``acceleration_m_s2`` are forces [N] when the
    FORCE_SET bit (512) is set. MAVSDK velocity-body: frame 8, mask 1479; MAVProxy ``velocity``: frame 8,
    mask 4039.
    """

    time_boot_ms: int
    coordinate_frame: int
    type_mask: int
    position_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    acceleration_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    target_system: int = 0
    target_component: int = 0


@event_class
class HilActuatorControls(MavlinkEvent):
    """HIL_ACTUATOR_CONTROLS (93): 16 normalised outputs, -1..1 (PX4 simulator convention).

    ``mode`` MAV_MODE_FLAG bits (armed = 128); ``flags`` HIL_ACTUATOR_CONTROLS_FLAGS (1 = lockstep).
    """

    time_usec: int
    controls: tuple[float, ...]  #: exactly 16
    mode: int = 0
    flags: int = 0


@event_class
class FileTransferProtocol(MavlinkEvent):
    """FILE_TRANSFER_PROTOCOL (110). ``payload`` is the MAVLink-FTP packet, zero-padded to 251 bytes."""

    target_network: int = 0
    target_system: int = 0
    target_component: int = 0
    payload: bytes = b""

    def __post_init__(self) -> None:
        if len(self.payload) > FTP_PAYLOAD_LEN:
            raise ValueError(f"FTP payload is {len(self.payload)} bytes, at most {FTP_PAYLOAD_LEN} fit")
        object.__setattr__(self, "payload", bytes(self.payload).ljust(FTP_PAYLOAD_LEN, b"\x00"))


@event_class
class MissionRequestList(MavlinkEvent):
    """MISSION_REQUEST_LIST (43): a GCS asks how many items of ``mission_type`` (MAV_MISSION_TYPE) there are."""

    target_system: int = 0
    target_component: int = 0
    mission_type: int = 0


@event_class
class MissionCount(MavlinkEvent):
    """MISSION_COUNT (44): the answer to MISSION_REQUEST_LIST, or the start of an upload."""

    target_system: int = 0
    target_component: int = 0
    count: int = 0
    mission_type: int = 0


@event_class
class MissionClearAll(MavlinkEvent):
    """MISSION_CLEAR_ALL (45)."""

    target_system: int = 0
    target_component: int = 0
    mission_type: int = 0


@event_class
class MissionAck(MavlinkEvent):
    """MISSION_ACK (47): ``type`` MAV_MISSION_RESULT."""

    target_system: int = 0
    target_component: int = 0
    type: int = 0
    mission_type: int = 0


@event_class
class SetMode(MavlinkEvent):
    """SET_MODE (11, deprecated for DO_SET_MODE but still sent by ArduPilot GCSs): ``base_mode`` MAV_MODE
    flags, ``custom_mode`` the autopilot's own mode number."""

    target_system: int = 0
    base_mode: int = 0
    custom_mode: int = 0


@event_class
class RequestDataStream(MavlinkEvent):
    """REQUEST_DATA_STREAM (66, deprecated for SET_MESSAGE_INTERVAL; ArduPilot GCSs send it): a
    MAV_DATA_STREAM group at ``req_message_rate`` Hz, ``start_stop`` 1 start, 0 stop."""

    target_system: int = 0
    target_component: int = 0
    req_stream_id: int = 0
    req_message_rate: int = 0
    start_stop: int = 0


@event_class
class BatteryStatus(MavlinkEvent):
    """BATTERY_STATUS (147), forwarded from the vehicle as it came: cell ``voltages`` mV (10, UINT16_MAX =
    none), ``current_battery`` cA (−1 unknown), ``battery_remaining`` % (−1 unknown), ``temperature`` cdegC."""

    id: int = 0
    battery_function: int = 0
    type: int = 0
    temperature: int = 0x7FFF
    voltages: tuple[int, ...] = (0xFFFF,) * 10   #: exactly 10
    current_battery: int = -1
    current_consumed: int = -1
    energy_consumed: int = -1
    battery_remaining: int = -1
    time_remaining: int = 0
    charge_state: int = 0
    voltages_ext: tuple[int, ...] = (0,) * 4     #: exactly 4
    mode: int = 0
    fault_bitmask: int = 0


@event_class
class Timesync(MavlinkEvent):
    """TIMESYNC (111). A request has ``tc1_ns`` = 0; the reply sets ``tc1_ns`` and echoes ``ts1_ns``."""

    tc1_ns: int
    ts1_ns: int


@event_class
class AutopilotVersion(MavlinkEvent):
    """AUTOPILOT_VERSION (148). ``capabilities`` MAV_PROTOCOL_CAPABILITY bits."""

    capabilities: int
    flight_sw_version: int = 0
    middleware_sw_version: int = 0
    os_sw_version: int = 0
    board_version: int = 0
    flight_custom_version: bytes = bytes(8)
    middleware_custom_version: bytes = bytes(8)
    os_custom_version: bytes = bytes(8)
    vendor_id: int = 0
    product_id: int = 0
    uid: int = 0
    uid2: bytes = bytes(18)


@event_class
class GlobalPositionInt(MavlinkEvent):
    """GLOBAL_POSITION_INT (33): the filtered global position (MAVSDK's ``position``, ``velocity_ned``,
    ``heading``).

    Wire: latitude/longitude int32 degE7, altitude and relative altitude int32 mm, velocity int16 cm/s
    (NED), heading uint16 cdeg with UINT16_MAX for unknown (``heading_deg`` None).
    """

    time_boot_ms: int = 0
    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    altitude_m: float = 0.0            #: above mean sea level
    relative_altitude_m: float = 0.0   #: above home
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)   #: NED
    heading_deg: float | None = None   #: 0 ≤ ψ < 360


@event_class
class ProtocolVersion(MavlinkEvent):
    """PROTOCOL_VERSION (300): the MAVLink versions a system speaks (×100: 200 = MAVLink 2) and 8-byte
    hashes of the message-definition and library sources it was built from."""

    version: int = 200
    min_version: int = 100
    max_version: int = 200
    spec_version_hash: bytes = bytes(8)
    library_version_hash: bytes = bytes(8)


@event_class
class ControlStatus(MavlinkEvent):
    """CONTROL_STATUS (512, development.xml): which GCS controls the vehicle. ``flags``
    GCS_CONTROL_STATUS_FLAGS (1 system manager, 2 takeover allowed); ``gcs_main`` 0 = nobody;
    ``gcs_secondary`` all zero in single-owner mode."""

    flags: int = 0
    gcs_main: int = 0
    gcs_secondary: tuple[int, ...] = (0,) * 10   #: exactly 10


@event_class
class HomePosition(MavlinkEvent):
    """HOME_POSITION (242). Answering it stops MAVProxy's GET_HOME_POSITION polling.

    Wire: latitude/longitude int32 degE7, altitude int32 mm (MSL); ``position_m`` local NED;
    ``approach_m`` local NED; ``q`` NaN if unknown.
    """

    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    altitude_m: float = 0.0
    position_m: Vec3 = (0.0, 0.0, 0.0)
    q: Quat = (1.0, 0.0, 0.0, 0.0)
    approach_m: Vec3 = (0.0, 0.0, 0.0)
    time_usec: int = 0


@event_class
class ExtendedSysState(MavlinkEvent):
    """EXTENDED_SYS_STATE (245): ``vtol_state`` MAV_VTOL_STATE, ``landed_state`` MAV_LANDED_STATE."""

    vtol_state: int = 0
    landed_state: int = 0


@event_class
class StatusText(MavlinkEvent):
    """STATUSTEXT (253). ASCII, ≤ 50 bytes per frame; encode truncates (use ``statustext_chunks``).

    ``severity`` MAV_SEVERITY (0 emergency … 7 debug). ``id`` 0 = single message, otherwise the chunk
    group id with ``chunk_seq`` 0, 1, …; a chunk shorter than 50 bytes ends the group.
    """

    severity: int
    text: str
    id: int = 0
    chunk_seq: int = 0


@event_class
class Odometry(MavlinkEvent):
    """ODOMETRY (331). Pose in ``frame_id``, twist in ``child_frame_id`` (MAV_FRAME; body FRD = 12).

    ``q`` (w, x, y, z) rotates ``child_frame_id`` into ``frame_id``. Covariances are the 21-element upper
    triangles; NaN in the first element means unknown.
    """

    time_usec: int
    frame_id: int
    child_frame_id: int
    position_m: Vec3
    q: Quat
    velocity_m_s: Vec3  #: in child_frame_id
    angular_velocity_rad_s: Vec3  #: roll, pitch, yaw rate in child_frame_id
    pose_covariance: tuple[float, ...] = _NAN_COVARIANCE
    velocity_covariance: tuple[float, ...] = _NAN_COVARIANCE
    reset_counter: int = 0
    estimator_type: int = 0
    quality_pct: int = 0  #: -1 = failed, 0 = unknown, 1..100


@event_class
class ActuatorOutputStatus(MavlinkEvent):
    """ACTUATOR_OUTPUT_STATUS (375): ``active`` outputs (PX4: a count), 32 raw output values."""

    time_usec: int
    active: int
    actuator: tuple[float, ...]  #: exactly 32


#: Union of everything :class:`~protocols.mavlink.codec.MavlinkCodec` can emit or encode.
Event = MavlinkEvent


def statustext_chunks(severity: int, text: str, chunk_id: int) -> list[StatusText]:
    """Split ``text`` into STATUSTEXT chunks of ≤ 50 bytes sharing ``chunk_id`` (1..65535).

    Text of exactly k·50 bytes gets an empty final chunk, which marks the end of the group.
    """
    if not 1 <= chunk_id <= 0xFFFF:
        raise ValueError(f"chunk_id must be in 1..65535, got {chunk_id}")
    raw = text.encode("ascii", "replace")
    pieces = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)] or [b""]
    if len(pieces[-1]) == STATUSTEXT_LEN:
        pieces.append(b"")
    if len(pieces) > 256:
        raise ValueError(f"text of {len(raw)} bytes needs more than 256 chunks")
    return [StatusText(severity=severity, text=p.decode("ascii"), id=chunk_id, chunk_seq=i)
            for i, p in enumerate(pieces)]
