"""protocols.zenoh_schema: round trips of every message, versioning, garbage never raises anything but
SchemaError, key space."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import zenoh_schema as zs

F = st.floats(allow_nan=False, allow_infinity=True, width=64)
F_NAN = st.floats(allow_nan=True, allow_infinity=True, width=64)
U32 = st.integers(0, 2**32 - 1)
U64 = st.integers(0, 2**64 - 1)
U8 = st.integers(0, 255)
V6 = st.tuples(F, F, F, F, F, F)
Q4 = st.tuples(F, F, F, F)
SOURCE = st.text(alphabet="abcXYZ019_.:-", max_size=16)
N = st.integers(0, zs.MAX_THRUSTERS)


@st.composite
def actuators(draw):  # type: ignore[no-untyped-def]
    n = draw(N)
    return zs.Actuators(draw(U32), draw(U64), tuple(draw(st.lists(F, min_size=n, max_size=n))),
                        tuple(draw(st.lists(F, min_size=n, max_size=n))), draw(U32), draw(U32))


PAYLOADS = st.one_of(
    st.builds(zs.State, U32, U64, U8, V6, V6, Q4),
    st.builds(zs.Setpoint, U32, U64, U8, st.sampled_from(zs.SetpointSource), SOURCE, U8, V6),
    st.builds(zs.Wrench, U32, U64, U8, V6, V6, V6),
    actuators(),
    st.builds(zs.Status, U32, U64, st.booleans(), st.sampled_from(zs.Mode), st.integers(0, 65535), U8,
              st.sampled_from(zs.SetpointSource), st.sampled_from(zs.Controller), N, U32, F, F,
              st.tuples(*[U32] * len(zs.COUNTER_NAMES))),
    st.builds(zs.CmdVelocity, U32, U64, SOURCE, st.tuples(*[st.none() | F] * 6)),
    st.builds(zs.Truth, U32, U64, st.booleans(), V6, Q4, V6, V6, st.lists(F, max_size=zs.MAX_THRUSTERS).map(tuple)),
)

PAYLOAD_OF_KIND = {zs.Kind.STATE: zs.State, zs.Kind.SETPOINT: zs.Setpoint, zs.Kind.WRENCH: zs.Wrench,
                   zs.Kind.ACTUATORS: zs.Actuators, zs.Kind.STATUS: zs.Status, zs.Kind.CMD_VELOCITY: zs.CmdVelocity,
                   zs.Kind.TRUTH: zs.Truth}


def examples() -> list[zs.Payload]:
    six = (0.1, -0.2, 0.3, -0.4, 0.5, -0.6)
    return [
        zs.State(1, 10_000, 0b100011, six, (1.0, 2.0, 3.0, 0.0, 0.1, 3.1), (1.0, 0.0, 0.0, 0.0)),
        zs.Setpoint(2, 10_000, 63, zs.SetpointSource.ZENOH, "planner-1", zs.SetpointFlags.STREAM_LOST, six),
        zs.Wrench(3, 10_000, 63, six, six, (0.0,) * 6),
        zs.Actuators(4, 10_000, (0.5, -0.5, 1.0), (10.0, -10.0, 40.0), 0b100, 0b010),
        zs.Status(5, 10_000, True, zs.Mode.OFFBOARD, zs.Failsafe.THRUSTER_FAILED, zs.LinkFlags.VEHICLE,
                  zs.SetpointSource.MAVLINK, zs.Controller.CLASSICAL, 8, 0b1000, 0.01, 0.05,
                  tuple(range(len(zs.COUNTER_NAMES)))),
        zs.CmdVelocity(6, 123, "joy", (0.3, None, None, None, None, 0.1)),
        zs.Truth(7, 10_000, False, six, (1.0, 0.0, 0.0, 0.0), six, six, (1.0, 2.0)),
    ]


@pytest.mark.parametrize("payload", examples(), ids=lambda p: type(p).__name__)
def test_every_message_round_trips(payload):
    data = zs.encode(payload)
    assert zs.decode(data) == payload
    version, kind = zs.peek_header(data)
    assert version == zs.SCHEMA_VERSION and data[:2] == b"GB"
    assert PAYLOAD_OF_KIND[kind] is type(payload)
    assert struct.unpack_from("<I", data, 4)[0] == len(data) - zs.HEADER_SIZE


def test_layouts_are_the_documented_sizes():
    sizes = {type(p).__name__: len(zs.encode(p)) for p in examples()}
    assert sizes == {"State": 152, "Setpoint": 88, "Wrench": 168, "Actuators": 32 + 16 * 3, "Status": 188,
                     "CmdVelocity": 88, "Truth": 200 + 8 * 2}


def test_status_carries_the_signing_counters_at_offset_92():
    status = next(p for p in examples() if isinstance(p, zs.Status))
    data = zs.encode(replace(status, signing_counters=(7, 8, 9)))
    assert len(data) == 188 and struct.unpack_from("<3I", data, 92) == (7, 8, 9)
    assert zs.decode(data).signing_counters == (7, 8, 9)  # type: ignore[union-attr]


def test_status_carries_the_can_counters_at_offset_104():
    status = next(p for p in examples() if isinstance(p, zs.Status))
    data = zs.encode(replace(status, signing_counters=(7, 8, 9), can_counters=(1, 2, 3, 4, 2**40)))
    assert struct.unpack_from("<5I", data, 104) == (1, 2, 3, 4, 0xFFFFFFFF)   # saturating
    decoded = zs.decode(data, expect=zs.Status)
    assert decoded.signing_counters == (7, 8, 9) and decoded.can_counters == (1, 2, 3, 4, 0xFFFFFFFF)


def test_status_carries_the_zenoh_command_feedback_at_offset_124():
    status = next(p for p in examples() if isinstance(p, zs.Status))
    reason = "a MAVLink GCS is streaming setpoints"
    data = zs.encode(replace(status, can_counters=(1, 2, 3, 4, 5), zenoh_command_counters=(10, 3, 95, 2**33),
                             last_rejection=reason))
    assert struct.unpack_from("<4I", data, 124) == (10, 3, 95, 0xFFFFFFFF)   # saturating
    assert data[140:188] == reason.encode().ljust(zs.REASON_LEN, b"\0")
    decoded = zs.decode(data, expect=zs.Status)
    assert decoded.can_counters == (1, 2, 3, 4, 5)
    assert decoded.zenoh_command_counters == (10, 3, 95, 0xFFFFFFFF) and decoded.last_rejection == reason


def test_a_rejection_reason_is_cut_to_its_field_and_made_ascii():
    status = next(p for p in examples() if isinstance(p, zs.Status))
    data = zs.encode(replace(status, last_rejection="zenoh source 'plänner' holds the setpoint " + "x" * 60))
    decoded = zs.decode(data, expect=zs.Status)
    assert decoded.last_rejection.startswith("zenoh source 'pl?nner' holds") and len(decoded.last_rejection) == 48


def test_garbage_in_the_reason_field_decodes_without_an_error():
    status = next(p for p in examples() if isinstance(p, zs.Status))
    data = bytearray(zs.encode(status))
    data[140:144] = b"\xff\x00ok"
    assert zs.decode(bytes(data), expect=zs.Status).last_rejection == "?\x00ok".replace("\x00", "?")


def test_state_bytes_are_the_documented_layout():
    p = examples()[0]
    data = zs.encode(p)
    assert data[:8] == b"GB\x03\x01" + struct.pack("<I", 144)
    assert struct.unpack_from("<IB", data, 8) == (1, 0b100011)
    assert struct.unpack_from("<Q", data, 16) == (10_000,)
    assert struct.unpack_from("<6d", data, 24) == p.nu
    assert struct.unpack_from("<4d", data, 120) == p.q_NB


@settings(max_examples=300, deadline=None)
@given(PAYLOADS)
def test_round_trip_property(payload):
    assert zs.decode(zs.encode(payload)) == payload


@settings(max_examples=100, deadline=None)
@given(st.builds(zs.State, U32, U64, U8, st.tuples(*[F_NAN] * 6), st.tuples(*[F_NAN] * 6), st.tuples(*[F_NAN] * 4)))
def test_nan_survives_bit_for_bit(payload):
    data = zs.encode(payload)
    assert zs.encode(zs.decode(data)) == data


def test_cmd_velocity_validity_mask():
    data = zs.encode(zs.CmdVelocity(0, 0, "x", (None, 1.0, None, None, None, None)))
    assert data[12] == 0b000010
    twist = zs.decode(data).twist  # type: ignore[union-attr]
    assert twist == (None, 1.0, None, None, None, None)


def _with_version(data: bytes, version: int) -> bytes:
    return data[:2] + bytes([version]) + data[3:]


@pytest.mark.parametrize("version", [0, 1, 2, 4, 255])
def test_unknown_version_gets_a_clear_error(version):
    data = _with_version(zs.encode(examples()[0]), version)
    with pytest.raises(zs.UnsupportedVersion) as info:
        zs.decode(data)
    assert info.value.version == version
    assert f"version {version} is not supported" in str(info.value)
    assert isinstance(info.value, zs.SchemaError)


@pytest.mark.parametrize("mutate, words", [
    (lambda d: b"XX" + d[2:], "magic"),
    (lambda d: d[:3] + b"\x63" + d[4:], "unknown message kind 99"),
    (lambda d: d[:-1], "body bytes"),
    (lambda d: d + b"\0", "body bytes"),
    (lambda d: d[:5], "shorter than"),
])
def test_malformed_payloads_are_named(mutate, words):
    with pytest.raises(zs.SchemaError, match=words):
        zs.decode(mutate(zs.encode(examples()[0])))


def test_consistent_header_but_wrong_body_size():
    data = zs.encode(examples()[0])
    short = data[:4] + struct.pack("<I", 100) + data[8:108]
    with pytest.raises(zs.SchemaError, match="STATE body must be 144 bytes"):
        zs.decode(short)


def test_expect_checks_the_kind():
    with pytest.raises(zs.SchemaError, match="expected a CmdVelocity"):
        zs.decode(zs.encode(examples()[0]), zs.CmdVelocity)


def test_bad_enum_codes_and_counts_are_schema_errors():
    status = bytearray(zs.encode(examples()[4]))
    status[13] = 77                    # mode
    with pytest.raises(zs.SchemaError, match="unknown mode code 77"):
        zs.decode(bytes(status))
    act = bytearray(zs.encode(examples()[3]))
    act[12] = 200                      # thruster count
    with pytest.raises(zs.SchemaError, match="claims 200 thrusters"):
        zs.decode(bytes(act))
    cmd = bytearray(zs.encode(examples()[5]))
    cmd[72] = 0xFF                     # source id byte
    with pytest.raises(zs.SchemaError, match="source id"):
        zs.decode(bytes(cmd))


def decoded_or_none(data: bytes) -> zs.Payload | None:
    """What decode returns, or None if it raised SchemaError; any other exception fails the test."""
    try:
        return zs.decode(data)
    except zs.SchemaError:
        return None


def assert_valid_decode(payload: zs.Payload, data: bytes) -> None:
    """A payload decode accepted is of the header's kind, fills the body exactly, and re-encodes to a payload
    that decodes to the same values (repr compares NaNs as equal)."""
    _, kind = zs.peek_header(data)
    assert type(payload) is PAYLOAD_OF_KIND[kind]
    again = zs.encode(payload)
    assert len(again) == len(data)
    assert repr(zs.decode(again)) == repr(payload)


def test_decoded_or_none_distinguishes_rejection_from_success():
    assert decoded_or_none(b"garbage") is None
    data = zs.encode(examples()[0])
    payload = decoded_or_none(data)
    assert payload == examples()[0]
    assert_valid_decode(payload, data)


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=400))
def test_garbage_raises_only_schema_error(data):
    payload = decoded_or_none(data)
    if payload is not None:
        assert_valid_decode(payload, data)


@settings(max_examples=2000, deadline=None)
@given(st.sampled_from(zs.Kind), st.data())
def test_random_bodies_behind_a_valid_header_raise_only_schema_error(kind, data):
    size = zs.BODY_SIZES[kind] + data.draw(st.sampled_from([0, 8, 16, 32, 128, 3, -1]))
    body = data.draw(st.binary(min_size=max(size, 0), max_size=max(size, 0)))
    raw = struct.pack("<2sBBI", b"GB", zs.SCHEMA_VERSION, kind, len(body)) + body
    payload = decoded_or_none(raw)
    if payload is None:
        return
    assert_valid_decode(payload, raw)
    if kind not in (zs.Kind.ACTUATORS, zs.Kind.TRUTH):  # the fixed-size bodies: any other size is rejected
        assert len(body) == zs.BODY_SIZES[kind]


@settings(max_examples=1000, deadline=None)
@given(PAYLOADS, st.data())
def test_corrupted_valid_payloads_raise_only_schema_error(payload, data):
    raw = bytearray(zs.encode(payload))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(U8)
    decoded = decoded_or_none(bytes(raw))
    if decoded is not None:
        assert_valid_decode(decoded, bytes(raw))


@pytest.mark.parametrize("thing", [None, "text", 12, [1, 2]])
def test_non_bytes_are_schema_errors(thing):
    with pytest.raises(zs.SchemaError):
        zs.decode(thing)  # type: ignore[arg-type]


def test_encode_refuses_what_the_layout_cannot_carry():
    with pytest.raises(zs.SchemaError, match="source id"):
        zs.encode(zs.CmdVelocity(0, 0, "a/b", (None,) * 6))
    with pytest.raises(zs.SchemaError, match="source id"):
        zs.encode(zs.CmdVelocity(0, 0, "x" * 17, (None,) * 6))
    with pytest.raises(zs.SchemaError, match="does not fit"):
        zs.encode(zs.State(-1, 0, 0, (0.0,) * 6, (0.0,) * 6, (1.0, 0, 0, 0)))
    with pytest.raises(zs.SchemaError, match="as many forces"):
        zs.encode(zs.Actuators(0, 0, (1.0,), (), 0, 0))
    with pytest.raises(zs.SchemaError, match="6 components"):
        zs.encode(zs.CmdVelocity(0, 0, "x", (1.0,)))  # type: ignore[arg-type]
    with pytest.raises(zs.SchemaError, match="not a payload"):
        zs.encode("state")  # type: ignore[arg-type]


def test_counters_saturate_at_u32():
    p = examples()[4]
    big = replace(p, counters=(2**40,) * len(zs.COUNTER_NAMES))
    assert zs.decode(zs.encode(big)).counters == (2**32 - 1,) * len(zs.COUNTER_NAMES)  # type: ignore[union-attr]


def test_counter_names_are_bridge_counters():
    from dataclasses import fields

    from gcs_bridge.core.bridge import Counters

    assert set(zs.COUNTER_NAMES) <= {f.name for f in fields(Counters)}


# ------------------------------------------------------------------------------------------ config

def test_config_round_trip_and_version():
    doc = {"vehicle": "rov1", "gains": {"transformed": {"k_D": {"u": 1.5}}}}
    out = zs.decode_config(zs.encode_config(doc))
    assert out["vehicle"] == "rov1" and out["version"] == zs.CONFIG_VERSION
    future = zs.encode_config(doc).replace(b'"version":1', b'"version":9')
    with pytest.raises(zs.SchemaError, match="version 9 is not supported"):
        zs.decode_config(future)


@pytest.mark.parametrize("data", [b"", b"\xff\xfe", b"[]", b'{"schema": "other"}', b"{" * 5000])
def test_config_garbage(data):
    with pytest.raises(zs.SchemaError):
        zs.decode_config(data)


def test_config_refuses_nan():
    with pytest.raises(zs.SchemaError, match="JSON"):
        zs.encode_config({"x": math.nan})


# ------------------------------------------------------------------------------------------ keys

@pytest.mark.parametrize("name", ["rov1", "BlueROV2-heavy", "a", "x.y_z", "9" * 64])
def test_safe_vehicle_names(name):
    assert zs.check_vehicle_name(name) == name


@pytest.mark.parametrize("name", ["", "a/b", "*", "**", "a*", "$x", "a?b", "a#b", "@x", "a b", "é", "x" * 65,
                                  ".hidden", "-x", None])
def test_unsafe_vehicle_names(name):
    with pytest.raises(zs.SchemaError, match="vehicle name"):
        zs.check_vehicle_name(name)  # type: ignore[arg-type]


def test_vehicle_name_from_free_text():
    assert zs.vehicle_name_from("BlueROV2 Heavy #2") == "BlueROV2_Heavy_2"
    assert zs.vehicle_name_from("///") == "vehicle"
    assert zs.check_vehicle_name(zs.vehicle_name_from("a" * 100 + "/b"))


def test_key_space():
    assert zs.bridge_key("rov1", "state") == "gcs_bridge/rov1/state"
    assert zs.bridge_key("rov1", "cmd/velocity") == "gcs_bridge/rov1/cmd/velocity"
    assert zs.bridge_key("*", "status") == "gcs_bridge/*/status"
    assert zs.truth_key("rov1") == "sim_vehicle/rov1/truth"
    assert zs.parse_key("gcs_bridge/rov1/cmd/velocity") == ("gcs_bridge", "rov1", "cmd/velocity")
    assert zs.parse_key("sim_vehicle/rov1/truth") == ("sim_vehicle", "rov1", "truth")
    for bad in ("gcs_bridge/rov1/bogus", "gcs_bridge/*/state", "other/rov1/state", "gcs_bridge/rov1",
                "sim_vehicle/rov1/state"):
        with pytest.raises(zs.SchemaError):
            zs.parse_key(bad)
    with pytest.raises(zs.SchemaError):
        zs.bridge_key("rov1", "bogus")
    with pytest.raises(zs.SchemaError):
        zs.bridge_key("a/b", "state")
