"""Wire format of the UDP real-time-target protocol: pure encode and decode, no sockets.

The byte-level specification is ``docs/udp_protocol.md``; this module is its reference
implementation and the doc's golden hex examples are checked against it by the tests.

Every datagram (version 2) is ``header (24 bytes) | payload (fixed per type) | tag (16 bytes)``,
all little-endian.  The tag is HMAC-SHA256 under the shared key (HELLO) or the session key
(everything else), truncated to 16 bytes, over every byte before it (:mod:`.auth`).  Every packet
type has exactly one length, and all are under 508 bytes, the largest UDP payload an IPv4 path
must deliver without fragmentation.

The package holds every piece both ends need to agree on, one module each, and re-exports
their public names (``from acc_bench.daq import udp_wire as w``; ``w.CmdPacket``, ``w.encode``):

* :mod:`.spec`: constants, enums (packet types, modes, flags, capabilities), :class:`WireError`,
  :func:`crc32` and sequence-number comparison (:func:`seq_newer`);
* :mod:`.packets`: the seven packet dataclasses, validated on construction;
* :mod:`.auth`: tags, session keys, the replay window, key files;
* :mod:`.codec`: :func:`encode`, :func:`decode` and the hex dumps of the golden examples;
* :mod:`.param_sets`: the parameter-set serialisation (:func:`pack_param_set`,
  :func:`chunk_param_set`) and its reassembly (:class:`ParamAssembler`);
* :mod:`.controller_set`: the controller set, what a parameter set holds for a closed loop
  (:func:`controller_param_set`, checked and rebuilt by :func:`controller_from_param_set`);
* :mod:`.telemetry`: the host's telemetry reassembly (:class:`TlmReassembler`);
* :mod:`.excitation`: the reference formula of the target-generated excitations
  (:func:`excitation_samples`).
"""

from .auth import (
    ReplayWindow, check_key, generate_key_file, new_nonce, read_key_file, session_key, tag, verify,
)
from .codec import (
    PACKET_BYTES, PAYLOAD_BYTES, decode, decode_unverified, encode, hexdump, packet_type, parse_hexdump, renumber,
    seal,
)
from .controller_set import (
    CONTROLLER_SET_VERSION, ControllerSetError, KERNEL_CURRENT, KERNEL_MATRICES, KERNEL_RTOL,
    KERNEL_SCALARS, KERNEL_SEQUENCE, OPTION_CODES, controller_from_param_set, controller_param_set,
)
from .excitation import MULTISINE_TABLES, excitation_samples, fade_window
from .packets import (
    AckPacket, ChallengePacket, CmdPacket, DrivePacket, ErrorPacket, HelloPacket, LimitsPacket, Packet, ParamPacket,
    StatusPacket, TlmPacket,
)
from .param_sets import ParamAssembler, chunk_param_set, pack_param_set, unpack_param_set
from .spec import (
    AckReason, AckStatus, CRC_BYTES, Capability, CmdFlag, DEFAULT_RAMP_MS,
    DEFAULT_REORDER_WINDOW_SAMPLES, DEFAULT_WATCHDOG_MS, DRIVE_CHANNELS, DRIVE_MAX_SAMPLES,
    ERROR_MESSAGE_BYTES, ErrorCode, Excitation, HEADER_BYTES, HEADER_FORMAT, HEARTBEAT_MIN_HZ,
    IO_LATENCY_UNKNOWN, KEY_BYTES, KEY_MIN_BYTES, LOSS_ABORT_FRACTION, NONCE_BYTES, REPLAY_WINDOW, TAG_BYTES, LOSS_MIN_EXPECTED_SAMPLES, MAGIC, MAX_DATAGRAM_BYTES, Mode,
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
    "ChallengePacket",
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
    "HelloPacket",
    "IO_LATENCY_UNKNOWN",
    "KERNEL_CURRENT",
    "KERNEL_MATRICES",
    "KERNEL_RTOL",
    "KERNEL_SCALARS",
    "KERNEL_SEQUENCE",
    "KEY_BYTES",
    "KEY_MIN_BYTES",
    "LOSS_ABORT_FRACTION",
    "LOSS_MIN_EXPECTED_SAMPLES",
    "LimitsPacket",
    "MAGIC",
    "MAX_DATAGRAM_BYTES",
    "MULTISINE_TABLES",
    "Mode",
    "NONCE_BYTES",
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
    "REPLAY_WINDOW",
    "ReplayWindow",
    "StatusPacket",
    "TAG_BYTES",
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
    "check_key",
    "chunk_param_set",
    "controller_from_param_set",
    "controller_param_set",
    "crc32",
    "decode",
    "decode_unverified",
    "encode",
    "excitation_samples",
    "fade_window",
    "generate_key_file",
    "hexdump",
    "new_nonce",
    "pack_param_set",
    "packet_type",
    "parse_hexdump",
    "read_key_file",
    "renumber",
    "seal",
    "seq_newer",
    "session_key",
    "tag",
    "unpack_param_set",
    "verify",
]
