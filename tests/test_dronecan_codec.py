"""protocols.dronecan against the `dronecan` package (its DSDL and Transfer framing) and against an
independent decoder written here (bit strings, no shared code with the codec)."""

from __future__ import annotations

import itertools
import math

import dronecan
import pytest
from dronecan.dsdl.common import crc16_from_bytes
from dronecan.transport import Transfer as DcTransfer
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.dronecan import (
    ESC_STATUS,
    HEALTH_ERROR,
    NODE_STATUS,
    RAW_COMMAND,
    CanFrame,
    CanId,
    DronecanDecoder,
    DronecanPublisher,
    EscStatus,
    NodeStatus,
    Priorities,
    RawCommand,
    Reassembler,
    crc16_ccitt,
    normalised_from_raw,
    raw_command_values,
    raw_from_normalised,
    segment,
    slots_from_thrusters,
    thrusters_from_slots,
)

GOLDEN_CMD = [0, 1000, 2000, 4000, 8191, -8192, -1, 123]
# RawCommand of GOLDEN_CMD from node 10 at priority 8, transfer id 0 (research/prior-art.md §2.6)
GOLDEN_FRAMES = [(0x0804060A, "65c50003a03d0180"), (0x0804060A, "e80fff7c020fff20"), (0x0804060A, "dec040")]
ALL = (RAW_COMMAND, ESC_STATUS, NODE_STATUS)


def dc_frames(payload, node: int, priority: int, tid: int) -> list[tuple[int, bytes]]:
    t = DcTransfer(transfer_id=tid, source_node_id=node, payload=payload, transfer_priority=priority)
    return [(f.message_id, bytes(f.bytes)) for f in t.to_frames()]


def ours(frames) -> list[tuple[int, bytes]]:
    return [(f.id, f.data) for f in frames]


# ------------------------------------------------------------------ an independent decoder (test-only)
def independent_reassemble(frames: list[tuple[int, bytes]], signature: int) -> bytes:
    """Tail bytes checked by hand, CRC by the dronecan package's crc16 seeded with the signature."""
    tails = [d[-1] for _, d in frames]
    assert tails[0] & 0x80 and tails[-1] & 0x40
    assert all(not t & 0x80 for t in tails[1:]) and all(not t & 0x40 for t in tails[:-1])
    assert [bool(t & 0x20) for t in tails] == [i % 2 == 1 for i in range(len(tails))]
    assert len({t & 0x1F for t in tails}) == 1
    body = b"".join(d[:-1] for _, d in frames)
    if len(frames) == 1:
        return body
    seed = crc16_from_bytes(signature.to_bytes(8, "little"))
    assert crc16_from_bytes(body[2:], initial=seed) == body[0] | body[1] << 8
    return body[2:]


def unpack_int14s(payload: bytes) -> list[int]:
    """DSDL v0 by the book: low byte first then the 6 high bits, each MSB first, in a '0'/'1' string."""
    bits = "".join(format(b, "08b") for b in payload)
    out = []
    while len(bits) >= 14:
        low, high, bits = bits[:8], bits[8:14], bits[14:]
        value = int(high + low, 2)
        out.append(value - (1 << 14) if value >= 1 << 13 else value)
    assert len(bits) < 8 and set(bits) <= {"0"}
    return out


# ------------------------------------------------------------------ data types and CRC
def test_data_type_ids_signatures_and_crc_seeds_match_the_dronecan_dsdl():
    pairs = [(RAW_COMMAND, dronecan.uavcan.equipment.esc.RawCommand),
             (ESC_STATUS, dronecan.uavcan.equipment.esc.Status), (NODE_STATUS, dronecan.uavcan.protocol.NodeStatus)]
    for ours_t, theirs in pairs:
        dt = dronecan.get_dronecan_data_type(theirs())
        assert (ours_t.full_name, ours_t.id, ours_t.signature, ours_t.base_crc) == (
            dt.full_name, dt.default_dtid, dt.get_data_type_signature(), dt.base_crc)
    assert RAW_COMMAND.signature == 0x217F5C87D7EC951D


@given(st.binary(max_size=64), st.integers(0, 0xFFFF))
def test_crc_is_the_dronecan_crc(data, seed):
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc16_ccitt(data, seed) == crc16_from_bytes(data, initial=seed)


# ------------------------------------------------------------------ RawCommand golden frames
def test_golden_raw_command_frames():
    frames = DronecanPublisher(10).raw_command(GOLDEN_CMD)
    assert ours(frames) == [(i, bytes.fromhex(h)) for i, h in GOLDEN_FRAMES]
    assert ours(frames) == dc_frames(dronecan.uavcan.equipment.esc.RawCommand(cmd=GOLDEN_CMD), 10, 8, 0)
    assert CanId.parse(frames[0].id) == CanId(priority=8, data_type_id=1030, source_node_id=10, service=False)
    payload = independent_reassemble(ours(frames), RAW_COMMAND.signature)
    assert len(payload) == 14 and unpack_int14s(payload) == GOLDEN_CMD
    decoder = DronecanDecoder(accept=ALL)
    assert [decoder.feed(f, 0.0) for f in frames] == [None, None, RawCommand(tuple(GOLDEN_CMD), 10)]


def test_four_escs_fit_one_frame_and_five_need_three():
    p = DronecanPublisher(10)
    one = p.raw_command([1, 2, 3, 4])
    assert len(one) == 1 and len(one[0].data) == 8 and one[0].data[-1] == 0xC0   # tid 0
    assert len(p.raw_command([1, 2, 3, 4, 5])) == 2
    assert len(p.raw_command([0] * 8)) == 3 and len(p.raw_command([0] * 20)) == 6


@settings(max_examples=150, deadline=None)
@given(cmd=st.lists(st.integers(-8192, 8191), min_size=1, max_size=20), node=st.integers(1, 127),
       priority=st.integers(0, 31), tid=st.integers(0, 31))
def test_raw_command_frames_equal_dronecans_for_any_count_and_values(cmd, node, priority, tid):
    p = DronecanPublisher(node, Priorities(raw_command=priority))
    for _ in range(tid):
        p.raw_command([0])
    frames = p.raw_command(cmd)
    assert ours(frames) == dc_frames(dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd), node, priority, tid)
    payload_bytes = math.ceil(14 * len(cmd) / 8)
    assert len(frames) == (1 if payload_bytes <= 7 else math.ceil((payload_bytes + 2) / 7))
    assert unpack_int14s(independent_reassemble(ours(frames), RAW_COMMAND.signature)) == cmd
    got = DronecanDecoder(accept=ALL).feed_all(frames, 0.0)
    assert got == [RawCommand(tuple(cmd), node)]


@given(st.lists(st.integers(-10**6, 10**6), min_size=1, max_size=20))
def test_out_of_range_values_saturate_like_dronecans_saturated_int14(cmd):
    frames = DronecanPublisher(10).raw_command(cmd)
    assert ours(frames) == dc_frames(dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd), 10, 8, 0)


def test_more_than_20_escs_is_our_bug():
    with pytest.raises(ValueError):
        DronecanPublisher(10).raw_command([0] * 21)


def test_transfer_ids_count_per_subject_and_wrap_at_32():
    p = DronecanPublisher(42)
    tids = [p.raw_command([0])[0].data[-1] & 0x1F for _ in range(33)]
    assert tids == [*range(32), 0]
    assert p.node_status(NodeStatus(uptime_s=1))[0].data[-1] & 0x1F == 0       # its own counter
    assert p.next_transfer_id(RAW_COMMAND) == 1 and p.next_transfer_id(NODE_STATUS) == 1


# ------------------------------------------------------------------ mapping
def test_mapping_reversible_unidirectional_and_slots():
    assert [raw_from_normalised(u) for u in (-1.0, -0.5, 0.0, 0.25, 1.0, 2.0, math.nan)] == \
        [-8191, -4096, 0, 2048, 8191, 8191, 0]
    assert [raw_from_normalised(u, reversible=False) for u in (-1.0, -0.1, 0.0, 0.5, 1.0)] == [0, 0, 0, 4096, 8191]
    assert normalised_from_raw(-8192) == -1.0 and normalised_from_raw(8191) == 1.0
    assert raw_command_values([0.5, -0.5, 1.0] + [0.0] * 13, 3, (True, False, True)) == (4096, 0, 8191)
    slots = slots_from_thrusters([0.1, 0.2, 0.3], esc_index=[2, 0, 1], direction=[1, -1, 1])
    assert slots == [-0.2, 0.3, 0.1]
    assert thrusters_from_slots(slots, [2, 0, 1], [1, -1, 1]) == pytest.approx([0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        slots_from_thrusters([0.1, 0.2], esc_index=[0, 0], direction=[1, 1])


@given(st.floats(-1.0, 1.0))
def test_mapping_round_trip_is_exact_to_one_step(u):
    raw = raw_from_normalised(u)
    assert raw == round(8191 * u)
    assert abs(normalised_from_raw(raw) - u) <= 0.5 / 8191 + 1e-12


# ------------------------------------------------------------------ Status and NodeStatus
status_fields = st.builds(
    EscStatus, esc_index=st.integers(0, 31), error_count=st.integers(0, 2**32 - 1),
    voltage_V=st.floats(0, 60, width=16), current_A=st.floats(-100, 200, width=16),
    temperature_K=st.floats(200, 500, width=16), rpm=st.integers(-(2**17), 2**17 - 1),
    power_rating_pct=st.integers(0, 127), source_node_id=st.integers(1, 127))


@settings(max_examples=100, deadline=None)
@given(status_fields)
def test_esc_status_frames_equal_dronecans_and_decode_both_ways(s):
    theirs = dronecan.uavcan.equipment.esc.Status(
        error_count=s.error_count, voltage=s.voltage_V, current=s.current_A, temperature=s.temperature_K,
        rpm=s.rpm, power_rating_pct=s.power_rating_pct, esc_index=s.esc_index)
    frames = DronecanPublisher(s.source_node_id).esc_status(s)
    assert ours(frames) == dc_frames(theirs, s.source_node_id, 16, 0)       # float16 values are exact here
    assert DronecanDecoder().feed_all(frames, 0.0) == [s]
    back = DcTransfer()
    back.from_frames([dronecan.transport.Frame(i, d) for i, d in ours(frames)])
    assert (back.payload.esc_index, back.payload.error_count, back.payload.rpm) == (s.esc_index, s.error_count, s.rpm)


@given(st.integers(0, 2**32 - 1), st.integers(0, 3), st.integers(0, 7), st.integers(0, 7), st.integers(0, 0xFFFF),
       st.integers(1, 127))
def test_node_status_frames_equal_dronecans(uptime, health, mode, sub_mode, vendor, node):
    s = NodeStatus(uptime, health, mode, sub_mode, vendor, node)
    theirs = dronecan.uavcan.protocol.NodeStatus(uptime_sec=uptime, health=health, mode=mode, sub_mode=sub_mode,
                                                 vendor_specific_status_code=vendor)
    frames = DronecanPublisher(node).node_status(s)
    assert ours(frames) == dc_frames(theirs, node, 31, 0) and len(frames) == 1
    assert DronecanDecoder().feed_all(frames, 0.0) == [s]


def _statuses(n_nodes: int) -> list[tuple[CanFrame, ...]]:
    return [DronecanPublisher(20 + k).esc_status(EscStatus(esc_index=k, error_count=k, voltage_V=16.0, rpm=100 * k,
                                                           source_node_id=20 + k)) for k in range(n_nodes)]


def test_interleaved_transfers_from_several_nodes_reassemble():
    transfers = _statuses(8)
    interleaved = [f for group in itertools.zip_longest(*transfers) for f in group if f is not None]
    got = DronecanDecoder().feed_all(interleaved, 0.0)
    assert sorted(s.esc_index for s in got) == list(range(8))
    assert all(s.rpm == 100 * s.esc_index and s.source_node_id == 20 + s.esc_index for s in got)


@settings(max_examples=50, deadline=None)
@given(st.randoms(use_true_random=False))
def test_any_interleaving_that_keeps_each_nodes_order_reassembles(rng):
    queues = [list(t) for t in _statuses(6)] + [list(DronecanPublisher(9).node_status(NodeStatus(5)))]
    one_by_one = [m for q in queues for m in DronecanDecoder().feed_all(q, 0.0)]  # no interleaving
    stream = []
    while any(queues):
        q = rng.choice([q for q in queues if q])
        stream.append(q.pop(0))
    got = DronecanDecoder().feed_all(stream, 0.0)
    assert len(got) == 7 and sum(isinstance(m, NodeStatus) for m in got) == 1
    assert sorted(got, key=repr) == sorted(one_by_one, key=repr)
    assert sorted((m.esc_index, m.rpm, m.source_node_id) for m in got if isinstance(m, EscStatus)) == [
        (k, 100 * k, 20 + k) for k in range(6)]


def test_corrupt_frames_are_dropped_and_counted_never_raised():
    decoder = DronecanDecoder()
    good = _statuses(1)[0]
    bad_middle = (good[0], CanFrame(good[1].id, bytes([good[1].data[0] ^ 0x01]) + good[1].data[1:]), good[2])
    assert decoder.feed_all(bad_middle, 0.0) == []
    assert decoder.stats.reassembly.bad_crc == 1
    assert decoder.feed_all((good[0], good[2]), 0.0) == []                   # a lost middle frame
    assert decoder.stats.reassembly.bad_toggle == 1
    assert decoder.feed_all(good[1:], 0.0) == []                             # joined mid-transfer
    assert decoder.stats.reassembly.orphan == 2
    short = CanFrame(good[0].id, good[0].data[:5] + good[0].data[-1:])
    assert decoder.feed_all((short, good[1], good[2]), 0.0) == []
    assert decoder.stats.reassembly.short_frame == 1
    for frame in (CanFrame(0x123, b"\x01\xc0", extended=False), CanFrame(good[0].id, b""),
                  CanFrame(0x1F00FF0A, b"\x00\xc0"), CanFrame(good[0].id | 0x80, b"\xc0")):
        assert decoder.feed(frame, 0.0) is None
    st_ = decoder.stats.reassembly
    assert (st_.not_extended, st_.empty, st_.ignored) == (1, 1, 2)
    wrong_length = CanFrame(NODE_STATUS_ID, b"\x01\x02\xc0")                 # a NodeStatus needs 7 bytes
    assert decoder.feed(wrong_length, 0.0) is None and decoder.stats.malformed == 1
    assert decoder.feed_all(good, 0.0) != []                                 # and still works
    assert decoder.stats.dropped == st_.dropped + 1


NODE_STATUS_ID = (31 << 24) | (341 << 8) | 33


def test_a_partial_transfer_times_out():
    r = Reassembler({ESC_STATUS.id: ESC_STATUS.base_crc}, timeout_s=2.0)
    frames = _statuses(1)[0]
    assert r.feed(frames[0], 0.0) is None and r.pending == 1
    assert r.feed(frames[1], 2.5) is None and r.stats.abandoned == 1
    assert r.stats.orphan == 1 and r.pending == 0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans()), max_size=30))
def test_random_frames_never_raise(frames):
    decoder = DronecanDecoder(accept=ALL)
    base = [CanFrame((8 << 24) | (1034 << 8) | 20, b"")]
    for i, (can_id, data, ext) in enumerate(frames):
        # half of them on a data type we read, so the reassembly paths are exercised
        fid = (can_id & ~0xFFFF00) | (1034 << 8) if i % 2 else can_id
        decoder.feed(CanFrame(fid, data, ext), float(i))
    decoder.feed_all(base, 0.0)
    assert decoder.stats.reassembly.frames == len(frames) + 1


def test_segment_single_frame_boundary():
    assert len(segment(b"1234567", can_id=1, transfer_id=3, base_crc=0)) == 1
    two = segment(b"12345678", can_id=1, transfer_id=3, base_crc=0)
    assert [f.data[-1] for f in two] == [0x83, 0x63]
    assert HEALTH_ERROR == 2
