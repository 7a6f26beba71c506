"""Host client of a real-time target over the UDP protocol (``--daq udp://HOST:PORT``).

The target (a Speedgoat / Simulink Real-Time model, a microcontroller or
``acc-bench target-emulator``) runs the sample loop; this backend configures, supervises and
logs it, following the host rules H1-H7 of ``docs/udp_protocol.md``:

* **heartbeat** (H1): a thread sends the whole desired state as a CMD at ``heartbeat_hz``
  (default 40 Hz, at least 20 Hz and four per watchdog period) from :meth:`open` to
  :meth:`close`;
* **telemetry** (H2, H3): TLM blocks are ordered by sample index in a
  :class:`~acc_bench.daq.udp_wire.TlmReassembler`; every hole becomes a ``"gap"`` event with its
  sample range and NaN inputs; past ``loss_threshold`` (default 1 % once 280 samples are
  accounted for) or, in real time, after ``max(250 ms, 2 watchdog_ms)`` without telemetry, the
  run is aborted (the target ramps the outputs to zero) and returned with ``status="aborted"``
  and an ``"abort"`` event saying why in one line;
* **no sample-by-sample stepping** (H4): in lockstep pacing the host advances the target by
  ``advance_samples`` (default 1792, 64 TLM blocks) per request; in real time it only streams;
* **parameter upload** (H5): :meth:`load_controller` uploads the controller set of
  :func:`~acc_bench.daq.udp_wire.controller_param_set` in chunks, re-sends what the ACKs
  say is missing, and checks the target's STATUS names the set; closed loop runs on the target
  (:meth:`run_closed_loop`), the host streams the disturbance and records;
* **drive streaming** (H6): ``playrec`` streams the drive in DRIVE blocks ahead of the target's
  play position, never more than ``drive_inflight_samples`` beyond what a STATUS confirmed;
* **exit** (H7): :meth:`zero_outputs` sends ABORT three times 10 ms apart (the target ramps to
  zero in ``ramp_ms``); it is idempotent and safe from signal handlers; a host that dies
  without it is caught by the target's watchdog.

After an abort the recording includes the target's ramp to zero (its ``drive`` ends at 0 V), so
the safety layer finds the outputs already at zero.  A target watchdog trip ends the run the
same way, with a ``"watchdog"`` event (``target watchdog tripped: no CMD for 262 ms ...``); the
latch is reset (RESET_WATCHDOG) only before the next run, with an ``"info"`` event saying so.

The I/O latency is the one the target declares (TLM ``io_latency_samples``) unless configured;
the converters' ranges are not in the protocol, so ``input_range`` and ``output_range_v`` come
from the configuration (the rig's; the defaults, 100 m/s^2 and 10 V, are the simulated bench's).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import secrets
import socket
import struct
import threading
import time
import typing
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from ..errors import BackendError, DataError, DesignError, ProtocolError
from . import udp_wire as w
from .base import (
    INPUTS,
    OUTPUTS,
    OVERLOAD_FRACTION,
    UNITS,
    AbortFlag,
    Capabilities,
    ProgressCallback,
    Recording,
    check_drive,
    flag_runs,
    overload_events,
)

Pacing = Literal["auto", "lockstep", "realtime"]

DEFAULT_ADVANCE_SAMPLES = 64 * w.TLM_MAX_SAMPLES  # H4: at most 64 blocks per lockstep request
DEFAULT_DRIVE_INFLIGHT_SAMPLES = 2048
DEFAULT_HEARTBEAT_HZ = 40.0
_RESEND_S = 0.1  # H2, H5, H6: 100 ms
_OVERLOAD_BITS = (w.TlmFlag.OVERLOAD_BASE, w.TlmFlag.OVERLOAD_PAYLOAD)
_SAT_BITS = (w.TlmFlag.SAT_SHAKER, w.TlmFlag.SAT_COIL)
_REFUSAL_CODES = (w.ErrorCode.BUSY, w.ErrorCode.FS_MISMATCH, w.ErrorCode.NO_PARAM_SET, w.ErrorCode.BAD_EXCITATION,
                  w.ErrorCode.WATCHDOG_LATCHED)


def _per_output(name: str, value: float | Mapping[str, float], names: tuple[str, ...]) -> dict[str, float]:
    if isinstance(value, Mapping):
        missing = [n for n in names if n not in value]
        if missing:
            raise ProtocolError(f"{name} lacks {missing}")
        out = {n: float(value[n]) for n in names}
    else:
        out = {n: float(value) for n in names}
    for n, v in out.items():
        if not (math.isfinite(v) and v > 0):
            raise ProtocolError(f"{name}[{n!r}] must be a finite number > 0, got {v!r}")
    return out


def parse_address(address: str) -> tuple[str, int]:
    """``"HOST:PORT"`` -> (host, port); raises :class:`ProtocolError`."""
    if not isinstance(address, str) or ":" not in address:
        raise ProtocolError(f"udp address must be 'HOST:PORT', got {address!r}")
    host, _, port_text = address.strip().rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        raise ProtocolError(f"udp address {address!r}: port {port_text!r} is not a number") from None
    if not host or not 1 <= port <= 65535:
        raise ProtocolError(f"udp address {address!r}: need a host and a port in 1-65535")
    return host, port


class UdpBackend:
    """A real-time target over UDP, a :class:`~acc_bench.daq.base.Backend` with closed loop on the target.

    Parameters
    ----------
    host, port : the target's address.
    fs_hz : the sample rate the host expects, Hz; :meth:`open` refuses a target at another rate
        (None: take the target's).
    pacing : ``"lockstep"`` (advance on request: deterministic), ``"realtime"`` (the target's
        clock) or ``"auto"`` (lockstep when the target offers it).
    watchdog_ms, ramp_ms, tlm_block_samples : the target settings every CMD carries.
    heartbeat_hz : CMD rate of the heartbeat thread.
    loss_threshold, loss_min_samples : the H3 abort rule (fraction lost, samples accounted for).
    advance_samples : lockstep request size, samples (tlm_block_samples .. 1792).
    drive_inflight_samples : drive frames sent beyond the last STATUS-confirmed frame.
    io_latency_samples : samples from a DAC write to its first effect at the ADC; None (default):
        the value the target declares in its telemetry.
    input_range, output_range_v, iepe, ac_coupled : declared in the :class:`Capabilities`
        (the protocol does not carry them: the rig's values).
    timeout_s : how long to wait for an answer before declaring the target unreachable.
    observer, mode, td_enabled, u_max_v, kalman_form : controller options used when
        :meth:`load_controller` gets a bare ``Design``.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        fs_hz: float | None = None,
        pacing: Pacing = "auto",
        watchdog_ms: int = w.DEFAULT_WATCHDOG_MS,
        ramp_ms: int = w.DEFAULT_RAMP_MS,
        tlm_block_samples: int = w.TLM_MAX_SAMPLES,
        heartbeat_hz: float = DEFAULT_HEARTBEAT_HZ,
        loss_threshold: float = w.LOSS_ABORT_FRACTION,
        loss_min_samples: int = w.LOSS_MIN_EXPECTED_SAMPLES,
        advance_samples: int = DEFAULT_ADVANCE_SAMPLES,
        drive_inflight_samples: int = DEFAULT_DRIVE_INFLIGHT_SAMPLES,
        reorder_window_samples: int = w.DEFAULT_REORDER_WINDOW_SAMPLES,
        io_latency_samples: int | None = None,
        input_range: float | Mapping[str, float] = 100.0,
        output_range_v: float | Mapping[str, float] = 10.0,
        iepe: bool = False,
        ac_coupled: bool = False,
        timeout_s: float = 1.0,
        observer: str = "kalman",
        mode: str = "acc",
        td_enabled: bool = True,
        u_max_v: float | None = None,
        kalman_form: str = "steady_state",
    ) -> None:
        if pacing not in typing.get_args(Pacing):
            raise ProtocolError(f"pacing must be one of {typing.get_args(Pacing)}, got {pacing!r}")
        if fs_hz is not None and not (isinstance(fs_hz, (int, float)) and math.isfinite(fs_hz) and fs_hz > 0):
            raise ProtocolError(f"fs_hz must be a finite number > 0 or None, got {fs_hz!r}")
        if not (isinstance(watchdog_ms, int) and w.WATCHDOG_MS_RANGE[0] <= watchdog_ms <= w.WATCHDOG_MS_RANGE[1]):
            raise ProtocolError(f"watchdog_ms must be an int in {w.WATCHDOG_MS_RANGE}, got {watchdog_ms!r}")
        if not (isinstance(ramp_ms, int) and w.RAMP_MS_RANGE[0] <= ramp_ms <= w.RAMP_MS_RANGE[1]):
            raise ProtocolError(f"ramp_ms must be an int in {w.RAMP_MS_RANGE}, got {ramp_ms!r}")
        if not (isinstance(tlm_block_samples, int) and 1 <= tlm_block_samples <= w.TLM_MAX_SAMPLES):
            raise ProtocolError(f"tlm_block_samples must be an int in 1-{w.TLM_MAX_SAMPLES}, got {tlm_block_samples!r}")
        min_hz = max(w.HEARTBEAT_MIN_HZ, 4000.0 / watchdog_ms)
        if not (isinstance(heartbeat_hz, (int, float)) and min_hz <= heartbeat_hz <= 1000):
            raise ProtocolError(f"heartbeat_hz must be in [{min_hz:g}, 1000] (H1: >= 20 Hz and 4 per watchdog_ms), got {heartbeat_hz!r}")
        if not (isinstance(loss_threshold, (int, float)) and 0 <= loss_threshold < 1):
            raise ProtocolError(f"loss_threshold must be in [0, 1), got {loss_threshold!r}")
        if not (isinstance(advance_samples, int) and tlm_block_samples <= advance_samples <= DEFAULT_ADVANCE_SAMPLES):
            raise ProtocolError(f"advance_samples must be an int in [{tlm_block_samples}, {DEFAULT_ADVANCE_SAMPLES}] (H4), got {advance_samples!r}")
        if not (isinstance(drive_inflight_samples, int) and drive_inflight_samples >= w.DRIVE_MAX_SAMPLES):
            raise ProtocolError(f"drive_inflight_samples must be an int >= {w.DRIVE_MAX_SAMPLES}, got {drive_inflight_samples!r}")
        if io_latency_samples is not None and not (isinstance(io_latency_samples, int) and io_latency_samples >= 0):
            raise ProtocolError(f"io_latency_samples must be an int >= 0 or None (the target's), got {io_latency_samples!r}")
        if not (isinstance(timeout_s, (int, float)) and timeout_s > 0):
            raise ProtocolError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.host, self.port = host, int(port)
        self.fs_hz = None if fs_hz is None else float(fs_hz)
        self.pacing = pacing
        self.watchdog_ms, self.ramp_ms, self.tlm_block_samples = watchdog_ms, ramp_ms, tlm_block_samples
        self.heartbeat_hz = float(heartbeat_hz)
        self.loss_threshold, self.loss_min_samples = float(loss_threshold), int(loss_min_samples)
        self.advance_samples = advance_samples
        self.drive_inflight_samples = drive_inflight_samples
        self.reorder_window_samples = int(reorder_window_samples)
        self.io_latency_samples = io_latency_samples
        self.input_range = _per_output("input_range", input_range, INPUTS)
        self.output_range_v = _per_output("output_range_v", output_range_v, OUTPUTS)
        self.iepe, self.ac_coupled = bool(iepe), bool(ac_coupled)
        self.timeout_s = float(timeout_s)
        self.controller_options = {"observer": observer, "mode": mode, "td_enabled": td_enabled, "u_max_v": u_max_v,
                                   "kalman_form": kalman_form}
        self.session_id = secrets.randbits(32)
        self.controller = None  # the ACCController last loaded
        self.loaded_set: tuple[int, int] | None = None  # (set_id, crc32) confirmed by the target
        self._caps: Capabilities | None = None
        self._sock: socket.socket | None = None
        self._closed = False
        self._lock = threading.RLock()
        self._seq = secrets.randbits(32)
        self._desired: w.CmdPacket | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._collecting = False
        self._reasm: w.TlmReassembler | None = None
        self._backlog: list[w.TlmPacket] = []
        self._status: w.StatusPacket | None = None
        self._errors: list[w.ErrorPacket] = []
        self._acks: list[w.AckPacket] = []
        self._trip: w.ErrorPacket | None = None
        self._last_tlm_time = 0.0
        self._unreachable = False
        self._tlm_latency: int | None = None
        self._suspended = False
        self._run_id = secrets.randbits(20) + 1
        self._set_id = 0
        self._notes: list[str] = []
        self.rx_decode_errors = 0
        self.status_target: w.StatusPacket | None = None

    # ------------------------------------------------------------------ properties
    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def lockstep(self) -> bool:
        return self._desired is not None and not self._desired.realtime

    @property
    def fs(self) -> float:
        assert self.fs_hz is not None
        return self.fs_hz

    def _n_ramp(self) -> int:
        return max(1, math.ceil(self.ramp_ms * self.fs / 1000.0))

    # ------------------------------------------------------------------ sending
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF_FFFF
        return self._seq

    def _send_packet(self, packet: w.Packet) -> int:
        """Number and send one packet (skipped while suspended or closed); returns its seq."""
        with self._lock:
            seq = self._next_seq()
            if self._suspended or self._sock is None:
                return seq
            data = bytearray(w.encode(packet))  # numbered here: patch seq and the CRC-32 (no re-validation)
            struct.pack_into("<I", data, 8, seq)
            struct.pack_into("<I", data, len(data) - w.CRC_BYTES, w.crc32(bytes(data[: -w.CRC_BYTES])))
            try:
                self._sock.send(data)
            except ConnectionRefusedError:
                self._unreachable = True
            except OSError:
                pass
            return seq

    def _send_cmd(self, **changes: Any) -> int:
        """Update the desired state and send it at once (atomic with the heartbeat)."""
        with self._lock:
            assert self._desired is not None
            if changes:
                self._desired = dataclasses.replace(self._desired, **changes)
            return self._send_packet(self._desired)

    def _heartbeat_loop(self) -> None:
        period = 1.0 / self.heartbeat_hz
        while not self._stop.wait(period):
            try:
                self._send_cmd()
            except Exception:  # noqa: BLE001 - the heartbeat thread must never die silently mid-run
                if self._stop.is_set():
                    return

    # ------------------------------------------------------------------ receiving
    def _rx_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                data = sock.recv(2048)
            except socket.timeout:
                continue
            except ConnectionRefusedError:
                self._unreachable = True
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if len(data) > 37 and data[5] == w.PacketType.TLM and not self._collecting:
                self._tlm_latency = data[37]  # the declared I/O latency; the samples are not needed
                continue  # telemetry outside a run (real-time targets stream while idle)
            try:
                packet = w.decode(data)
            except w.WireError:
                self.rx_decode_errors += 1
                continue
            self._queue.put((time.monotonic(), packet))

    def _handle(self, arrival: float, packet: w.Packet) -> None:
        if isinstance(packet, w.TlmPacket):
            self._last_tlm_time = arrival
            self._tlm_latency = packet.io_latency_samples
            if self._reasm is not None:
                self._reasm.push(packet)
            elif self._collecting:
                self._backlog.append(packet)
        elif isinstance(packet, w.StatusPacket):
            if self._status is None or w.seq_newer(packet.seq, self._status.seq):
                self._status = packet
                self.status_target = packet
        elif isinstance(packet, w.AckPacket):
            self._acks.append(packet)
        elif isinstance(packet, w.ErrorPacket):
            self._errors.append(packet)
            if packet.code == w.ErrorCode.WATCHDOG_TRIPPED and self._trip is None:
                self._trip = packet

    def _pump(self, timeout: float) -> None:
        """Process received packets, waiting up to ``timeout`` s for the first."""
        try:
            item = self._queue.get(timeout=max(timeout, 0.0)) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return
        self._handle(*item)
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            self._handle(*item)

    def _wait_status(self, pred, *, timeout: float | None = None, what: str = "an answer", resend: bool = True,
                     stop_on_trip: bool = False) -> w.StatusPacket | None:
        """Pump until the latest STATUS satisfies ``pred``; re-send the desired CMD every 100 ms."""
        timeout = self.timeout_s if timeout is None else timeout
        if self._suspended:
            timeout = max(timeout, 4.0 * self.watchdog_ms / 1000.0 + 1.0)
        start = time.monotonic()
        deadline = start + timeout
        last_send = start
        while True:
            s = self._status
            if s is not None and pred(s):
                return s
            if stop_on_trip and self._trip is not None:
                return None
            now = time.monotonic()
            if now > deadline:
                hint = " (the port is closed: is the target running?)" if self._unreachable else ""
                raise BackendError(f"udp target at {self.address} did not send {what} within {timeout:g} s{hint}")
            if resend and now - last_send >= _RESEND_S:
                self._send_cmd()
                last_send = now
            self._pump(min(0.01, max(deadline - now, 0.0)))

    def _answers(self, seq: int):
        return lambda s: s.ack_seq == seq or w.seq_newer(s.ack_seq, seq)

    def _ping(self, **changes: Any) -> w.StatusPacket:
        seq = self._send_cmd(**changes)
        s = self._wait_status(self._answers(seq))
        assert s is not None
        return s

    # ------------------------------------------------------------------ life cycle
    def open(self) -> Capabilities:
        """Handshake: ABORT (ends whatever a previous session left running), STATUS, capabilities,
        sample-rate check, watchdog latch reset; starts the heartbeat."""
        if self._closed:
            raise BackendError("udp backend was closed; create a new one")
        if self._caps is not None:
            return self._caps
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        try:
            sock.connect((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise BackendError(f"cannot reach udp target {self.address}: {exc}") from None
        sock.settimeout(0.05)
        self._sock = sock
        self._stop.clear()
        rx = threading.Thread(target=self._rx_loop, name="acc-bench-udp-rx", daemon=True)
        rx.start()
        self._threads = [rx]
        try:
            caps = self._handshake()
        except BaseException:
            self._shutdown_threads()
            raise
        hb = threading.Thread(target=self._heartbeat_loop, name="acc-bench-udp-heartbeat", daemon=True)
        hb.start()
        self._threads.append(hb)
        self._caps = caps
        return caps

    def _handshake(self) -> Capabilities:
        realtime = self.pacing == "realtime"
        self._desired = w.CmdPacket(
            fs_hz=self.fs_hz or 1.0, mode=w.Mode.ABORT, session_id=self.session_id, watchdog_ms=self.watchdog_ms,
            ramp_ms=self.ramp_ms, tlm_block_samples=self.tlm_block_samples, realtime=realtime, advance_to=0,
        )
        status = None
        for _ in range(3):
            seq = self._send_cmd()
            try:
                status = self._wait_status(self._answers(seq), timeout=self.timeout_s / 3, resend=False)
                break
            except BackendError:
                continue
        if status is None:
            hint = "the port is closed" if self._unreachable else "no answer"
            raise BackendError(
                f"udp target at {self.address}: {hint} within {self.timeout_s:g} s; is it running? "
                f"(acc-bench target-emulator --port {self.port})"
            )
        for err in self._errors:
            if err.code == w.ErrorCode.VERSION:
                raise BackendError(f"udp target at {self.address} speaks protocol version {err.detail}, this host {w.PROTOCOL_VERSION}")
        caps = status.capabilities
        if self.fs_hz is None:
            self.fs_hz = float(status.fs_hz)
        elif abs(status.fs_hz - self.fs_hz) > 1e-9 * self.fs_hz:
            raise BackendError(f"udp target at {self.address} runs at {status.fs_hz:g} Hz, the protocol expects {self.fs_hz:g} Hz")
        want_lockstep = self.pacing in ("auto", "lockstep") and bool(caps & w.Capability.LOCKSTEP)
        if self.pacing == "lockstep" and not caps & w.Capability.LOCKSTEP:
            raise BackendError(f"udp target at {self.address} does not offer lockstep pacing (pacing='lockstep')")
        if self.pacing == "realtime" and not caps & w.Capability.REALTIME:
            raise BackendError(f"udp target at {self.address} does not offer real-time pacing (pacing='realtime')")
        if not want_lockstep and not caps & w.Capability.REALTIME:
            raise BackendError(f"udp target at {self.address} offers neither pacing this host can use")
        with self._lock:
            self._desired = dataclasses.replace(self._desired, fs_hz=self.fs, realtime=not want_lockstep)
        status = self._settle()
        latency = self.io_latency_samples if self.io_latency_samples is not None else self._declared_latency(status)
        return Capabilities(
            hardware_timed=True,
            shared_clock=True,
            dc_output=True,
            io_latency_samples=latency,
            closed_loop="target" if caps & w.Capability.CLOSED_LOOP else "none",
            deterministic=want_lockstep,
            inputs=INPUTS,
            outputs=OUTPUTS,
            input_range=dict(self.input_range),
            output_range_v=dict(self.output_range_v),
            iepe=self.iepe,
            ac_coupled=self.ac_coupled,
            fs_hz=self.fs,
        )

    def _declared_latency(self, status: w.StatusPacket) -> int:
        """The I/O latency the target declares in its telemetry (TLM ``io_latency_samples``)."""
        self._tlm_latency = None
        deadline = time.monotonic() + self.timeout_s
        if self.lockstep:
            self._ping(advance_to=status.sample_index + 1)  # one idle sample: one short TLM block
        while self._tlm_latency is None and time.monotonic() < deadline:
            self._pump(0.01)
        latency = self._tlm_latency
        if latency is None or latency == w.IO_LATENCY_UNKNOWN:
            what = "sent no telemetry" if latency is None else "does not declare its I/O latency"
            raise BackendError(f"udp target at {self.address} {what}; give io_latency_samples in the backend options "
                               f"(bench.daq_options)")
        return int(latency)

    def _settle(self) -> w.StatusPacket:
        """Bring the target to idle with the watchdog OK: let ramps run out (lockstep: advance
        through them), reset a latched watchdog (noted for the next recording)."""
        status = self._ping()
        deadline = time.monotonic() + max(3.0, 4.0 * self.timeout_s)
        while True:
            if time.monotonic() > deadline:
                raise BackendError(f"udp target at {self.address} stays busy (run, ramp or watchdog latch) after ABORT")
            busy = bool(status.flags & (w.TlmFlag.RUN_ACTIVE | w.TlmFlag.RAMPING)) or status.watchdog_state == w.WatchdogState.RAMPING
            if status.watchdog_state == w.WatchdogState.TRIPPED and not busy:
                status = self._ping(mode=w.Mode.RESET_WATCHDOG)
                if status.watchdog_state == w.WatchdogState.OK:
                    self._notes.append("target watchdog latch reset (RESET_WATCHDOG) before this run: it had tripped earlier")
                continue
            if not busy:
                if self._desired is not None and self._desired.mode != w.Mode.IDLE:
                    status = self._ping(mode=w.Mode.IDLE)
                return status
            if self.lockstep:
                mode = w.Mode.ABORT if status.watchdog_state == w.WatchdogState.OK else self._desired.mode
                status = self._ping(mode=mode, advance_to=status.sample_index + self._n_ramp())
            else:
                if status.flags & w.TlmFlag.RUN_ACTIVE and status.watchdog_state == w.WatchdogState.OK:
                    self._send_cmd(mode=w.Mode.ABORT)
                self._pump(0.02)
                status = self._ping()

    def zero_outputs(self) -> None:
        """ABORT three times 10 ms apart (H7): the target ramps both outputs to zero in ``ramp_ms``.

        Idempotent, never raises once opened; in lockstep the ABORT also advances the target
        through the ramp so the outputs reach zero.
        """
        if self._sock is None or self._desired is None:
            return
        try:
            with self._lock:
                changes: dict[str, Any] = {"mode": w.Mode.ABORT}
                if self.lockstep and self.fs_hz is not None:
                    known = self._status.sample_index if self._status is not None else 0
                    changes["advance_to"] = max(self._desired.advance_to, known + self._n_ramp())
                self._desired = dataclasses.replace(self._desired, **changes)
            was_suspended = self._suspended
            self._suspended = False
            for i in range(3):
                self._send_cmd()
                if i < 2:
                    time.sleep(0.01)
            self._suspended = was_suspended
        except Exception:  # noqa: BLE001 - zeroing must never raise (finally, atexit, signal handlers)
            pass

    def close(self) -> None:
        if self._closed:
            return
        self.zero_outputs()
        self._shutdown_threads()
        self._closed = True

    def _shutdown_threads(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        self._threads = []
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None

    def _require_open(self) -> Capabilities:
        if self._closed:
            raise BackendError("udp backend is closed")
        if self._caps is None:
            raise BackendError("udp backend is not open: call open() first")
        return self._caps

    # ------------------------------------------------------------------ test hooks
    def suspend_commands(self) -> None:
        """Test hook: send nothing more (no heartbeat, no CMD), as a hung host would.  The target's
        watchdog then trips; the running acquisition reports it and sending resumes."""
        self._suspended = True

    def resume_commands(self) -> None:
        self._suspended = False

    # ------------------------------------------------------------------ acquisitions
    def playrec(
        self,
        drive: Mapping[str, np.ndarray],
        *,
        progress: ProgressCallback | None = None,
        abort_event: AbortFlag | None = None,
    ) -> Recording:
        """Stream ``drive`` (output -> volts, (n_samples,)) to the target and record (a STREAM
        PLAYREC run).  The drive travels as float32 (what the target plays); the record's
        ``drive`` is the commanded drive wherever the target's echo confirms it played its
        float32 rounding, else the echo (the target's ramp, clipping at its DAC limit)."""
        self._require_open()
        cmd = check_drive(drive, OUTPUTS)
        frames = np.column_stack([cmd[name] for name in OUTPUTS])
        return self._acquire(w.Mode.PLAYREC, frames, progress=progress, abort_event=abort_event)

    def playrec_generated(
        self,
        excitation: Literal["sine", "log_sweep", "multisine"],
        *,
        duration_samples: int,
        amplitude_v: float,
        f0_hz: float,
        f1_hz: float = 0.0,
        fade_samples: int = 0,
        output: str = "shaker",
        param_set_id: int = 0,
        progress: ProgressCallback | None = None,
        abort_event: AbortFlag | None = None,
    ) -> Recording:
        """A run whose excitation the target computes itself (protocol section 6); multisine
        reads its tables from the loaded parameter set ``param_set_id``."""
        self._require_open()
        kinds = {"sine": w.Excitation.SINE, "log_sweep": w.Excitation.LOG_SWEEP, "multisine": w.Excitation.MULTISINE}
        if excitation not in kinds:
            raise DataError(f"excitation must be one of {sorted(kinds)}, got {excitation!r}")
        if output not in OUTPUTS:
            raise DataError(f"output must be one of {list(OUTPUTS)}, got {output!r}")
        if not (isinstance(duration_samples, int) and duration_samples > 0):
            raise DataError(f"duration_samples must be an int > 0, got {duration_samples!r}")
        fields = dict(excitation=kinds[excitation], amplitude_v=float(amplitude_v), f0_hz=float(f0_hz),
                      f1_hz=float(f1_hz), fade_samples=int(fade_samples), drive_channel=OUTPUTS.index(output),
                      param_set_id=int(param_set_id))
        return self._acquire(w.Mode.PLAYREC, None, n_total=duration_samples, fields=fields, progress=progress,
                             abort_event=abort_event)

    def load_controller(self, design: Any, **options: Any) -> None:
        """Upload a controller and wait until the target has checked it (H5).

        ``design`` is an :class:`~acc_bench.controller.ACCController` (its options are used), a
        :class:`~acc_bench.synthesis.Design` or the mapping of ``Design.to_arrays()`` (with the
        backend's ``controller_options`` updated by ``options``), or a ready controller set
        (a mapping with ``acc_set_version``).  The set is checked here first, exactly as the
        target checks it (:func:`~acc_bench.daq.udp_wire.controller_from_param_set`).

        Raises
        ------
        DesignError : the design or the set is invalid (nothing uploaded).
        BackendError : the target refused the set or did not confirm it.
        """
        from ..controller import ACCController
        from ..synthesis import Design
        from .udp_wire import ControllerSetError, controller_from_param_set, controller_param_set

        self._require_open()
        if isinstance(design, Mapping) and "acc_set_version" in design:
            arrays = {k: np.asarray(v, dtype=float) for k, v in design.items()}
            try:
                ctrl = controller_from_param_set(arrays, fs_hz=self.fs)
            except ControllerSetError as exc:
                raise DesignError(f"controller set refused before upload: {exc}") from None
        else:
            if isinstance(design, Mapping):
                design = Design.from_arrays(dict(design))
            if isinstance(design, ACCController):
                ctrl = design
            elif isinstance(design, Design):
                opts = {**self.controller_options, **options}
                ctrl = ACCController(design, **opts)
            else:
                raise DesignError(f"load_controller needs an ACCController, a Design or its arrays, got {type(design).__name__}")
            try:
                arrays = controller_param_set(ctrl)
                controller_from_param_set(arrays, fs_hz=self.fs)
            except ControllerSetError as exc:
                raise DesignError(f"controller set refused before upload: {exc}") from None
        set_id, crc = self.upload_param_set(arrays)
        self.controller = ctrl
        self.loaded_set = (set_id, crc)

    def upload_param_set(self, arrays: Mapping[str, np.ndarray], *, set_id: int | None = None) -> tuple[int, int]:
        """Upload any parameter set in PARAM chunks (H5); returns ``(set_id, crc32)`` once the
        target answered OK and its STATUS names the set.

        Raises
        ------
        BackendError : the target refused the set (reason in the message) or never confirmed it.
        """
        self._require_open()
        if set_id is None:
            self._set_id = self._set_id % 0xFFFF + 1
            set_id = self._set_id
        chunks = w.chunk_param_set(arrays, set_id)
        crc, total, count = chunks[0].set_crc32, chunks[0].total_bytes, chunks[0].chunk_count

        def mine(a: w.AckPacket) -> bool:
            return a.set_id == set_id and a.total_bytes == total

        def send(indices) -> None:
            # in batches of 32, each waiting (50 ms at most) for the target to answer half of it
            for b in range(0, len(indices), 32):
                before = sum(1 for a in self._acks if mine(a))
                for i in indices[b : b + 32]:
                    self._send_packet(chunks[i])
                until = time.monotonic() + 0.05
                while sum(1 for a in self._acks if mine(a)) < before + min(16, len(indices) - b) and time.monotonic() < until:
                    self._pump(0.002)

        n_seen = len(self._acks)  # before sending: an OK may arrive while the batches go out
        send(list(range(count)))
        deadline = time.monotonic() + max(2.0, 2 * self.timeout_s + 0.01 * count)
        last_progress = time.monotonic()
        crc_retries = 0
        first_missing = 0
        while True:
            self._pump(0.01)
            acks = [a for a in self._acks[n_seen:] if mine(a)]
            n_seen = len(self._acks)
            now = time.monotonic()
            for ack in acks:
                if ack.status == w.AckStatus.OK:
                    if ack.set_crc32 != crc:
                        raise BackendError(f"target confirmed parameter set {set_id} with CRC 0x{ack.set_crc32:08x}, uploaded 0x{crc:08x}")
                    status = self._ping()
                    if (status.param_set_id, status.param_set_crc32) != (set_id, crc):
                        raise BackendError(f"target acknowledged parameter set {set_id} but its STATUS names set {status.param_set_id} (CRC 0x{status.param_set_crc32:08x})")
                    return set_id, crc
                if ack.status == w.AckStatus.REFUSED:
                    why = {w.AckReason.TOO_LARGE: f"{total} bytes is more than the target's parameter memory",
                           w.AckReason.BUSY: "closed loop is running with another set",
                           w.AckReason.MALFORMED: "CRC right but the content is invalid (not a valid set or controller)"}.get(ack.reason, ack.reason.name)
                    raise BackendError(f"target refused parameter set {set_id}: {why}")
                if ack.status == w.AckStatus.CRC_MISMATCH:
                    crc_retries += 1
                    if crc_retries > 3:
                        raise BackendError(f"parameter set {set_id}: CRC mismatch on the target after {crc_retries} uploads")
                    send(list(range(count)))  # H5: everything again
                    last_progress = time.monotonic()
                elif ack.status == w.AckStatus.INCOMPLETE and ack.first_missing < count:
                    if ack.first_missing != first_missing:
                        last_progress = now
                    first_missing = ack.first_missing
            if now - last_progress >= _RESEND_S:
                # H5: no OK for 100 ms: re-send from the first chunk the target lacks (it ignores
                # the ones it holds)
                send(list(range(first_missing, count)))
                last_progress = time.monotonic()
            if now > deadline:
                raise BackendError(f"parameter set {set_id} ({count} chunks): the target did not confirm it within the timeout")

    def run_closed_loop(
        self,
        disturbance: Mapping[str, np.ndarray],
        *,
        progress: ProgressCallback | None = None,
        abort_event: AbortFlag | None = None,
        param_set_id: int | None = None,
        **options: Any,
    ) -> Recording:
        """Closed loop on the target with the loaded controller: stream ``disturbance``
        (``"shaker"`` volts, optionally ``"coil"`` added to the controller's output) and record.

        The target refuses closed loop without a complete, checked controller set: the
        refusal comes back as :class:`BackendError` with the target's message.
        """
        self._require_open()
        if options:
            raise DataError(f"run_closed_loop: unknown options {sorted(options)}")
        cmd = check_drive(disturbance, OUTPUTS)
        frames = np.column_stack([cmd[name] for name in OUTPUTS])
        set_id = param_set_id if param_set_id is not None else (self.loaded_set[0] if self.loaded_set else 0)
        return self._acquire(w.Mode.CLOSED_LOOP, frames, fields={"param_set_id": int(set_id)}, progress=progress,
                             abort_event=abort_event)

    # ------------------------------------------------------------------ the run
    def _new_run_id(self) -> int:
        self._run_id = self._run_id % 0xFFFF_FFFE + 1
        return self._run_id

    def _send_frames(self, run_id: int, frames: np.ndarray, start: int, stop: int) -> None:
        for k in range(start, stop, w.DRIVE_MAX_SAMPLES):
            block = frames[k : min(k + w.DRIVE_MAX_SAMPLES, stop)].astype(np.float32)
            self._send_packet(w.DrivePacket(run_id=run_id, first_index=k, samples=block))

    def _acquire(
        self,
        kind: w.Mode,
        frames: np.ndarray | None,
        *,
        n_total: int | None = None,
        fields: dict[str, Any] | None = None,
        progress: ProgressCallback | None,
        abort_event: AbortFlag | None,
    ) -> Recording:
        n = int(frames.shape[0]) if frames is not None else int(n_total or 0)
        if n > 0xFFFF_FFFF:
            raise DataError(f"a run holds at most 2^32 - 1 samples, got {n}")
        self._trip = None
        status = self._settle()
        notes, self._notes = self._notes, []
        run_id = self._new_run_id()
        buf = status.drive_buffer_samples
        sent = 0
        send_times: dict[int, float] = {}
        if frames is not None:
            # H6: pre-buffer up to the drive buffer, in steps of the in-flight limit confirmed by STATUS
            goal = min(n, buf)
            upto = min(goal, self.drive_inflight_samples)
            while True:
                self._send_frames(run_id, frames, sent, upto)
                send_times[sent] = time.monotonic()
                sent = upto
                status = self._ping()
                if status.drive_contiguous >= goal:
                    break
                if status.drive_contiguous < sent:
                    sent = status.drive_contiguous  # frames lost on the way: re-send them
                upto = min(goal, status.drive_contiguous + self.drive_inflight_samples)
        start_fields = {"mode": kind, "run_id": run_id, "duration_samples": n,
                        "excitation": w.Excitation.STREAM if frames is not None else w.Excitation.NONE}
        start_fields.update(fields or {})
        if self.lockstep:
            start_fields["advance_to"] = status.sample_index
        n_errors = len(self._errors)
        self._collecting = True
        self._backlog = []
        try:
            seq = self._send_cmd(**start_fields)
            status = self._wait_status(self._answers(seq), what="the run's STATUS")
            assert status is not None
            refusals = [e for e in self._errors[n_errors:] if e.code in _REFUSAL_CODES]
            if status.run_id != run_id or not status.flags & w.TlmFlag.RUN_ACTIVE:
                why = f"{refusals[0].code.name}: {refusals[0].message}" if refusals else "no reason given"
                extra = f" (target's loaded set: {refusals[0].detail})" if refusals and refusals[0].code == w.ErrorCode.NO_PARAM_SET else ""
                raise BackendError(f"udp target refused the {kind.name.lower()} run: {why}{extra}")
            run_start = status.run_start_index
            self._reasm = w.TlmReassembler(start_index=run_start, window_samples=max(self.reorder_window_samples, w.TLM_MAX_SAMPLES))
            for pkt in self._backlog:
                self._reasm.push(pkt)
            self._backlog = []
            loop = self._run_lockstep if self.lockstep else self._run_realtime
            outcome = loop(run_id, run_start, n, frames, sent, send_times, status, progress, abort_event)
            return self._recording(kind, run_id, run_start, n, frames, outcome, notes)
        finally:
            self._collecting = False
            self._reasm = None
            self._backlog = []
            if self._suspended and self._trip is not None:
                self._suspended = False

    # the loops return a dict: stop (absolute, exclusive), status ("complete"/"aborted"), events
    def _loss_reason(self) -> str | None:
        r = self._reasm
        assert r is not None
        if r.loss_exceeded(threshold=self.loss_threshold, min_samples=self.loss_min_samples):
            total = r.received_samples + r.lost_samples
            return (f"telemetry loss {100 * r.loss_fraction:.1f} % ({r.lost_samples} of {total} samples in {len(r.gaps)} gaps) "
                    f"exceeds the {100 * self.loss_threshold:g} % threshold; run aborted")
        return None

    def _trip_reason(self) -> str:
        trip = self._trip
        assert trip is not None
        return (f"target watchdog tripped: no heartbeat for {trip.detail} ms (T_wd {self.watchdog_ms} ms); "
                f"outputs ramped to zero in {self.ramp_ms} ms")

    def _run_lockstep(self, run_id, run_start, n, frames, sent, send_times, status, progress, abort_event) -> dict:
        reasm = self._reasm
        assert reasm is not None
        stop = run_start + n
        counter = status.sample_index
        confirmed = status.drive_contiguous
        buf = status.drive_buffer_samples
        reported = 0
        stalled_since = None
        while True:
            done = reasm.next_index - run_start
            if progress is not None and done > reported:
                reported = min(done, n)
                progress(reported, n)
            if done >= n:
                return {"stop": stop, "status": "complete", "events": []}
            if self._trip is not None:
                return self._after_trip(run_id, stop)
            if abort_event is not None and abort_event.is_set():
                return self._abort_lockstep(run_id, counter, f"abort requested by the host; the target ramped the outputs to zero in {self.ramp_ms} ms")
            played = counter - run_start
            if frames is not None:
                upto = min(n, played + buf, confirmed + self.drive_inflight_samples)
                if confirmed < sent:  # H6: the target is missing frames we sent
                    stalled_since = stalled_since or time.monotonic()
                    if time.monotonic() - stalled_since >= _RESEND_S:
                        sent, stalled_since = confirmed, None
                else:
                    stalled_since = None
                if upto > sent:
                    self._send_frames(run_id, frames, sent, upto)
                    sent = upto
                target = min(counter + self.advance_samples, stop, run_start + confirmed)
            else:
                target = min(counter + self.advance_samples, stop)
            target = max(target, counter)
            seq = self._send_cmd(advance_to=target)
            s = self._wait_status(lambda s, seq=seq, target=target: self._answers(seq)(s) and s.sample_index >= target,
                                  what="the lockstep advance's STATUS", stop_on_trip=True)
            if s is None:
                return self._after_trip(run_id, stop)
            counter, confirmed = s.sample_index, s.drive_contiguous
            if s.run_id == run_id and not s.flags & w.TlmFlag.RUN_ACTIVE and s.run_stop_index and s.run_stop_index < stop:
                reasm.flush(s.run_stop_index)
                return {"stop": s.run_stop_index, "status": "aborted", "events": self._early_end_events(s)}
            reasm.flush(min(counter, stop))  # H2: holes of this advance are lost now
            reason = self._loss_reason()
            if reason is not None:
                out = self._abort_lockstep(run_id, counter, reason)
                return out

    def _abort_lockstep(self, run_id: int, counter: int, reason: str) -> dict:
        reasm = self._reasm
        assert reasm is not None
        target = counter + self._n_ramp()
        seq = self._send_cmd(mode=w.Mode.ABORT, advance_to=target)
        s = self._wait_status(lambda s: self._answers(seq)(s) and s.sample_index >= target, what="the abort's STATUS",
                              stop_on_trip=True)
        if s is None:
            return self._after_trip(run_id, counter)
        stop = s.run_stop_index if (s.run_id == run_id and s.run_stop_index) else s.sample_index
        reasm.flush(stop)
        return {"stop": stop, "status": "aborted", "events": [{"sample": counter, "kind": "abort", "detail": reason}]}

    def _after_trip(self, run_id: int, planned_stop: int) -> dict:
        """The target's watchdog tripped mid-run: collect the ramp, report in one line."""
        reasm = self._reasm
        assert reasm is not None and self._trip is not None
        trip = self._trip
        self._suspended = False
        latched = w.WatchdogState.TRIPPED if self.lockstep else w.WatchdogState.RAMPING
        s = self._wait_status(lambda s: s.watchdog_state >= latched,
                              what="the STATUS after the watchdog trip", resend=False,
                              timeout=max(self.timeout_s, 2 * self.ramp_ms / 1000 + 0.5))
        assert s is not None
        stop = s.run_stop_index if (s.run_id == run_id and s.run_stop_index) else trip.sample_index
        deadline = time.monotonic() + 0.5 + (stop - s.sample_index) / self.fs
        while reasm.next_index < stop and time.monotonic() < deadline:
            self._pump(0.01)
        reasm.flush(stop)
        with self._lock:  # after a trip only ABORT is accepted without an error
            self._desired = dataclasses.replace(self._desired, mode=w.Mode.ABORT)
        reason = self._trip_reason()
        return {"stop": stop, "status": "aborted",
                "events": [{"sample": trip.sample_index, "kind": "watchdog", "detail": reason},
                           {"sample": trip.sample_index, "kind": "abort", "detail": reason}]}

    def _early_end_events(self, s: w.StatusPacket) -> list[dict]:
        errs = [e for e in self._errors if e.code in (w.ErrorCode.DRIVE_UNDERRUN, w.ErrorCode.WATCHDOG_TRIPPED)]
        why = f"{errs[-1].code.name}: {errs[-1].message}" if errs else "the target ended the run early"
        return [{"sample": s.run_stop_index, "kind": "abort", "detail": f"run ended by the target ({why})"}]

    def _run_realtime(self, run_id, run_start, n, frames, sent, send_times, status, progress, abort_event) -> dict:
        reasm = self._reasm
        assert reasm is not None
        stop = run_start + n
        buf = status.drive_buffer_samples
        no_tlm_s = max(0.25, 2 * self.watchdog_ms / 1000.0)
        self._last_tlm_time = time.monotonic()
        reported = 0
        last_confirmed, confirmed_since = -1, time.monotonic()
        end_seen: float | None = None
        abort_reason: str | None = None
        events: list[dict] = []
        while True:
            self._pump(0.01)
            now = time.monotonic()
            done = reasm.next_index - run_start
            if progress is not None and (done - reported >= 0.1 * self.fs or (done >= n and reported < n)):
                reported = min(done, n)
                progress(reported, n)
            if done >= (stop - run_start):
                return {"stop": stop, "status": "aborted" if abort_reason else "complete", "events": events}
            if self._trip is not None:
                return self._after_trip(run_id, stop)
            s = self._status
            if abort_reason is None:
                if abort_event is not None and abort_event.is_set():
                    abort_reason = f"abort requested by the host; the target ramped the outputs to zero in {self.ramp_ms} ms"
                elif now - self._last_tlm_time > no_tlm_s:
                    abort_reason = f"no telemetry for {1000 * (now - self._last_tlm_time):.0f} ms; run aborted"
                else:
                    abort_reason = self._loss_reason()
                if abort_reason is not None:
                    at = s.sample_index if s is not None else run_start
                    events.append({"sample": at, "kind": "abort", "detail": abort_reason})
                    seq = self._send_cmd(mode=w.Mode.ABORT)
                    s = self._wait_status(self._answers(seq), what="the abort's STATUS", stop_on_trip=True)
                    if s is None:
                        return self._after_trip(run_id, stop)
                    if s.run_id == run_id and s.run_stop_index:
                        stop = s.run_stop_index
                    end_seen = None
                    continue
            if s is None or s.run_id != run_id:
                continue
            if not s.flags & w.TlmFlag.RUN_ACTIVE and s.run_stop_index and s.run_stop_index < stop and abort_reason is None:
                stop = s.run_stop_index
                events += self._early_end_events(s)
                abort_reason = "ended by the target"
            if frames is not None and abort_reason is None:
                played = max(0, s.sample_index - run_start)
                confirmed = s.drive_contiguous
                if confirmed != last_confirmed:
                    last_confirmed, confirmed_since = confirmed, now
                elif confirmed < sent and now - confirmed_since > _RESEND_S:
                    sent = confirmed  # H6: re-send from drive_contiguous
                    confirmed_since = now
                upto = min(n, played + buf, confirmed + self.drive_inflight_samples)
                if upto > sent:
                    self._send_frames(run_id, frames, sent, upto)
                    sent = upto
            if s.sample_index >= stop:
                end_seen = end_seen or now
                if now - end_seen > _RESEND_S:  # H2: the end of the run: the remaining holes are lost
                    reasm.flush(stop)

    # ------------------------------------------------------------------ the record
    def _recording(self, kind: w.Mode, run_id: int, run_start: int, n: int, frames: np.ndarray | None, outcome: dict,
                   notes: list[str]) -> Recording:
        reasm = self._reasm
        assert reasm is not None
        stop = outcome["stop"]
        reasm.flush(stop)
        seg = reasm.pop()
        m = stop - run_start
        samples = np.full((m, len(w.TLM_CHANNELS)), np.nan)
        valid = np.zeros(m, dtype=bool)
        flags = np.zeros(m, dtype=np.uint16)
        k0 = seg.first_index - run_start
        k1 = min(k0 + seg.samples.shape[0], m)
        if k1 > k0:
            samples[k0:k1] = seg.samples[: k1 - k0]
            valid[k0:k1] = seg.valid[: k1 - k0]
            flags[k0:k1] = seg.flags[: k1 - k0]
        channels = {name: samples[:, j].astype(float) for j, name in enumerate(INPUTS)}
        drive = {name: samples[:, 2 + j].astype(float) for j, name in enumerate(OUTPUTS)}
        if frames is not None:
            # the target echoes what it wrote, as float32: where that is the float32 rounding of
            # the commanded (clipped) value, or the echo was lost, the record holds the command
            # itself; elsewhere (ramps, clipping at the target's own limit, the controller's
            # coil output) the echo
            k = min(n, m)
            for j, name in enumerate(OUTPUTS):
                if kind == w.Mode.CLOSED_LOOP and name == "coil":
                    continue
                lim = self.output_range_v[name]
                cmd = np.clip(frames[:k, j], -lim, lim)
                echo = drive[name][:k]
                same = ~valid[:k] | (echo == cmd.astype(np.float32).astype(float))
                drive[name][:k] = np.where(same, cmd, echo)
        events: list[dict] = []
        for gap in reasm.gaps:
            events.append({"sample": gap.start, "kind": "gap",
                           "detail": f"telemetry samples [{gap.start}, {gap.stop}) lost in transfer ({gap.n_samples} samples, stored as NaN)"})
        overload = {}
        for j, name in enumerate(INPUTS):
            bit = (flags & int(_OVERLOAD_BITS[j])) != 0
            x = np.abs(np.nan_to_num(channels[name], nan=0.0))
            over = bit & (x >= OVERLOAD_FRACTION * self.input_range[name])
            if bit.any() and not over.any():
                over = bit  # the target's range differs from the configured one: flag its blocks
            overload[name] = over
        events += overload_events(overload, self.input_range, self.fs, offset=run_start)
        merge = max(1, int(round(0.1 * self.fs)))
        for j, name in enumerate(OUTPUTS):
            for a, b, count in flag_runs((flags & int(_SAT_BITS[j])) != 0, merge_gap=merge):
                events.append({"sample": run_start + a, "kind": "saturation",
                               "detail": f"{name}: clipped at the target's output limit in TLM blocks covering samples [{run_start + a}, {run_start + b})"})
        events += outcome["events"]
        for note in notes:
            events.append({"sample": run_start, "kind": "info", "detail": note})
        events.sort(key=lambda ev: ev["sample"])
        meta = {
            "backend": "udp", "target": self.address, "pacing": "lockstep" if self.lockstep else "realtime",
            "run_id": run_id, "session_id": self.session_id, "received_samples": reasm.received_samples,
            "lost_samples": reasm.lost_samples, "duplicate_blocks": reasm.duplicate_blocks, "late_blocks": reasm.late_blocks,
            "gaps": [[g.start, g.stop] for g in reasm.gaps],
        }
        if kind == w.Mode.CLOSED_LOOP and self.loaded_set is not None:
            meta["param_set_id"], meta["param_set_crc32"] = self.loaded_set
            if self.controller is not None:
                meta["controller"] = {"observer": self.controller.observer, "mode": self.controller.mode,
                                      "td_enabled": self.controller.td_enabled, "u_max_v": self.controller.u_max_v}
        return Recording(fs_hz=self.fs, channels=channels, drive=drive, units=dict(UNITS), status=outcome["status"],
                         events=events, overload=overload, start_index=int(run_start), n_samples=int(m), meta=meta)


def open_backend(address: str, *, fs_hz: float | None = None, **config: Any) -> UdpBackend:
    """The backend for ``udp://HOST:PORT`` (not yet opened); ``config`` as :class:`UdpBackend`."""
    host, port = parse_address(address)
    try:
        return UdpBackend(host, port, fs_hz=fs_hz, **config)
    except TypeError as exc:
        raise ProtocolError(f"udp backend: {exc}") from None


def backend_from_url(address: str, **config: Any) -> UdpBackend:
    """Entry point of :func:`acc_bench.daq.base.open_backend` (``udp://HOST:PORT``)."""
    return open_backend(address, **config)
