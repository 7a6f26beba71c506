"""Wire format of the UDP real-time-target protocol: pure encode and decode, no sockets.

The byte-level specification is ``docs/udp_protocol.md``; this module is its reference
implementation and the doc's golden hex examples are checked against it by the tests.

Every datagram is ``header (24 bytes) | payload (fixed per type) | CRC-32 (4 bytes)``, all
little-endian.  The CRC is ``zlib.crc32`` (IEEE 802.3, reflected polynomial ``0xEDB88320``) over
every byte before it.  Every packet type has exactly one length, and all are under 508 bytes,
the largest UDP payload an IPv4 path must deliver without fragmentation.

Besides the packet dataclasses, :func:`encode` and :func:`decode`, the module holds the pieces
both ends need to agree on: the parameter-set serialisation (:func:`pack_param_set`,
:func:`chunk_param_set`, :class:`ParamAssembler`), the host's telemetry reassembly
(:class:`TlmReassembler`), sequence-number comparison (:func:`seq_newer`) and the reference
formula of the target-generated excitations (:func:`excitation_samples`).
"""

from __future__ import annotations

import bisect
import dataclasses
import enum
import math
import re
import struct
import zlib
from collections.abc import Mapping
from typing import Literal

import numpy as np

from ..errors import DataError

# ---------------------------------------------------------------------------------- constants
MAGIC = b"ACCB"
PROTOCOL_VERSION = 1
MAX_DATAGRAM_BYTES = 508  # every packet is strictly shorter (IPv4 576 - 60 IP - 8 UDP)

HEADER_FORMAT = "<4sBBHIHHQ"  # magic, version, type, flags, seq, payload_len, reserved, sample_index
HEADER_BYTES = struct.calcsize(HEADER_FORMAT)  # 24
CRC_BYTES = 4
OVERHEAD_BYTES = HEADER_BYTES + CRC_BYTES  # 28

TLM_CHANNELS = ("base_acc", "payload_acc", "shaker_v", "coil_v")
TLM_UNITS = ("m/s^2", "m/s^2", "V", "V")
TLM_MAX_SAMPLES = 28
DRIVE_CHANNELS = ("shaker_v", "coil_v")
DRIVE_MAX_SAMPLES = 56
PARAM_CHUNK_BYTES = 448
PARAM_MAX_CHUNKS = 0xFFFF
NO_MISSING_CHUNK = 0xFFFF  # ACK.first_missing when nothing is missing
IO_LATENCY_UNKNOWN = 0xFF  # TLM.io_latency_samples of a target that does not declare it
ERROR_MESSAGE_BYTES = 48

DEFAULT_WATCHDOG_MS = 250
WATCHDOG_MS_RANGE = (20, 0xFFFF)
DEFAULT_RAMP_MS = 20
RAMP_MS_RANGE = (1, 1000)
HEARTBEAT_MIN_HZ = 20.0
DEFAULT_REORDER_WINDOW_SAMPLES = 16 * TLM_MAX_SAMPLES
LOSS_ABORT_FRACTION = 0.01
LOSS_MIN_EXPECTED_SAMPLES = 10 * TLM_MAX_SAMPLES

PARAM_SET_MAGIC = b"ACCP"
PARAM_SET_VERSION = 1
PARAM_NAME_BYTES = 16
_PARAM_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,15}")

_U8, _U16, _U32, _U64 = 0xFF, 0xFFFF, 0xFFFF_FFFF, 0xFFFF_FFFF_FFFF_FFFF


# ---------------------------------------------------------------------------------- enums
class PacketType(enum.IntEnum):
    """Header ``type`` byte."""

    CMD = 1  # host -> target
    DRIVE = 2  # host -> target
    PARAM = 3  # host -> target
    ACK = 4  # target -> host
    TLM = 5  # target -> host
    STATUS = 6  # target -> host
    ERROR = 7  # target -> host


class Mode(enum.IntEnum):
    """CMD ``mode`` (requested) and TLM/STATUS ``mode`` (current; only 0-2 occur there)."""

    IDLE = 0
    PLAYREC = 1
    CLOSED_LOOP = 2
    ABORT = 3
    RESET_WATCHDOG = 4


class Excitation(enum.IntEnum):
    """CMD ``excitation``: what the target plays during a run."""

    NONE = 0
    SINE = 1
    LOG_SWEEP = 2
    MULTISINE = 3  # tables ms_freq_hz, ms_amp, ms_phase_rad from the loaded parameter set
    STREAM = 4  # frames from DRIVE packets


class WatchdogState(enum.IntEnum):
    """Target watchdog: running normally, ramping outputs to zero after a trip, or latched."""

    OK = 0
    RAMPING = 1
    TRIPPED = 2


class AckStatus(enum.IntEnum):
    """ACK ``status`` of a parameter-set upload."""

    OK = 0  # complete, CRC checked, serialisation valid: the set is loaded
    CRC_MISMATCH = 1  # complete but the CRC-32 of the set differs; chunks discarded
    INCOMPLETE = 2  # chunk stored, others still missing
    REFUSED = 3  # see AckReason


class AckReason(enum.IntEnum):
    """ACK ``reason``; non-zero only with :attr:`AckStatus.REFUSED`."""

    NONE = 0
    TOO_LARGE = 1  # total_bytes exceeds the target's parameter memory
    BUSY = 2  # closed loop is running with the loaded set
    MALFORMED = 3  # CRC matches but the serialised set is invalid


class ErrorCode(enum.IntEnum):
    """ERROR ``code``."""

    BAD_PACKET = 1  # length or CRC wrong (optional: a target may only count these)
    VERSION = 2  # detail = the target's protocol version
    UNKNOWN_TYPE = 3
    NO_PARAM_SET = 4  # closed loop / multisine refused; detail = loaded set id (0 = none)
    WATCHDOG_LATCHED = 5  # mode refused until RESET_WATCHDOG
    FS_MISMATCH = 6  # detail = target's sample rate in mHz
    BAD_EXCITATION = 7
    BUSY = 8  # a new run was requested while one is active
    DRIVE_UNDERRUN = 9  # detail = run-relative frame that was missing
    DRIVE_WINDOW = 10  # detail = run-relative first frame of the refused DRIVE block
    OVERRUN = 11  # detail = overrun count
    WATCHDOG_TRIPPED = 12  # detail = ms since the last CMD


class CmdFlag(enum.IntFlag):
    """Header flags of CMD."""

    REALTIME = 1 << 0  # pace by wall clock; clear = lockstep (advance to header sample_index)


class TlmFlag(enum.IntFlag):
    """Header flags of TLM (per block) and STATUS (since the previous STATUS)."""

    OVERLOAD_BASE = 1 << 0
    OVERLOAD_PAYLOAD = 1 << 1
    SAT_SHAKER = 1 << 2
    SAT_COIL = 1 << 3
    WATCHDOG_TRIPPED = 1 << 4
    PARAM_SET_LOADED = 1 << 5
    CLOSED_LOOP_ACTIVE = 1 << 6
    RUN_ACTIVE = 1 << 7
    DRIVE_UNDERRUN = 1 << 8
    LOCKSTEP = 1 << 9
    RAMPING = 1 << 10


class Capability(enum.IntFlag):
    """STATUS ``capabilities``."""

    LOCKSTEP = 1 << 0
    REALTIME = 1 << 1
    CLOSED_LOOP = 1 << 2
    STREAM = 1 << 3
    MULTISINE = 1 << 4


_TLM_FLAG_MASK = sum(int(f) for f in TlmFlag)
_CAPABILITY_MASK = sum(int(f) for f in Capability)


# ---------------------------------------------------------------------------------- errors
WireReason = Literal["truncated", "magic", "version", "length", "crc", "type", "field", "param_set", "assembly"]


class WireError(DataError):
    """A datagram or parameter set that does not follow the protocol.

    ``reason`` names the check that failed, so a receiver can count errors by kind.
    """

    def __init__(self, message: str, *, reason: WireReason = "field") -> None:
        super().__init__(message)
        self.reason = reason


def crc32(data: bytes) -> int:
    """CRC-32 of IEEE 802.3 as zlib computes it (check value ``crc32(b"123456789") == 0xCBF43926``)."""
    return zlib.crc32(data) & _U32


def seq_newer(a: int, b: int) -> bool:
    """True when sequence number ``a`` is newer than ``b`` (u32 serial arithmetic, RFC 1982)."""
    diff = (a - b) & _U32
    return 0 < diff < 0x8000_0000


# ---------------------------------------------------------------------------------- validation
def _uint(name: str, value: object, limit: int, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise WireError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if not minimum <= value <= limit:
        raise WireError(f"{name} must be in [{minimum}, {limit}], got {value}")
    return value


def _int64(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise WireError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if not -(1 << 63) <= value < (1 << 63):
        raise WireError(f"{name} must fit in int64, got {value}")
    return value


def _real(name: str, value: object, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise WireError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        need = "> 0" if positive else ">= 0"
        raise WireError(f"{name} must be finite and {need}, got {value!r}")
    return value


def _enum(name: str, cls: type[enum.IntEnum], value: object) -> enum.IntEnum:
    try:
        return cls(value)
    except ValueError:
        raise WireError(f"unknown {name} {value!r}", reason="field") from None


def _frames(name: str, value: object, n_channels: int, max_samples: int, *, finite: bool) -> np.ndarray:
    array = np.asarray(value)
    if array.ndim != 2 or array.shape[1] != n_channels:
        raise WireError(f"{name} must have shape (n, {n_channels}), got {array.shape}")
    if not 1 <= array.shape[0] <= max_samples:
        raise WireError(f"{name} must hold 1..{max_samples} samples, got {array.shape[0]}")
    if not np.issubdtype(array.dtype, np.floating) and not np.issubdtype(array.dtype, np.integer):
        raise WireError(f"{name} must be real numbers, got dtype {array.dtype}")
    array = np.ascontiguousarray(array, dtype=np.float32)
    if finite and not np.all(np.isfinite(array)):
        raise WireError(f"{name} must be finite (as float32)")
    array.flags.writeable = False
    return array


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


# ---------------------------------------------------------------------------------- packets
@dataclasses.dataclass(frozen=True, kw_only=True)
class CmdPacket:
    """Host -> target command; also the heartbeat (send at least every 1/HEARTBEAT_MIN_HZ s).

    Parameters
    ----------
    fs_hz : sample rate the host expects, Hz; the target refuses a mismatch (ERROR FS_MISMATCH).
    mode : requested mode; ABORT and RESET_WATCHDOG are actions that end in IDLE.
    excitation : what a run plays; see :func:`excitation_samples` for the formulas.
    drive_channel : output a generated excitation drives: 0 shaker, 1 coil.
    session_id : random per host session; a new value resets the target's sequence tracking.
    run_id : a run starts when a PLAYREC/CLOSED_LOOP CMD carries a run_id not seen before (0 = none).
    duration_samples : run length in samples (0 with CLOSED_LOOP: until the host ends it).
    fade_samples : raised-cosine fade-in and fade-out length of a generated excitation, samples.
    param_set_id : parameter set the run needs (closed loop, multisine); 0 = none.
    watchdog_ms : target watchdog timeout T_wd, ms.
    ramp_ms : time of the linear ramp to zero on ABORT, watchdog trip or drive underrun, ms.
    tlm_block_samples : samples per TLM block, 1..TLM_MAX_SAMPLES.
    amplitude_v, f0_hz, f1_hz : excitation amplitude (peak volts) and frequencies (Hz).
    realtime : header flag: pace by wall clock; False = lockstep.
    advance_to : header sample_index; lockstep: advance until the target's counter equals it.
    seq : header sequence number of the sender.
    """

    fs_hz: float
    mode: Mode = Mode.IDLE
    excitation: Excitation = Excitation.NONE
    drive_channel: int = 0
    session_id: int = 0
    run_id: int = 0
    duration_samples: int = 0
    fade_samples: int = 0
    param_set_id: int = 0
    watchdog_ms: int = DEFAULT_WATCHDOG_MS
    ramp_ms: int = DEFAULT_RAMP_MS
    tlm_block_samples: int = TLM_MAX_SAMPLES
    amplitude_v: float = 0.0
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    realtime: bool = False
    advance_to: int = 0
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "mode", _enum("mode", Mode, self.mode))
        _set(self, "excitation", _enum("excitation", Excitation, self.excitation))
        _set(self, "drive_channel", _uint("drive_channel", self.drive_channel, 1))
        for name in ("session_id", "run_id", "duration_samples", "fade_samples", "seq"):
            _set(self, name, _uint(name, getattr(self, name), _U32))
        _set(self, "param_set_id", _uint("param_set_id", self.param_set_id, _U16))
        _set(self, "watchdog_ms", _uint("watchdog_ms", self.watchdog_ms, WATCHDOG_MS_RANGE[1], minimum=WATCHDOG_MS_RANGE[0]))
        _set(self, "ramp_ms", _uint("ramp_ms", self.ramp_ms, RAMP_MS_RANGE[1], minimum=RAMP_MS_RANGE[0]))
        _set(self, "tlm_block_samples", _uint("tlm_block_samples", self.tlm_block_samples, TLM_MAX_SAMPLES, minimum=1))
        for name in ("amplitude_v", "f0_hz", "f1_hz"):
            _set(self, name, _real(name, getattr(self, name)))
        _set(self, "fs_hz", _real("fs_hz", self.fs_hz, positive=True))
        _set(self, "realtime", bool(self.realtime))
        _set(self, "advance_to", _uint("advance_to", self.advance_to, _U64))


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class DrivePacket:
    """Host -> target block of drive frames for an ``Excitation.STREAM`` run.

    Parameters
    ----------
    run_id : run the frames belong to.
    first_index : header sample_index; run-relative index of the first frame.
    samples : (n, 2) float32 volts, columns DRIVE_CHANNELS = (shaker_v, coil_v), 1 <= n <= 56.
    """

    run_id: int
    first_index: int
    samples: np.ndarray
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "run_id", _uint("run_id", self.run_id, _U32))
        _set(self, "first_index", _uint("first_index", self.first_index, _U64))
        _set(self, "samples", _frames("samples", self.samples, len(DRIVE_CHANNELS), DRIVE_MAX_SAMPLES, finite=True))
        _set(self, "seq", _uint("seq", self.seq, _U32))

    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[0])


@dataclasses.dataclass(frozen=True, kw_only=True)
class ParamPacket:
    """Host -> target chunk of a serialised parameter set (see :func:`pack_param_set`).

    Parameters
    ----------
    set_id : parameter-set id, 1..65535.
    chunk_index, chunk_count : this chunk and the number of chunks, ``ceil(total_bytes / 448)``.
    total_bytes : length of the serialised set, bytes.
    set_crc32 : CRC-32 of the whole serialised set.
    data : this chunk's bytes: 448, the last one ``total_bytes - 448 (chunk_count - 1)``.
    """

    set_id: int
    chunk_index: int
    chunk_count: int
    total_bytes: int
    set_crc32: int
    data: bytes
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "set_id", _uint("set_id", self.set_id, _U16, minimum=1))
        _set(self, "chunk_count", _uint("chunk_count", self.chunk_count, PARAM_MAX_CHUNKS, minimum=1))
        _set(self, "chunk_index", _uint("chunk_index", self.chunk_index, self.chunk_count - 1))
        _set(self, "total_bytes", _uint("total_bytes", self.total_bytes, PARAM_MAX_CHUNKS * PARAM_CHUNK_BYTES, minimum=1))
        _set(self, "set_crc32", _uint("set_crc32", self.set_crc32, _U32))
        _set(self, "seq", _uint("seq", self.seq, _U32))
        if not isinstance(self.data, (bytes, bytearray, memoryview)):
            raise WireError(f"data must be bytes, got {type(self.data).__name__}")
        _set(self, "data", bytes(self.data))
        expected_count = -(-self.total_bytes // PARAM_CHUNK_BYTES)
        if self.chunk_count != expected_count:
            raise WireError(f"chunk_count {self.chunk_count} does not match total_bytes {self.total_bytes} (expected {expected_count})")
        last = self.total_bytes - PARAM_CHUNK_BYTES * (self.chunk_count - 1)
        expected_bytes = last if self.chunk_index == self.chunk_count - 1 else PARAM_CHUNK_BYTES
        if len(self.data) != expected_bytes:
            raise WireError(f"chunk {self.chunk_index} must carry {expected_bytes} bytes, got {len(self.data)}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class AckPacket:
    """Target -> host answer to every PARAM chunk.

    ``first_missing`` is the lowest chunk index not yet received (NO_MISSING_CHUNK = none);
    ``set_crc32`` is the CRC the target computed once complete, else the announced one.
    """

    set_id: int
    status: AckStatus
    reason: AckReason = AckReason.NONE
    chunks_received: int = 0
    chunk_count: int = 0
    first_missing: int = NO_MISSING_CHUNK
    total_bytes: int = 0
    set_crc32: int = 0
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "set_id", _uint("set_id", self.set_id, _U16))
        _set(self, "status", _enum("ack status", AckStatus, self.status))
        _set(self, "reason", _enum("ack reason", AckReason, self.reason))
        for name in ("chunks_received", "chunk_count", "first_missing"):
            _set(self, name, _uint(name, getattr(self, name), _U16))
        for name in ("total_bytes", "set_crc32", "seq"):
            _set(self, name, _uint(name, getattr(self, name), _U32))


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class TlmPacket:
    """Target -> host block of samples of every channel.

    Parameters
    ----------
    first_index : header sample_index; absolute target index of the first sample.
    samples : (n, 4) float32, columns TLM_CHANNELS (base_acc, payload_acc in m/s^2; shaker_v,
        coil_v in V as written to the converters), 1 <= n <= 28.
    flags : header flags, :class:`TlmFlag`, any sample of the block.
    run_id : run active at the block's first sample (0 = none).
    overrun_count : cumulative count of missed sample deadlines since the target started.
    mode, watchdog_state, param_set_id : target state at the block's last sample.
    io_latency_samples : the target's declared I/O latency: samples from writing a DAC value to
        its first effect at the ADC (0..254; ``IO_LATENCY_UNKNOWN`` = 255: not declared).
    """

    first_index: int
    samples: np.ndarray
    flags: TlmFlag = TlmFlag(0)
    run_id: int = 0
    overrun_count: int = 0
    mode: Mode = Mode.IDLE
    watchdog_state: WatchdogState = WatchdogState.OK
    param_set_id: int = 0
    io_latency_samples: int = 0
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "first_index", _uint("first_index", self.first_index, _U64))
        _set(self, "samples", _frames("samples", self.samples, len(TLM_CHANNELS), TLM_MAX_SAMPLES, finite=False))
        _set(self, "flags", TlmFlag(_uint("flags", int(self.flags), _U16) & _TLM_FLAG_MASK))
        for name in ("run_id", "overrun_count", "seq"):
            _set(self, name, _uint(name, getattr(self, name), _U32))
        _set(self, "mode", _enum("mode", Mode, self.mode))
        _set(self, "watchdog_state", _enum("watchdog state", WatchdogState, self.watchdog_state))
        _set(self, "param_set_id", _uint("param_set_id", self.param_set_id, _U16))
        _set(self, "io_latency_samples", _uint("io_latency_samples", self.io_latency_samples, _U8))

    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[0])

    @property
    def stop_index(self) -> int:
        """One past the last sample index of the block."""
        return self.first_index + self.n_samples


@dataclasses.dataclass(frozen=True, kw_only=True)
class StatusPacket:
    """Target -> host state; a reply to every CMD (``ack_seq``) and unsolicited on a trip.

    ``sample_index`` (header) is the target's sample counter: the index of the next sample.
    ``run_stop_index`` is exclusive; ``drive_contiguous`` is the number of run-relative drive
    frames buffered without a hole from frame 0.
    """

    sample_index: int
    fs_hz: float
    flags: TlmFlag = TlmFlag(0)
    ack_seq: int = 0
    run_id: int = 0
    run_start_index: int = 0
    run_stop_index: int = 0
    overrun_count: int = 0
    rx_errors: int = 0
    drive_contiguous: int = 0
    drive_buffer_samples: int = 0
    param_set_crc32: int = 0
    param_set_id: int = 0
    watchdog_ms: int = DEFAULT_WATCHDOG_MS
    tlm_block_samples: int = TLM_MAX_SAMPLES
    capabilities: Capability = Capability(0)
    mode: Mode = Mode.IDLE
    watchdog_state: WatchdogState = WatchdogState.OK
    last_error: int = 0
    seq: int = 0

    def __post_init__(self) -> None:
        for name in ("sample_index", "run_start_index", "run_stop_index"):
            _set(self, name, _uint(name, getattr(self, name), _U64))
        _set(self, "fs_hz", _real("fs_hz", self.fs_hz, positive=True))
        _set(self, "flags", TlmFlag(_uint("flags", int(self.flags), _U16) & _TLM_FLAG_MASK))
        for name in ("ack_seq", "run_id", "overrun_count", "rx_errors", "drive_contiguous",
                     "drive_buffer_samples", "param_set_crc32", "seq"):
            _set(self, name, _uint(name, getattr(self, name), _U32))
        for name in ("param_set_id", "watchdog_ms", "tlm_block_samples", "last_error"):
            _set(self, name, _uint(name, getattr(self, name), _U16))
        _set(self, "capabilities", Capability(_uint("capabilities", int(self.capabilities), _U16) & _CAPABILITY_MASK))
        _set(self, "mode", _enum("mode", Mode, self.mode))
        _set(self, "watchdog_state", _enum("watchdog state", WatchdogState, self.watchdog_state))


@dataclasses.dataclass(frozen=True, kw_only=True)
class ErrorPacket:
    """Target -> host refusal or fault, with a short ASCII message (at most 48 bytes)."""

    sample_index: int
    code: ErrorCode
    ref_type: int = 0  # PacketType of the packet that caused it, 0 = none
    ref_seq: int = 0
    detail: int = 0
    message: str = ""
    seq: int = 0

    def __post_init__(self) -> None:
        _set(self, "sample_index", _uint("sample_index", self.sample_index, _U64))
        _set(self, "code", _enum("error code", ErrorCode, self.code))
        _set(self, "ref_type", _uint("ref_type", self.ref_type, max(PacketType)))
        _set(self, "ref_seq", _uint("ref_seq", self.ref_seq, _U32))
        _set(self, "detail", _int64("detail", self.detail))
        _set(self, "seq", _uint("seq", self.seq, _U32))
        if not isinstance(self.message, str):
            raise WireError(f"message must be str, got {type(self.message).__name__}")
        try:
            raw = self.message.encode("ascii")
        except UnicodeEncodeError:
            raise WireError(f"message must be ASCII, got {self.message!r}") from None
        if len(raw) > ERROR_MESSAGE_BYTES or "\x00" in self.message:
            raise WireError(f"message must be at most {ERROR_MESSAGE_BYTES} ASCII bytes without NUL, got {len(raw)}")


Packet = CmdPacket | DrivePacket | ParamPacket | AckPacket | TlmPacket | StatusPacket | ErrorPacket

# payload formats (after the 24-byte header); fixed payload sizes per type
_CMD_FORMAT = "<BBBBIIIIHHHHIdddd"
_DRIVE_FORMAT = "<IHBB"
_PARAM_FORMAT = "<HHHHII"
_ACK_FORMAT = "<HBBHHHHII"
_TLM_FORMAT = "<IIHBBBBH"
_STATUS_FORMAT = "<IIQQdIIIIIHHHHBBH"
_ERROR_FORMAT = f"<HBBIq{ERROR_MESSAGE_BYTES}s"

PAYLOAD_BYTES: dict[PacketType, int] = {
    PacketType.CMD: struct.calcsize(_CMD_FORMAT),
    PacketType.DRIVE: struct.calcsize(_DRIVE_FORMAT) + DRIVE_MAX_SAMPLES * len(DRIVE_CHANNELS) * 4,
    PacketType.PARAM: struct.calcsize(_PARAM_FORMAT) + PARAM_CHUNK_BYTES,
    PacketType.ACK: struct.calcsize(_ACK_FORMAT),
    PacketType.TLM: struct.calcsize(_TLM_FORMAT) + TLM_MAX_SAMPLES * len(TLM_CHANNELS) * 4,
    PacketType.STATUS: struct.calcsize(_STATUS_FORMAT),
    PacketType.ERROR: struct.calcsize(_ERROR_FORMAT),
}
PACKET_BYTES: dict[PacketType, int] = {t: OVERHEAD_BYTES + n for t, n in PAYLOAD_BYTES.items()}
assert max(PACKET_BYTES.values()) < MAX_DATAGRAM_BYTES


def _pad_frames(samples: np.ndarray, max_samples: int) -> bytes:
    padded = np.zeros((max_samples, samples.shape[1]), dtype="<f4")
    padded[: samples.shape[0]] = samples
    return padded.tobytes()


def _encode_payload(packet: Packet) -> tuple[PacketType, int, int, bytes]:
    """(type, header flags, header sample_index, payload bytes) of a packet."""
    if isinstance(packet, CmdPacket):
        p = packet
        payload = struct.pack(
            _CMD_FORMAT, p.mode, p.excitation, p.drive_channel, 0, p.session_id, p.run_id,
            p.duration_samples, p.fade_samples, p.param_set_id, p.watchdog_ms, p.ramp_ms,
            p.tlm_block_samples, 0, p.amplitude_v, p.f0_hz, p.f1_hz, p.fs_hz,
        )
        flags = int(CmdFlag.REALTIME) if p.realtime else 0
        return PacketType.CMD, flags, p.advance_to, payload
    if isinstance(packet, DrivePacket):
        head = struct.pack(_DRIVE_FORMAT, packet.run_id, packet.n_samples, len(DRIVE_CHANNELS), 0)
        return PacketType.DRIVE, 0, packet.first_index, head + _pad_frames(packet.samples, DRIVE_MAX_SAMPLES)
    if isinstance(packet, ParamPacket):
        p = packet
        head = struct.pack(_PARAM_FORMAT, p.set_id, p.chunk_index, p.chunk_count, len(p.data), p.total_bytes, p.set_crc32)
        return PacketType.PARAM, 0, 0, head + p.data.ljust(PARAM_CHUNK_BYTES, b"\x00")
    if isinstance(packet, AckPacket):
        p = packet
        payload = struct.pack(
            _ACK_FORMAT, p.set_id, p.status, p.reason, p.chunks_received, p.chunk_count,
            p.first_missing, 0, p.total_bytes, p.set_crc32,
        )
        return PacketType.ACK, 0, 0, payload
    if isinstance(packet, TlmPacket):
        p = packet
        head = struct.pack(
            _TLM_FORMAT, p.run_id, p.overrun_count, p.n_samples, len(TLM_CHANNELS), p.mode,
            p.watchdog_state, p.io_latency_samples, p.param_set_id,
        )
        return PacketType.TLM, int(p.flags), p.first_index, head + _pad_frames(p.samples, TLM_MAX_SAMPLES)
    if isinstance(packet, StatusPacket):
        p = packet
        payload = struct.pack(
            _STATUS_FORMAT, p.ack_seq, p.run_id, p.run_start_index, p.run_stop_index, p.fs_hz,
            p.overrun_count, p.rx_errors, p.drive_contiguous, p.drive_buffer_samples,
            p.param_set_crc32, p.param_set_id, p.watchdog_ms, p.tlm_block_samples,
            int(p.capabilities), p.mode, p.watchdog_state, p.last_error,
        )
        return PacketType.STATUS, int(p.flags), p.sample_index, payload
    if isinstance(packet, ErrorPacket):
        p = packet
        payload = struct.pack(_ERROR_FORMAT, p.code, p.ref_type, 0, p.ref_seq, p.detail, p.message.encode("ascii"))
        return PacketType.ERROR, 0, p.sample_index, payload
    raise WireError(f"cannot encode {type(packet).__name__}: not a packet of this protocol")


def encode(packet: Packet) -> bytes:
    """Bytes of one datagram: header, fixed-size payload, CRC-32.

    Raises
    ------
    WireError
        ``packet`` is not one of the packet classes.
    """
    ptype, flags, sample_index, payload = _encode_payload(packet)
    header = struct.pack(HEADER_FORMAT, MAGIC, PROTOCOL_VERSION, ptype, flags, packet.seq, len(payload), 0, sample_index)
    body = header + payload
    return body + struct.pack("<I", crc32(body))


def _frames_from(payload: bytes, offset: int, n: int, n_channels: int, max_samples: int) -> np.ndarray:
    if not 1 <= n <= max_samples:
        raise WireError(f"n_samples must be 1..{max_samples}, got {n}")
    return np.frombuffer(payload, dtype="<f4", count=n * n_channels, offset=offset).reshape(n, n_channels).astype(np.float32)


def _check_channels(ptype: PacketType, got: int, expected: int) -> None:
    if got != expected:
        raise WireError(f"{ptype.name} n_channels must be {expected}, got {got}")


def _decode_payload(ptype: PacketType, flags: int, seq: int, sample_index: int, payload: bytes) -> Packet:
    if ptype is PacketType.CMD:
        (mode, excitation, drive_channel, _, session_id, run_id, duration, fade, param_set_id,
         watchdog_ms, ramp_ms, block, _, amplitude, f0, f1, fs) = struct.unpack(_CMD_FORMAT, payload)
        return CmdPacket(
            fs_hz=fs, mode=mode, excitation=excitation, drive_channel=drive_channel, session_id=session_id,
            run_id=run_id, duration_samples=duration, fade_samples=fade, param_set_id=param_set_id,
            watchdog_ms=watchdog_ms, ramp_ms=ramp_ms, tlm_block_samples=block, amplitude_v=amplitude,
            f0_hz=f0, f1_hz=f1, realtime=bool(flags & CmdFlag.REALTIME), advance_to=sample_index, seq=seq,
        )
    if ptype is PacketType.DRIVE:
        run_id, n, n_channels, _ = struct.unpack_from(_DRIVE_FORMAT, payload)
        _check_channels(ptype, n_channels, len(DRIVE_CHANNELS))
        samples = _frames_from(payload, struct.calcsize(_DRIVE_FORMAT), n, n_channels, DRIVE_MAX_SAMPLES)
        return DrivePacket(run_id=run_id, first_index=sample_index, samples=samples, seq=seq)
    if ptype is PacketType.PARAM:
        set_id, index, count, chunk_bytes, total, set_crc = struct.unpack_from(_PARAM_FORMAT, payload)
        if chunk_bytes > PARAM_CHUNK_BYTES:
            raise WireError(f"PARAM chunk_bytes must be <= {PARAM_CHUNK_BYTES}, got {chunk_bytes}")
        offset = struct.calcsize(_PARAM_FORMAT)
        return ParamPacket(
            set_id=set_id, chunk_index=index, chunk_count=count, total_bytes=total, set_crc32=set_crc,
            data=payload[offset : offset + chunk_bytes], seq=seq,
        )
    if ptype is PacketType.ACK:
        set_id, status, reason, received, count, first_missing, _, total, set_crc = struct.unpack(_ACK_FORMAT, payload)
        return AckPacket(
            set_id=set_id, status=status, reason=reason, chunks_received=received, chunk_count=count,
            first_missing=first_missing, total_bytes=total, set_crc32=set_crc, seq=seq,
        )
    if ptype is PacketType.TLM:
        run_id, overruns, n, n_channels, mode, wd_state, latency, param_set_id = struct.unpack_from(_TLM_FORMAT, payload)
        _check_channels(ptype, n_channels, len(TLM_CHANNELS))
        samples = _frames_from(payload, struct.calcsize(_TLM_FORMAT), n, n_channels, TLM_MAX_SAMPLES)
        return TlmPacket(
            first_index=sample_index, samples=samples, flags=TlmFlag(flags & _TLM_FLAG_MASK), run_id=run_id,
            overrun_count=overruns, mode=mode, watchdog_state=wd_state, param_set_id=param_set_id,
            io_latency_samples=latency, seq=seq,
        )
    if ptype is PacketType.STATUS:
        (ack_seq, run_id, run_start, run_stop, fs, overruns, rx_errors, drive_contiguous, drive_buffer,
         param_crc, param_id, watchdog_ms, block, caps, mode, wd_state, last_error) = struct.unpack(_STATUS_FORMAT, payload)
        return StatusPacket(
            sample_index=sample_index, fs_hz=fs, flags=TlmFlag(flags & _TLM_FLAG_MASK), ack_seq=ack_seq,
            run_id=run_id, run_start_index=run_start, run_stop_index=run_stop, overrun_count=overruns,
            rx_errors=rx_errors, drive_contiguous=drive_contiguous, drive_buffer_samples=drive_buffer,
            param_set_crc32=param_crc, param_set_id=param_id, watchdog_ms=watchdog_ms,
            tlm_block_samples=block, capabilities=Capability(caps & _CAPABILITY_MASK), mode=mode,
            watchdog_state=wd_state, last_error=last_error, seq=seq,
        )
    # PacketType.ERROR
    code, ref_type, _, ref_seq, detail, raw = struct.unpack(_ERROR_FORMAT, payload)
    raw = raw.split(b"\x00", 1)[0]
    try:
        message = raw.decode("ascii")
    except UnicodeDecodeError:
        raise WireError("ERROR message is not ASCII") from None
    return ErrorPacket(sample_index=sample_index, code=code, ref_type=ref_type, ref_seq=ref_seq, detail=detail, message=message, seq=seq)


def decode(data: bytes) -> Packet:
    """Packet of one datagram, after checking it in this order: size, magic, version,
    declared length, CRC-32, type, the type's fixed length, then the fields.

    Raises
    ------
    WireError
        with ``reason`` "truncated", "magic", "version", "length", "crc", "type" or "field".
    """
    data = bytes(data)
    if len(data) < OVERHEAD_BYTES:
        raise WireError(f"datagram of {len(data)} bytes is shorter than header + CRC ({OVERHEAD_BYTES})", reason="truncated")
    magic, version, ptype, flags, seq, payload_len, _, sample_index = struct.unpack_from(HEADER_FORMAT, data)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r}, expected {MAGIC!r}", reason="magic")
    if version != PROTOCOL_VERSION:
        raise WireError(f"unsupported protocol version {version}, expected {PROTOCOL_VERSION}", reason="version")
    if len(data) != OVERHEAD_BYTES + payload_len:
        raise WireError(f"datagram is {len(data)} bytes but its header declares {OVERHEAD_BYTES + payload_len}", reason="length")
    (crc_sent,) = struct.unpack_from("<I", data, len(data) - CRC_BYTES)
    crc_calc = crc32(data[:-CRC_BYTES])
    if crc_sent != crc_calc:
        raise WireError(f"CRC-32 mismatch: packet carries 0x{crc_sent:08x}, bytes give 0x{crc_calc:08x}", reason="crc")
    try:
        ptype = PacketType(ptype)
    except ValueError:
        raise WireError(f"unknown packet type {ptype}", reason="type") from None
    if payload_len != PAYLOAD_BYTES[ptype]:
        raise WireError(f"{ptype.name} payload must be {PAYLOAD_BYTES[ptype]} bytes, got {payload_len}", reason="length")
    return _decode_payload(ptype, flags, seq, sample_index, data[HEADER_BYTES:-CRC_BYTES])


# ---------------------------------------------------------------------------------- parameter sets
_PSET_HEADER_FORMAT = "<4sHH"  # magic, version, n_entries
_PSET_ENTRY_FORMAT = f"<{PARAM_NAME_BYTES}sB3xIII"  # name, ndim, pad, dim0, dim1, offset (float64 elements)
_PSET_HEADER_BYTES = struct.calcsize(_PSET_HEADER_FORMAT)  # 8
_PSET_ENTRY_BYTES = struct.calcsize(_PSET_ENTRY_FORMAT)  # 32


def pack_param_set(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Serialise named real arrays as a parameter set (layout in docs/udp_protocol.md).

    Parameters
    ----------
    arrays : name -> array of 0, 1 or 2 dimensions, finite real values (stored as float64,
        row-major).  Names: 1-16 ASCII characters ``[A-Za-z_][A-Za-z0-9_]*``.  Order is kept.

    Returns
    -------
    bytes : ``8 + 32 n_entries + 8 sum(sizes)`` bytes.
    """
    if not isinstance(arrays, Mapping) or not arrays:
        raise WireError("arrays must be a non-empty mapping of name -> array", reason="param_set")
    if len(arrays) > _U16:
        raise WireError(f"a parameter set holds at most {_U16} arrays, got {len(arrays)}", reason="param_set")
    toc, blocks, offset = [], [], 0
    for name, value in arrays.items():
        if not isinstance(name, str) or not _PARAM_NAME_RE.fullmatch(name):
            raise WireError(f"parameter name must match [A-Za-z_][A-Za-z0-9_]{{0,15}}, got {name!r}", reason="param_set")
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            raise WireError(f"parameter {name} must be real, got dtype {array.dtype}", reason="param_set")
        if array.ndim > 2:
            raise WireError(f"parameter {name} must have at most 2 dimensions, got shape {array.shape}", reason="param_set")
        array = np.asarray(array, dtype="<f8", order="C")  # keeps 0-d (ascontiguousarray would not)
        if not np.all(np.isfinite(array)):
            raise WireError(f"parameter {name} must be finite", reason="param_set")
        dims = array.shape + (1,) * (2 - array.ndim)
        if max(dims) > _U32 or offset + array.size > _U32:
            raise WireError(f"parameter {name} is too large for a parameter set", reason="param_set")
        toc.append(struct.pack(_PSET_ENTRY_FORMAT, name.encode("ascii"), array.ndim, dims[0], dims[1], offset))
        blocks.append(array.tobytes())
        offset += array.size
    header = struct.pack(_PSET_HEADER_FORMAT, PARAM_SET_MAGIC, PARAM_SET_VERSION, len(toc))
    return header + b"".join(toc) + b"".join(blocks)


def unpack_param_set(blob: bytes) -> dict[str, np.ndarray]:
    """Arrays of a serialised parameter set (inverse of :func:`pack_param_set`).

    Returns read-only float64 arrays with the stored shapes (0-d for scalars).

    Raises
    ------
    WireError
        (reason "param_set") on a bad magic, version, name, shape, offset, length or value.
    """
    blob = bytes(blob)
    if len(blob) < _PSET_HEADER_BYTES:
        raise WireError(f"parameter set of {len(blob)} bytes is shorter than its header", reason="param_set")
    magic, version, n_entries = struct.unpack_from(_PSET_HEADER_FORMAT, blob)
    if magic != PARAM_SET_MAGIC:
        raise WireError(f"bad parameter-set magic {magic!r}, expected {PARAM_SET_MAGIC!r}", reason="param_set")
    if version != PARAM_SET_VERSION:
        raise WireError(f"unsupported parameter-set version {version}, expected {PARAM_SET_VERSION}", reason="param_set")
    if n_entries == 0:
        raise WireError("parameter set has no entries", reason="param_set")
    data_start = _PSET_HEADER_BYTES + n_entries * _PSET_ENTRY_BYTES
    if len(blob) < data_start:
        raise WireError(f"parameter set of {len(blob)} bytes is too short for {n_entries} entries", reason="param_set")
    entries, expected_offset = [], 0
    for i in range(n_entries):
        raw_name, ndim, dim0, dim1, offset = struct.unpack_from(_PSET_ENTRY_FORMAT, blob, _PSET_HEADER_BYTES + i * _PSET_ENTRY_BYTES)
        stripped = raw_name.rstrip(b"\x00")
        try:
            name = stripped.decode("ascii")
        except UnicodeDecodeError:
            name = ""
        if not _PARAM_NAME_RE.fullmatch(name):
            raise WireError(f"parameter-set entry {i} has an invalid name {raw_name!r}", reason="param_set")
        if any(e[0] == name for e in entries):
            raise WireError(f"parameter-set entry {i} repeats the name {name!r}", reason="param_set")
        if ndim > 2 or (ndim == 0 and (dim0, dim1) != (1, 1)) or (ndim == 1 and dim1 != 1):
            raise WireError(f"parameter {name} has an invalid shape: ndim {ndim}, dims ({dim0}, {dim1})", reason="param_set")
        if offset != expected_offset:
            raise WireError(f"parameter {name} starts at element {offset}, expected {expected_offset}", reason="param_set")
        shape = ((), (dim0,), (dim0, dim1))[ndim]
        entries.append((name, shape, offset, dim0 * dim1))
        expected_offset += dim0 * dim1
    if len(blob) != data_start + 8 * expected_offset:
        raise WireError(f"parameter set is {len(blob)} bytes, its table of contents needs {data_start + 8 * expected_offset}", reason="param_set")
    values = np.frombuffer(blob, dtype="<f8", offset=data_start).astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise WireError("parameter set holds non-finite values", reason="param_set")
    out = {}
    for name, shape, offset, size in entries:
        array = values[offset : offset + size].reshape(shape).copy()
        array.flags.writeable = False
        out[name] = array
    return out


def chunk_param_set(arrays: Mapping[str, np.ndarray], set_id: int) -> list[ParamPacket]:
    """PARAM packets (seq 0; the sender numbers them) carrying ``pack_param_set(arrays)``."""
    _uint("set_id", set_id, _U16, minimum=1)
    blob = pack_param_set(arrays)
    count = -(-len(blob) // PARAM_CHUNK_BYTES)
    if count > PARAM_MAX_CHUNKS:
        raise WireError(f"parameter set of {len(blob)} bytes needs {count} chunks, at most {PARAM_MAX_CHUNKS}", reason="param_set")
    set_crc = crc32(blob)
    return [
        ParamPacket(
            set_id=set_id, chunk_index=i, chunk_count=count, total_bytes=len(blob), set_crc32=set_crc,
            data=blob[i * PARAM_CHUNK_BYTES : (i + 1) * PARAM_CHUNK_BYTES],
        )
        for i in range(count)
    ]


class ParamAssembler:
    """Target side of a parameter-set upload: collects PARAM chunks and answers each with an ACK.

    Chunks are accepted in any order.  A chunk whose (set_id, total_bytes, set_crc32) differs
    from the upload in progress starts a new upload (the partial one is dropped).  A chunk
    already held is counted in :attr:`duplicates` (the first copy is kept).  Once every chunk
    is in, the CRC-32 of the joined bytes is checked and the set is parsed; success makes it
    the loaded set, failure discards the chunks.  The loaded set only changes on success.

    Parameters
    ----------
    max_bytes : largest serialised set accepted; larger ones are refused (TOO_LARGE).
    """

    def __init__(self, *, max_bytes: int = 1 << 20) -> None:
        self.max_bytes = _uint("max_bytes", max_bytes, PARAM_MAX_CHUNKS * PARAM_CHUNK_BYTES, minimum=1)
        self._key: tuple[int, int, int] | None = None
        self._count = 0
        self._chunks: dict[int, bytes] = {}
        self.duplicates = 0
        self.loaded_set_id = 0
        self.loaded_crc32 = 0
        self._loaded: dict[str, np.ndarray] | None = None

    @property
    def loaded(self) -> bool:
        """True when a complete, CRC-checked, valid set is loaded."""
        return self._loaded is not None

    def missing(self) -> tuple[int, ...]:
        """Chunk indices of the upload in progress not yet received."""
        return tuple(i for i in range(self._count) if i not in self._chunks)

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays of the loaded set.

        Raises
        ------
        WireError
            (reason "assembly") when no complete, checked set is loaded.
        """
        if self._loaded is None:
            missing = self.missing()
            detail = f"; {len(missing)} of {self._count} chunks missing" if self._count else ""
            raise WireError(f"no complete checked parameter set is loaded{detail}", reason="assembly")
        return dict(self._loaded)

    def _ack(self, chunk: ParamPacket, status: AckStatus, reason: AckReason = AckReason.NONE, crc: int | None = None) -> AckPacket:
        missing = self.missing()
        return AckPacket(
            set_id=chunk.set_id, status=status, reason=reason, chunks_received=len(self._chunks),
            chunk_count=chunk.chunk_count, first_missing=missing[0] if missing else NO_MISSING_CHUNK,
            total_bytes=chunk.total_bytes, set_crc32=chunk.set_crc32 if crc is None else crc,
        )

    def _reset(self) -> None:
        self._key, self._count, self._chunks = None, 0, {}

    def add(self, chunk: ParamPacket) -> AckPacket:
        """Store one chunk; return the ACK the target sends (seq 0; the sender numbers it)."""
        if not isinstance(chunk, ParamPacket):
            raise WireError(f"expected a ParamPacket, got {type(chunk).__name__}", reason="assembly")
        if chunk.total_bytes > self.max_bytes:
            return AckPacket(set_id=chunk.set_id, status=AckStatus.REFUSED, reason=AckReason.TOO_LARGE,
                             chunk_count=chunk.chunk_count, total_bytes=chunk.total_bytes, set_crc32=chunk.set_crc32)
        key = (chunk.set_id, chunk.total_bytes, chunk.set_crc32)
        if self.loaded and key == (self.loaded_set_id, chunk.total_bytes, self.loaded_crc32):
            # a re-sent chunk of the set already loaded: confirm again
            self.duplicates += 1
            return AckPacket(set_id=chunk.set_id, status=AckStatus.OK, chunks_received=chunk.chunk_count,
                             chunk_count=chunk.chunk_count, total_bytes=chunk.total_bytes, set_crc32=self.loaded_crc32)
        if key != self._key:
            self._reset()
            self._key, self._count = key, chunk.chunk_count
        if chunk.chunk_index in self._chunks:
            self.duplicates += 1
        else:
            self._chunks[chunk.chunk_index] = chunk.data
        if len(self._chunks) < self._count:
            return self._ack(chunk, AckStatus.INCOMPLETE)
        blob = b"".join(self._chunks[i] for i in range(self._count))
        crc = crc32(blob)
        if crc != chunk.set_crc32:
            self._reset()
            return AckPacket(set_id=chunk.set_id, status=AckStatus.CRC_MISMATCH, chunks_received=chunk.chunk_count,
                             chunk_count=chunk.chunk_count, total_bytes=chunk.total_bytes, set_crc32=crc)
        try:
            arrays = unpack_param_set(blob)
        except WireError:
            self._reset()
            return AckPacket(set_id=chunk.set_id, status=AckStatus.REFUSED, reason=AckReason.MALFORMED,
                             chunks_received=chunk.chunk_count, chunk_count=chunk.chunk_count,
                             total_bytes=chunk.total_bytes, set_crc32=crc)
        self._reset()
        self._loaded, self.loaded_set_id, self.loaded_crc32 = arrays, chunk.set_id, crc
        return AckPacket(set_id=chunk.set_id, status=AckStatus.OK, chunks_received=chunk.chunk_count,
                         chunk_count=chunk.chunk_count, total_bytes=chunk.total_bytes, set_crc32=crc)


# ---------------------------------------------------------------------------------- telemetry
@dataclasses.dataclass(frozen=True)
class Gap:
    """Lost samples ``[start, stop)`` (absolute target indices)."""

    start: int
    stop: int

    @property
    def n_samples(self) -> int:
        return self.stop - self.start


@dataclasses.dataclass(frozen=True, eq=False)
class TlmSegment:
    """Samples released in index order by :class:`TlmReassembler`.

    Attributes
    ----------
    first_index : absolute index of ``samples[0]``.
    samples : (n, 4) float32, columns TLM_CHANNELS; NaN where lost.
    valid : (n,) bool, False where lost.
    flags : (n,) uint16, the TLM flags of the block each sample came in (0 where lost).
    gaps : gaps declared inside this segment.
    """

    first_index: int
    samples: np.ndarray
    valid: np.ndarray
    flags: np.ndarray
    gaps: tuple[Gap, ...]

    @property
    def stop_index(self) -> int:
        return self.first_index + int(self.samples.shape[0])


class TlmReassembler:
    """Host side: orders TLM blocks by sample index and declares the holes as gaps.

    A block is released once every sample before it has been released or declared lost.  A
    hole is declared lost when the receiver holds a sample more than ``window_samples`` past
    the hole's start, so reordering by less than the window costs nothing.  Blocks arriving
    after their range was released or declared lost are dropped and counted (``late_blocks``
    when they fall in a gap, ``duplicate_blocks`` otherwise); blocks before ``start_index`` are
    counted in ``stale_blocks``.

    Parameters
    ----------
    start_index : first sample index the host expects (e.g. a run's ``run_start_index``).
    window_samples : reordering tolerance, samples (>= one TLM block).
    """

    def __init__(self, *, start_index: int = 0, window_samples: int = DEFAULT_REORDER_WINDOW_SAMPLES) -> None:
        self._next = _uint("start_index", start_index, _U64)
        self.window_samples = _uint("window_samples", window_samples, _U32, minimum=TLM_MAX_SAMPLES)
        self.start_index = self._next
        self._pending: dict[int, TlmPacket] = {}
        self._max_stop = self._next
        self._out_start = self._next
        self._out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._out_gaps: list[Gap] = []
        self._gaps: list[Gap] = []
        self.received_samples = 0
        self.lost_samples = 0
        self.duplicate_blocks = 0
        self.late_blocks = 0
        self.stale_blocks = 0
        self.last_packet: TlmPacket | None = None

    @property
    def next_index(self) -> int:
        """Index of the first sample neither released nor declared lost."""
        return self._next

    @property
    def gaps(self) -> tuple[Gap, ...]:
        """Every gap declared so far, in index order (adjacent lost blocks merge into one)."""
        return tuple(self._gaps)

    @property
    def loss_fraction(self) -> float:
        """Lost samples / samples accounted for (released + lost); 0 before any."""
        total = self.received_samples + self.lost_samples
        return self.lost_samples / total if total else 0.0

    def loss_exceeded(self, *, threshold: float = LOSS_ABORT_FRACTION, min_samples: int = LOSS_MIN_EXPECTED_SAMPLES) -> bool:
        """The host's abort rule: more than ``threshold`` of the samples lost, once at least
        ``min_samples`` are accounted for."""
        total = self.received_samples + self.lost_samples
        return total >= min_samples and self.lost_samples > threshold * total

    def _in_gap(self, start: int, stop: int) -> bool:
        i = bisect.bisect_right(self._gaps, start, key=lambda g: g.start) - 1
        for gap in self._gaps[max(i, 0) : i + 2]:
            if gap.start < stop and start < gap.stop:
                return True
        return False

    def _release(self, packet: TlmPacket) -> None:
        skip = self._next - packet.first_index
        samples = packet.samples[skip:]
        n = samples.shape[0]
        self._out.append((samples, np.ones(n, dtype=bool), np.full(n, int(packet.flags), dtype=np.uint16)))
        self.received_samples += n
        self._next += n

    def _declare_gap(self, stop: int) -> Gap:
        n = stop - self._next
        gap = Gap(self._next, stop)
        if self._gaps and self._gaps[-1].stop == gap.start:
            # a continuation of the previous gap: merge
            gap_merged = Gap(self._gaps[-1].start, stop)
            self._gaps[-1] = gap_merged
            if self._out_gaps and self._out_gaps[-1].stop == gap.start:
                self._out_gaps[-1] = Gap(self._out_gaps[-1].start, stop)
            else:
                self._out_gaps.append(gap)
        else:
            self._gaps.append(gap)
            self._out_gaps.append(gap)
        self._out.append((np.full((n, len(TLM_CHANNELS)), np.nan, dtype=np.float32), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.uint16)))
        self.lost_samples += n
        self._next = stop
        return gap

    def _drain(self, force_until: int | None = None) -> tuple[Gap, ...]:
        declared: list[Gap] = []
        while True:
            if self._pending:
                first = min(self._pending)
                packet = self._pending[first]
                if packet.stop_index <= self._next:
                    del self._pending[first]
                    self._count_old(packet)
                    continue
                if first <= self._next:
                    del self._pending[first]
                    self._release(packet)
                    continue
                if force_until is not None or self._max_stop - self._next > self.window_samples:
                    declared.append(self._declare_gap(first))
                    continue
            elif force_until is not None and force_until > self._next:
                declared.append(self._declare_gap(force_until))
            return tuple(declared)

    def _count_old(self, packet: TlmPacket) -> None:
        if self._in_gap(packet.first_index, packet.stop_index):
            self.late_blocks += 1
        else:
            self.duplicate_blocks += 1

    def push(self, packet: TlmPacket) -> tuple[Gap, ...]:
        """Accept one block; return the gaps this declared (usually none)."""
        if not isinstance(packet, TlmPacket):
            raise WireError(f"expected a TlmPacket, got {type(packet).__name__}")
        if packet.stop_index <= self.start_index:
            self.stale_blocks += 1
            return ()
        if packet.stop_index <= self._next:
            self._count_old(packet)
            return ()
        if packet.first_index in self._pending:
            self.duplicate_blocks += 1
            return ()
        if self.last_packet is None or packet.stop_index >= self.last_packet.stop_index:
            self.last_packet = packet
        self._pending[packet.first_index] = packet
        self._max_stop = max(self._max_stop, packet.stop_index)
        return self._drain()

    def flush(self, stop_index: int | None = None) -> tuple[Gap, ...]:
        """Release everything held and declare every hole up to ``stop_index`` (default: the
        end of the newest block) lost; for the end of a run or of a lockstep advance.

        Blocks held beyond ``stop_index`` are released too."""
        stop = self._max_stop if stop_index is None else _uint("stop_index", stop_index, _U64)
        return self._drain(force_until=max(stop, self._next))

    def pop(self) -> TlmSegment:
        """Samples released (or declared lost) since the previous pop, in index order."""
        if self._out:
            samples = np.concatenate([o[0] for o in self._out])
            valid = np.concatenate([o[1] for o in self._out])
            flags = np.concatenate([o[2] for o in self._out])
        else:
            samples = np.empty((0, len(TLM_CHANNELS)), dtype=np.float32)
            valid = np.empty(0, dtype=bool)
            flags = np.empty(0, dtype=np.uint16)
        segment = TlmSegment(first_index=self._out_start, samples=samples, valid=valid, flags=flags, gaps=tuple(self._out_gaps))
        self._out, self._out_gaps, self._out_start = [], [], self._next
        return segment


# ---------------------------------------------------------------------------------- excitation
MULTISINE_TABLES = ("ms_freq_hz", "ms_amp", "ms_phase_rad")


def fade_window(n_total: int, fade_samples: int, index: np.ndarray) -> np.ndarray:
    """Raised-cosine fade-in/out gain at run-relative ``index`` (docs/udp_protocol.md, "Excitation").

    ``w[n] = 0.5 (1 - cos(pi n / F))`` for ``n < F``, ``0.5 (1 - cos(pi (N - 1 - n) / F))`` for
    ``n >= N - F``, else 1; ``F = min(fade_samples, N // 2)``; ``F = 0`` gives 1 everywhere.
    """
    index = np.asarray(index, dtype=np.float64)
    f = min(int(fade_samples), int(n_total) // 2)
    w = np.ones_like(index)
    if f > 0:
        head = index < f
        tail = index >= n_total - f
        w[head] = 0.5 * (1.0 - np.cos(np.pi * index[head] / f))
        w[tail] = 0.5 * (1.0 - np.cos(np.pi * (n_total - 1 - index[tail]) / f))
    return w


def excitation_samples(
    cmd: CmdPacket,
    *,
    start: int = 0,
    stop: int | None = None,
    tables: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Reference samples of a target-generated excitation, volts, run-relative ``[start, stop)``.

    With ``t = n / fs_hz``, ``N = duration_samples``, ``T = N / fs_hz``, ``A = amplitude_v`` and
    the fade ``w[n]`` of :func:`fade_window`:

    * SINE:       ``u[n] = A w[n] sin(2 pi f0 t)``
    * LOG_SWEEP:  ``u[n] = A w[n] sin(2 pi f0 L (exp(t / L) - 1))``, ``L = T / ln(f1 / f0)``
      (exponential sweep, instantaneous frequency ``f0 exp(t / L)``: f0 at t = 0, f1 at t = T)
    * MULTISINE:  ``u[n] = A w[n] sum_i a_i sin(2 pi f_i t + phi_i)`` with ``f_i, a_i, phi_i``
      the tables ``ms_freq_hz, ms_amp, ms_phase_rad`` of the loaded parameter set
    * NONE:       zeros.  STREAM has no formula (frames come from DRIVE) and is refused here.

    Returns
    -------
    np.ndarray : (stop - start,) float64.

    Raises
    ------
    WireError
        an excitation the target would refuse (ERROR BAD_EXCITATION or NO_PARAM_SET).
    """
    n_total = cmd.duration_samples
    stop = n_total if stop is None else stop
    if not 0 <= start <= stop <= n_total:
        raise WireError(f"excitation range [{start}, {stop}) must lie in [0, {n_total}]")
    n = np.arange(start, stop, dtype=np.float64)
    t = n / cmd.fs_hz
    nyquist = cmd.fs_hz / 2
    kind = cmd.excitation
    if kind is Excitation.NONE:
        return np.zeros(n.shape)
    if kind is Excitation.STREAM:
        raise WireError("excitation STREAM has no formula: its frames come from DRIVE packets")
    if kind is Excitation.SINE:
        if not 0 < cmd.f0_hz < nyquist:
            raise WireError(f"sine f0_hz must be in (0, {nyquist}), got {cmd.f0_hz}")
        # u[n] = A w[n] sin(2 pi f0 t)
        wave = np.sin(2 * np.pi * cmd.f0_hz * t)
    elif kind is Excitation.LOG_SWEEP:
        if not (0 < cmd.f0_hz < nyquist and 0 < cmd.f1_hz < nyquist and cmd.f0_hz != cmd.f1_hz):
            raise WireError(f"log sweep needs 0 < f0_hz != f1_hz < {nyquist}, got {cmd.f0_hz}, {cmd.f1_hz}")
        if n_total < 2:
            raise WireError(f"log sweep needs duration_samples >= 2, got {n_total}")
        # L = T / ln(f1/f0);  u = A w sin(2 pi f0 L (exp(t/L) - 1))
        rate_l = (n_total / cmd.fs_hz) / math.log(cmd.f1_hz / cmd.f0_hz)
        wave = np.sin(2 * np.pi * cmd.f0_hz * rate_l * np.expm1(t / rate_l))
    else:  # MULTISINE
        if tables is None or any(k not in tables for k in MULTISINE_TABLES):
            raise WireError(f"multisine needs the tables {', '.join(MULTISINE_TABLES)} of the loaded parameter set")
        freq, amp, phase = (np.asarray(tables[k], dtype=np.float64).reshape(-1) for k in MULTISINE_TABLES)
        if not freq.size == amp.size == phase.size or freq.size == 0:
            raise WireError(f"multisine tables must have one equal, non-zero length, got {freq.size}, {amp.size}, {phase.size}")
        if np.any(freq <= 0) or np.any(freq >= nyquist):
            raise WireError(f"multisine ms_freq_hz must lie in (0, {nyquist})")
        # u = A w sum_i a_i sin(2 pi f_i t + phi_i)
        wave = np.sin(2 * np.pi * t[:, None] * freq[None, :] + phase[None, :]) @ amp
    return cmd.amplitude_v * fade_window(n_total, cmd.fade_samples, n) * wave


# ---------------------------------------------------------------------------------- hex dumps
def hexdump(data: bytes) -> str:
    """Golden-example layout: ``OOOO  hh hh ...``, 16 bytes a line, offsets in hex.

    As in ``hexdump -C``, a line ``*`` stands for repeats of the line above up to the next
    offset; the last line is always written out.
    """
    lines: list[str] = []
    previous = None
    n_lines = -(-len(data) // 16)
    for number, off in enumerate(range(0, len(data), 16)):
        chunk = data[off : off + 16]
        if chunk == previous and number != n_lines - 1:
            if lines[-1] != "*":
                lines.append("*")
            continue
        previous = chunk
        left = " ".join(f"{b:02x}" for b in chunk[:8])
        right = " ".join(f"{b:02x}" for b in chunk[8:])
        lines.append(f"{off:04x}  {left}  {right}".rstrip())
    return "\n".join(lines)


def parse_hexdump(text: str) -> bytes:
    """Inverse of :func:`hexdump` (offsets checked, ``*`` expanded, blank lines ignored)."""
    out = bytearray()
    last = b""
    repeat = False
    for line in text.splitlines():
        fields = line.split()
        if not fields:
            continue
        if fields == ["*"]:
            repeat = True
            continue
        offset = int(fields[0], 16)
        if repeat:
            while len(out) < offset and last:
                out.extend(last)
            repeat = False
        if offset != len(out):
            raise WireError(f"hex dump line at offset {fields[0]} follows {len(out)} bytes")
        last = bytes.fromhex("".join(fields[1:]))
        out.extend(last)
    return bytes(out)
