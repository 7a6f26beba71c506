"""The simulated bench: a seeded, deterministic plant in virtual time.

Physical model (continuous time, simulated exactly with a zero-order hold on both DAC outputs)
------------------------------------------------------------------------------------------------
Shaker.  The power amplifier (second-order Butterworth low-pass at ``shaker_amplifier_hz``,
its output ``a``) drives the shaker coil, whose current lags the voltage (first order,
``shaker_electrical_hz``); the current's force moves a table on its suspension
(``shaker_suspension_hz``, ``shaker_suspension_zeta``).  With the current ``i`` in volt
equivalents, ``omega_e = 2 pi f_e``, ``omega_s = 2 pi f_s`` and ``g`` the flat-band gain:

    a''    = omega_a^2 (v_shaker - a) - sqrt(2) omega_a a'         (amplifier)
    i'     = omega_e (a - i)
    y_d''  = -omega_s^2 y_d - 2 zeta_s omega_s y_d' + g i          (base acceleration)

so ``y_d'' / v_shaker = g`` between the suspension and electrical corners, falls as ``s^2`` below
the suspension (a shaker cannot hold a DC acceleration), and has no direct feed-through: the base
acceleration is continuous and the ZOH images are attenuated.  The amplifier matters for
sampling: the DAC's staircase has images at ``fs +- f`` of relative size about ``f / fs``; an
accelerometer sampled without an anti-aliasing filter (as here) folds what survives of them back
onto ``f`` in the *base* record but not in the payload record (the payload filters them), a
spurious phase lead in the primary FRF (0.2 samples with the current lag alone, a chi-square of
3 per line in the fit).  The amplifier's roll-off (1 kHz: 28 dB at 4.95 kHz) brings it below
the noise, as a real bench's amplifier bandwidth and ADC anti-aliasing filter do.  The table is taken as much heavier
than the payload (no reaction of the payload or coil force on the base).

Payload (Eqs. 1-3 of the paper):

    m y'' = -k (y - y_d) - c (y' - y_d') + k_u u_coil

Optional unmodelled higher mode (``higher_mode_hz``).  A fraction ``mu = higher_mode_mass_ratio``
of the payload mass (a thin top plate or a cantilevered part) sits on its own spring and damper
on the rest, ``m_1 = (1 - mu) m`` carrying the spring, damper, coil and accelerometer:

    m_1 y'' = -k (y - y_d) - c (y' - y_d') - k_2 (y - y_2) - c_2 (y' - y_2') + k_u u_coil
    m_2 y_2'' = -k_2 (y_2 - y) - c_2 (y_2' - y')

with ``m_2 = mu m``, ``k_2 = m_2 omega_h^2``, ``c_2 = 2 zeta_h m_2 omega_h``.  ``higher_mode_hz``
is the mode's frequency with the main mass held still (the anti-resonance of the payload
accelerometer); the coupled resonance sits just above, near ``f_h / sqrt(1 - mu)`` when
``f_h >> f_n``.  The total mass is still ``m``, so the low-frequency behaviour (and the fitted
``k``, ``c``) is that of the SDOF truth; above the mode only ``m_1`` moves with the coil.

Sensors: ``reading = acceleration + noise_mean + white N(0, noise_var) [+ flicker]``, then the
ADC: clipped at ``+-adc_range`` (flagged as overload) and quantised to ``adc_bits``.  Flicker
noise, when ``flicker_corner_hz`` is set, adds a one-sided PSD ``S_w f_c / f`` on top of the
white PSD ``S_w = 2 noise_var / fs``: at the corner both are equal.

I/O delay: the DAC outputs act ``io_delay_samples`` samples after they are commanded.

Faults (small and tested): ``dropout_prob`` loses each packet of ``dropout_packet_samples``
input samples with that probability (NaN in every input and a ``"gap"`` event, as a host does
when a sample-index gap shows up); ``stuck_sensor`` freezes one input at its value at
``stuck_at_s``.

Randomness and virtual time: acquisition number ``j`` of a :class:`SimBench` (0, 1, ...) draws
from ``np.random.SeedSequence([seed, j])``, so every acquisition is reproducible and distinct.
Between acquisitions the bench idles with zero outputs long enough to come to rest: each
acquisition starts from rest, and depends only on the configuration, ``j`` and the drive.  The
record does not depend on the block size used to compute it (bit-identical).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from .. import lti
from ..errors import BackendError, ProtocolError
from ..plant import Plant, zoh
from .base import (
    INPUTS,
    OUTPUTS,
    UNITS,
    AbortFlag,
    Capabilities,
    ProgressCallback,
    Recording,
    check_drive,
    flag_runs,
    overload_events,
)


def _paper_plant() -> Plant:
    return Plant(m_kg=0.76, k_n_per_m=3.74e4, c_ns_per_m=9.5, ku_n_per_v=4.5)


def _positive(owner: str, name: str, value: Any, *, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        rel = ">= 0" if allow_zero else "> 0"
        raise ProtocolError(f"{owner}.{name} must be a finite number {rel}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """One accelerometer and its ADC channel.

    Parameters
    ----------
    noise_mean : mean of the sensor noise (offset), m/s^2.
    noise_var : variance of the white Gaussian noise per sample, (m/s^2)^2.
    adc_range : full-scale range, m/s^2: readings are clipped at +-adc_range.
    adc_bits : ADC resolution in bits (LSB = 2 adc_range / 2^bits), None for no quantisation.
    flicker_corner_hz : corner of an added 1/f noise (PSD equal to the white PSD there), Hz;
        None for white noise only.
    """

    noise_mean: float = 0.0
    noise_var: float = 0.0
    adc_range: float = 100.0
    adc_bits: int | None = None
    flicker_corner_hz: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.noise_mean, (int, float)) and math.isfinite(self.noise_mean)):
            raise ProtocolError(f"SensorConfig.noise_mean must be a finite number, got {self.noise_mean!r}")
        _positive("SensorConfig", "noise_var", self.noise_var, allow_zero=True)
        _positive("SensorConfig", "adc_range", self.adc_range)
        if self.adc_bits is not None and not (
            isinstance(self.adc_bits, int) and not isinstance(self.adc_bits, bool) and 2 <= self.adc_bits <= 32
        ):
            raise ProtocolError(f"SensorConfig.adc_bits must be an int in 2-32 or None, got {self.adc_bits!r}")
        if self.flicker_corner_hz is not None:
            _positive("SensorConfig", "flicker_corner_hz", self.flicker_corner_hz)

    @property
    def lsb(self) -> float | None:
        """Quantisation step, m/s^2 (None without quantisation)."""
        return None if self.adc_bits is None else 2.0 * self.adc_range / 2**self.adc_bits


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Everything the simulated bench is (the protocol's ``[sim]`` table).

    Parameters
    ----------
    truth : the true payload (m, k, c, k_u).
    fs_hz : sample rate of every channel, Hz.
    seed : root seed (>= 0) of every random draw.
    shaker_gain_mps2_per_v : base acceleration per volt in the flat band, (m/s^2)/V.
    shaker_suspension_hz, shaker_suspension_zeta : table suspension mode.
    shaker_electrical_hz : corner of the current lag, Hz.
    shaker_amplifier_hz : corner of the amplifier's second-order Butterworth roll-off, Hz
        (None: an ideal amplifier).
    higher_mode_hz, higher_mode_zeta, higher_mode_mass_ratio : optional unmodelled mode (see the
        module docstring); None for none.
    sensors : input name -> :class:`SensorConfig` (missing inputs get the defaults; a mapping of
        field values is accepted in place of a SensorConfig).
    io_delay_samples : samples between commanding a DAC value and its effect.
    dac_range_v : DAC saturation, V (both outputs).
    dropout_prob : probability that a packet of ``dropout_packet_samples`` input samples is lost.
    dropout_packet_samples : samples per packet for ``dropout_prob``.
    stuck_sensor : input name that freezes at ``stuck_at_s`` (None for none).
    stuck_at_s : time into each acquisition at which ``stuck_sensor`` freezes, s.
    block_s : length of the blocks ``playrec`` works in (abort and progress granularity), s.
    pace : 0 (default) runs as fast as possible in virtual time; ``pace > 0`` paces the blocks
        so that virtual time runs ``pace`` times as fast as wall-clock time (1: real time), for
        demos and for tests that interrupt an acquisition.  The data do not depend on it.
    """

    truth: Plant = dataclasses.field(default_factory=_paper_plant)
    fs_hz: float = 5000.0
    seed: int = 0
    shaker_gain_mps2_per_v: float = 2.0
    shaker_suspension_hz: float = 3.0
    shaker_suspension_zeta: float = 0.2
    shaker_electrical_hz: float = 2000.0
    shaker_amplifier_hz: float | None = 1000.0
    higher_mode_hz: float | None = None
    higher_mode_zeta: float = 0.02
    higher_mode_mass_ratio: float = 0.05
    sensors: dict[str, SensorConfig] = dataclasses.field(default_factory=dict)
    io_delay_samples: int = 0
    dac_range_v: float = 10.0
    dropout_prob: float = 0.0
    dropout_packet_samples: int = 50
    stuck_sensor: str | None = None
    stuck_at_s: float = 0.0
    block_s: float = 0.1
    pace: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.truth, Plant):
            raise ProtocolError(f"SimConfig.truth must be a plant.Plant, got {type(self.truth).__name__}")
        _positive("SimConfig", "fs_hz", self.fs_hz)
        if not (isinstance(self.seed, (int, np.integer)) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ProtocolError(f"SimConfig.seed must be an int >= 0, got {self.seed!r}")
        for name in ("shaker_gain_mps2_per_v", "shaker_suspension_hz", "shaker_suspension_zeta",
                     "shaker_electrical_hz", "higher_mode_zeta", "dac_range_v", "block_s"):
            _positive("SimConfig", name, getattr(self, name))
        if self.higher_mode_hz is not None:
            _positive("SimConfig", "higher_mode_hz", self.higher_mode_hz)
        if self.shaker_amplifier_hz is not None:
            _positive("SimConfig", "shaker_amplifier_hz", self.shaker_amplifier_hz)
        if not (isinstance(self.higher_mode_mass_ratio, (int, float)) and 0 < self.higher_mode_mass_ratio < 0.5):
            raise ProtocolError(
                f"SimConfig.higher_mode_mass_ratio must be in (0, 0.5), got {self.higher_mode_mass_ratio!r}"
            )
        for name in ("io_delay_samples", "dropout_packet_samples"):
            value = getattr(self, name)
            low = 0 if name == "io_delay_samples" else 1
            if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= low):
                raise ProtocolError(f"SimConfig.{name} must be an int >= {low}, got {value!r}")
        if not (isinstance(self.dropout_prob, (int, float)) and 0 <= self.dropout_prob < 1):
            raise ProtocolError(f"SimConfig.dropout_prob must be in [0, 1), got {self.dropout_prob!r}")
        if self.stuck_sensor is not None and self.stuck_sensor not in INPUTS:
            raise ProtocolError(f"SimConfig.stuck_sensor must be one of {list(INPUTS)} or None, got {self.stuck_sensor!r}")
        _positive("SimConfig", "stuck_at_s", self.stuck_at_s, allow_zero=True)
        _positive("SimConfig", "pace", self.pace, allow_zero=True)
        if not isinstance(self.sensors, Mapping):
            raise ProtocolError(f"SimConfig.sensors must be a mapping of input name -> SensorConfig, got {self.sensors!r}")
        sensors = {}
        for name, sc in self.sensors.items():
            if name not in INPUTS:
                raise ProtocolError(f"SimConfig.sensors has unknown input {name!r}; inputs are {list(INPUTS)}")
            if isinstance(sc, Mapping):
                try:
                    sc = SensorConfig(**sc)
                except TypeError as exc:
                    raise ProtocolError(f"SimConfig.sensors[{name!r}]: {exc}") from exc
            if not isinstance(sc, SensorConfig):
                raise ProtocolError(f"SimConfig.sensors[{name!r}] must be a SensorConfig, got {sc!r}")
            sensors[name] = sc
        for name in INPUTS:
            sensors.setdefault(name, SensorConfig())
        object.__setattr__(self, "sensors", sensors)

    @property
    def block_samples(self) -> int:
        return max(1, int(round(self.block_s * self.fs_hz)))


class StateSpaceModel(NamedTuple):
    """A state-space model with named signals: ``(A, B, C, D, states, inputs, outputs)``.

    Continuous: ``x' = A x + B u``; discrete: ``x[k+1] = A x[k] + B u[k]``; both
    ``y = C x + D u`` (inputs in volts, outputs in m/s^2).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def augmented_model(config: SimConfig) -> StateSpaceModel:
    """The augmented continuous model of the bench (see the module docstring).

    Returns a :class:`StateSpaceModel` with states ``[shaker_current_v, base_disp_m,
    base_vel_mps, payload_disp_m, payload_vel_mps (, mode_disp_m, mode_vel_mps)
    (, shaker_amp_v, shaker_amp_rate_v_per_s)]``, inputs
    ``[shaker_v, coil_v]`` and noise-free outputs ``[base_acc, payload_acc]`` in m/s^2.
    """
    p = config.truth
    we = 2 * math.pi * config.shaker_electrical_hz
    ws = 2 * math.pi * config.shaker_suspension_hz
    zs = config.shaker_suspension_zeta
    g = config.shaker_gain_mps2_per_v
    m, k, c, ku = p.m_kg, p.k_n_per_m, p.c_ns_per_m, p.ku_n_per_v
    higher = config.higher_mode_hz is not None
    amp = config.shaker_amplifier_hz is not None
    n = (7 if higher else 5) + (2 if amp else 0)
    I, YD, VD, Y, V, Y2, V2 = range(7)
    A1, A2 = n - 2, n - 1  # amplifier output and its derivative, last so the others keep their index
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    # i' = omega_e (a - i), a = v_shaker without the amplifier
    A[I, I] = -we
    if amp:
        wa = 2 * math.pi * config.shaker_amplifier_hz
        # a' = a_dot ;  a_dot' = omega_a^2 (v_shaker - a) - sqrt(2) omega_a a_dot
        A[A1, A2] = 1.0
        A[A2, A1] = -wa**2
        A[A2, A2] = -math.sqrt(2) * wa
        B[A2, 0] = wa**2
        A[I, A1] = we
    else:
        B[I, 0] = we
    # y_d' = v_d ;  v_d' = -omega_s^2 y_d - 2 zeta_s omega_s v_d + g i
    A[YD, VD] = 1.0
    A[VD, YD] = -ws**2
    A[VD, VD] = -2 * zs * ws
    A[VD, I] = g
    # m_1 v' = -k (y - y_d) - c (v - v_d) [- k_2 (y - y_2) - c_2 (v - v_2)] + k_u u
    m1 = m * (1 - config.higher_mode_mass_ratio) if higher else m
    A[Y, V] = 1.0
    A[V, Y] = -k / m1
    A[V, V] = -c / m1
    A[V, YD] = k / m1
    A[V, VD] = c / m1
    B[V, 1] = ku / m1
    if higher:
        m2 = m * config.higher_mode_mass_ratio
        wh = 2 * math.pi * config.higher_mode_hz
        k2 = m2 * wh**2
        c2 = 2 * config.higher_mode_zeta * m2 * wh
        A[V, Y] -= k2 / m1
        A[V, V] -= c2 / m1
        A[V, Y2] = k2 / m1
        A[V, V2] = c2 / m1
        # m_2 v_2' = -k_2 (y_2 - y) - c_2 (v_2 - v)
        A[Y2, V2] = 1.0
        A[V2, Y2] = -k2 / m2
        A[V2, V2] = -c2 / m2
        A[V2, Y] = k2 / m2
        A[V2, V] = c2 / m2
    # outputs: the accelerations are the rows of v_d' and v'
    C = np.vstack([A[VD], A[V]])
    D = np.vstack([B[VD], B[V]])
    states = ("shaker_current_v", "base_disp_m", "base_vel_mps", "payload_disp_m", "payload_vel_mps")
    if higher:
        states += ("mode_disp_m", "mode_vel_mps")
    if amp:
        states += ("shaker_amp_v", "shaker_amp_rate_v_per_s")
    return StateSpaceModel(A, B, C, D, states, ("shaker_v", "coil_v"), INPUTS)


class SimBench:
    """The simulated bench, a :class:`~acc_bench.daq.base.Backend`.

    Parameters
    ----------
    config : the bench (see :class:`SimConfig`).
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        self._model = augmented_model(self.config)
        Ad, Bd = zoh(self._model.A, self._model.B, 1.0 / self.config.fs_hz)
        self._discrete = StateSpaceModel(Ad, Bd, self._model.C, self._model.D, self._model.states,
                                         self._model.inputs, self._model.outputs)
        self._opened = False
        self._closed = False
        self._acquisition = 0
        self._sample_clock = 0
        self.held_outputs_v = {name: 0.0 for name in OUTPUTS}
        self.zero_calls = 0

    # ------------------------------------------------------------------ models
    def continuous_model(self) -> StateSpaceModel:
        """The augmented continuous plant: (A, B, C, D, states, inputs, outputs), see :func:`augmented_model`."""
        return self._model

    def discrete_model(self) -> StateSpaceModel:
        """The ZOH discretisation at ``fs_hz``: ``x[k+1] = A_d x[k] + B_d u[k]``, ``y[k] = C x[k] + D u[k]``.

        ``u[k]`` is the DAC value acting during sample k (``io_delay_samples`` after it was
        commanded); returned in the same 7-tuple form as :meth:`continuous_model`.
        """
        return self._discrete

    def truth_dict(self) -> dict[str, Any]:
        """The truth for the run file (JSON-serialisable; never shown to the estimators)."""
        cfg = self.config
        out: dict[str, Any] = dict(cfg.truth.as_dict())
        out["fn_hz"] = cfg.truth.fn_hz
        out["zeta"] = cfg.truth.zeta
        for f in dataclasses.fields(cfg):
            if f.name in ("truth", "sensors"):
                continue
            out[f.name] = getattr(cfg, f.name)
        out["sensors"] = {name: dataclasses.asdict(sc) for name, sc in cfg.sensors.items()}
        return out

    # ------------------------------------------------------------------ Backend protocol
    def open(self) -> Capabilities:
        if self._closed:
            raise BackendError("sim backend was closed; create a new SimBench")
        self._opened = True
        cfg = self.config
        return Capabilities(
            hardware_timed=True,
            shared_clock=True,
            dc_output=True,
            io_latency_samples=int(cfg.io_delay_samples),
            closed_loop="none",
            deterministic=True,
            inputs=INPUTS,
            outputs=OUTPUTS,
            input_range={name: float(cfg.sensors[name].adc_range) for name in INPUTS},
            output_range_v={name: float(cfg.dac_range_v) for name in OUTPUTS},
            iepe=True,
            ac_coupled=False,
            fs_hz=float(cfg.fs_hz),
        )

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError("sim backend is closed")
        if not self._opened:
            raise BackendError("sim backend is not open: call open() first")

    def playrec(
        self,
        drive: Mapping[str, np.ndarray],
        *,
        progress: ProgressCallback | None = None,
        abort_event: AbortFlag | None = None,
    ) -> Recording:
        """Play ``drive`` (output -> volts, shape (n_samples,)) and record both accelerometers.

        Works in blocks of ``config.block_s``; ``abort_event`` is checked before each block, and
        once set the samples done so far are returned with ``status="aborted"``.
        """
        self._check_open()
        cfg = self.config
        fs = cfg.fs_hz
        cmd = check_drive(drive, OUTPUTS)
        n_total = len(cmd[OUTPUTS[0]])
        acq = self._acquisition
        self._acquisition += 1
        start_index = self._sample_clock

        # DAC saturation: what the converters really put out
        dac = {name: np.clip(cmd[name], -cfg.dac_range_v, cfg.dac_range_v) for name in OUTPUTS}
        u_all = np.column_stack([dac[name] for name in OUTPUTS])

        noise, lost = self._draw_randomness(acq, n_total)
        sim = lti.LtiSimulator(self._discrete.A, self._discrete.B, self._discrete.C, self._discrete.D)
        d = int(cfg.io_delay_samples)
        pending = np.zeros((d, 2))
        channels = {name: np.empty(n_total) for name in INPUTS}
        overload = {name: np.zeros(n_total, dtype=bool) for name in INPUTS}
        k_stuck = int(round(cfg.stuck_at_s * fs))
        stuck_value: float | None = None
        block = cfg.block_samples
        done = 0
        status = "complete"
        events: list[dict] = []
        t_start = time.monotonic()
        while done < n_total:
            if abort_event is not None and abort_event.is_set():
                status = "aborted"
                break
            stop = min(done + block, n_total)
            # DAC values act io_delay_samples late: u_eff[k] = dac[k - d]
            ext = np.concatenate([pending, u_all[done:stop]])
            u_eff, pending = ext[: stop - done], ext[stop - done:]
            y = sim.run(u_eff)
            for j, name in enumerate(INPUTS):
                sc = cfg.sensors[name]
                x = y[:, j] + sc.noise_mean + noise[name][done:stop]
                if cfg.stuck_sensor == name and stop > k_stuck:
                    i0 = max(k_stuck - done, 0)
                    if stuck_value is None:
                        stuck_value = float(x[i0])
                    x[i0:] = stuck_value
                over = np.abs(x) >= sc.adc_range
                x = np.clip(x, -sc.adc_range, sc.adc_range)
                if sc.lsb is not None:
                    half = 2 ** (sc.adc_bits - 1)
                    x = np.clip(np.round(x / sc.lsb), -half, half - 1) * sc.lsb
                if lost is not None:
                    x[lost[done:stop]] = np.nan
                channels[name][done:stop] = x
                overload[name][done:stop] = over
            done = stop
            if progress is not None:
                progress(done, n_total)
            if cfg.pace > 0:
                ahead = done / fs / cfg.pace - (time.monotonic() - t_start)
                if ahead > 0:
                    time.sleep(ahead)

        channels = {name: arr[:done] for name, arr in channels.items()}
        overload = {name: arr[:done] for name, arr in overload.items()}
        played = {name: dac[name][:done].copy() for name in OUTPUTS}
        events += overload_events(overload, {n: cfg.sensors[n].adc_range for n in INPUTS}, fs, offset=start_index)
        events += self._saturation_events(cmd, done, start_index)
        if lost is not None:
            merge = 1
            for a, b, _ in flag_runs(lost[:done], merge_gap=merge):
                events.append({"sample": start_index + a, "kind": "gap",
                               "detail": f"inputs lost in samples [{start_index + a}, {start_index + b}) (injected dropout)"})
        if status == "aborted":
            events.append({"sample": start_index + done, "kind": "abort",
                           "detail": f"aborted after {done} of {n_total} samples"})
        events.sort(key=lambda ev: ev["sample"])
        if done:
            self.held_outputs_v = {name: float(played[name][-1]) for name in OUTPUTS}
        self._sample_clock += done
        return Recording(
            fs_hz=float(fs),
            channels=channels,
            drive=played,
            units=dict(UNITS),
            status=status,
            events=events,
            overload=overload,
            start_index=start_index,
            n_samples=done,
            meta={"backend": "sim", "acquisition": acq, "seed": int(cfg.seed)},
        )

    def _draw_randomness(self, acq: int, n: int) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Noise per input (n,) and the lost-sample mask (or None), from SeedSequence([seed, acq])."""
        cfg = self.config
        kids = np.random.SeedSequence([int(cfg.seed), acq]).spawn(len(INPUTS) + 1)
        noise = {}
        for j, name in enumerate(INPUTS):
            sc = cfg.sensors[name]
            rng = np.random.default_rng(kids[j])
            # white draw first, so switching flicker on leaves the white part unchanged
            e = rng.standard_normal(n) * math.sqrt(sc.noise_var)
            if sc.flicker_corner_hz is not None and sc.noise_var > 0 and n > 1:
                e = e + flicker_noise(n, cfg.fs_hz, noise_var=sc.noise_var, corner_hz=sc.flicker_corner_hz, rng=rng)
            noise[name] = e
        lost = None
        if cfg.dropout_prob > 0:
            rng = np.random.default_rng(kids[len(INPUTS)])
            n_packets = -(-n // cfg.dropout_packet_samples)
            lost_packets = rng.random(n_packets) < cfg.dropout_prob
            lost = np.repeat(lost_packets, cfg.dropout_packet_samples)[:n]
        return noise, lost

    def _saturation_events(self, cmd: dict[str, np.ndarray], done: int, offset: int) -> list[dict]:
        cfg = self.config
        events = []
        merge = max(1, int(round(0.1 * cfg.fs_hz)))
        for name in OUTPUTS:
            flags = np.abs(cmd[name][:done]) > cfg.dac_range_v
            for a, b, count in flag_runs(flags, merge_gap=merge):
                events.append({"sample": offset + a, "kind": "saturation",
                               "detail": (f"{name}: {count} sample(s) beyond the DAC range +-{cfg.dac_range_v:g} V "
                                          f"in samples [{offset + a}, {offset + b}), clipped")})
        return events

    def load_controller(self, design: Any) -> None:
        raise BackendError("the sim backend declares closed_loop='none': closed-loop runs use acc_bench.closedloop")

    def run_closed_loop(self, disturbance: Mapping[str, np.ndarray], **options: Any) -> Recording:
        raise BackendError("the sim backend declares closed_loop='none': closed-loop runs use acc_bench.closedloop")

    def zero_outputs(self) -> None:
        """Set both DAC outputs to 0 V (idempotent, never raises)."""
        self.held_outputs_v = {name: 0.0 for name in OUTPUTS}
        self.zero_calls += 1

    def close(self) -> None:
        self.zero_outputs()
        self._closed = True


def flicker_noise(n: int, fs_hz: float, *, noise_var: float, corner_hz: float, rng: np.random.Generator) -> np.ndarray:
    """1/f noise whose one-sided PSD is ``(2 noise_var / fs_hz) corner_hz / f``, shape (n,).

    White Gaussian noise shaped in the frequency domain by ``sqrt(corner_hz / f)`` (the DC line
    set to zero), so at ``f = corner_hz`` it equals the PSD of white noise of variance
    ``noise_var``.
    """
    e = rng.standard_normal(n)
    E = np.fft.rfft(e)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    shape = np.zeros_like(f)
    shape[1:] = np.sqrt(corner_hz / f[1:])
    return np.fft.irfft(E * shape, n=n) * math.sqrt(noise_var)
