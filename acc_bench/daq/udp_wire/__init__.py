"""Wire format of the UDP real-time-target protocol: pure encode and decode, no sockets.

The byte-level specification is ``docs/udp_protocol.md``; this module is its reference
implementation and the doc's golden hex examples are checked against it by the tests.

Every datagram is ``header (24 bytes) | payload (fixed per type) | CRC-32 (4 bytes)``, all
little-endian.  The CRC is ``zlib.crc32`` (IEEE 802.3, reflected polynomial ``0xEDB88320``) over
every byte before it.  Every packet type has exactly one length, and all are under 508 bytes,
the largest UDP payload an IPv4 path must deliver without fragmentation.

The package holds every piece both ends need to agree on, one module each, and re-exports
their public names (``from acc_bench.daq import udp_wire as w``; ``w.CmdPacket``, ``w.encode``):

* :mod:`.spec`: constants, enums (packet types, modes, flags, capabilities), :class:`WireError`,
  :func:`crc32` and sequence-number comparison (:func:`seq_newer`);
* :mod:`.packets`: the seven packet dataclasses, validated on construction;
* :mod:`.codec`: :func:`encode`, :func:`decode` and the hex dumps of the golden examples;
* :mod:`.param_sets`: the parameter-set serialisation (:func:`pack_param_set`,
  :func:`chunk_param_set`) and its reassembly (:class:`ParamAssembler`);
* :mod:`.controller_set`: the controller set, what a parameter set holds for a closed loop
  (:func:`controller_param_set`, checked and rebuilt by :func:`controller_from_param_set`);
* :mod:`.telemetry`: the host's telemetry reassembly (:class:`TlmReassembler`);
* :mod:`.excitation`: the reference formula of the target-generated excitations
  (:func:`excitation_samples`).
"""

from .codec import PACKET_BYTES, PAYLOAD_BYTES, decode, encode, hexdump, parse_hexdump
from .controller_set import (
    CONTROLLER_SET_VERSION, ControllerSetError, KERNEL_CURRENT, KERNEL_MATRICES, KERNEL_RTOL,
    KERNEL_SCALARS, KERNEL_SEQUENCE, OPTION_CODES, controller_from_param_set, controller_param_set,
)
from .excitation import MULTISINE_TABLES, excitation_samples, fade_window
from .packets import (
    AckPacket, CmdPacket, DrivePacket, ErrorPacket, Packet, ParamPacket, StatusPacket, TlmPacket,
)
from .param_sets import ParamAssembler, chunk_param_set, pack_param_set, unpack_param_set
from .spec import (
    AckReason, AckStatus, CRC_BYTES, Capability, CmdFlag, DEFAULT_RAMP_MS,
    DEFAULT_REORDER_WINDOW_SAMPLES, DEFAULT_WATCHDOG_MS, DRIVE_CHANNELS, DRIVE_MAX_SAMPLES,
    ERROR_MESSAGE_BYTES, ErrorCode, Excitation, HEADER_BYTES, HEADER_FORMAT, HEARTBEAT_MIN_HZ,
    IO_LATENCY_UNKNOWN, LOSS_ABORT_FRACTION, LOSS_MIN_EXPECTED_SAMPLES, MAGIC, MAX_DATAGRAM_BYTES, Mode,
    NO_MISSING_CHUNK, OVERHEAD_BYTES, PARAM_CHUNK_BYTES, PARAM_MAX_CHUNKS, PARAM_NAME_BYTES,
    PARAM_SET_MAGIC, PARAM_SET_VERSION, PROTOCOL_VERSION, PacketType, RAMP_MS_RANGE, TLM_CHANNELS,
    TLM_MAX_SAMPLES, TLM_UNITS, TlmFlag, WATCHDOG_MS_RANGE, WatchdogState, WireError, WireReason, crc32,
    seq_newer,
)
from .telemetry import Gap, TlmReassembler, TlmSegment

__all__ = [
    "AckPacket",
    "AckReason",
    "AckStatus",
    "CONTROLLER_SET_VERSION",
    "CRC_BYTES",
    "Capability",
    "CmdFlag",
    "CmdPacket",
    "ControllerSetError",
    "DEFAULT_RAMP_MS",
    "DEFAULT_REORDER_WINDOW_SAMPLES",
    "DEFAULT_WATCHDOG_MS",
    "DRIVE_CHANNELS",
    "DRIVE_MAX_SAMPLES",
    "DrivePacket",
    "ERROR_MESSAGE_BYTES",
    "ErrorCode",
    "ErrorPacket",
    "Excitation",
    "Gap",
    "HEADER_BYTES",
    "HEADER_FORMAT",
    "HEARTBEAT_MIN_HZ",
    "IO_LATENCY_UNKNOWN",
    "KERNEL_CURRENT",
    "KERNEL_MATRICES",
    "KERNEL_RTOL",
    "KERNEL_SCALARS",
    "KERNEL_SEQUENCE",
    "LOSS_ABORT_FRACTION",
    "LOSS_MIN_EXPECTED_SAMPLES",
    "MAGIC",
    "MAX_DATAGRAM_BYTES",
    "MULTISINE_TABLES",
    "Mode",
    "NO_MISSING_CHUNK",
    "OPTION_CODES",
    "OVERHEAD_BYTES",
    "PACKET_BYTES",
    "PARAM_CHUNK_BYTES",
    "PARAM_MAX_CHUNKS",
    "PARAM_NAME_BYTES",
    "PARAM_SET_MAGIC",
    "PARAM_SET_VERSION",
    "PAYLOAD_BYTES",
    "PROTOCOL_VERSION",
    "Packet",
    "PacketType",
    "ParamAssembler",
    "ParamPacket",
    "RAMP_MS_RANGE",
    "StatusPacket",
    "TLM_CHANNELS",
    "TLM_MAX_SAMPLES",
    "TLM_UNITS",
    "TlmFlag",
    "TlmPacket",
    "TlmReassembler",
    "TlmSegment",
    "WATCHDOG_MS_RANGE",
    "WatchdogState",
    "WireError",
    "WireReason",
    "chunk_param_set",
    "controller_from_param_set",
    "controller_param_set",
    "crc32",
    "decode",
    "encode",
    "excitation_samples",
    "fade_window",
    "hexdump",
    "pack_param_set",
    "parse_hexdump",
    "seq_newer",
    "unpack_param_set",
]
