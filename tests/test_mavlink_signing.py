"""MAVLink 2 signing: unsigned, forged and replayed frames are rejected; a forged frame with a future
timestamp does not lock the real sender out (pymavlink's own check would); state survives a restart."""

from __future__ import annotations

import dataclasses
import struct

import pytest

from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec, SigningConfig
from protocols.mavlink.signing import SignatureChecker, key_from_text, looks_like_raw_key, timestamp_from_unix

KEY = key_from_text("correct-horse-battery-staple")
OTHER = key_from_text("not-the-key")
SETPOINT = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=12, type_mask=1479,
                                        velocity_m_s=(0.3, 0, 0), target_system=1, target_component=1)
T0 = 1_765_000_000.0   # a Unix time in 2025


def gcs(key=KEY, link_id=1):
    return MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(key), link_id=link_id))


def bridge(**kw):
    return MavlinkCodec(1, 1, signing=SigningConfig(SignatureChecker(KEY), **kw))


def test_key_from_text_hashes_every_passphrase_as_mavproxy_does_and_takes_raw_keys_only_marked():
    from MAVProxy.modules.mavproxy_signing import SigningModule

    def mavproxy_key(passphrase: str) -> bytes:   # MAVProxy's own derivation, called unbound
        return bytes(SigningModule.passphrase_to_key(None, passphrase))

    for passphrase in ("pass", "correct-horse-battery-staple", "00" * 32, "hex-is-not-a-prefix"):
        assert key_from_text(passphrase + "\n") == mavproxy_key(passphrase), passphrase
    # 64 bare hex digits are a passphrase like any other; a raw key must say so
    assert key_from_text("00" * 32) != bytes(32)
    assert looks_like_raw_key("00" * 32) and not looks_like_raw_key("pass")
    assert key_from_text("hex:" + "00" * 32) == bytes(32)
    assert key_from_text("HEX:" + "ab" * 32) == bytes([0xAB]) * 32
    for bad in ("  ", "hex:" + "00" * 31, "hex:" + "zz" * 32, "two words", "caf\u00e9", "tab\there"):
        with pytest.raises(ValueError):
            key_from_text(bad)


def float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def test_signed_frames_verify_and_unsigned_or_forged_ones_do_not():
    rx = bridge()
    received = dataclasses.replace(SETPOINT, velocity_m_s=(float32(0.3), 0.0, 0.0), source_system=255,
                                   source_component=190)
    assert rx.feed(gcs().encode(SETPOINT, T0), 0.0) == [received]
    assert rx.stats.signed_unverified == 0
    assert rx.feed(MavlinkCodec(255, 190).encode(SETPOINT), 0.0) == []          # unsigned
    assert rx.feed(gcs(OTHER).encode(SETPOINT, T0 + 1), 0.0) == []              # wrong key
    frame = bytearray(gcs().encode(SETPOINT, T0 + 2))
    frame[-1] ^= 0x40                                                            # signature forged
    assert rx.feed(bytes(frame), 0.0) == []
    frame = bytearray(gcs().encode(SETPOINT, T0 + 3))
    frame[12] ^= 0x40                                                            # payload tampered: CRC
    assert rx.feed(bytes(frame), 0.0) == []
    assert rx.stats.signature_rejected == 3 and rx.stats.bad_crc == 1
    # HEARTBEAT may come unsigned (PX4 does the same)
    hb = ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
    assert len(rx.feed(MavlinkCodec(255, 190).encode(hb), 0.0)) == 1


def test_replay_is_rejected():
    rx = bridge()
    tx = gcs()
    frame = tx.encode(SETPOINT, T0)
    assert len(rx.feed(frame, 0.0)) == 1
    assert rx.feed(frame, 0.0) == []                                             # the same capture again
    assert len(rx.feed(tx.encode(SETPOINT, T0 + 0.01), 0.0)) == 1               # the live stream goes on


def test_a_forged_future_timestamp_cannot_lock_out_the_real_sender():
    rx = bridge()
    tx = gcs()
    assert len(rx.feed(tx.encode(SETPOINT, T0), 0.0)) == 1
    forged = bytearray(gcs(OTHER).encode(SETPOINT, T0 + 10 * 365 * 86400))     # ten years ahead, bad key
    assert rx.feed(bytes(forged), 0.0) == []
    assert len(rx.feed(tx.encode(SETPOINT, T0 + 0.02), 0.0)) == 1               # still accepted
    # pymavlink alone would have been locked out: its check stores the timestamp before verifying
    from pymavlink.dialects.v20 import common as m

    naive = m.MAVLink(None, srcSystem=1, srcComponent=1)
    naive.robust_parsing = True
    naive.signing.secret_key = KEY
    naive.parse_buffer(gcs().encode(SETPOINT, T0))
    naive.parse_buffer(bytes(forged))
    after = naive.parse_buffer(gcs().encode(SETPOINT, T0 + 0.03)) or []
    locked_out = not any(getattr(x, "get_type", lambda: "")() == "SET_POSITION_TARGET_LOCAL_NED" for x in after)
    assert locked_out, "pymavlink's check no longer has the flaw; the comment in signing.py should say so"


def test_state_survives_a_restart():
    tx = gcs()
    checker = SignatureChecker(KEY)
    rx = MavlinkCodec(1, 1, signing=SigningConfig(checker))
    old = tx.encode(SETPOINT, T0)
    assert len(rx.feed(old, 0.0)) == 1
    assert len(rx.feed(tx.encode(SETPOINT, T0 + 1), 0.0)) == 1
    restored = MavlinkCodec(1, 1, signing=SigningConfig(SignatureChecker.from_state(KEY, checker.state())))
    assert restored.feed(old, 0.0) == []                                         # the old capture stays dead
    assert len(restored.feed(tx.encode(SETPOINT, T0 + 2), 0.0)) == 1
    with pytest.raises(ValueError):
        SignatureChecker.from_state(KEY, {"streams": [["x"]]})


def test_a_new_stream_older_than_a_minute_is_rejected():
    rx = bridge()
    assert len(rx.feed(gcs(link_id=1).encode(SETPOINT, T0), 0.0)) == 1
    assert rx.feed(gcs(link_id=2).encode(SETPOINT, T0 - 120), 0.0) == []       # another link, 2 min old
    assert len(rx.feed(gcs(link_id=3).encode(SETPOINT, T0 - 30), 0.0)) == 1
    assert timestamp_from_unix(T0 + 1) - timestamp_from_unix(T0) == 100_000


def test_each_refusal_is_counted_under_its_reason():
    rx, tx = bridge(), gcs()
    rx.feed(MavlinkCodec(255, 190).encode(SETPOINT), 0.0)                        # unsigned
    rx.feed(gcs(OTHER).encode(SETPOINT, T0), 0.0)                                 # another key
    frame = tx.encode(SETPOINT, T0 + 1)
    rx.feed(frame, 0.0)
    rx.feed(frame, 0.0)                                                           # replayed
    s = rx.stats
    assert (s.unsigned_rejected, s.bad_signature, s.replayed, s.signature_ok) == (1, 1, 1, 1)


def test_a_new_stream_more_than_a_minute_behind_the_local_clock_is_refused_state_or_not():
    """The local timestamp is the clock the shell tells (and every timestamp signed or accepted): a
    capture older than a minute is refused even by a checker that never saw its stream."""
    capture = gcs().encode(SETPOINT, T0)
    restarted = SignatureChecker(KEY)
    restarted.advance_clock(timestamp_from_unix(T0 + 61))                     # restarted 61 s later
    fresh_bridge = MavlinkCodec(1, 1, signing=SigningConfig(restarted))
    assert fresh_bridge.feed(capture, 0.0) == []
    assert fresh_bridge.stats.replayed == 1
    sooner = SignatureChecker(KEY)
    sooner.advance_clock(timestamp_from_unix(T0 + 59))
    assert len(MavlinkCodec(1, 1, signing=SigningConfig(sooner)).feed(capture, 0.0)) == 1
    # what the bridge signs moves its local clock too (one local timestamp per system, as the spec has it)
    signer = bridge()
    signer.encode(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4), T0 + 61)
    assert signer.feed(capture, 0.0) == []


def test_the_local_timestamp_at_start_is_the_larger_of_the_clock_and_the_stored_one():
    stored = SignatureChecker(KEY, newest=timestamp_from_unix(T0 + 3600))       # the clock was set back
    restored = SignatureChecker.from_state(KEY, stored.state())
    restored.advance_clock(timestamp_from_unix(T0))
    assert restored.newest == timestamp_from_unix(T0 + 3600)
    later = SignatureChecker.from_state(KEY, SignatureChecker(KEY, newest=timestamp_from_unix(T0)).state())
    later.advance_clock(timestamp_from_unix(T0 + 10))
    assert later.newest == timestamp_from_unix(T0 + 10)


def test_the_state_is_due_for_saving_on_every_new_stream_and_every_few_seconds():
    from protocols.mavlink.signing import STATE_SAVE_PERIOD, UNITS_PER_S

    checker = SignatureChecker(KEY)
    checker.advance_clock(timestamp_from_unix(T0))
    assert checker.save_due()                                                     # never saved
    checker.mark_saved()
    assert not checker.save_due()
    assert checker.check(gcs(link_id=1).encode(SETPOINT, T0)) is None             # a new stream
    assert checker.save_due()
    checker.mark_saved()
    assert checker.check(gcs(link_id=1).encode(SETPOINT, T0 + 0.5)) is None       # a known stream
    assert not checker.save_due()
    checker.advance_clock(timestamp_from_unix(T0) + STATE_SAVE_PERIOD)
    assert checker.save_due()
    assert STATE_SAVE_PERIOD <= 60 * UNITS_PER_S                                  # the guide's minimum
    checker.mark_saved()
    assert checker.check(gcs(OTHER, link_id=3).encode(SETPOINT, T0 + 9)) == "bad signature"
    assert not checker.save_due(), "a forged frame is no new stream"
