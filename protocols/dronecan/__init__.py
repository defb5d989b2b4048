"""Sans-I/O DroneCAN (UAVCAN v0) layer: CAN frames ⇄ RawCommand / esc.Status / NodeStatus.

No python-can, sockets, threads or clocks: frames are :class:`CanFrame` values and time is passed in.
The serialisation follows the DSDL of the ``dronecan`` package and is checked frame for frame against
that package's ``Transfer.to_frames`` in the tests. See DESIGN.md §3 and docs/dronecan.md.
"""

from protocols.dronecan.codec import DecoderStats, DronecanDecoder, DronecanPublisher, Priorities
from protocols.dronecan.frames import (
    PRIORITY_HIGH,
    PRIORITY_HIGHEST,
    PRIORITY_LOW,
    PRIORITY_LOWEST,
    PRIORITY_MEDIUM,
    CanFrame,
    CanId,
    Reassembler,
    ReassemblyStats,
    Transfer,
    crc16_ccitt,
    message_can_id,
    segment,
    signature_crc,
)
from protocols.dronecan.mapping import (
    normalised_from_raw,
    raw_command_values,
    raw_from_normalised,
    slots_from_thrusters,
    thrusters_from_slots,
)
from protocols.dronecan.messages import (
    ESC_STATUS,
    HEALTH_CRITICAL,
    HEALTH_ERROR,
    HEALTH_OK,
    HEALTH_WARNING,
    INT14_MAX,
    INT14_MIN,
    MODE_OPERATIONAL,
    NODE_STATUS,
    RAW_COMMAND,
    RAW_COMMAND_MAX_ESCS,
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

__all__ = [
    "ESC_STATUS", "HEALTH_CRITICAL", "HEALTH_ERROR", "HEALTH_OK", "HEALTH_WARNING", "INT14_MAX", "INT14_MIN",
    "MODE_OPERATIONAL", "NODE_STATUS", "PRIORITY_HIGH", "PRIORITY_HIGHEST", "PRIORITY_LOW", "PRIORITY_LOWEST",
    "PRIORITY_MEDIUM", "RAW_COMMAND", "RAW_COMMAND_MAX_ESCS", "CanFrame", "CanId", "DataType", "DecoderStats",
    "DronecanDecoder", "DronecanMessage", "DronecanPublisher", "EscStatus", "MalformedPayload", "NodeStatus",
    "Priorities", "RawCommand", "Reassembler", "ReassemblyStats", "Transfer", "crc16_ccitt", "decode_esc_status",
    "decode_node_status", "decode_raw_command", "encode_esc_status", "encode_node_status", "encode_raw_command",
    "message_can_id", "normalised_from_raw", "raw_command_values", "raw_from_normalised", "segment",
    "signature_crc", "slots_from_thrusters", "thrusters_from_slots",
]
