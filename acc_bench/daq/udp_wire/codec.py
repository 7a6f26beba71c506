"""Packets to datagrams and back (:func:`encode`, :func:`decode`).

Every datagram is ``header (24 bytes) | payload (fixed per type) | CRC-32 (4 bytes)``; the payload
layouts are the ``_*_FORMAT`` struct strings below.  :func:`hexdump` and :func:`parse_hexdump`
write and read the layout of the golden examples in ``docs/udp_protocol.md``.
"""

from __future__ import annotations

import struct

import numpy as np

from .spec import (
    CRC_BYTES,
    Capability,
    CmdFlag,
    DRIVE_CHANNELS,
    DRIVE_MAX_SAMPLES,
    ERROR_MESSAGE_BYTES,
    HEADER_BYTES,
    HEADER_FORMAT,
    MAGIC,
    MAX_DATAGRAM_BYTES,
    OVERHEAD_BYTES,
    PARAM_CHUNK_BYTES,
    PROTOCOL_VERSION,
    PacketType,
    TLM_CHANNELS,
    TLM_MAX_SAMPLES,
    TlmFlag,
    WireError,
    _CAPABILITY_MASK,
    _TLM_FLAG_MASK,
    crc32,
)
from .packets import (
    AckPacket,
    CmdPacket,
    DrivePacket,
    ErrorPacket,
    Packet,
    ParamPacket,
    StatusPacket,
    TlmPacket,
)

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
