"""The codec's fast path against pymavlink, byte for byte and event for event: random events of the
fast-path messages encode to pymavlink's bytes and decode to pymavlink's events; fuzzed datagrams (CRC-valid
frames with hostile values, signed and MAVLink 1 frames, unknown ids, damaged, cut-off and glued frames,
garbage) give the same events and the same counters with the fast path as without it, in datagram and in
stream mode; and whatever is unusual is handed to pymavlink, not decoded by the fast path."""

from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as pymav

from protocols.mavlink import events as ev
from protocols.mavlink import fast_path
from protocols.mavlink.codec import MavlinkCodec
from tests.test_mavlink_codec import FAST, STRATEGIES
from tools.fuzz_mavlink import frames as hostile_datagrams

FAST_TYPES = sorted(fast_path.ENCODERS, key=lambda c: c.__name__)
DECODED_TYPES = (ev.Odometry, ev.Attitude, ev.AttitudeQuaternion, ev.LocalPositionNed, ev.HilActuatorControls,
                 ev.SetPositionTargetLocalNed, ev.SetAttitudeTarget, ev.Heartbeat, ev.GlobalPositionInt,
                 ev.ActuatorOutputStatus)


def pair() -> tuple[MavlinkCodec, MavlinkCodec]:
    """(fast path on, everything through pymavlink), same ids."""
    return MavlinkCodec(1, 1), MavlinkCodec(1, 1, fast_path=False)


def same_decoding(datagrams: list[bytes], *, datagram: bool = True) -> tuple[int, int]:
    """Feed both codecs; assert equal events (by repr: NaN == NaN) and equal counters. Returns (events,
    frames the fast path decoded)."""
    fast, reference = MavlinkCodec(1, 1, datagram=datagram), MavlinkCodec(1, 1, datagram=datagram, fast_path=False)
    events = 0
    for i, data in enumerate(datagrams):
        got, want = fast.feed(data, float(i)), reference.feed(data, float(i))
        assert repr(got) == repr(want), (i, data.hex())
        events += len(got)
    assert fast.stats == reference.stats
    return events, sum(1 for data in datagrams if fast_path.decode_frame(data, 0) is not None)


@pytest.mark.parametrize("cls", FAST_TYPES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data(), seq=st.integers(0, 255))
def test_encoded_bytes_are_pymavlinks(cls, data, seq):
    event = data.draw(STRATEGIES[cls])
    fast, reference = pair()
    beat = ev.Heartbeat(type=12, autopilot=0, base_mode=0, custom_mode=0, system_status=3)
    for _ in range(seq):                         # both at sequence number ``seq``
        assert fast.encode(beat) == reference.encode(beat)
    frame = fast.encode(event)
    assert frame == reference.encode(event)
    assert fast.next_seq == reference.next_seq == (seq + 1) % 256
    assert fast.stats == reference.stats


@pytest.mark.parametrize("cls", DECODED_TYPES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_decoded_events_are_pymavlinks(cls, data):
    event = data.draw(STRATEGIES[cls])
    frame = MavlinkCodec(255, 190, fast_path=False).encode(event)
    assert fast_path.decode_frame(frame, 0) is not None      # the ordinary case: decoded past pymavlink
    events, _ = same_decoding([frame, frame + frame])
    assert events == 3


def test_an_event_the_fast_encoder_does_not_take_is_refused_as_before():
    fast, reference = pair()
    for event in (ev.HilActuatorControls(time_usec=1, controls=(0.0,) * 15),        # wrong length
                  ev.HilActuatorControls(time_usec=-1, controls=(0.0,) * 16),       # out of uint64
                  ev.Attitude(time_boot_ms=1, roll_rad=1e39, pitch_rad=0.0, yaw_rad=0.0,
                              body_rates_rad_s=(0.0, 0.0, 0.0))):                   # beyond float32
        with pytest.raises(ValueError):
            fast.encode(event)
        with pytest.raises(ValueError):
            reference.encode(event)
    # a list where a tuple is declared goes the pymavlink way, to the same bytes
    listed = ev.HilActuatorControls(time_usec=1, controls=[0.5] * 16)  # type: ignore[arg-type]
    assert fast.encode(listed) == reference.encode(listed)
    assert fast.stats == reference.stats and fast.next_seq == reference.next_seq


def test_unusual_frames_are_left_to_pymavlink():
    mav = pymav.MAVLink(None, srcSystem=1, srcComponent=1)
    ordinary = pymav.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)
    assert fast_path.decode_frame(ordinary, 0) is not None
    signer = pymav.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(32), True
    signed = pymav.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(signer)
    v1 = pymav.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav, force_mavlink1=True)
    other_id = pymav.MAVLink_param_request_list_message(1, 1).pack(mav)
    bad_crc = ordinary[:-1] + bytes([ordinary[-1] ^ 1])
    too_long = bytearray(ordinary)
    too_long[1] += 1
    for unusual in (signed, v1, other_id, bad_crc, ordinary[:-1], bytes(too_long), b"\x00" + ordinary):
        assert fast_path.decode_frame(unusual, 0) is None
    events, _ = same_decoding([signed, v1, other_id, bad_crc, ordinary[:-1], ordinary + signed + ordinary])
    assert events == 6      # signed, v1 and the other id decoded by pymavlink, the damaged ones dropped


def test_a_signing_codec_never_takes_the_fast_path():
    from protocols.mavlink.codec import SigningConfig
    from protocols.mavlink.signing import SignatureChecker

    codec = MavlinkCodec(1, 1, signing=SigningConfig(SignatureChecker(bytes(range(32)))))
    frame = MavlinkCodec(255, 190).encode(ev.Attitude(time_boot_ms=1, roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0,
                                                      body_rates_rad_s=(0.0, 0.0, 0.0)))
    assert codec.feed(frame, 0.0) == [] and codec.stats.unsigned_rejected == 1
    signed = codec.encode(ev.Heartbeat(type=12, autopilot=0, base_mode=0, custom_mode=0, system_status=3))
    assert signed[2] & 0x01          # signed: pymavlink's encoder, not the fast path


def _hostile_fast_frames(rng: random.Random, count: int) -> list[bytes]:
    """CRC-valid frames of the fast-path ids with random payload bytes and random lengths (NaN, Inf,
    huge floats, every integer), as one frame, several glued, or with a damaged or cut-off tail."""
    mav = pymav.MAVLink(None, srcSystem=255, srcComponent=190)
    ids = sorted(fast_path.DECODERS)
    out = []
    for _ in range(count):
        glued = b""
        for _ in range(rng.choice((1, 1, 2, 3))):
            msg_id = rng.choice(ids)
            layout, crc_extra, _ = fast_path.DECODERS[msg_id]
            length = rng.choice((layout.size, layout.size, rng.randrange(0, layout.size + 1)))
            payload = bytes(rng.randrange(256) for _ in range(length))
            header = struct.pack("<BBBBBBBHB", 0xFD, length, 0, rng.choice((0, 0, 1)), rng.randrange(256), 255, 190,
                                 msg_id & 0xFFFF, msg_id >> 16)
            crc = pymav.x25crc(header[1:] + payload)
            crc.accumulate(crc_extra)
            glued += header + payload + struct.pack("<H", crc.crc)
        data = bytearray(glued)
        roll = rng.random()
        if roll < 0.1:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif roll < 0.2:
            data = data[: rng.randrange(1, len(data))]
        elif roll < 0.25:
            data += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
        out.append(bytes(data))
    del mav
    return out


@pytest.mark.parametrize("datagram", [True, False], ids=["datagram", "stream"])
def test_fuzzed_datagrams_decode_the_same_with_and_without_the_fast_path(datagram):
    rng = random.Random(12)
    datagrams = list(hostile_datagrams(12, 3000)) + _hostile_fast_frames(rng, 3000)
    rng.shuffle(datagrams)
    events, fast_decoded = same_decoding(datagrams, datagram=datagram)
    assert events > 2500 and fast_decoded > 1500   # the fuzz reached both paths
    reference = MavlinkCodec(1, 1, fast_path=False)
    for i, data in enumerate(datagrams):
        reference.feed(data, float(i))
    stats = reference.stats
    assert stats.non_finite > 500 and stats.bad_crc > 100 and stats.truncated + stats.bad_prefix > 100
