"""The zenoh key space and payload schema of gcs-bridge (pure: no zenoh, no I/O). Layouts: docs/zenoh.md.

Key space (``<vehicle>`` is a name checked by `check_vehicle_name`)::

    gcs_bridge/<vehicle>/state          State        published by the bridge
    gcs_bridge/<vehicle>/setpoint       Setpoint     published by the bridge
    gcs_bridge/<vehicle>/wrench         Wrench       published by the bridge
    gcs_bridge/<vehicle>/actuators      Actuators    published by the bridge
    gcs_bridge/<vehicle>/status         Status       published by the bridge
    gcs_bridge/<vehicle>/cmd/velocity   CmdVelocity  subscribed by the bridge (input)
    gcs_bridge/<vehicle>/config         JSON         queryable of the bridge (`encode_config`)
    sim_vehicle/<vehicle>/truth         Truth        published by sim-vehicle (never read by the bridge)

Encoding: a fixed little-endian binary layout per message (`struct`, no dependency, readable from any
language with a struct/byte-buffer library or a numpy dtype), behind an 8-byte header
``magic "GB" | schema version u8 | kind u8 | body length u32``. The header is 8 bytes and every body
keeps its float64 fields at offsets that are multiples of 8 from the start of the payload, so a reader
can also cast a buffer in place. ``decode`` never raises anything but `SchemaError` on any input.

Vectors follow DESIGN.md §4: Fossen order ``[u, v, w, p, q, r]`` / ``[X, Y, Z, K, M, N]``, body FRD,
earth NED, SI units, ZYX Euler angles, quaternions ``(w, x, y, z)``. Six-vectors are always full 6-DOF;
DOFs a reduced model does not control are NaN and have their bit clear in ``dof_mask`` (bit i = DOF i).
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, TypeVar, cast, overload

_OptTwist = tuple[float | None, float | None, float | None, float | None, float | None, float | None]

SCHEMA_VERSION = 3   # 2: Status carries the signing refusals; 3: the CAN counters and the zenoh command feedback
SUPPORTED_VERSIONS = (3,)
MAGIC = b"GB"
HEADER = struct.Struct("<2sBBI")          # magic, version, kind, body length
HEADER_SIZE = HEADER.size                 # 8
MAX_THRUSTERS = 32                        # masks are u32
SOURCE_ID_LEN = 16                        # bytes, ASCII, NUL-padded
ALL_DOFS = 0b111111

BRIDGE_ROOT = "gcs_bridge"
SIM_ROOT = "sim_vehicle"
BRIDGE_TOPICS = ("state", "setpoint", "wrench", "actuators", "status")
CMD_VELOCITY_TOPIC = "cmd/velocity"
CONFIG_TOPIC = "config"
TRUTH_TOPIC = "truth"
CONFIG_SCHEMA = "gcs_bridge/config"
CONFIG_VERSION = 1

_VEHICLE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_SOURCE_ID = re.compile(r"[A-Za-z0-9_.:-]*")

Vec6 = tuple[float, float, float, float, float, float]
Quat = tuple[float, float, float, float]


class SchemaError(ValueError):
    """A payload or key that is not valid under this schema; the message is one sentence."""


class UnsupportedVersion(SchemaError):
    """A well-formed header carrying a schema version this reader does not know."""

    def __init__(self, version: int) -> None:
        self.version = version
        known = ", ".join(str(v) for v in SUPPORTED_VERSIONS)
        super().__init__(f"payload schema version {version} is not supported by this reader (it reads version "
                         f"{known}); upgrade the reader or run the publisher at a matching version")


class Kind(IntEnum):
    """Message kind, byte 3 of the header."""

    STATE = 1
    SETPOINT = 2
    WRENCH = 3
    ACTUATORS = 4
    STATUS = 5
    CMD_VELOCITY = 6
    TRUTH = 7


class Mode(IntEnum):
    """The bridge's flight mode (PX4 names as the MAVLink side reports them)."""

    UNKNOWN = 0
    MANUAL = 1
    POSITION = 2
    OFFBOARD = 3
    HOLD = 4


class SetpointSource(IntEnum):
    """Who the current velocity setpoint comes from."""

    NONE = 0        # no setpoint ever, or none in force
    MAVLINK = 1     # a MAVLink GCS (SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET, MANUAL_CONTROL)
    ZENOH = 2       # gcs_bridge/<vehicle>/cmd/velocity
    OTHER = 3       # known to be set, source not tracked (no arbiter)


class Controller(IntEnum):
    TRANSFORMED = 0   # the paper's law, K_D = Φᵀ k_D Φ
    CLASSICAL = 1     # the baseline, K_D = k_D


class Failsafe:
    """Bits of `Status.failsafe`."""

    TELEMETRY_LOST = 1 << 0     # vehicle telemetry timed out: thrusters zeroed
    SETPOINT_LOST = 1 << 1      # setpoint stream timed out: ν_d ramps to zero
    THRUSTER_FAILED = 1 << 2    # at least one thruster marked failed (re-allocated around)
    DOF_UNREACHABLE = 1 << 3    # the healthy thrusters cannot hold some controlled DOF
    NO_TELEMETRY_YET = 1 << 4   # never had vehicle telemetry


class LinkFlags:
    """Bits of `Status.link`."""

    VEHICLE = 1 << 0            # vehicle telemetry live
    MAVLINK_SETPOINTS = 1 << 1  # a MAVLink setpoint stream is live
    ZENOH_SETPOINTS = 1 << 2    # a zenoh setpoint stream is live


class SetpointFlags:
    """Bits of `Setpoint.flags`."""

    STREAM_LOST = 1 << 0        # the stream timed out; ν_d is the ramp to zero


# Counters carried by Status, in wire order (names of gcs_bridge.core.bridge.Counters fields).
COUNTER_NAMES = ("setpoints_accepted", "setpoints_rejected", "setpoints_clamped", "foreign_target",
                 "non_finite_telemetry", "control_steps", "duplicate_telemetry", "commands_zeroed_nonfinite",
                 "telemetry_timeouts", "setpoint_timeouts", "foreign_source")
# MAVLink frames the GCS links refused because of signing (summed over the links), in wire order
SIGNING_COUNTER_NAMES = ("signing_unsigned", "signing_bad_signature", "signing_replayed")
# the DroneCAN output (zero without CAN), in wire order: garbage frames / transfers dropped by the decoder,
# esc.Status from a node other than the one bound to its slot, sends slower than the send timeout,
# failed sends, RawCommands from another node
CAN_COUNTER_NAMES = ("can_rx_garbage", "can_foreign_status", "can_late_sends", "can_send_failures",
                     "can_foreign_raw_commands")
# what became of the cmd/velocity samples the bridge received, in wire order: handed to the controller,
# refused (arbitration: a MAVLink stream or another zenoh source holds the setpoint; or the core refused it),
# not a valid CmdVelocity, a duplicate or out-of-order sequence number
ZENOH_COMMAND_COUNTER_NAMES = ("zenoh_cmd_accepted", "zenoh_cmd_rejected", "zenoh_cmd_malformed", "zenoh_cmd_stale")
REASON_LEN = 48                           # bytes of Status.last_rejection, ASCII, NUL-padded


# ---------------------------------------------------------------------------------------------- payloads

@dataclass(frozen=True, slots=True)
class State:
    """Vehicle state as the bridge sees it. ``time_usec``: the vehicle's telemetry time (the control clock).
    ``nu``: body twist; ``eta``: NED position (NaN until the vehicle sent one) and ZYX Euler angles;
    ``q_NB``: attitude quaternion (w, x, y, z), body to NED."""

    seq: int
    time_usec: int
    dof_mask: int
    nu: Vec6
    eta: Vec6
    q_NB: Quat


@dataclass(frozen=True, slots=True)
class Setpoint:
    """ν_d in force (body, after clamping, during a loss ramp the ramped value) and where it came from."""

    seq: int
    time_usec: int
    dof_mask: int
    source: SetpointSource
    source_id: str        # zenoh source id, "mavlink", or ""
    flags: int            # SetpointFlags
    nu_d: Vec6


@dataclass(frozen=True, slots=True)
class Wrench:
    """τ the law asked for, τ the allocation delivers (B f), and their difference (not delivered)."""

    seq: int
    time_usec: int
    dof_mask: int
    tau_commanded: Vec6
    tau_achieved: Vec6
    tau_unallocated: Vec6


@dataclass(frozen=True, slots=True)
class Actuators:
    """Per thruster (vehicle-file order): normalised command −1..1 as sent, force N; bit masks."""

    seq: int
    time_usec: int
    commands: tuple[float, ...]
    forces_N: tuple[float, ...]
    saturated_mask: int
    failed_mask: int


@dataclass(frozen=True, slots=True)
class Status:
    """Arming, mode, failsafes, link health, counters. Ages in s on the bridge's clock (NaN = never)."""

    seq: int
    time_usec: int
    armed: bool
    mode: Mode
    failsafe: int                 # Failsafe bits
    link: int                     # LinkFlags bits
    active_source: SetpointSource
    controller: Controller
    n_thrusters: int
    failed_mask: int
    telemetry_age_s: float
    setpoint_age_s: float
    counters: tuple[int, ...]     # COUNTER_NAMES order
    signing_counters: tuple[int, ...] = (0, 0, 0)   # SIGNING_COUNTER_NAMES order
    can_counters: tuple[int, ...] = (0, 0, 0, 0, 0)   # CAN_COUNTER_NAMES order
    zenoh_command_counters: tuple[int, ...] = (0, 0, 0, 0)   # ZENOH_COMMAND_COUNTER_NAMES order
    last_rejection: str = ""      # why the last refused (or malformed, or stale) zenoh command was refused


@dataclass(frozen=True, slots=True)
class CmdVelocity:
    """A body-twist setpoint (u, v, w, p, q, r) in m/s, rad/s; None = component not set (held).
    ``source_id`` names the sender (≤ 16 ASCII characters); ``seq`` increases per message of a sender;
    ``time_usec`` is the sender's clock (informational, 0 if none)."""

    seq: int
    time_usec: int
    source_id: str
    twist: _OptTwist


@dataclass(frozen=True, slots=True)
class Truth:
    """Simulator ground truth at step time ``time_usec``: state and the wrench/forces applied over the step."""

    seq: int
    time_usec: int
    armed: bool
    eta: Vec6
    q_NB: Quat
    nu: Vec6
    tau: Vec6
    forces_N: tuple[float, ...]


Payload = State | Setpoint | Wrench | Actuators | Status | CmdVelocity | Truth

# fixed-size bodies (after the header); Actuators and Truth add n float64 arrays
_STATE = struct.Struct("<IB3xQ6d6d4d")
_SETPOINT = struct.Struct("<IBBBxQ6d16s")
_WRENCH = struct.Struct("<IB3xQ6d6d6d")
_ACTUATORS = struct.Struct("<IB3xQII")
_STATUS_COUNTERS = len(COUNTER_NAMES) + len(SIGNING_COUNTER_NAMES) + len(CAN_COUNTER_NAMES) + len(
    ZENOH_COMMAND_COUNTER_NAMES)
_STATUS = struct.Struct(f"<IBBHQddBBBBI{_STATUS_COUNTERS}I{REASON_LEN}s")
_CMD = struct.Struct("<IB3xQ6d16s")
_TRUTH = struct.Struct("<IBB2xQ6d4d6d6d")
BODY_SIZES = {Kind.STATE: _STATE.size, Kind.SETPOINT: _SETPOINT.size, Kind.WRENCH: _WRENCH.size,
              Kind.ACTUATORS: _ACTUATORS.size, Kind.STATUS: _STATUS.size, Kind.CMD_VELOCITY: _CMD.size,
              Kind.TRUTH: _TRUTH.size}   # minimum body sizes (Actuators: + 16 n, Truth: + 8 n)
_U32 = 0xFFFFFFFF
_NAN = math.nan


# ---------------------------------------------------------------------------------------------- encode
# `pack_*` take the fields positionally (the dataclass field order) and return header + body in one
# `struct` call: the bridge's publish path uses them directly, without building dataclasses.

def _full_struct(body: struct.Struct) -> struct.Struct:
    return struct.Struct(HEADER.format + body.format.lstrip("<"))


_STATE_W, _SETPOINT_W, _WRENCH_W = _full_struct(_STATE), _full_struct(_SETPOINT), _full_struct(_WRENCH)
_STATUS_W, _CMD_W, _TRUTH_W = _full_struct(_STATUS), _full_struct(_CMD), _full_struct(_TRUTH)
_ACTUATORS_W: dict[int, struct.Struct] = {
    n: struct.Struct(HEADER.format + _ACTUATORS.format.lstrip("<") + f"{2 * n}d") for n in range(MAX_THRUSTERS + 1)}
_TRUTH_N: dict[int, struct.Struct] = {
    n: struct.Struct(_TRUTH_W.format + f"{n}d") for n in range(MAX_THRUSTERS + 1)}


def _spans(start: int, *lengths: int) -> list[slice]:
    out = []
    for n in lengths:
        out.append(slice(start, start + n))
        start += n
    return out


# where each counter group sits in the unpacked Status tuple
_COUNTERS_AT, _SIGNING_AT, _CAN_AT, _ZENOH_COMMANDS_AT = _spans(
    12, len(COUNTER_NAMES), len(SIGNING_COUNTER_NAMES), len(CAN_COUNTER_NAMES), len(ZENOH_COMMAND_COUNTER_NAMES))


def reason_bytes(text: str) -> bytes:
    """A rejection reason as it fits Status: printable ASCII (others become '?'), cut to REASON_LEN."""
    printable = "".join(c if " " <= c <= "~" else "?" for c in text)
    return printable.encode("ascii")[:REASON_LEN]


def _reason_str(raw: bytes) -> str:
    """Human text: decoded leniently (a bad byte becomes '?', never an error)."""
    return "".join(chr(b) if 32 <= b <= 126 else "?" for b in raw.rstrip(b"\0"))


def _source_bytes(source_id: str) -> bytes:
    if len(source_id) > SOURCE_ID_LEN or not _SOURCE_ID.fullmatch(source_id):
        raise SchemaError(f"source id {source_id!r} must be at most {SOURCE_ID_LEN} characters of "
                          "A-Z a-z 0-9 _ . : -")
    return source_id.encode("ascii")


def _fit(name: str, fn: Callable[..., bytes], *args: Any) -> bytes:
    try:
        return fn(*args)
    except (struct.error, TypeError, OverflowError) as exc:
        raise SchemaError(f"{name} does not fit its layout: {exc}") from None


def pack_state(seq: int, time_usec: int, dof_mask: int, nu: Vec6, eta: Vec6, q_NB: Quat) -> bytes:
    return _fit("State", lambda: _STATE_W.pack(MAGIC, SCHEMA_VERSION, Kind.STATE, _STATE.size, seq, dof_mask,
                                                time_usec, *nu, *eta, *q_NB))


def pack_setpoint(seq: int, time_usec: int, dof_mask: int, source: int, source_id: str, flags: int,
                  nu_d: Vec6) -> bytes:
    sid = _source_bytes(source_id)
    return _fit("Setpoint", lambda: _SETPOINT_W.pack(MAGIC, SCHEMA_VERSION, Kind.SETPOINT, _SETPOINT.size, seq,
                                                      dof_mask, int(source), flags, time_usec, *nu_d, sid))


def pack_wrench(seq: int, time_usec: int, dof_mask: int, tau_commanded: Vec6, tau_achieved: Vec6,
                tau_unallocated: Vec6) -> bytes:
    return _fit("Wrench", lambda: _WRENCH_W.pack(MAGIC, SCHEMA_VERSION, Kind.WRENCH, _WRENCH.size, seq, dof_mask,
                                                  time_usec, *tau_commanded, *tau_achieved, *tau_unallocated))


def pack_actuators(seq: int, time_usec: int, commands: Sequence[float], forces_N: Sequence[float],
                   saturated_mask: int, failed_mask: int) -> bytes:
    n = len(commands)
    if len(forces_N) != n or n > MAX_THRUSTERS:
        raise SchemaError(f"actuators need as many forces as commands, at most {MAX_THRUSTERS}; "
                          f"got {n} commands and {len(forces_N)} forces")
    return _fit("Actuators", lambda: _ACTUATORS_W[n].pack(
        MAGIC, SCHEMA_VERSION, Kind.ACTUATORS, _ACTUATORS.size + 16 * n, seq, n, time_usec, saturated_mask,
        failed_mask, *commands, *forces_N))


def pack_status(seq: int, time_usec: int, armed: bool, mode: int, failsafe: int, link: int, active_source: int,
                controller: int, n_thrusters: int, failed_mask: int, telemetry_age_s: float,
                setpoint_age_s: float, counters: Sequence[int], signing_counters: Sequence[int] = (0, 0, 0),
                can_counters: Sequence[int] = (0, 0, 0, 0, 0),
                zenoh_command_counters: Sequence[int] = (0, 0, 0, 0), last_rejection: str = "") -> bytes:
    if len(counters) != len(COUNTER_NAMES):
        raise SchemaError(f"status carries {len(COUNTER_NAMES)} counters, got {len(counters)}")
    if len(signing_counters) != len(SIGNING_COUNTER_NAMES):
        raise SchemaError(f"status carries {len(SIGNING_COUNTER_NAMES)} signing counters, got {len(signing_counters)}")
    if len(can_counters) != len(CAN_COUNTER_NAMES):
        raise SchemaError(f"status carries {len(CAN_COUNTER_NAMES)} CAN counters, got {len(can_counters)}")
    if len(zenoh_command_counters) != len(ZENOH_COMMAND_COUNTER_NAMES):
        raise SchemaError(f"status carries {len(ZENOH_COMMAND_COUNTER_NAMES)} zenoh command counters, "
                          f"got {len(zenoh_command_counters)}")
    return _fit("Status", lambda: _STATUS_W.pack(
        MAGIC, SCHEMA_VERSION, Kind.STATUS, _STATUS.size, seq, 1 if armed else 0, int(mode), failsafe,
        time_usec, telemetry_age_s, setpoint_age_s, int(active_source), int(controller), link, n_thrusters,
        failed_mask, *(c if c <= _U32 else _U32 for c in (*counters, *signing_counters, *can_counters,
                                                          *zenoh_command_counters)),
        reason_bytes(last_rejection)))


def pack_cmd_velocity(seq: int, time_usec: int, source_id: str, twist: Sequence[float | None]) -> bytes:
    if len(twist) != 6:
        raise SchemaError(f"a velocity command has 6 components, got {len(twist)}")
    sid = _source_bytes(source_id)
    mask = sum(1 << i for i, v in enumerate(twist) if v is not None)
    return _fit("CmdVelocity", lambda: _CMD_W.pack(
        MAGIC, SCHEMA_VERSION, Kind.CMD_VELOCITY, _CMD.size, seq, mask, time_usec,
        *(_NAN if v is None else v for v in twist), sid))


def pack_truth(seq: int, time_usec: int, armed: bool, eta: Vec6, q_NB: Quat, nu: Vec6, tau: Vec6,
               forces_N: Sequence[float]) -> bytes:
    n = len(forces_N)
    if n > MAX_THRUSTERS:
        raise SchemaError(f"truth carries at most {MAX_THRUSTERS} thruster forces, got {n}")
    return _fit("Truth", lambda: _TRUTH_N[n].pack(
        MAGIC, SCHEMA_VERSION, Kind.TRUTH, _TRUTH.size + 8 * n, seq, n, 1 if armed else 0, time_usec, *eta, *q_NB,
        *nu, *tau, *forces_N))


def encode(payload: Payload) -> bytes:
    """Header + body of ``payload``. Raises SchemaError for values the layout cannot carry (our misuse)."""
    p = payload
    if isinstance(p, State):
        return pack_state(p.seq, p.time_usec, p.dof_mask, p.nu, p.eta, p.q_NB)
    if isinstance(p, Setpoint):
        return pack_setpoint(p.seq, p.time_usec, p.dof_mask, p.source, p.source_id, p.flags, p.nu_d)
    if isinstance(p, Wrench):
        return pack_wrench(p.seq, p.time_usec, p.dof_mask, p.tau_commanded, p.tau_achieved, p.tau_unallocated)
    if isinstance(p, Actuators):
        return pack_actuators(p.seq, p.time_usec, p.commands, p.forces_N, p.saturated_mask, p.failed_mask)
    if isinstance(p, Status):
        return pack_status(p.seq, p.time_usec, p.armed, p.mode, p.failsafe, p.link, p.active_source,
                           p.controller, p.n_thrusters, p.failed_mask, p.telemetry_age_s, p.setpoint_age_s,
                           p.counters, p.signing_counters, p.can_counters, p.zenoh_command_counters,
                           p.last_rejection)
    if isinstance(p, CmdVelocity):
        return pack_cmd_velocity(p.seq, p.time_usec, p.source_id, p.twist)
    if isinstance(p, Truth):
        return pack_truth(p.seq, p.time_usec, p.armed, p.eta, p.q_NB, p.nu, p.tau, p.forces_N)
    raise SchemaError(f"{type(payload).__name__} is not a payload of this schema")


# ---------------------------------------------------------------------------------------------- decode

def peek_header(data: bytes) -> tuple[int, Kind]:
    """(version, kind) of a payload, checking magic, version, kind and length; raises SchemaError."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise SchemaError(f"a payload is bytes, got {type(data).__name__}")
    if len(data) < HEADER_SIZE:
        raise SchemaError(f"payload of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, kind, length = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise SchemaError(f"not a gcs-bridge payload (magic {bytes(magic)!r}, expected {MAGIC!r})")
    if version not in SUPPORTED_VERSIONS:
        raise UnsupportedVersion(version)
    try:
        k = Kind(kind)
    except ValueError:
        raise SchemaError(f"unknown message kind {kind} in a version {version} payload") from None
    if length != len(data) - HEADER_SIZE:
        raise SchemaError(f"{k.name} header says {length} body bytes, payload has {len(data) - HEADER_SIZE}")
    return version, k


def _enum(cls: type[IntEnum], value: int, what: str) -> Any:
    try:
        return cls(value)
    except ValueError:
        raise SchemaError(f"unknown {what} code {value}") from None


def _source_str(raw: bytes) -> str:
    text = raw.rstrip(b"\0")
    if b"\0" in text:
        raise SchemaError("source id has a NUL inside it")
    try:
        s = text.decode("ascii")
    except UnicodeDecodeError:
        raise SchemaError("source id is not ASCII") from None
    if not _SOURCE_ID.fullmatch(s):
        raise SchemaError(f"source id {s!r} has characters outside A-Z a-z 0-9 _ . : -")
    return s


def _exact(kind: Kind, body: memoryview, size: int) -> None:
    if len(body) != size:
        raise SchemaError(f"{kind.name} body must be {size} bytes, got {len(body)}")


_PayloadT = TypeVar("_PayloadT", bound=Payload)


@overload
def decode(data: bytes, expect: None = None) -> Payload: ...
@overload
def decode(data: bytes, expect: type[_PayloadT]) -> _PayloadT: ...


def decode(data: bytes, expect: type[_PayloadT] | None = None) -> Payload:
    """The payload in ``data``; with ``expect``, also checks it is that class. Raises only SchemaError."""
    _, kind = peek_header(data)
    body = memoryview(data)[HEADER_SIZE:]
    payload = _decode_body(kind, body)
    if expect is not None and not isinstance(payload, expect):
        raise SchemaError(f"expected a {expect.__name__} payload, got {type(payload).__name__}")
    return payload


def _decode_body(kind: Kind, body: memoryview) -> Payload:
    if kind is Kind.STATE:
        _exact(kind, body, _STATE.size)
        v = _STATE.unpack(body)
        return State(seq=v[0], dof_mask=v[1], time_usec=v[2], nu=v[3:9], eta=v[9:15], q_NB=v[15:19])
    if kind is Kind.SETPOINT:
        _exact(kind, body, _SETPOINT.size)
        v = _SETPOINT.unpack(body)
        return Setpoint(seq=v[0], dof_mask=v[1], source=_enum(SetpointSource, v[2], "setpoint source"),
                        flags=v[3], time_usec=v[4], nu_d=v[5:11], source_id=_source_str(v[11]))
    if kind is Kind.WRENCH:
        _exact(kind, body, _WRENCH.size)
        v = _WRENCH.unpack(body)
        return Wrench(seq=v[0], dof_mask=v[1], time_usec=v[2], tau_commanded=v[3:9], tau_achieved=v[9:15],
                      tau_unallocated=v[15:21])
    if kind is Kind.ACTUATORS:
        if len(body) < _ACTUATORS.size:
            raise SchemaError(f"ACTUATORS body must be at least {_ACTUATORS.size} bytes, got {len(body)}")
        seq, n, time_usec, saturated, failed = _ACTUATORS.unpack_from(body)
        if n > MAX_THRUSTERS:
            raise SchemaError(f"ACTUATORS claims {n} thrusters, at most {MAX_THRUSTERS}")
        _exact(kind, body, _ACTUATORS.size + 16 * n)
        arrays = struct.unpack_from(f"<{2 * n}d", body, _ACTUATORS.size)
        return Actuators(seq=seq, time_usec=time_usec, commands=arrays[:n], forces_N=arrays[n:],
                         saturated_mask=saturated, failed_mask=failed)
    if kind is Kind.STATUS:
        _exact(kind, body, _STATUS.size)
        v = _STATUS.unpack(body)
        if v[1] > 1:
            raise SchemaError(f"STATUS armed must be 0 or 1, got {v[1]}")
        if v[10] > MAX_THRUSTERS:
            raise SchemaError(f"STATUS claims {v[10]} thrusters, at most {MAX_THRUSTERS}")
        return Status(seq=v[0], armed=bool(v[1]), mode=_enum(Mode, v[2], "mode"), failsafe=v[3],
                      time_usec=v[4], telemetry_age_s=v[5], setpoint_age_s=v[6],
                      active_source=_enum(SetpointSource, v[7], "setpoint source"),
                      controller=_enum(Controller, v[8], "controller"), link=v[9], n_thrusters=v[10],
                      failed_mask=v[11], counters=v[_COUNTERS_AT], signing_counters=v[_SIGNING_AT],
                      can_counters=v[_CAN_AT], zenoh_command_counters=v[_ZENOH_COMMANDS_AT],
                      last_rejection=_reason_str(v[-1]))
    if kind is Kind.CMD_VELOCITY:
        _exact(kind, body, _CMD.size)
        v = _CMD.unpack(body)
        mask = v[1]
        if mask > ALL_DOFS:
            raise SchemaError(f"CMD_VELOCITY validity mask {mask:#x} has bits beyond the 6 components")
        # the _CMD layout holds exactly six twist floats, v[3:9]
        twist = cast(_OptTwist, tuple(x if mask >> i & 1 else None for i, x in enumerate(v[3:9])))
        return CmdVelocity(seq=v[0], time_usec=v[2], twist=twist, source_id=_source_str(v[9]))
    # kind is Kind.TRUTH (peek_header admits only known kinds)
    if len(body) < _TRUTH.size:
        raise SchemaError(f"TRUTH body must be at least {_TRUTH.size} bytes, got {len(body)}")
    v = _TRUTH.unpack_from(body)
    n = v[1]
    if n > MAX_THRUSTERS:
        raise SchemaError(f"TRUTH claims {n} thrusters, at most {MAX_THRUSTERS}")
    if v[2] > 1:
        raise SchemaError(f"TRUTH armed must be 0 or 1, got {v[2]}")
    _exact(Kind.TRUTH, body, _TRUTH.size + 8 * n)
    return Truth(seq=v[0], armed=bool(v[2]), time_usec=v[3], eta=v[4:10], q_NB=v[10:14], nu=v[14:20],
                 tau=v[20:26], forces_N=struct.unpack_from(f"<{n}d", body, _TRUTH.size))


# ---------------------------------------------------------------------------------------------- config

def encode_config(document: Mapping[str, Any]) -> bytes:
    """The config queryable's answer: UTF-8 JSON, ``{"schema": CONFIG_SCHEMA, "version": 1, ...}``.
    Raises SchemaError for a document JSON cannot carry (NaN, non-string keys)."""
    try:
        return json.dumps({"schema": CONFIG_SCHEMA, "version": CONFIG_VERSION, **document},
                          allow_nan=False, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"config document cannot be encoded as JSON: {exc}") from None


def decode_config(data: bytes) -> dict[str, Any]:
    """The config document; raises SchemaError for anything else (and names an unknown version)."""
    try:
        doc = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, TypeError, RecursionError):
        raise SchemaError("config reply is not UTF-8 JSON") from None
    if not isinstance(doc, dict) or doc.get("schema") != CONFIG_SCHEMA:
        raise SchemaError(f"config reply is not a {CONFIG_SCHEMA} document")
    if doc.get("version") != CONFIG_VERSION:
        raise SchemaError(f"config document version {doc.get('version')!r} is not supported by this reader "
                          f"(it reads version {CONFIG_VERSION})")
    return doc


# ---------------------------------------------------------------------------------------------- keys

def check_vehicle_name(name: str) -> str:
    """``name`` if it is safe as one key-expression chunk (1–64 of A-Z a-z 0-9 _ . -, starting with a
    letter or digit: no ``/``, wildcards ``*``/``$``, ``?``, ``#``, ``@``); else SchemaError."""
    if not isinstance(name, str) or not _VEHICLE_NAME.fullmatch(name):
        raise SchemaError(f"vehicle name {name!r} must be 1 to 64 characters of A-Z a-z 0-9 _ . - starting "
                          "with a letter or digit")
    return name


def vehicle_name_from(text: str) -> str:
    """A safe vehicle name made from free text (a file stem, a vehicle-file name): other characters
    become ``_``, e.g. ``"BlueROV2 Heavy #2"`` → ``"BlueROV2_Heavy_2"``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.-")[:64].rstrip("_.-")
    return check_vehicle_name(name or "vehicle")


def bridge_key(vehicle: str, topic: str) -> str:
    """``gcs_bridge/<vehicle>/<topic>`` for a topic in BRIDGE_TOPICS, CMD_VELOCITY_TOPIC or CONFIG_TOPIC;
    ``vehicle`` may be ``*`` (every vehicle) for subscriptions."""
    if topic not in (*BRIDGE_TOPICS, CMD_VELOCITY_TOPIC, CONFIG_TOPIC):
        raise SchemaError(f"{topic!r} is not a gcs_bridge topic")
    return f"{BRIDGE_ROOT}/{vehicle if vehicle == '*' else check_vehicle_name(vehicle)}/{topic}"


def truth_key(vehicle: str) -> str:
    return f"{SIM_ROOT}/{vehicle if vehicle == '*' else check_vehicle_name(vehicle)}/{TRUTH_TOPIC}"


def parse_key(key: str) -> tuple[str, str, str]:
    """(root, vehicle, topic) of a concrete key of this key space; raises SchemaError otherwise."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] in (BRIDGE_ROOT, SIM_ROOT) and _VEHICLE_NAME.fullmatch(parts[1]):
        topic = "/".join(parts[2:])
        known = (*BRIDGE_TOPICS, CMD_VELOCITY_TOPIC, CONFIG_TOPIC) if parts[0] == BRIDGE_ROOT else (TRUTH_TOPIC,)
        if topic in known:
            return parts[0], parts[1], topic
    raise SchemaError(f"{key!r} is not a key of the gcs_bridge / sim_vehicle key space")


TOPIC_PAYLOAD: dict[str, type] = {"state": State, "setpoint": Setpoint, "wrench": Wrench, "actuators": Actuators,
                                  "status": Status, CMD_VELOCITY_TOPIC: CmdVelocity, TRUTH_TOPIC: Truth}

__all__ = [
    "BRIDGE_ROOT",
    "BRIDGE_TOPICS",
    "CAN_COUNTER_NAMES",
    "CMD_VELOCITY_TOPIC",
    "CONFIG_TOPIC",
    "COUNTER_NAMES",
    "REASON_LEN",
    "SCHEMA_VERSION",
    "SIGNING_COUNTER_NAMES",
    "SIM_ROOT",
    "TOPIC_PAYLOAD",
    "TRUTH_TOPIC",
    "ZENOH_COMMAND_COUNTER_NAMES",
    "Actuators",
    "CmdVelocity",
    "Controller",
    "Failsafe",
    "Kind",
    "LinkFlags",
    "Mode",
    "Payload",
    "SchemaError",
    "Setpoint",
    "SetpointFlags",
    "SetpointSource",
    "State",
    "Status",
    "Truth",
    "UnsupportedVersion",
    "Wrench",
    "bridge_key",
    "check_vehicle_name",
    "decode",
    "decode_config",
    "encode",
    "encode_config",
    "pack_actuators",
    "pack_cmd_velocity",
    "pack_setpoint",
    "pack_state",
    "pack_status",
    "pack_truth",
    "pack_wrench",
    "parse_key",
    "peek_header",
    "reason_bytes",
    "truth_key",
    "vehicle_name_from",
]
