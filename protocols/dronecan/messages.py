"""The DroneCAN messages the bridge and the emulated ESCs speak, and their DSDL serialisation.

Data types (DSDL in dronecan/DSDL, the ``dronecan`` package's ``dsdl_specs``; ids and signatures are
checked against that package in the tests):

* ``uavcan.equipment.esc.RawCommand`` (1030): ``saturated int14[<=20] cmd``; the last field, so the
  array has no length prefix (tail-array optimisation) and its length follows from the payload size.
* ``uavcan.equipment.esc.Status`` (1034): ``uint32 error_count, float16 voltage [V], float16 current [A],
  float16 temperature [K], int18 rpm, uint7 power_rating_pct, uint5 esc_index`` (110 bits, 14 bytes).
* ``uavcan.protocol.NodeStatus`` (341): ``uint32 uptime_sec, uint2 health, uint3 mode, uint3 sub_mode,
  uint16 vendor_specific_status_code`` (56 bits, 7 bytes).

DSDL v0 bit order: a value of n bits is cut into its little-endian bytes (the last piece holding the
n mod 8 top bits), each piece written most significant bit first; the stream is zero-padded to a byte.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from protocols.dronecan.frames import signature_crc

INT14_MIN, INT14_MAX = -8192, 8191
RAW_COMMAND_MAX_ESCS = 20
FLOAT16_MAX = 65504.0

HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR, HEALTH_CRITICAL = 0, 1, 2, 3
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_MAINTENANCE, MODE_SOFTWARE_UPDATE, MODE_OFFLINE = 0, 1, 2, 3, 7


class MalformedPayload(ValueError):
    """A payload that does not decode as its data type (the decoder counts and drops it)."""


@dataclass(frozen=True, slots=True)
class DataType:
    full_name: str
    id: int
    signature: int

    @property
    def base_crc(self) -> int:
        return signature_crc(self.signature)


RAW_COMMAND = DataType("uavcan.equipment.esc.RawCommand", 1030, 0x217F5C87D7EC951D)
ESC_STATUS = DataType("uavcan.equipment.esc.Status", 1034, 0xA9AF28AEA2FBB254)
NODE_STATUS = DataType("uavcan.protocol.NodeStatus", 341, 0x0F0868D0C1A7C6F1)
DATA_TYPES = {t.id: t for t in (RAW_COMMAND, ESC_STATUS, NODE_STATUS)}


@dataclass(frozen=True, slots=True)
class RawCommand:
    """esc.RawCommand: one int14 per ESC index (slot i drives the ESC with esc_index i)."""

    cmd: tuple[int, ...]
    source_node_id: int = 0


@dataclass(frozen=True, slots=True)
class EscStatus:
    """esc.Status of one ESC."""

    esc_index: int
    error_count: int = 0
    voltage_V: float = 0.0
    current_A: float = 0.0
    temperature_K: float = 0.0
    rpm: int = 0
    power_rating_pct: int = 0
    source_node_id: int = 0


@dataclass(frozen=True, slots=True)
class NodeStatus:
    """protocol.NodeStatus: every node's heartbeat (≤ 1 s period; offline after 3 s of silence)."""

    uptime_s: int
    health: int = HEALTH_OK
    mode: int = MODE_OPERATIONAL
    sub_mode: int = 0
    vendor_specific_status_code: int = 0
    source_node_id: int = 0


DronecanMessage = RawCommand | EscStatus | NodeStatus


class _BitWriter:
    __slots__ = ("acc", "n")

    def __init__(self) -> None:
        self.acc = 0
        self.n = 0

    def put(self, value: int, bits: int) -> None:
        """An unsigned ``bits``-bit value in DSDL v0 order (little-endian bytes, MSB first within)."""
        acc, n = self.acc, self.n
        while bits >= 8:
            acc = (acc << 8) | (value & 0xFF)
            value >>= 8
            bits -= 8
            n += 8
        if bits:
            acc = (acc << bits) | (value & ((1 << bits) - 1))
            n += bits
        self.acc, self.n = acc, n

    def to_bytes(self) -> bytes:
        pad = -self.n % 8
        return (self.acc << pad).to_bytes((self.n + pad) // 8, "big")


class _BitReader:
    __slots__ = ("left", "value")

    def __init__(self, data: bytes) -> None:
        self.value = int.from_bytes(data, "big")
        self.left = 8 * len(data)

    def take(self, bits: int) -> int:
        if bits > self.left:
            raise MalformedPayload(f"needs {bits} more bits, {self.left} left")
        out, shift = 0, 0
        while bits > 0:
            k = 8 if bits >= 8 else bits
            self.left -= k
            out |= ((self.value >> self.left) & ((1 << k) - 1)) << shift
            shift += k
            bits -= k
        return out


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def _f16_bits(value: float) -> int:
    if math.isnan(value):
        return 0x7E00
    value = min(max(value, -FLOAT16_MAX), FLOAT16_MAX)   # DSDL "saturated" float16
    bits: int = struct.unpack("<H", struct.pack("<e", value))[0]
    return bits


def _f16(bits: int) -> float:
    value: float = struct.unpack("<e", struct.pack("<H", bits))[0]
    return value


def _uint(value: int, bits: int) -> int:
    return min(max(int(value), 0), (1 << bits) - 1)          # saturated


def encode_raw_command(cmd: tuple[int, ...] | list[int]) -> bytes:
    """RawCommand payload; values saturate to int14, at most 20 ESCs (more is our bug: ValueError)."""
    if len(cmd) > RAW_COMMAND_MAX_ESCS:
        raise ValueError(f"RawCommand carries at most {RAW_COMMAND_MAX_ESCS} ESCs, got {len(cmd)}")
    w = _BitWriter()
    for v in cmd:
        w.put(min(max(int(v), INT14_MIN), INT14_MAX) & 0x3FFF, 14)
    return w.to_bytes()


def decode_raw_command(payload: bytes) -> tuple[int, ...]:
    bits = 8 * len(payload)
    n = bits // 14
    if bits - 14 * n >= 8 or n > RAW_COMMAND_MAX_ESCS:
        raise MalformedPayload(f"{len(payload)} bytes is not a RawCommand")
    r = _BitReader(payload)
    return tuple(_signed(r.take(14), 14) for _ in range(n))


def encode_esc_status(s: EscStatus) -> bytes:
    w = _BitWriter()
    w.put(_uint(s.error_count, 32), 32)
    for value in (s.voltage_V, s.current_A, s.temperature_K):
        w.put(_f16_bits(value), 16)
    w.put(min(max(int(s.rpm), -(1 << 17)), (1 << 17) - 1) & 0x3FFFF, 18)
    w.put(_uint(s.power_rating_pct, 7), 7)
    w.put(_uint(s.esc_index, 5), 5)
    return w.to_bytes()


def decode_esc_status(payload: bytes, source_node_id: int = 0) -> EscStatus:
    r = _BitReader(payload)
    error_count = r.take(32)
    voltage, current, temperature = _f16(r.take(16)), _f16(r.take(16)), _f16(r.take(16))
    rpm = _signed(r.take(18), 18)
    power = r.take(7)
    return EscStatus(esc_index=r.take(5), error_count=error_count, voltage_V=voltage, current_A=current,
                     temperature_K=temperature, rpm=rpm, power_rating_pct=power, source_node_id=source_node_id)


def encode_node_status(s: NodeStatus) -> bytes:
    w = _BitWriter()
    w.put(_uint(s.uptime_s, 32), 32)
    w.put(_uint(s.health, 2), 2)
    w.put(_uint(s.mode, 3), 3)
    w.put(_uint(s.sub_mode, 3), 3)
    w.put(_uint(s.vendor_specific_status_code, 16), 16)
    return w.to_bytes()


def decode_node_status(payload: bytes, source_node_id: int = 0) -> NodeStatus:
    r = _BitReader(payload)
    return NodeStatus(uptime_s=r.take(32), health=r.take(2), mode=r.take(3), sub_mode=r.take(3),
                      vendor_specific_status_code=r.take(16), source_node_id=source_node_id)
