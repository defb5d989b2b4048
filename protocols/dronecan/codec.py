"""DroneCAN messages ⇄ CAN frames for one node: :class:`DronecanPublisher` (messages out, one
transfer-id counter per data type) and :class:`DronecanDecoder` (frames in, interleaved transfers of
several nodes reassembled; anything malformed is dropped and counted, never raised)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from protocols.dronecan.frames import (
    PRIORITY_HIGH,
    PRIORITY_LOWEST,
    PRIORITY_MEDIUM,
    TID_MASK,
    TRANSFER_TIMEOUT_S,
    CanFrame,
    Reassembler,
    ReassemblyStats,
    message_can_id,
    segment,
)
from protocols.dronecan.messages import (
    ESC_STATUS,
    NODE_STATUS,
    RAW_COMMAND,
    DataType,
    DronecanMessage,
    EscStatus,
    MalformedPayload,
    NodeStatus,
    RawCommand,
    decode_esc_status,
    decode_node_status,
    decode_raw_command,
    encode_esc_status,
    encode_node_status,
    encode_raw_command,
)


@dataclass(frozen=True, slots=True)
class Priorities:
    """Transfer priorities (0 highest … 31 lowest). RawCommand HIGH (8) as libcanard names it
    (ArduPilot uses 7, PX4 5); ESC Status MEDIUM; NodeStatus LOWEST, as pydronecan sends it."""

    raw_command: int = PRIORITY_HIGH
    esc_status: int = PRIORITY_MEDIUM
    node_status: int = PRIORITY_LOWEST


class DronecanPublisher:
    """Frames of the messages one node publishes."""

    def __init__(self, node_id: int, priorities: Priorities | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id must be 1..127, got {node_id}")
        self.node_id = node_id
        self.priorities = priorities or Priorities()
        self._transfer_ids: dict[int, int] = {}
        self._can_ids = {t.id: message_can_id(p, t.id, node_id) for t, p in (
            (RAW_COMMAND, self.priorities.raw_command), (ESC_STATUS, self.priorities.esc_status),
            (NODE_STATUS, self.priorities.node_status))}
        self._base_crcs = {t.id: t.base_crc for t in (RAW_COMMAND, ESC_STATUS, NODE_STATUS)}

    def next_transfer_id(self, data_type: DataType) -> int:
        """The transfer id the next transfer of ``data_type`` will carry (0..31, wraps)."""
        return self._transfer_ids.get(data_type.id, 0)

    def _frames(self, data_type: DataType, payload: bytes) -> tuple[CanFrame, ...]:
        tid = self._transfer_ids.get(data_type.id, 0)
        self._transfer_ids[data_type.id] = (tid + 1) & TID_MASK
        return segment(payload, can_id=self._can_ids[data_type.id], transfer_id=tid,
                       base_crc=self._base_crcs[data_type.id])

    def raw_command(self, cmd: Iterable[int]) -> tuple[CanFrame, ...]:
        """esc.RawCommand with one int14 per ESC slot (saturated); 1–4 ESCs fit one frame, 5–8 three."""
        return self._frames(RAW_COMMAND, encode_raw_command(tuple(cmd)))

    def esc_status(self, status: EscStatus) -> tuple[CanFrame, ...]:
        return self._frames(ESC_STATUS, encode_esc_status(status))

    def node_status(self, status: NodeStatus) -> tuple[CanFrame, ...]:
        return self._frames(NODE_STATUS, encode_node_status(status))


@dataclass
class DecoderStats:
    reassembly: ReassemblyStats = field(default_factory=ReassemblyStats)
    messages: int = 0
    malformed: int = 0            # CRC-valid transfers whose payload does not decode

    @property
    def dropped(self) -> int:
        return self.reassembly.dropped + self.malformed


_DECODERS: dict[int, Callable[[bytes, int], DronecanMessage]] = {
    RAW_COMMAND.id: lambda payload, src: RawCommand(decode_raw_command(payload), src),
    ESC_STATUS.id: decode_esc_status,
    NODE_STATUS.id: decode_node_status,
}


class DronecanDecoder:
    """Frames -> RawCommand / EscStatus / NodeStatus, for the data types in ``accept``."""

    def __init__(self, accept: Iterable[DataType] = (ESC_STATUS, NODE_STATUS),
                 timeout_s: float = TRANSFER_TIMEOUT_S) -> None:
        types = tuple(accept)
        unknown = [t.full_name for t in types if t.id not in _DECODERS]
        if unknown:
            raise ValueError(f"no decoder for {unknown}")
        self.stats = DecoderStats()
        self._reassembler = Reassembler({t.id: t.base_crc for t in types}, timeout_s)
        self.stats.reassembly = self._reassembler.stats

    def feed(self, frame: CanFrame, now_s: float) -> DronecanMessage | None:
        """One received frame; the message it completes, if any."""
        transfer = self._reassembler.feed(frame, now_s)
        if transfer is None:
            return None
        try:
            message = _DECODERS[transfer.data_type_id](transfer.payload, transfer.source_node_id)
        except (MalformedPayload, ValueError):
            self.stats.malformed += 1
            return None
        self.stats.messages += 1
        return message

    def feed_all(self, frames: Iterable[CanFrame], now_s: float) -> list[DronecanMessage]:
        out = []
        for frame in frames:
            message = self.feed(frame, now_s)
            if message is not None:
                out.append(message)
        return out
