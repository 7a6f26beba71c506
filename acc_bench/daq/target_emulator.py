"""The emulated real-time target: the UDP protocol's target side, on loopback, in its own process.

``python -m acc_bench.daq.target_emulator --port P`` (or ``acc-bench target-emulator --port P``)
serves ``docs/udp_protocol.md`` version 1 as a Speedgoat model or a microcontroller would, with
the simulated bench behind it:

* **the plant** is :class:`~acc_bench.daq.sim.SimBench`'s model exactly (its ZOH discretisation,
  I/O delay, DAC saturation, sensor noise, ADC clipping and quantisation, the same seeded noise
  per acquisition), so an open-loop run through UDP reproduces ``SimBench.playrec`` to the
  float32 rounding of the wire (see :class:`EmulatedPlant`);
* **closed loop** runs the reference kernel :class:`~acc_bench.controller.ACCController`, built
  from an uploaded, CRC-checked parameter set (the contract is :func:`controller_param_set` /
  :func:`controller_from_param_set`), one ``step`` per sample;
* **the target rules** T1-T8: CMD acceptance by session and sequence number, the wall-clock
  watchdog (ramp to zero in ``ramp_ms``, latched until RESET_WATCHDOG), runs with generated or
  streamed (DRIVE) excitation, telemetry in every mode, lockstep (advance on request: the run is
  bit-reproducible) and real-time pacing (by the wall clock; overruns counted), parameter
  uploads answered chunk by chunk;
* **fault injection**: each outgoing TLM block is dropped with probability ``loss`` and held back
  behind the next block with probability ``reorder`` (one seeded generator), so a test can
  compare the host's gap report with the emulator's log of what it dropped;
* **a log** (``--log FILE``): one JSON object per line for every event (runs, trips, dropped
  blocks, uploads, errors), and the last ``log_samples`` samples of every channel as written to
  the converters in ``FILE`` with the suffix ``.npz`` (rewritten at every run end, trip and at
  exit), for tests that check the outputs ramped to zero; :func:`read_log` reads both.

The emulator binds to loopback only unless ``allow_remote`` is given: it is a test fixture, not a
network service.
"""

from __future__ import annotations

import argparse
import collections
import copy
import dataclasses
import json
import math
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import AccBenchError, DataError, DesignError, ProtocolError
from ..lti import LtiSimulator
from . import udp_wire as w
from .base import INPUTS, OVERLOAD_FRACTION
from ..bench import SensorConfig, SimConfig, acquisition_randomness, discrete_model

PacingChoice = Literal["lockstep", "realtime", "any"]

DEFAULT_DRIVE_BUFFER_SAMPLES = 8192
DEFAULT_LOG_SAMPLES = 40_000
#: Largest lockstep advance the emulator computes in one go (a host asks for at most 1792).
MAX_ADVANCE_CHUNK = 64 * w.TLM_MAX_SAMPLES
_ERROR_RATE_PER_S = 10.0


# =============================================================================== controller set
class ControllerSetError(DataError):
    """A parameter set that claims to hold a controller (``acc_set_version``) but is not a valid one."""


CONTROLLER_SET_VERSION = 1

#: Option entries of a controller set: name -> the values their codes 0, 1, ... stand for.
OPTION_CODES: dict[str, tuple[Any, ...]] = {
    "observer": ("kalman", "luenberger"),
    "mode": ("acc", "feedforward", "feedback"),
    "td_enabled": (False, True),
    "observer_input": ("feedback", "full"),
    "feedthrough": ("current", "previous"),
    "kalman_form": ("steady_state", "time_varying"),
}
#: Scalars of the kernel (names as in ``ACCController.export()``).
KERNEL_SCALARS = ("fs_hz", "td_r", "td_h0_s", "td_h_s")
#: Matrices of the kernel, always present.
KERNEL_MATRICES = ("ff_A", "ff_B", "ff_C", "ff_D", "dhat_C", "dhat_D", "obs_A", "obs_B", "obs_C", "obs_D",
                   "obs_K", "lqr_K")
#: Present with ``feedthrough = current`` (the algebraic-loop solution) / the time-varying Kalman gains.
KERNEL_CURRENT = ("obs_M", "obs_MK")
KERNEL_SEQUENCE = "obs_K_sequence"
_DESIGN_KEYS, _DESIGN_KINDS, _DESIGN_PREFIX = "dsg_keys", "dsg_kinds", "dsg_"
_KIND_FLOAT, _KIND_INT, _KIND_BOOL, _KIND_STR, _KIND_ARRAY, _KIND_COMPLEX, _KIND_NONFINITE = range(7)
_NONFINITE = (math.nan, math.inf, -math.inf)  # a non-finite float travels as its index here
#: Relative tolerance between the uploaded kernel matrices and those of the rebuilt controller.
KERNEL_RTOL = 1e-12


def _design_entries(design_arrays: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``Design.to_arrays()`` as parameter-set entries (names of at most 16 characters).

    The keys (longer than a parameter name may be) travel as ASCII codes in ``dsg_keys``
    (joined by newlines), one kind code per key in ``dsg_kinds`` and the values in ``dsg_0000``,
    ``dsg_0001``, ...; strings as ASCII codes, complex vectors as ``(n, 2)`` [re, im], a
    non-finite float (``prewarp_hz = nan`` for none) as a code 0 nan, 1 +inf, 2 -inf.  The
    informational groups ``stability/`` and ``model/`` are left out.
    """
    keys, kinds, out = [], [], {}
    for key, value in design_arrays.items():
        if key.startswith(("stability/", "model/")):
            continue
        i = len(keys)
        name = f"{_DESIGN_PREFIX}{i:04d}"
        if isinstance(value, str):
            kind, arr = _KIND_STR, np.frombuffer(value.encode("ascii"), dtype=np.uint8).astype(float)
            if arr.size == 0:
                arr = np.zeros(0)
        elif isinstance(value, (bool, np.bool_)):
            kind, arr = _KIND_BOOL, np.float64(bool(value))
        elif isinstance(value, (int, np.integer)):
            kind, arr = _KIND_INT, np.float64(int(value))
        elif isinstance(value, (float, np.floating)):
            if math.isfinite(value):
                kind, arr = _KIND_FLOAT, np.float64(value)
            else:
                kind, arr = _KIND_NONFINITE, np.float64(0 if math.isnan(value) else (1 if value > 0 else 2))
        else:
            a = np.asarray(value)
            if np.iscomplexobj(a):
                if a.ndim != 1:
                    raise ControllerSetError(f"design entry {key!r}: complex arrays must be 1-D, got shape {a.shape}")
                kind, arr = _KIND_COMPLEX, np.column_stack([a.real, a.imag])
            elif a.dtype.kind in "biuf" and a.ndim <= 2 and np.all(np.isfinite(a)):
                kind, arr = _KIND_ARRAY, a.astype(float)
            else:
                raise ControllerSetError(f"design entry {key!r} of dtype {a.dtype} and shape {a.shape} cannot travel in a parameter set")
        if "\n" in key or not key.isascii():
            raise ControllerSetError(f"design key {key!r} must be ASCII without newlines")
        keys.append(key)
        kinds.append(kind)
        out[name] = arr
    text = "\n".join(keys).encode("ascii")
    out[_DESIGN_KEYS] = np.frombuffer(text, dtype=np.uint8).astype(float)
    out[_DESIGN_KINDS] = np.array(kinds, dtype=float)
    return out


def _design_arrays(entries: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Inverse of :func:`_design_entries`."""
    if _DESIGN_KEYS not in entries or _DESIGN_KINDS not in entries:
        raise ControllerSetError(f"controller set lacks the design entries {_DESIGN_KEYS} and {_DESIGN_KINDS}")
    codes = np.asarray(entries[_DESIGN_KEYS]).reshape(-1)
    if codes.size == 0 or np.any((codes < 1) | (codes > 127) | (codes != np.round(codes))):
        raise ControllerSetError(f"{_DESIGN_KEYS} must hold ASCII codes 1-127")
    keys = bytes(codes.astype(np.uint8)).decode("ascii").split("\n")
    kinds = np.asarray(entries[_DESIGN_KINDS]).reshape(-1)
    if kinds.size != len(keys):
        raise ControllerSetError(f"{_DESIGN_KINDS} has {kinds.size} codes for {len(keys)} design keys")
    out: dict[str, Any] = {}
    for i, (key, kind) in enumerate(zip(keys, kinds.tolist())):
        name = f"{_DESIGN_PREFIX}{i:04d}"
        if name not in entries:
            raise ControllerSetError(f"controller set lacks {name} (design key {key!r})")
        v = np.asarray(entries[name])
        if kind == _KIND_FLOAT:
            out[key] = float(v)
        elif kind == _KIND_INT:
            out[key] = int(v)
        elif kind == _KIND_BOOL:
            out[key] = bool(v)
        elif kind == _KIND_STR:
            c = v.reshape(-1)
            if np.any((c < 0) | (c > 127) | (c != np.round(c))):
                raise ControllerSetError(f"{name} (design key {key!r}) must hold ASCII codes")
            out[key] = bytes(c.astype(np.uint8)).decode("ascii")
        elif kind == _KIND_ARRAY:
            out[key] = np.array(v, dtype=float)
        elif kind == _KIND_NONFINITE:
            if v.shape != () or float(v) not in (0.0, 1.0, 2.0):
                raise ControllerSetError(f"{name} (design key {key!r}) must be a non-finite code 0, 1 or 2")
            out[key] = _NONFINITE[int(float(v))]
        elif kind == _KIND_COMPLEX:
            if v.ndim != 2 or v.shape[1] != 2:
                raise ControllerSetError(f"{name} (design key {key!r}) must have shape (n, 2), got {v.shape}")
            out[key] = v[:, 0] + 1j * v[:, 1]
        else:
            raise ControllerSetError(f"{_DESIGN_KINDS}[{i}] = {kind!r} is not a known kind code")
    return out


def _code(name: str, value: Any) -> float:
    choices = OPTION_CODES[name]
    if value not in choices:
        raise ControllerSetError(f"controller option {name}={value!r} is not one of {choices}")
    return float(choices.index(value))


def controller_param_set(controller: Any) -> dict[str, np.ndarray]:
    """The parameter set a real-time target needs to run ``controller`` (an ``ACCController``).

    Contents (every value a float64 array; names at most 16 characters):

    * ``acc_set_version`` = 1: marks the set as a controller set;
    * options as codes (:data:`OPTION_CODES`): ``observer``, ``mode``, ``td_enabled``,
      ``observer_input``, ``feedthrough``, ``kalman_form``; ``u_max_v`` (V, 0 = no limit);
    * the kernel, as ``ACCController.export()`` names it: scalars ``fs_hz``, ``td_r``,
      ``td_h0_s``, ``td_h_s``; matrices ``ff_A ff_B ff_C ff_D`` (feedforward, Eq. 9),
      ``dhat_C dhat_D`` (measured disturbance force), ``obs_A obs_B obs_C obs_D`` (observer
      model), ``obs_K`` (correction gain), ``lqr_K``; ``obs_M obs_MK`` with
      ``feedthrough = current``; ``obs_K_sequence`` (n, 2) with the time-varying Kalman filter.
      These are what a Simulink or microcontroller target implements the per-sample equations of
      :mod:`acc_bench.controller` with;
    * the design itself (``dsg_keys``, ``dsg_kinds``, ``dsg_0000`` ...; see
      :func:`_design_entries`), from which the emulator rebuilds the very same
      ``ACCController`` and checks it against the kernel entries.
    """
    from ..controller import ACCController

    if not isinstance(controller, ACCController):
        raise DesignError(f"controller_param_set needs an ACCController, got {type(controller).__name__}")
    exp = controller.export()
    out: dict[str, np.ndarray] = {"acc_set_version": np.float64(CONTROLLER_SET_VERSION)}
    for name in OPTION_CODES:
        out[name] = np.float64(_code(name, exp[name]))
    u_max = exp["u_max_v"]
    out["u_max_v"] = np.float64(0.0 if not math.isfinite(u_max) else u_max)
    for name in KERNEL_SCALARS:
        out[name] = np.float64(exp[name])
    for name in KERNEL_MATRICES + KERNEL_CURRENT:
        if name in exp:
            out[name] = np.asarray(exp[name], dtype=float)
    if KERNEL_SEQUENCE in exp:
        seq = np.asarray(exp[KERNEL_SEQUENCE], dtype=float)
        out[KERNEL_SEQUENCE] = seq.reshape(seq.shape[0], -1)
    out.update(_design_entries(controller.design.to_arrays()))
    return out


def _kernel_entries(exp: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The numeric kernel entries of an ``export()`` in parameter-set form."""
    out = {name: np.asarray(exp[name], dtype=float) for name in KERNEL_SCALARS + KERNEL_MATRICES + KERNEL_CURRENT if name in exp}
    if KERNEL_SEQUENCE in exp:
        seq = np.asarray(exp[KERNEL_SEQUENCE], dtype=float)
        out[KERNEL_SEQUENCE] = seq.reshape(seq.shape[0], -1)
    return out


def controller_from_param_set(arrays: Mapping[str, np.ndarray], *, fs_hz: float | None = None):
    """Check a controller set and build its ``ACCController`` (the target's side of the contract).

    Checks, in order: ``acc_set_version``; every option present with a known code; every kernel
    entry present and finite; the design rebuilt by ``Design.from_arrays``; the controller built
    with the options; its ``export()`` equal to the uploaded kernel entries (shapes exactly,
    values to :data:`KERNEL_RTOL` of each matrix's largest element); ``fs_hz`` equal to the
    target's rate (1e-9 relative).

    Raises
    ------
    ControllerSetError
        naming the first check that failed.
    """
    from ..controller import ACCController
    from ..synthesis import Design

    version = arrays.get("acc_set_version")
    if version is None:
        raise ControllerSetError("parameter set holds no controller (no acc_set_version entry)")
    if float(np.asarray(version)) != CONTROLLER_SET_VERSION:
        raise ControllerSetError(f"controller set version {float(np.asarray(version)):g} is not {CONTROLLER_SET_VERSION}")
    required = list(OPTION_CODES) + ["u_max_v"] + list(KERNEL_SCALARS) + list(KERNEL_MATRICES)
    missing = [name for name in required if name not in arrays]
    if missing:
        raise ControllerSetError(f"controller set lacks {', '.join(missing)}")
    options: dict[str, Any] = {}
    for name, choices in OPTION_CODES.items():
        v = np.asarray(arrays[name])
        if v.shape != () or float(v) not in range(len(choices)):
            raise ControllerSetError(f"controller option {name} must be a scalar code 0..{len(choices) - 1}, got {v.tolist()!r}")
        options[name] = choices[int(float(v))]
    u_max = float(np.asarray(arrays["u_max_v"]))
    if not (np.asarray(arrays["u_max_v"]).shape == () and u_max >= 0):
        raise ControllerSetError(f"u_max_v must be a scalar >= 0 (0 = no limit), got {u_max!r}")
    if options["feedthrough"] == "current":
        lacking = [name for name in KERNEL_CURRENT if name not in arrays]
        if lacking:
            raise ControllerSetError(f"controller set with feedthrough=current lacks {', '.join(lacking)}")
    if options["kalman_form"] == "time_varying" and KERNEL_SEQUENCE not in arrays:
        raise ControllerSetError(f"controller set with kalman_form=time_varying lacks {KERNEL_SEQUENCE}")
    set_fs = float(np.asarray(arrays["fs_hz"]))
    if fs_hz is not None and abs(set_fs - fs_hz) > 1e-9 * fs_hz:
        raise ControllerSetError(f"controller designed for fs_hz = {set_fs:g} Hz, the target runs at {fs_hz:g} Hz")
    try:
        design = Design.from_arrays(_design_arrays(arrays))
    except ControllerSetError:
        raise
    except (AccBenchError, KeyError, TypeError, ValueError) as exc:
        raise ControllerSetError(f"controller set: the design cannot be rebuilt ({exc})") from None
    if options["observer_input"] != design.observer_input or options["feedthrough"] != design.feedthrough:
        raise ControllerSetError("controller set: observer_input/feedthrough codes contradict the design")
    try:
        ctrl = ACCController(design, observer=options["observer"], mode=options["mode"],
                             td_enabled=options["td_enabled"], u_max_v=None if u_max == 0 else u_max,
                             kalman_form=options["kalman_form"])
    except (AccBenchError, ValueError) as exc:
        raise ControllerSetError(f"controller set: the controller cannot be built ({exc})") from None
    for name, ref in _kernel_entries(ctrl.export()).items():
        if name not in arrays:
            raise ControllerSetError(f"controller set lacks {name}")
        got = np.asarray(arrays[name], dtype=float)
        if got.shape != ref.shape:
            raise ControllerSetError(f"controller entry {name} has shape {got.shape}, the design gives {ref.shape}")
        scale = float(np.max(np.abs(ref))) if ref.size else 0.0
        if ref.size and np.max(np.abs(got - ref)) > KERNEL_RTOL * max(scale, 1e-300):
            raise ControllerSetError(f"controller entry {name} differs from the design's kernel (beyond {KERNEL_RTOL:g} relative)")
    return ctrl


# =============================================================================== the plant
class EmulatedPlant:
    """SimBench's bench, run continuously in chunks (open loop) or per sample (closed loop).

    An *acquisition* (one run) starts from rest and takes its noise from
    ``SimBench``'s draw for acquisition number ``j`` (0, 1, ... counted per emulator), so with
    the same :class:`~acc_bench.daq.sim.SimConfig` and the same sequence of drives the emulator's
    ``j``-th run reproduces ``SimBench.playrec``'s ``j``-th acquisition: the same chunk-invariant
    ``LtiSimulator``, the same sensor pipeline (offset, noise, stuck sensor, clipping,
    quantisation) in the same order.  Between runs the plant keeps running with the outputs at
    zero and fresh white noise (what the telemetry shows while idle).

    Closed loop (per sample, sample ``k``): the DAC values acting during sample ``k`` are those
    written ``d = io_delay_samples`` samples earlier; the ADC reading is ``y = C x + D u_act``
    (SimBench's convention); the controller's output is written at ``k``.  With ``d = 0`` the
    reading depends on the coil value being computed (the paper's algebraic loop, Eq. 11): it
    is solved per sample from two probe steps of a copy of the controller (``u`` is affine in
    the reading), on the unquantised reading; with ADC quantisation the loop has no exact
    solution and the plant gets the controller's actual output.
    """

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        m = discrete_model(config)
        self.A, self.B, self.C, self.D = (np.asarray(M, dtype=float) for M in (m.A, m.B, m.C, m.D))
        self.fs_hz = float(config.fs_hz)
        self.delay = int(config.io_delay_samples)
        self.dac_v = float(config.dac_range_v)
        self.sensors = tuple(config.sensors[name] for name in INPUTS)
        self._sim = LtiSimulator(self.A, self.B, self.C, self.D)
        self._pending = np.zeros((self.delay, 2))
        self._x: list[float] | None = None  # state while stepping per sample (None: in _sim)
        self._acq = 0
        self._noise: np.ndarray | None = None
        self._lost: np.ndarray | None = None
        self._n_total = 0
        self._k = 0
        self._in_acq = False
        self._stuck_value: float | None = None
        self._k_stuck = int(round(config.stuck_at_s * self.fs_hz))
        self._stuck_j = INPUTS.index(config.stuck_sensor) if config.stuck_sensor is not None else -1
        self._idle_rng = np.random.default_rng(np.random.SeedSequence([int(config.seed), 0x1D1E]))
        self._open_rng: np.random.Generator | None = None
        self._A_rows = tuple(tuple(r) for r in self.A.tolist())
        self._B_rows = tuple(tuple(r) for r in self.B.tolist())
        self._C_rows = tuple(tuple(r) for r in self.C.tolist())
        self._D_rows = tuple(tuple(r) for r in self.D.tolist())

    @property
    def acquisitions(self) -> int:
        return self._acq

    def begin_acquisition(self, n_total: int) -> int:
        """Start run number ``j`` from rest with ``n_total`` samples (0: open-ended); returns ``j``."""
        acq = self._acq
        self._acq += 1
        self._sim.reset()
        self._x = None
        self._pending = np.zeros((self.delay, 2))
        self._n_total = int(n_total)
        self._k = 0
        self._in_acq = True
        self._stuck_value = None
        if n_total > 0:
            noise, lost = acquisition_randomness(self.config, acq, int(n_total))  # SimBench's draw: same noise
            self._noise = np.column_stack([noise[name] for name in INPUTS])
            self._lost = lost
            self._open_rng = None
        else:
            self._noise, self._lost = None, None
            self._open_rng = np.random.default_rng(np.random.SeedSequence([int(self.config.seed), acq, 0x0BE4]))
        return acq

    def end_acquisition(self) -> None:
        self._in_acq = False
        self._noise = self._lost = None
        self._open_rng = None

    # ------------------------------------------------------------------ noise
    def _white(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.column_stack([rng.standard_normal(n) * math.sqrt(sc.noise_var) for sc in self.sensors])

    def _take_noise(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Noise (n, 2) and lost mask (n,) for the next n samples."""
        lost = np.zeros(n, dtype=bool)
        if self._in_acq and self._noise is not None:
            k0 = self._k
            m = max(0, min(n, self._n_total - k0))
            parts = [self._noise[k0 : k0 + m]]
            if self._lost is not None:
                lost[:m] = self._lost[k0 : k0 + m]
            if m < n:
                parts.append(self._white(self._idle_rng, n - m))
            return (parts[0] if len(parts) == 1 else np.concatenate(parts)), lost
        rng = self._open_rng if (self._in_acq and self._open_rng is not None) else self._idle_rng
        return self._white(rng, n), lost

    # ------------------------------------------------------------------ sensors
    def _sense_block(self, y: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Readings and overload flags, SimBench's pipeline in its order; y (n, 2)."""
        n = y.shape[0]
        out = np.empty((n, 2))
        over = np.zeros((n, 2), dtype=bool)
        k0 = self._k
        for j, sc in enumerate(self.sensors):
            x = y[:, j] + sc.noise_mean + noise[:, j]
            if j == self._stuck_j and self._in_acq and k0 + n > self._k_stuck:
                i0 = max(self._k_stuck - k0, 0)
                if self._stuck_value is None:
                    self._stuck_value = float(x[i0])
                x[i0:] = self._stuck_value
            over[:, j] = np.abs(x) >= OVERLOAD_FRACTION * sc.adc_range
            x = np.clip(x, -sc.adc_range, sc.adc_range)
            if sc.lsb is not None:
                half = 2 ** (sc.adc_bits - 1)
                x = np.clip(np.round(x / sc.lsb), -half, half - 1) * sc.lsb
            out[:, j] = x
        return out, over

    def _sense_one(self, j: int, y: float, noise: float, k: int) -> tuple[float, bool]:
        sc = self.sensors[j]
        x = y + sc.noise_mean + noise
        if j == self._stuck_j and self._in_acq and k >= self._k_stuck:
            if self._stuck_value is None:
                self._stuck_value = x
            x = self._stuck_value
        over = abs(x) >= OVERLOAD_FRACTION * sc.adc_range
        x = min(max(x, -sc.adc_range), sc.adc_range)
        if sc.lsb is not None:
            half = 2 ** (sc.adc_bits - 1)
            x = min(max(round(x / sc.lsb), -half), half - 1) * sc.lsb
        return x, over

    # ------------------------------------------------------------------ state representations
    def _to_sim(self) -> None:
        if self._x is not None:
            self._sim.reset(np.array(self._x))
            self._x = None

    def _to_list(self) -> list[float]:
        if self._x is None:
            self._x = [float(v) for v in self._sim.state]
        return self._x

    # ------------------------------------------------------------------ open loop
    def open_loop(self, dac_cmd: np.ndarray) -> dict[str, np.ndarray]:
        """Play commanded DAC values (n, 2) [shaker, coil] V; returns the sample record.

        Keys: ``readings`` (n, 2) m/s^2, ``written`` (n, 2) V (after DAC saturation),
        ``overload`` (n, 2), ``saturated`` (n, 2), ``lost`` (n,).
        """
        self._to_sim()
        cmd = np.asarray(dac_cmd, dtype=float)
        n = cmd.shape[0]
        written = np.clip(cmd, -self.dac_v, self.dac_v)
        saturated = np.abs(cmd) > self.dac_v
        if self.delay:
            # DAC values act io_delay_samples late: u_eff[k] = dac[k - d]
            ext = np.concatenate([self._pending, written])
            u_eff, self._pending = ext[:n], ext[n:]
        else:
            u_eff = written
        y = self._sim.run(u_eff)
        noise, lost = self._take_noise(n)
        readings, over = self._sense_block(y, noise)
        self._k += n
        return {"readings": readings, "written": written, "overload": over, "saturated": saturated, "lost": lost}

    # ------------------------------------------------------------------ closed loop
    def closed_loop(self, shaker_cmd: np.ndarray, coil_add: np.ndarray, controller: Any) -> dict[str, np.ndarray]:
        """Run ``controller`` (``step(a_base, a_payload) -> volts``) on the coil for n samples.

        ``shaker_cmd`` (n,) is the shaker's commanded value, ``coil_add`` (n,) is added to the
        controller's output before the DAC (an injection point).  Returns as :meth:`open_loop`.
        """
        x = self._to_list()
        n = len(shaker_cmd)
        shaker_cmd = np.asarray(shaker_cmd, dtype=float).tolist()
        coil_add = np.asarray(coil_add, dtype=float).tolist()
        noise, lost = self._take_noise(n)
        nb, npl = noise[:, 0].tolist(), noise[:, 1].tolist()
        readings = np.empty((n, 2))
        written = np.empty((n, 2))
        over = np.zeros((n, 2), dtype=bool)
        saturated = np.zeros((n, 2), dtype=bool)
        A, B, C, D = self._A_rows, self._B_rows, self._C_rows, self._D_rows
        (c0, c1) = C
        (d00, d01), (d10, d11) = D
        lim = self.dac_v
        pending = collections.deque(tuple(r) for r in self._pending.tolist())
        delay = self.delay
        mean0, mean1 = self.sensors[0].noise_mean, self.sensors[1].noise_mean
        step = controller.step
        mul = _mul
        for i in range(n):
            k = self._k + i
            s_cmd = shaker_cmd[i]
            s_w = min(max(s_cmd, -lim), lim)
            cx0 = sum(map(mul, c0, x))
            cx1 = sum(map(mul, c1, x))
            if delay:
                ua0, ua1 = pending.popleft()
                # y = C x + D u_act, u_act = dac[k - d]
                yb = cx0 + d00 * ua0 + d01 * ua1
                yp = cx1 + d10 * ua0 + d11 * ua1
                rb, ob = self._sense_one(0, yb, nb[i], k)
                rp, op = self._sense_one(1, yp, npl[i], k)
                u = step(rb, rp)
                c_cmd = u + coil_add[i]
                c_w = min(max(c_cmd, -lim), lim)
                pending.append((s_w, c_w))
            else:
                ua0 = s_w
                yb0 = cx0 + d00 * s_w
                yp0 = cx1 + d10 * s_w
                coil = 0.0
                if d01 != 0.0 or d11 != 0.0:
                    # the reading depends on the coil value being computed: u = u_a + s coil,
                    # coil = u + inj  =>  coil = (u_a + inj) / (1 - s)
                    z0b, z0p = yb0 + mean0 + nb[i], yp0 + mean1 + npl[i]
                    u_a = copy.copy(controller).step(z0b, z0p)
                    u_b = copy.copy(controller).step(z0b + d01, z0p + d11)
                    slope = u_b - u_a
                    coil = (u_a + coil_add[i]) / (1.0 - slope) if slope != 1.0 else u_a + coil_add[i]
                    coil = min(max(coil, -lim), lim)
                rb, ob = self._sense_one(0, yb0 + d01 * coil, nb[i], k)
                rp, op = self._sense_one(1, yp0 + d11 * coil, npl[i], k)
                u = step(rb, rp)
                c_cmd = u + coil_add[i]
                c_w = min(max(c_cmd, -lim), lim)
                ua1 = c_w
            # x[k+1] = A x[k] + B u_act[k]
            x = [sum(map(mul, a_row, x)) + b0 * ua0 + b1 * ua1 for a_row, (b0, b1) in zip(A, B)]
            readings[i, 0] = rb
            readings[i, 1] = rp
            written[i, 0] = s_w
            written[i, 1] = c_w
            over[i, 0] = ob
            over[i, 1] = op
            saturated[i, 0] = abs(s_cmd) > lim
            saturated[i, 1] = abs(c_cmd) > lim
        self._x = x
        self._pending = np.array(list(pending), dtype=float).reshape(delay, 2)
        self._k += n
        return {"readings": readings, "written": written, "overload": over, "saturated": saturated, "lost": lost}


def _mul(a: float, b: float) -> float:
    return a * b



# =============================================================================== drive buffer
class _DriveBuffer:
    """Run-relative drive frames of one STREAM run in a ring of ``capacity`` frames (rule T7)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.reset(0)

    def reset(self, run_id: int) -> None:
        self.run_id = int(run_id)
        self.frames = np.zeros((self.capacity, 2))
        self.have = np.zeros(self.capacity, dtype=bool)
        self.played = 0  # next frame to play
        self.contiguous = 0  # first frame not buffered (frames [played, contiguous) are held)

    def put(self, first: int, samples: np.ndarray) -> bool:
        """Store the frames inside the window ``[played, played + capacity)``; False if none is."""
        n = samples.shape[0]
        lo, hi = max(first, self.played), min(first + n, self.played + self.capacity)
        if hi <= lo:
            return False
        ks = np.arange(lo, hi)
        idx = ks % self.capacity
        new = ~self.have[idx]  # duplicate frames overwrite nothing
        self.frames[idx[new]] = samples[(ks - first)[new]]
        self.have[idx[new]] = True
        self._extend()
        return True

    def _extend(self) -> None:
        limit = self.played + self.capacity
        while self.contiguous < limit and self.have[self.contiguous % self.capacity]:
            self.contiguous += 1

    def available(self, n: int) -> int:
        return max(0, min(n, self.contiguous - self.played))

    def take(self, n: int) -> np.ndarray:
        idx = np.arange(self.played, self.played + n) % self.capacity
        out = self.frames[idx].copy()
        self.have[idx] = False
        self.played += n
        self._extend()
        return out


@dataclasses.dataclass
class _Run:
    run_id: int
    kind: w.Mode
    cmd: w.CmdPacket
    start: int
    n_total: int
    acq: int
    controller: Any = None
    tables: dict[str, np.ndarray] | None = None
    stop: int = 0  # absolute, one past the last sample; 0 while open-ended
    ending: bool = False


@dataclasses.dataclass
class _Ramp:
    v0: tuple[float, float]
    n: int
    reason: str
    in_run: bool
    j: int = 0
    first_flags: int = 0


@dataclasses.dataclass
class _Loaded:
    set_id: int
    crc32: int
    arrays: dict[str, np.ndarray]
    controller: Any  # ACCController or None (a set without acc_set_version)


# =============================================================================== the target
class TargetEmulator:
    """The target side of ``docs/udp_protocol.md`` over a UDP socket (see the module docstring).

    Parameters
    ----------
    sim_config : the emulated bench (its ``fs_hz`` is the target's sample rate).
    host, port : address to bind; port 0 picks a free port (see :attr:`address`).
    loss : probability that an outgoing TLM block is dropped, in [0, 1).
    reorder : probability that a TLM block is held back and sent after the next one, in [0, 1).
    seed : seed of the loss and reorder generator.
    mode : pacings offered: ``"lockstep"``, ``"realtime"`` or ``"any"`` (both).
    log_path : JSON-lines event log; the last samples go to ``log_path`` with suffix ``.npz``.
    allow_remote : bind a non-loopback address (refused otherwise).
    drive_buffer_samples : capacity of the drive buffer, frames.
    log_samples : samples kept for the ``.npz`` log.
    param_max_bytes : largest parameter set accepted, bytes.
    """

    def __init__(
        self,
        *,
        sim_config: SimConfig | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        loss: float = 0.0,
        reorder: float = 0.0,
        seed: int = 0,
        mode: PacingChoice = "any",
        log_path: str | os.PathLike | None = None,
        allow_remote: bool = False,
        drive_buffer_samples: int = DEFAULT_DRIVE_BUFFER_SAMPLES,
        log_samples: int = DEFAULT_LOG_SAMPLES,
        param_max_bytes: int = 1 << 20,
    ) -> None:
        for name, p in (("loss", loss), ("reorder", reorder)):
            if not (isinstance(p, (int, float)) and 0.0 <= p < 1.0):
                raise ProtocolError(f"{name} must be a probability in [0, 1), got {p!r}")
        if mode not in typing.get_args(PacingChoice):
            raise ProtocolError(f"mode must be one of {typing.get_args(PacingChoice)}, got {mode!r}")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ProtocolError(f"port must be an int in 0-65535, got {port!r}")
        if not allow_remote and not _is_loopback(host):
            raise ProtocolError(f"the target emulator binds to loopback only, got host {host!r} (pass allow_remote to override)")
        if not (isinstance(drive_buffer_samples, int) and drive_buffer_samples >= w.DRIVE_MAX_SAMPLES):
            raise ProtocolError(f"drive_buffer_samples must be an int >= {w.DRIVE_MAX_SAMPLES}, got {drive_buffer_samples!r}")
        self.config = sim_config if sim_config is not None else SimConfig()
        self.plant = EmulatedPlant(self.config)
        self.fs_hz = self.plant.fs_hz
        self.loss = float(loss)
        self.reorder = float(reorder)
        self.pacings = mode
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E1E]))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, 4 << 20)
            except OSError:
                pass
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()[:2]
        # ---- protocol state
        self.counter = 0
        self.realtime = mode == "realtime"
        self._epoch: tuple[float, int] | None = None
        self.armed = False
        self.last_cmd_time = 0.0
        self.wd_state = w.WatchdogState.OK
        self.watchdog_ms = w.DEFAULT_WATCHDOG_MS
        self.ramp_ms = w.DEFAULT_RAMP_MS
        self.tlm_block = w.TLM_MAX_SAMPLES
        self._session: int | None = None
        self._last_seq = 0
        self._last_cmd_seq = 0
        self.host_addr: Any = None
        self._run: _Run | None = None
        self._ramp: _Ramp | None = None
        self._last_run = (0, 0, 0)  # run_id, start, stop
        self._seen_runs: set[int] = set()
        self._out_last = (0.0, 0.0)
        self._flags_since_status = 0
        self.overrun_count = 0
        self._overrun_reported = (0, 0.0)
        self.rx_errors = 0
        self.last_error = 0
        self._error_times: collections.deque[float] = collections.deque()
        self.assembler = w.ParamAssembler(max_bytes=param_max_bytes)
        self._loaded: _Loaded | None = None
        self._rejected: dict[tuple[int, int], str] = {}
        self.drive = _DriveBuffer(drive_buffer_samples)
        self._seq = int(self._rng.integers(0, 1 << 32))
        self._tlm_parts: list[dict[str, np.ndarray]] = []
        self._tlm_count = 0
        self._held: tuple[w.TlmPacket, float] | None = None
        # ---- log
        self.log_path = Path(log_path) if log_path is not None else None
        self._log_file = open(self.log_path, "w", encoding="utf-8") if self.log_path is not None else None  # noqa: SIM115
        self._ring = np.zeros((int(log_samples), 6))
        self._ring_n = 0
        self._t0 = time.monotonic()
        self.capabilities = w.Capability.CLOSED_LOOP | w.Capability.STREAM | w.Capability.MULTISINE
        if mode in ("lockstep", "any"):
            self.capabilities |= w.Capability.LOCKSTEP
        if mode in ("realtime", "any"):
            self.capabilities |= w.Capability.REALTIME
        self.event("start", address=f"{self.address[0]}:{self.address[1]}", fs_hz=self.fs_hz, loss=self.loss,
                   reorder=self.reorder, mode=mode, io_delay_samples=self.plant.delay)

    # ------------------------------------------------------------------ logging
    def event(self, name: str, **fields: Any) -> None:
        """Append one JSON line ``{"t_s", "sample", "event", ...}`` to the log (if any)."""
        if self._log_file is None:
            return
        rec = {"t_s": round(time.monotonic() - self._t0, 6), "sample": self.counter, "event": name, **fields}
        self._log_file.write(json.dumps(rec, default=_json_default) + "\n")
        self._log_file.flush()

    def _log_samples(self, first: int, samples: np.ndarray, flags: np.ndarray) -> None:
        n = samples.shape[0]
        size = self._ring.shape[0]
        if size == 0 or n == 0:
            return
        rows = np.column_stack([np.arange(first, first + n, dtype=float), samples, flags.astype(float)])
        if n >= size:
            rows = rows[-size:]
            n = size
        pos = self._ring_n % size
        end = pos + n
        if end <= size:
            self._ring[pos:end] = rows
        else:
            self._ring[pos:] = rows[: size - pos]
            self._ring[: end - size] = rows[size - pos :]
        self._ring_n += n

    def dump_samples(self) -> None:
        """Write the last samples to ``log_path.with_suffix('.npz')`` (atomically)."""
        if self.log_path is None:
            return
        size = self._ring.shape[0]
        n = min(self._ring_n, size)
        pos = self._ring_n % size if size else 0
        rows = np.concatenate([self._ring[pos:], self._ring[:pos]]) if self._ring_n > size else self._ring[:n]
        target = self.log_path.with_suffix(".npz")
        tmp = target.with_name(target.name + ".tmp.npz")
        np.savez(tmp, index=rows[:, 0].astype(np.int64), base_acc=rows[:, 1], payload_acc=rows[:, 2],
                 shaker_v=rows[:, 3], coil_v=rows[:, 4], flags=rows[:, 5].astype(np.uint16))
        os.replace(tmp, target)

    # ------------------------------------------------------------------ sending
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF_FFFF
        return self._seq

    def _send(self, packet: w.Packet, addr: Any = None) -> None:
        addr = addr if addr is not None else self.host_addr
        if addr is None:
            return
        # number the packet when it really leaves (a held-back TLM block gets a later seq):
        # patch the header's seq into the encoded datagram and recompute its CRC-32
        data = bytearray(w.encode(packet))
        struct.pack_into("<I", data, 8, self._next_seq())
        struct.pack_into("<I", data, len(data) - w.CRC_BYTES, w.crc32(bytes(data[: -w.CRC_BYTES])))
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass  # the host went away: the watchdog handles it

    def _error(self, code: w.ErrorCode, message: str, *, ref: w.Packet | None = None, detail: int = 0,
               addr: Any = None, limited: bool = False) -> None:
        now = time.monotonic()
        if limited:
            while self._error_times and now - self._error_times[0] > 1.0:
                self._error_times.popleft()
            if len(self._error_times) >= _ERROR_RATE_PER_S:
                return
            self._error_times.append(now)
        ref_type = {w.CmdPacket: 1, w.DrivePacket: 2, w.ParamPacket: 3}.get(type(ref), 0)
        msg = message.encode("ascii", "replace")[: w.ERROR_MESSAGE_BYTES].decode("ascii")
        self.last_error = int(code)
        self._send(w.ErrorPacket(sample_index=self.counter, code=code, ref_type=ref_type,
                                 ref_seq=getattr(ref, "seq", 0), detail=int(detail), message=msg), addr)
        self.event("error_sent", code=code.name, message=message, detail=int(detail))

    def _status(self, ack_seq: int) -> w.StatusPacket:
        run_id, start, stop = self._last_run
        if self._run is not None:
            run = self._run
            run_id, start, stop = run.run_id, run.start, run.stop
        sticky = self._flags_since_status
        self._flags_since_status = 0
        loaded = self._loaded
        return w.StatusPacket(
            sample_index=self.counter, fs_hz=self.fs_hz, flags=w.TlmFlag(sticky | self._state_flags()),
            ack_seq=ack_seq, run_id=run_id, run_start_index=start, run_stop_index=stop,
            overrun_count=self.overrun_count & 0xFFFF_FFFF, rx_errors=self.rx_errors & 0xFFFF_FFFF,
            drive_contiguous=self.drive.contiguous, drive_buffer_samples=self.drive.capacity,
            param_set_crc32=loaded.crc32 if loaded else 0, param_set_id=loaded.set_id if loaded else 0,
            watchdog_ms=self.watchdog_ms, tlm_block_samples=self.tlm_block, capabilities=self.capabilities,
            mode=self._mode_now(), watchdog_state=self.wd_state, last_error=self.last_error,
        )

    def _send_status(self, ack_seq: int | None = None) -> None:
        self._flush_held()
        self._send(self._status(self._last_cmd_seq if ack_seq is None else ack_seq))

    # ------------------------------------------------------------------ state helpers
    def _mode_now(self) -> w.Mode:
        if self._run is not None:
            return self._run.kind
        return w.Mode.IDLE

    def _state_flags(self) -> int:
        f = 0
        if self.wd_state != w.WatchdogState.OK:
            f |= w.TlmFlag.WATCHDOG_TRIPPED
        if self._loaded is not None:
            f |= w.TlmFlag.PARAM_SET_LOADED
        if self._run is not None:
            f |= w.TlmFlag.RUN_ACTIVE
            if self._run.kind == w.Mode.CLOSED_LOOP and not self._run.ending:
                f |= w.TlmFlag.CLOSED_LOOP_ACTIVE
        if not self.realtime:
            f |= w.TlmFlag.LOCKSTEP
        if self._ramp is not None:
            f |= w.TlmFlag.RAMPING
        return int(f)

    def _n_ramp(self) -> int:
        return max(1, math.ceil(self.ramp_ms * self.fs_hz / 1000.0))

    def _start_ramp(self, reason: str, *, in_run: bool, extra_flags: int = 0) -> None:
        n = self._n_ramp()
        self._ramp = _Ramp(v0=self._out_last, n=n, reason=reason, in_run=in_run, first_flags=extra_flags)
        if in_run and self._run is not None:
            self._run.ending = True
            self._run.stop = self.counter + n
        self.event("ramp_start", reason=reason, n_samples=n, from_v=list(self._out_last))

    def _finish_run(self, how: str) -> None:
        run = self._run
        if run is None:
            return
        stop = run.stop if run.stop else self.counter
        self._last_run = (run.run_id, run.start, stop)
        self._run = None
        self.plant.end_acquisition()
        self.event("run_end", run_id=run.run_id, how=how, start=run.start, stop=stop)
        self.dump_samples()

    # ------------------------------------------------------------------ sample production
    def _common_flags(self) -> int:
        f = 0
        if self._loaded is not None:
            f |= w.TlmFlag.PARAM_SET_LOADED
        if not self.realtime:
            f |= w.TlmFlag.LOCKSTEP
        if self.wd_state != w.WatchdogState.OK:
            f |= w.TlmFlag.WATCHDOG_TRIPPED
        return int(f)

    def _part(self, rec: dict[str, np.ndarray], flags: int, run_id: int, mode: w.Mode) -> dict[str, np.ndarray]:
        m = rec["written"].shape[0]
        samples = np.column_stack([rec["readings"], rec["written"]])
        f = np.full(m, flags | self._common_flags(), dtype=np.int64)
        over, sat = rec["overload"], rec["saturated"]
        f |= np.where(over[:, 0], int(w.TlmFlag.OVERLOAD_BASE), 0) | np.where(over[:, 1], int(w.TlmFlag.OVERLOAD_PAYLOAD), 0)
        f |= np.where(sat[:, 0], int(w.TlmFlag.SAT_SHAKER), 0) | np.where(sat[:, 1], int(w.TlmFlag.SAT_COIL), 0)
        self._log_samples(self.counter, samples, f)
        tlm = samples.copy()
        lost = rec["lost"]
        if lost.any():
            tlm[lost, :2] = np.nan  # SimBench's injected input dropout (not the TLM loss injection)
        if m:
            self._out_last = (float(rec["written"][-1, 0]), float(rec["written"][-1, 1]))
        part = {"first": np.int64(self.counter), "samples": tlm, "flags": f,
                "run_id": np.full(m, run_id, dtype=np.int64), "mode": np.full(m, int(mode), dtype=np.int64),
                "wd": np.full(m, int(self.wd_state), dtype=np.int64)}
        self.counter += m
        self._flags_since_status |= int(np.bitwise_or.reduce(f)) if m else 0
        return part

    def _produce(self, n: int) -> None:
        """Compute the next ``n`` samples and queue their telemetry."""
        left = n
        while left > 0:
            if self._ramp is not None:
                part = self._ramp_part(left)
            elif self._run is not None:
                part = self._run_part(left)
                if part is None:
                    continue
            else:
                part = self._part(self.plant.open_loop(np.zeros((left, 2))), 0, 0, w.Mode.IDLE)
            m = part["samples"].shape[0]
            left -= m
            self._tlm_parts.append(part)
            self._tlm_count += m
            self._emit_tlm(final=False)

    def _ramp_part(self, left: int) -> dict[str, np.ndarray]:
        ramp = self._ramp
        assert ramp is not None
        m = min(left, ramp.n - ramp.j)
        j = np.arange(ramp.j + 1, ramp.j + m + 1, dtype=float)
        # linear ramp from the present values: v = v0 (1 - j / n), j = 1 .. n (exactly 0 at j = n)
        shape = 1.0 - j / ramp.n
        if ramp.j + m == ramp.n:
            shape[-1] = 0.0
        cmd = np.column_stack([ramp.v0[0] * shape, ramp.v0[1] * shape])
        flags = int(w.TlmFlag.RAMPING)
        run_id, mode = 0, w.Mode.IDLE
        if ramp.in_run and self._run is not None:
            flags |= int(w.TlmFlag.RUN_ACTIVE)
            run_id, mode = self._run.run_id, self._run.kind
        part = self._part(self.plant.open_loop(cmd), flags, run_id, mode)
        if ramp.j == 0 and ramp.first_flags:
            part["flags"][0] |= ramp.first_flags
        ramp.j += m
        if ramp.j >= ramp.n:
            self._ramp = None
            self.event("ramp_end", reason=ramp.reason, to_v=list(self._out_last))
            if ramp.in_run:
                self._finish_run(ramp.reason)
            if ramp.reason == "watchdog":
                self.wd_state = w.WatchdogState.TRIPPED
                self.event("watchdog_latched")
                self.dump_samples()
        return part

    def _generated(self, run: _Run, r: int, m: int) -> np.ndarray:
        cmd = run.cmd
        if not run.n_total:
            cmd = dataclasses.replace(cmd, duration_samples=0xFFFF_FFFF)  # open-ended: fade-in only
        return w.excitation_samples(cmd, start=r, stop=r + m, tables=run.tables)

    def _run_part(self, left: int) -> dict[str, np.ndarray] | None:
        run = self._run
        assert run is not None
        r = self.counter - run.start
        if run.n_total and r >= run.n_total:
            self._end_run_naturally()
            return None
        m = left if not run.n_total else min(left, run.n_total - r)
        if run.cmd.excitation == w.Excitation.STREAM:
            avail = self.drive.available(m)
            if avail == 0:
                self._error(w.ErrorCode.DRIVE_UNDERRUN, f"drive underrun at frame {r}", detail=r)
                self._flags_since_status |= int(w.TlmFlag.DRIVE_UNDERRUN)
                self.event("drive_underrun", run_id=run.run_id, frame=r)
                self._start_ramp("underrun", in_run=True, extra_flags=int(w.TlmFlag.DRIVE_UNDERRUN))
                return None
            m = avail
            frames = self.drive.take(m)
            shaker, second = frames[:, 0], frames[:, 1]
        else:
            gen = self._generated(run, r, m)
            zeros = np.zeros(m)
            shaker, second = (gen, zeros) if run.cmd.drive_channel == 0 else (zeros, gen)
        flags = int(w.TlmFlag.RUN_ACTIVE)
        if run.kind == w.Mode.CLOSED_LOOP:
            flags |= int(w.TlmFlag.CLOSED_LOOP_ACTIVE)
            rec = self.plant.closed_loop(shaker, second, run.controller)
        else:
            rec = self.plant.open_loop(np.column_stack([shaker, second]))
        part = self._part(rec, flags, run.run_id, run.kind)
        if run.n_total and self.counter - run.start >= run.n_total:
            self._end_run_naturally()  # at once, so the STATUS after this sample shows the run ended
        return part

    def _end_run_naturally(self) -> None:
        run = self._run
        assert run is not None
        run.stop = run.start + run.n_total
        self._finish_run("complete")
        if self._out_last != (0.0, 0.0):
            # a run that ends on non-zero outputs (closed loop: the coil) ramps them to zero
            self._start_ramp("end", in_run=False)

    # ------------------------------------------------------------------ telemetry
    def _emit_tlm(self, *, final: bool) -> None:
        """Send every complete TLM block queued (and, with ``final``, the short rest)."""
        block = self.tlm_block
        if self._tlm_count < block and not (final and self._tlm_count > 0):
            return
        parts = self._tlm_parts
        first = int(parts[0]["first"])
        cat = {key: np.concatenate([p[key] for p in parts]) for key in ("samples", "flags", "run_id", "mode", "wd")}
        total = self._tlm_count
        n_send = total if final else total - total % block
        param_id = self._loaded.set_id if self._loaded else 0
        latency = min(self.plant.delay, w.IO_LATENCY_UNKNOWN - 1)
        overruns = self.overrun_count & 0xFFFF_FFFF
        for a in range(0, n_send, block):
            b = min(a + block, n_send)
            pkt = w.TlmPacket(
                first_index=first + a, samples=cat["samples"][a:b], flags=w.TlmFlag(int(np.bitwise_or.reduce(cat["flags"][a:b])) & 0xFFFF),
                run_id=int(cat["run_id"][a]), overrun_count=overruns, mode=int(cat["mode"][b - 1]),
                watchdog_state=int(cat["wd"][b - 1]), param_set_id=param_id, io_latency_samples=latency,
            )
            self._send_tlm(pkt)
        rest = total - n_send
        if rest:
            self._tlm_parts = [{"first": np.int64(first + n_send), **{key: v[n_send:] for key, v in cat.items()}}]
        else:
            self._tlm_parts = []
        self._tlm_count = rest

    def _send_tlm(self, pkt: w.TlmPacket) -> None:
        r_loss, r_reorder = self._rng.random(2)
        if r_loss < self.loss:
            self.event("tlm_dropped", first=pkt.first_index, n=pkt.n_samples)
            return
        if self._held is not None:
            held, _ = self._held
            self._held = None
            self._send(pkt)
            self._send(held)
            self.event("tlm_reordered", first=held.first_index, n=held.n_samples, after=pkt.first_index)
            return
        if r_reorder < self.reorder:
            self._held = (pkt, time.monotonic())
            return
        self._send(pkt)

    def _flush_held(self) -> None:
        if self._held is not None:
            held, _ = self._held
            self._held = None
            self._send(held)

    # ------------------------------------------------------------------ receiving
    def handle_datagram(self, data: bytes, addr: Any) -> None:
        try:
            packet = w.decode(data)
        except w.WireError as exc:
            self.rx_errors += 1
            code = {"version": w.ErrorCode.VERSION, "type": w.ErrorCode.UNKNOWN_TYPE}.get(exc.reason, w.ErrorCode.BAD_PACKET)
            detail = w.PROTOCOL_VERSION if code == w.ErrorCode.VERSION else 0
            self._error(code, str(exc)[: w.ERROR_MESSAGE_BYTES], detail=detail, addr=addr, limited=True)
            return
        if isinstance(packet, w.CmdPacket):
            self._on_cmd(packet, addr)
        elif isinstance(packet, w.DrivePacket):
            self._on_drive(packet, addr)
        elif isinstance(packet, w.ParamPacket):
            self._on_param(packet, addr)
        else:
            self.rx_errors += 1  # a target -> host packet sent to the target

    def _on_cmd(self, cmd: w.CmdPacket, addr: Any) -> None:
        # T1: accept a new session, or a newer sequence number of the current one
        if self._session is not None and cmd.session_id == self._session and not w.seq_newer(cmd.seq, self._last_seq):
            return
        if cmd.session_id != self._session:
            self.event("session", session_id=cmd.session_id, host=f"{addr[0]}:{addr[1]}")
        self._session, self._last_seq, self._last_cmd_seq = cmd.session_id, cmd.seq, cmd.seq
        self.host_addr = addr
        self.last_cmd_time = time.monotonic()
        if not self.armed:
            self.armed = True
            if self.realtime:
                self._epoch = (self.last_cmd_time, self.counter)
        self.watchdog_ms, self.ramp_ms, self.tlm_block = cmd.watchdog_ms, cmd.ramp_ms, cmd.tlm_block_samples
        if self.wd_state != w.WatchdogState.OK:
            if cmd.mode == w.Mode.RESET_WATCHDOG and self.wd_state == w.WatchdogState.TRIPPED:
                self.wd_state = w.WatchdogState.OK
                self.event("watchdog_reset")
            elif cmd.mode not in (w.Mode.ABORT, w.Mode.RESET_WATCHDOG):
                self._error(w.ErrorCode.WATCHDOG_LATCHED, "watchdog tripped: send RESET_WATCHDOG", ref=cmd, limited=True)
        else:
            self._apply_pacing(cmd)
            self._apply_mode(cmd)
        if not self.realtime and cmd.advance_to > self.counter:
            self._advance_to(cmd.advance_to)
        self._send_status(cmd.seq)

    def _apply_pacing(self, cmd: w.CmdPacket) -> None:
        if cmd.realtime == self.realtime:
            return
        offered = w.Capability.REALTIME if cmd.realtime else w.Capability.LOCKSTEP
        if not self.capabilities & offered:
            self._error(w.ErrorCode.BAD_EXCITATION, f"pacing {'realtime' if cmd.realtime else 'lockstep'} not offered",
                        ref=cmd, limited=True)
            return
        if self._run is not None or self._ramp is not None:
            self._error(w.ErrorCode.BUSY, "pacing changes only while idle", ref=cmd, limited=True)
            return
        self._emit_tlm(final=True)
        self.realtime = cmd.realtime
        self._epoch = (time.monotonic(), self.counter) if self.realtime else None
        self.event("pacing", realtime=self.realtime)

    def _apply_mode(self, cmd: w.CmdPacket) -> None:
        mode = cmd.mode
        if mode in (w.Mode.IDLE, w.Mode.ABORT, w.Mode.RESET_WATCHDOG):
            if self._run is not None and not self._run.ending:
                self.event("run_stop_requested", run_id=self._run.run_id, mode=mode.name)
                self._start_ramp(mode.name.lower(), in_run=True)
            return
        if cmd.run_id == 0 or cmd.run_id in self._seen_runs:
            return  # the heartbeat of the current (or a finished) run: changes nothing
        self._seen_runs.add(cmd.run_id)
        reason = self._refuse_run(cmd)
        if reason is not None:
            code, message, detail = reason
            self._error(code, message, ref=cmd, detail=detail)
            self.event("run_refused", run_id=cmd.run_id, code=code.name, message=message)
            return
        controller = None
        tables = None
        if self._loaded is not None and cmd.param_set_id == self._loaded.set_id:
            tables = self._loaded.arrays
        if mode == w.Mode.CLOSED_LOOP:
            assert self._loaded is not None
            controller = self._loaded.controller
            controller.reset()
        acq = self.plant.begin_acquisition(cmd.duration_samples)
        run = _Run(run_id=cmd.run_id, kind=mode, cmd=cmd, start=self.counter, n_total=cmd.duration_samples,
                   acq=acq, controller=controller, tables=tables)
        run.stop = run.start + run.n_total if run.n_total else 0
        if cmd.excitation == w.Excitation.STREAM and self.drive.run_id != cmd.run_id:
            self.drive.reset(cmd.run_id)  # nothing pre-buffered: the first sample underruns
        self._run = run
        self.event("run_start", run_id=run.run_id, kind=mode.name, excitation=cmd.excitation.name, start=run.start,
                   n_samples=run.n_total, acquisition=acq, param_set_id=cmd.param_set_id,
                   drive_buffered=self.drive.contiguous if cmd.excitation == w.Excitation.STREAM else 0)

    def _refuse_run(self, cmd: w.CmdPacket) -> tuple[w.ErrorCode, str, int] | None:
        if self._run is not None or self._ramp is not None:
            return w.ErrorCode.BUSY, "a run is active", 0
        if abs(cmd.fs_hz - self.fs_hz) > 1e-9 * self.fs_hz:
            return w.ErrorCode.FS_MISMATCH, f"target runs at {self.fs_hz:g} Hz", int(round(self.fs_hz * 1000))
        loaded = self._loaded
        needs_set = cmd.mode == w.Mode.CLOSED_LOOP or cmd.excitation == w.Excitation.MULTISINE
        if needs_set:
            loaded_id = loaded.set_id if loaded else 0
            if loaded is None or cmd.param_set_id != loaded.set_id:
                return w.ErrorCode.NO_PARAM_SET, f"{'closed loop' if cmd.mode == w.Mode.CLOSED_LOOP else 'multisine'} refused: no checked parameter set {cmd.param_set_id}", loaded_id
            if cmd.mode == w.Mode.CLOSED_LOOP and loaded.controller is None:
                return w.ErrorCode.NO_PARAM_SET, f"closed loop refused: set {loaded.set_id} holds no controller", loaded_id
        if cmd.mode == w.Mode.PLAYREC and cmd.duration_samples == 0:
            return w.ErrorCode.BAD_EXCITATION, "PLAYREC needs duration_samples > 0", 0
        if cmd.excitation == w.Excitation.STREAM:
            return None
        if cmd.excitation == w.Excitation.LOG_SWEEP and cmd.duration_samples == 0:
            return w.ErrorCode.BAD_EXCITATION, "a log sweep needs duration_samples > 0", 0
        tables = loaded.arrays if (loaded is not None and cmd.param_set_id == loaded.set_id) else None
        probe = cmd if cmd.duration_samples else dataclasses.replace(cmd, duration_samples=0xFFFF_FFFF)
        try:
            w.excitation_samples(probe, start=0, stop=1, tables=tables)
        except w.WireError as exc:
            return w.ErrorCode.BAD_EXCITATION, str(exc), 0
        peak = cmd.amplitude_v
        if cmd.excitation == w.Excitation.MULTISINE and tables is not None:
            peak *= float(np.sum(np.abs(np.asarray(tables["ms_amp"], dtype=float))))
        if peak > self.plant.dac_v:
            return w.ErrorCode.BAD_EXCITATION, f"peak {peak:.3g} V beyond the output limit {self.plant.dac_v:g} V", 0
        return None

    def _advance_to(self, target: int) -> None:
        """Lockstep: compute samples up to ``target`` (exclusive), send their telemetry (T5)."""
        while self.counter < target:
            self._produce(min(MAX_ADVANCE_CHUNK, target - self.counter))
        self._emit_tlm(final=True)

    def _on_drive(self, pkt: w.DrivePacket, addr: Any) -> None:
        run = self._run
        accepted = False
        if run is not None and not run.ending and run.cmd.excitation == w.Excitation.STREAM and pkt.run_id == run.run_id:
            accepted = self.drive.put(pkt.first_index, pkt.samples.astype(np.float64))
        elif run is None and pkt.run_id != 0 and pkt.run_id not in self._seen_runs:
            if self.drive.run_id != pkt.run_id:
                self.drive.reset(pkt.run_id)  # pre-buffering for a run that has not started yet
            accepted = self.drive.put(pkt.first_index, pkt.samples.astype(np.float64))
        if not accepted:
            self._error(w.ErrorCode.DRIVE_WINDOW, f"DRIVE run {pkt.run_id} frame {pkt.first_index} refused",
                        ref=pkt, detail=pkt.first_index, addr=addr, limited=True)

    def _on_param(self, chunk: w.ParamPacket, addr: Any) -> None:
        loaded = self._loaded
        running_cl = self._run is not None and self._run.kind == w.Mode.CLOSED_LOOP
        same_as_loaded = loaded is not None and (chunk.set_id, chunk.set_crc32) == (loaded.set_id, loaded.crc32)
        if running_cl and not same_as_loaded:
            ack = w.AckPacket(set_id=chunk.set_id, status=w.AckStatus.REFUSED, reason=w.AckReason.BUSY,
                              chunk_count=chunk.chunk_count, total_bytes=chunk.total_bytes, set_crc32=chunk.set_crc32)
        else:
            ack = self.assembler.add(chunk)
            if ack.status == w.AckStatus.OK and not same_as_loaded:
                key = (ack.set_id, ack.set_crc32)
                problem = self._rejected.get(key)
                if problem is None:
                    problem = self._load(ack.set_id, ack.set_crc32, self.assembler.arrays())
                if problem is not None:
                    self._rejected[key] = problem
                    ack = dataclasses.replace(ack, status=w.AckStatus.REFUSED, reason=w.AckReason.MALFORMED)
        self._send(ack, addr)
        if ack.status != w.AckStatus.INCOMPLETE or ack.chunks_received == 1:
            self.event("param_ack", set_id=ack.set_id, status=ack.status.name, reason=ack.reason.name,
                       chunks_received=ack.chunks_received, chunk_count=ack.chunk_count)

    def _load(self, set_id: int, crc: int, arrays: dict[str, np.ndarray]) -> str | None:
        """Make a complete, CRC-checked set the loaded one; the reason it is refused, else None."""
        controller = None
        if "acc_set_version" in arrays:
            try:
                controller = controller_from_param_set(arrays, fs_hz=self.fs_hz)
            except ControllerSetError as exc:
                self.event("param_refused", set_id=set_id, reason=str(exc))
                return str(exc)
        self._loaded = _Loaded(set_id=set_id, crc32=crc, arrays=arrays, controller=controller)
        self.event("param_loaded", set_id=set_id, crc32=f"0x{crc:08x}", controller=controller is not None,
                   entries=len(arrays))
        return None

    # ------------------------------------------------------------------ watchdog and pacing
    def check_watchdog(self, now: float | None = None) -> None:
        """T2: trip when no CMD was accepted for ``watchdog_ms`` of wall-clock time."""
        if not self.armed or self.wd_state != w.WatchdogState.OK:
            return
        now = time.monotonic() if now is None else now
        silent_ms = (now - self.last_cmd_time) * 1000.0
        if silent_ms <= self.watchdog_ms:
            return
        self.wd_state = w.WatchdogState.RAMPING
        if not self.realtime:
            self._emit_tlm(final=True)
        in_run = self._run is not None
        if self._ramp is not None:
            # already ramping (an abort): keep ramping, but now as the watchdog's ramp
            self._ramp.reason = "watchdog"
        else:
            self._start_ramp("watchdog", in_run=in_run)
            if in_run:
                assert self._run is not None
                self._run.ending = True
        self.event("watchdog_trip", silent_ms=round(silent_ms, 1), watchdog_ms=self.watchdog_ms,
                   from_v=list(self._out_last))
        self._error(w.ErrorCode.WATCHDOG_TRIPPED, f"watchdog tripped: no CMD for {silent_ms:.0f} ms",
                    detail=int(silent_ms))
        if not self.realtime:
            # lockstep: advance by itself through the ramp so the outputs end at zero
            remaining = self._ramp.n - self._ramp.j if self._ramp is not None else 0
            self._advance_to(self.counter + remaining)
        self._send_status()

    def run_realtime(self, now: float | None = None) -> None:
        """Real-time pacing: produce every sample whose time has come."""
        if not (self.realtime and self.armed and self._epoch is not None):
            return
        now = time.monotonic() if now is None else now
        t_epoch, c_epoch = self._epoch
        due = c_epoch + int((now - t_epoch) * self.fs_hz)
        if due <= self.counter:
            return
        # samples more than one block period plus 10 ms late missed their deadline (T8)
        tolerance = self.tlm_block + int(0.01 * self.fs_hz)
        late = max(0, due - tolerance - self.counter)
        if late:
            self.overrun_count += late
        while self.counter < due:
            self._produce(min(MAX_ADVANCE_CHUNK, due - self.counter))
        if self._held is not None and now - self._held[1] > 0.02:
            self._flush_held()
        if self.overrun_count > self._overrun_reported[0] and now - self._overrun_reported[1] > 1.0:
            self._overrun_reported = (self.overrun_count, now)
            self._error(w.ErrorCode.OVERRUN, f"{self.overrun_count} late samples", detail=self.overrun_count)

    def _timeout(self) -> float:
        now = time.monotonic()
        t = 0.05
        if self.armed and self.wd_state == w.WatchdogState.OK:
            t = min(t, max(0.0, self.last_cmd_time + self.watchdog_ms / 1000.0 - now) + 1e-4)
        if self.realtime and self.armed:
            t = min(t, self.tlm_block / self.fs_hz)
        return t

    def serve_forever(self, stop_event: threading.Event | None = None) -> None:
        """Run until ``stop_event`` is set (or forever)."""
        while stop_event is None or not stop_event.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], self._timeout())
            except InterruptedError:
                continue
            if ready:
                for _ in range(512):
                    try:
                        data, addr = self.sock.recvfrom(2048)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # e.g. ICMP port unreachable from a host that went away
                    self.handle_datagram(data, addr)
                    if self.realtime:
                        self.run_realtime()
            self.check_watchdog()
            self.run_realtime()

    def close(self) -> None:
        self.event("exit")
        try:
            self.dump_samples()
        finally:
            if self._log_file is not None:
                self._log_file.close()
                self._log_file = None
            self.sock.close()


# =============================================================================== helpers
def _is_loopback(host: str) -> bool:
    if host in ("localhost", "::1"):
        return True
    try:
        import ipaddress

        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def read_log(log_path: str | os.PathLike) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """The emulator's events (one dict per JSON line) and its last samples (the ``.npz``).

    The samples are ``index`` (absolute sample index), ``base_acc``, ``payload_acc`` (m/s^2),
    ``shaker_v``, ``coil_v`` (V, as written to the converters) and ``flags`` (TlmFlag bits), in
    time order; empty arrays when no ``.npz`` was written.
    """
    path = Path(log_path)
    events = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()] if path.exists() else []
    npz = path.with_suffix(".npz")
    samples: dict[str, np.ndarray] = {}
    if npz.exists():
        with np.load(npz) as data:
            samples = {k: data[k] for k in data.files}
    return events, samples


def sim_config_from(protocol_path: str | os.PathLike | None = None, overrides: Sequence[str] = ()) -> SimConfig:
    """The bench to emulate: a protocol's ``[sim]`` table (``overrides`` as ``--set`` on it), or
    :class:`SimConfig` defaults with ``overrides`` ``NAME=VALUE`` on its fields (``noise_mean``,
    ``noise_var``, ``adc_range``, ``adc_bits`` set both sensors; ``k_n_per_m``, ``m_kg``,
    ``c_ns_per_m``, ``ku_n_per_v`` the truth)."""
    if protocol_path is not None:
        from ..protocol import load  # the protocol sits above the hardware layer: loaded only when asked for

        loaded = load(protocol_path, overrides=list(overrides))
        if loaded.protocol.sim is None:
            raise ProtocolError(f"{protocol_path}: has no [sim] table to emulate")
        return loaded.protocol.sim
    from ..plant import Plant

    fields = {f.name: f for f in dataclasses.fields(SimConfig)}
    kwargs: dict[str, Any] = {}
    sensor: dict[str, Any] = {}
    truth: dict[str, float] = {}
    for item in overrides:
        if "=" not in item:
            raise ProtocolError(f"--set needs NAME=VALUE, got {item!r}")
        name, text = (s.strip() for s in item.split("=", 1))
        value: Any = _parse_value(text)
        if name in ("noise_mean", "noise_var", "adc_range", "adc_bits", "flicker_corner_hz"):
            sensor[name] = value
        elif name in ("m_kg", "k_n_per_m", "c_ns_per_m", "ku_n_per_v"):
            truth[name] = float(value)
        elif name in fields and name not in ("truth", "sensors"):
            kwargs[name] = value
        else:
            raise ProtocolError(f"--set {name}: not a SimConfig field (fields: {', '.join(sorted(fields))})")
    if truth:
        base = SimConfig().truth
        kwargs["truth"] = Plant(**{**dataclasses.asdict(base), **truth})
    if sensor:
        kwargs["sensors"] = {name: SensorConfig(**sensor) for name in INPUTS}
    return SimConfig(**kwargs)


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def serve(
    host: str = "127.0.0.1",
    port: int = 0,
    *,
    sim_config: SimConfig | None = None,
    loss: float = 0.0,
    reorder: float = 0.0,
    seed: int = 0,
    mode: PacingChoice = "any",
    log_path: str | os.PathLike | None = None,
    allow_remote: bool = False,
    drive_buffer_samples: int = DEFAULT_DRIVE_BUFFER_SAMPLES,
    log_samples: int = DEFAULT_LOG_SAMPLES,
    announce: Callable[[str], None] | None = None,
    stop_event: threading.Event | None = None,
    install_signal_handlers: bool = True,
) -> None:
    """Serve the emulated target until SIGINT/SIGTERM (or ``stop_event``).

    ``announce`` receives one line with the bound address (default: printed to stdout and
    flushed), e.g. ``acc-bench target emulator listening on udp://127.0.0.1:40123 ...``, so a
    caller that passed port 0 learns the port.
    """
    emulator = TargetEmulator(sim_config=sim_config, host=host, port=port, loss=loss, reorder=reorder, seed=seed,
                              mode=mode, log_path=log_path, allow_remote=allow_remote,
                              drive_buffer_samples=drive_buffer_samples, log_samples=log_samples)
    stop = stop_event if stop_event is not None else threading.Event()
    previous: dict[int, Any] = {}
    if install_signal_handlers and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, frame: stop.set())
    line = (f"acc-bench target emulator listening on udp://{emulator.address[0]}:{emulator.address[1]} "
            f"(fs {emulator.fs_hz:g} Hz, pacing {mode}, loss {loss:g}, reorder {reorder:g})")
    if announce is None:
        print(line, flush=True)
    else:
        announce(line)
    try:
        emulator.serve_forever(stop)
    finally:
        emulator.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m acc_bench.daq.target_emulator --port P [options]``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="acc-bench target-emulator",
                                     description="Emulated real-time target (docs/udp_protocol.md) on loopback.")
    parser.add_argument("--port", type=int, required=True, help="UDP port to listen on (0: pick a free one)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (loopback only unless --allow-remote)")
    parser.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host")
    parser.add_argument("--loss", type=float, default=0.0, help="probability of dropping each outgoing TLM block")
    parser.add_argument("--reorder", type=float, default=0.0, help="probability of sending a TLM block after the next")
    parser.add_argument("--seed", type=int, default=0, help="seed of the loss and reorder injection")
    parser.add_argument("--mode", choices=typing.get_args(PacingChoice), default="any", help="pacings offered")
    parser.add_argument("--protocol", default=None, help="protocol file whose [sim] table is the emulated bench")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override (protocol key with --protocol, else a SimConfig field); repeatable")
    parser.add_argument("--log", default=None, help="JSON-lines event log; last samples in the same name with .npz")
    parser.add_argument("--drive-buffer", type=int, default=DEFAULT_DRIVE_BUFFER_SAMPLES, help="drive buffer, frames")
    parser.add_argument("--log-samples", type=int, default=DEFAULT_LOG_SAMPLES, help="samples kept for the .npz log")
    args = parser.parse_args(argv)
    try:
        config = sim_config_from(args.protocol, args.set)
        serve(args.host, args.port, sim_config=config, loss=args.loss, reorder=args.reorder, seed=args.seed,
              mode=args.mode, log_path=args.log, allow_remote=args.allow_remote,
              drive_buffer_samples=args.drive_buffer, log_samples=args.log_samples)
    except AccBenchError as exc:
        print(f"acc-bench target-emulator: {exc}", file=sys.stderr)
        return int(exc.exit_status)
    except OSError as exc:
        print(f"acc-bench target-emulator: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 5
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
