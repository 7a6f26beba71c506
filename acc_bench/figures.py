"""The paper's figures and the reproduction table, from simulation (``make paper-figures``).

``python -m acc_bench.figures --out figures [--fast] [--seed N]`` computes, on the simulated
bench, the paper's Figures 3, 4, 6, 8, 9, 10 and 11, a robustness figure beyond the paper, and a
reproduction table (``reproduction.md`` and ``reproduction.csv``) with one row per number or
qualitative claim of the paper: the paper's value, ours (computed by this run), agree or differ
by a stated criterion, and for every difference its mechanism with a number.

Two benches, both with the paper's identified parameters as the truth (``PAPER_PLANT``: m =
0.76 kg, k = 3.74e4 N/m, c = 9.5 N s/m, k_u = 4.5 N/V), 5 kHz, one sample of I/O delay and the
paper's accelerometer noise (mean -0.0056 m/s^2, variance 0.0057 (m/s^2)^2) on both sensors:

* the *simulation* bench (Figures 3, 4, 6 and the robustness figure): exactly the SDOF model,
  as the paper's Simulink model of Sec. 4;
* the *experiment* bench (Figures 8-11): the same plus an unmodelled higher mode, as the
  paper's thin plate and beam rig had (Sec. 5.2).  We put 5 % of the payload mass (38 g, a
  thin top plate) on its own spring at ``HIGHER_MODE_HZ`` = 220 Hz with 2 % damping (a bolted
  plate): 6.2 times the 35 Hz suspension mode, so it sits outside the paper's 10-100 Hz
  identification and evaluation band (the fit cannot see it directly) but inside the
  bandwidth of the velocity feedback, whose loop gain it changes.  Figure 8 sweeps the
  identification to 400 Hz (the fit stays on 10-100 Hz) to show the extra resonance and
  anti-resonance (that sweep at 2 V: above 100 Hz the payload response is near the noise); Figure
  11(b) shows the closed loops with and without the mode.

Everything the table reports is computed here: the paper's values are the only typed numbers
(``PAPER``).  ``--fast`` runs shorter sweeps and records and fewer robustness points and seeds;
it produces the same figures and rows.

The computation returns frozen records (:class:`PaperResults`); :mod:`acc_bench.plots.paper`
draws them; :func:`write_outputs` saves PNG and PDF files and the table.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
import scipy.stats

from . import closedloop as cl
from . import evaluate as ev
from . import identify
from . import protocol as protocol_mod
from . import runfile as rf
from .daq.sim import SimBench, SimConfig
from .frf import db
from .errors import AccBenchError, DataError, DesignError, UnstableError
from .fit import FitResult, model_band
from .frf import FRF
from .lti import simulate_lti
from .noise import NoiseStats, characterise_noise
from .plant import Plant
from .signals import Excitation, log_sweep
from .synthesis import PAPER_Q_KF, PAPER_R, Design, LQRDesign, design_from_plant
from .synthesize import design_kwargs

#: The paper's identified plant (Sec. 5.2): the truth of both simulated benches.
PAPER_PLANT = Plant(m_kg=0.76, k_n_per_m=3.74e4, c_ns_per_m=9.5, ku_n_per_v=4.5)

#: The paper's numbers (the only typed-in values of the table; EQUATIONS.md "Numbers").
PAPER: dict[str, float] = {
    "k_n_per_m": 3.74e4, "c_ns_per_m": 9.5, "ku_n_per_v": 4.5, "fn_hz": 35.0,
    "k1": 0.06, "k2": 29.58, "noise_mean": -0.0056, "noise_var": 0.0057,
    "alpha_hz": 2.0, "reduction_proposed_db": 40.5, "reduction_model_based_db": 37.0,
    "reduction_gain_db": 3.5, "improvement_30_65_db": 5.0, "luenberger_error_at_10_pct": 10.0,
    "q_sim_high": 1e-3, "q_sim_low": 1e-6, "q_experiment": PAPER_Q_KF,
}

#: The experiment bench's unmodelled mode (module docstring).
HIGHER_MODE_HZ = 220.0
HIGHER_MODE_ZETA = 0.02
HIGHER_MODE_MASS_RATIO = 0.05
#: Band of the Figure 8 identification sweeps on the experiment bench, Hz (the fit keeps 10-100).
IDENT_WIDE_STOP_HZ = 400.0
#: The measured-minus-fit excess of Figure 8 is sought on lines within this multiple of the mode
#: frequency (where we put the mode) whose coherence is at least EXCESS_COHERENCE_MIN.
EXCESS_WINDOW = (0.8, 1.25)
EXCESS_COHERENCE_MIN = 0.5
#: Shaker amplitude of the wide (10-400 Hz) primary identification sweep, V (safety limit 5 V).
IDENT_WIDE_AMPLITUDE_V = 2.0
#: The paper's model-error cases (k and c of the design model scaled by 1 - e).
FF_ERRORS = (0.0, 0.01, 0.1, 0.2)
ACC_ERRORS = (0.0, 0.2)
#: Kalman q of the paper's simulations (Sec. 4.2, 4.3).
SIM_Q = (1e-3, 1e-6)
#: A model-weighted Kalman q (beyond the paper) drawn in Figure 10 to show what filtering needs.
FILTERING_Q = 1e-14
#: The coil limit of the evaluations, V (the bench's DAC range).
U_MAX_V = 10.0

DEFAULT_PROTOCOL = Path(__file__).resolve().parent.parent / "protocols" / "paper_bench.toml"


# =============================================================================== settings
@dataclasses.dataclass(frozen=True)
class Settings:
    """Lengths of the sweeps and records (the full and ``--fast`` variants differ only here).

    Attributes
    ----------
    name : "full" or "fast".
    sweep_period_s, sweep_periods : the simulation figures' periodic log sweep (10-100 Hz,
        1 V on the shaker), one period and the number of periods (the first is dropped).
    experiment_period_s, experiment_periods : the Figure 11 sweep's period (s) and periods.
    identify_overrides : protocol ``--set`` overrides shortening the identification.
    estimator_duration_s : record of the Figure 4 estimator study, s.
    kalman_duration_s : record of the Figure 10 traces, s.
    robust_errors : model errors of the robustness figure (k and c scaled by 1 + e).
    robust_seeds : noise seeds per error.
    robust_period_s, robust_periods : the robustness sweep.
    wide_grid_points : points of the analytic 0.5-100 Hz feedforward curves.
    """

    name: str
    sweep_period_s: float
    sweep_periods: int
    experiment_period_s: float
    experiment_periods: int
    identify_overrides: tuple[str, ...]
    estimator_duration_s: float
    kalman_duration_s: float
    robust_errors: tuple[float, ...]
    robust_seeds: int
    robust_period_s: float
    robust_periods: int
    wide_grid_points: int


FULL = Settings(
    name="full", sweep_period_s=4.0, sweep_periods=6, experiment_period_s=2.0, experiment_periods=16,
    identify_overrides=(), estimator_duration_s=2.0, kalman_duration_s=1.0,
    robust_errors=tuple(np.round(np.linspace(-0.3, 0.3, 13), 10)), robust_seeds=5,
    robust_period_s=2.0, robust_periods=4, wide_grid_points=800,
)
FAST = Settings(
    name="fast", sweep_period_s=2.0, sweep_periods=3, experiment_period_s=2.0, experiment_periods=4,
    identify_overrides=("identify.primary.period_s=2.0", "identify.primary.n_periods=6",
                        "identify.secondary.n_periods=6", "identify.noise.duration_s=5.0"),
    estimator_duration_s=1.0, kalman_duration_s=0.6,
    robust_errors=(-0.3, -0.15, 0.0, 0.15, 0.3), robust_seeds=2, robust_period_s=2.0, robust_periods=3,
    wide_grid_points=300,
)


def _pinned_overrides(seed: int) -> list[str]:
    """Protocol overrides fixing the paper's truth, rate, delay and noise (whatever the file says)."""
    t = PAPER_PLANT
    out = ["bench.fs_hz=5000.0", f"bench.m_kg={t.m_kg!r}", f"sim.seed={int(seed)}",
           f"sim.truth.m_kg={t.m_kg!r}", f"sim.truth.k_n_per_m={t.k_n_per_m!r}",
           f"sim.truth.c_ns_per_m={t.c_ns_per_m!r}", f"sim.truth.ku_n_per_v={t.ku_n_per_v!r}",
           "sim.io_delay_samples=1", f"sim.sensors.noise_mean={PAPER['noise_mean']!r}",
           f"sim.sensors.noise_var={PAPER['noise_var']!r}"]
    for ch in ("base_acc", "payload_acc"):
        out += [f"sim.sensors.{ch}.noise_mean={PAPER['noise_mean']!r}",
                f"sim.sensors.{ch}.noise_var={PAPER['noise_var']!r}"]
    return out


def _mode_overrides() -> list[str]:
    return [f"sim.higher_mode.hz={HIGHER_MODE_HZ!r}", f"sim.higher_mode.zeta={HIGHER_MODE_ZETA!r}",
            f"sim.higher_mode.mass_ratio={HIGHER_MODE_MASS_RATIO!r}"]


# =============================================================================== records
@dataclasses.dataclass(frozen=True)
class FeedforwardFigure:
    """Figure 3: feedforward only under model error, with and without noise.

    Attributes
    ----------
    study : passive and feedforward per model error (0, 1, 10, 20 %) and noise (off, on).
    wide_freq_hz : (n,) 0.5-100 Hz grid of the analytic panel, Hz.
    wide_T : label -> complex (n,) predicted (linear, noise-free) transmissibility.
    alpha_hz : label -> weak-integrator corner alpha / 2 pi, Hz (feedforward labels only).
    onset_hz : label -> lowest frequency above which |T| < 1 up to 100 Hz, Hz.
    """

    study: ev.UncertaintyStudy
    wide_freq_hz: np.ndarray
    wide_T: dict[str, np.ndarray]
    alpha_hz: dict[str, float]
    onset_hz: dict[str, float]


@dataclasses.dataclass(frozen=True)
class IdentificationFigure:
    """Figure 8: identified FRFs of the experiment bench and the SDOF fits.

    Attributes
    ----------
    primary, secondary : the FRFs (lines up to ``IDENT_WIDE_STOP_HZ``).
    primary_used, secondary_used : (n_lines,) bool lines drawn as measured (excited, not flagged).
    fit : the joint fit (10-100 Hz).
    fit_freq_hz : (m,) dense grid, Hz; ``fit_primary``, ``fit_secondary`` complex (m,) fitted models.
    fit_primary_lo, fit_primary_hi, fit_secondary_lo, fit_secondary_hi : (m,) 95 % magnitude bands.
    band_hz : the fitted band.
    higher_mode_hz : the mode's anti-resonance (payload held), Hz; ``coupled_mode_hz`` its resonance.
    excess_db, excess_hz : largest measured-minus-fit |H| of the primary channel (dB) within
        ``EXCESS_WINDOW`` times the mode frequency on lines with coherence >= ``EXCESS_COHERENCE_MIN``,
        and where.
    excess_secondary_db, excess_secondary_hz : the same for the secondary channel.
    """

    primary: FRF
    secondary: FRF
    primary_used: np.ndarray
    secondary_used: np.ndarray
    fit: FitResult
    fit_freq_hz: np.ndarray
    fit_primary: np.ndarray
    fit_secondary: np.ndarray
    fit_primary_lo: np.ndarray
    fit_primary_hi: np.ndarray
    fit_secondary_lo: np.ndarray
    fit_secondary_hi: np.ndarray
    band_hz: tuple[float, float]
    higher_mode_hz: float
    coupled_mode_hz: float
    excess_db: float
    excess_hz: float
    excess_secondary_db: float
    excess_secondary_hz: float


@dataclasses.dataclass(frozen=True)
class NoiseFigure:
    """Figure 9: the payload accelerometer's record at rest and its distribution.

    Attributes
    ----------
    time_s, x_mps2 : (n,) the record, s and m/s^2.
    stats : its :class:`~acc_bench.noise.NoiseStats`.
    bin_edges_mps2 : (b + 1,) histogram edges; density_per_mps2 : (b,) density, 1/(m/s^2).
    pdf_x_mps2, pdf_per_mps2 : (p,) the fitted normal density.
    paper_mean, paper_var : the paper's values (drawn for comparison).
    """

    time_s: np.ndarray
    x_mps2: np.ndarray
    stats: NoiseStats
    bin_edges_mps2: np.ndarray
    density_per_mps2: np.ndarray
    pdf_x_mps2: np.ndarray
    pdf_per_mps2: np.ndarray
    paper_mean: float
    paper_var: float


@dataclasses.dataclass(frozen=True)
class KalmanTrace:
    """One Figure 10 panel: a sine into the voice coil, the payload accelerometer and the estimates.

    Attributes
    ----------
    freq_hz : drive frequency, Hz (1 V amplitude).
    time_s : (n,) window shown, s.
    truth, measured, estimate, estimate_filtering : (n,) true, measured (noisy), Kalman estimate
        (the paper's Q) and the model-weighted Kalman estimate (``FILTERING_Q``), m/s^2.
    e_measured, e_estimate, e_filtering : Eq. 37 errors against the truth after the first 0.2 s.
    lag_deg, lag_filtering_deg : phase lag of each estimate behind the truth at ``freq_hz``, deg.
    """

    freq_hz: float
    time_s: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    estimate: np.ndarray
    estimate_filtering: np.ndarray
    e_measured: float
    e_estimate: float
    e_filtering: float
    lag_deg: float
    lag_filtering_deg: float


@dataclasses.dataclass(frozen=True)
class KalmanFigure:
    """Figure 10: the traces at 10 and 25 Hz; q and R of the two filters."""

    traces: tuple[KalmanTrace, ...]
    q: float
    q_filtering: float
    R: float
    cpc_over_r: float
    cpc_over_r_filtering: float


@dataclasses.dataclass(frozen=True)
class ExperimentFigure:
    """Figure 11: closed-loop transmissibility on the experiment bench.

    Attributes
    ----------
    evaluation : passive, feedforward, model-based and proposed ACC on the bench with the mode.
    evaluation_no_mode : the same controllers on the bench without it.
    dense_freq_hz : (m,) 10-400 Hz, Hz; ``dense_mode`` / ``dense_no_mode``: name -> complex (m,)
        predicted transmissibility with and without the mode.
    noise_rms_mps2 : name -> RMS payload acceleration driven by the sensor noise alone (m/s^2),
        from the linear closed loop (discrete H2 norm).
    """

    evaluation: ev.Evaluation
    evaluation_no_mode: ev.Evaluation
    dense_freq_hz: np.ndarray
    dense_mode: dict[str, np.ndarray]
    dense_no_mode: dict[str, np.ndarray]
    noise_rms_mps2: dict[str, float]
    higher_mode_hz: float


@dataclasses.dataclass(frozen=True)
class RobustnessFigure:
    """Beyond the paper: resonance reduction and the 30-65 Hz advantage against model error.

    Attributes
    ----------
    model_error : (m,) design model's k and c are ``(1 + e)`` times the truth's.
    seeds : (s,) noise seeds.
    reduction_model_based_db, reduction_proposed_db : (s, m) passive minus controlled |T| at
        the resonance line, dB (NaN where the loop diverged).
    improvement_30_65_db : (s, m) model-based minus proposed mean dB over 30-65 Hz.
    """

    model_error: np.ndarray
    seeds: np.ndarray
    reduction_model_based_db: np.ndarray
    reduction_proposed_db: np.ndarray
    improvement_30_65_db: np.ndarray


@dataclasses.dataclass(frozen=True)
class PaperResults:
    """Everything one run computes (the figures' records and the table's inputs)."""

    settings: Settings
    seed: int
    fig3: FeedforwardFigure
    fig4: ev.EstimatorStudy
    fig6: ev.UncertaintyStudy
    fig8: IdentificationFigure
    fig9: NoiseFigure
    fig10: KalmanFigure
    fig11: ExperimentFigure
    robustness: RobustnessFigure
    lqr_paper: LQRDesign
    design_sim: Design
    design_experiment: Design
    kalman_gains: dict[float, np.ndarray]
    analytic: dict[str, float]
    ff_onset_factor: float
    seconds: dict[str, float]


# =============================================================================== helpers
def _sweep(period_s: float, n_periods: int, fs_hz: float) -> Excitation:
    """The periodic 10-100 Hz log sweep of 1 V on the shaker (the paper's band)."""
    return log_sweep(10.0, 100.0, fs_hz=fs_hz, amplitude_v=1.0, duration_s=period_s, fade_s=0.05, n_periods=n_periods)


#: Upper end of the band in which the feedforward's isolation onset is sought, Hz (below the resonance).
ONSET_BAND_TOP_HZ = 20.0


def _onset_hz(freq_hz: np.ndarray, T: np.ndarray, *, top_hz: float = ONSET_BAND_TOP_HZ) -> float:
    """Lowest grid frequency above which |T| < 1 up to ``top_hz`` (NaN if |T| >= 1 at ``top_hz``).

    The band stops below the resonance: the claim is about where isolation starts at low
    frequency, not about the resonance's residual.
    """
    sel = freq_hz <= top_hz
    f, above = freq_hz[sel], np.abs(T[sel]) >= 1.0
    if above[-1]:
        return math.nan
    idx = np.nonzero(above)[0]
    return float(f[0] if idx.size == 0 else f[idx[-1] + 1])


def _lines(case: ev.UncertaintyCase, name: str, band: tuple[float, float] = (10.0, 100.0)) -> np.ndarray:
    """Lines of a study case the sweep drove within ``band`` (where the prediction is defined)."""
    f = case.freq_hz
    return np.isfinite(case.T_predicted[name]) & (f >= band[0]) & (f <= band[1])


def _band_meandb(case: ev.UncertaintyCase, name: str, band: tuple[float, float]) -> float:
    sel = _lines(case, name, band)
    return float(np.mean(db(case.T[name][sel])))


def noise_driven_rms(config: SimConfig, controller: Any) -> float:
    """RMS true payload acceleration driven by the two sensors' white noise alone, m/s^2.

    From the linear closed loop (:func:`acc_bench.closedloop.closed_loop_ss`, inputs
    ``[v_shaker, n_base, n_payload]``): with ``W = diag(0, var_b, var_p)``,
    ``P = A P A^T + B W B^T`` and ``rms^2 = c P c^T + d W d^T`` for the payload-true row.
    """
    if controller is None:
        return 0.0
    A, B, C, D = cl.closed_loop_ss(config, controller)
    W = np.diag([0.0, config.sensors["base_acc"].noise_var, config.sensors["payload_acc"].noise_var])
    # P = A P A^T + B W B^T
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    c, d = C[3], D[3]
    return float(math.sqrt(max(c @ P @ c + d @ W @ d, 0.0)))


def _lock_in(x: np.ndarray, f0: float, fs_hz: float) -> complex:
    t = np.arange(x.size) / fs_hz
    return complex(np.sum(x * np.exp(-2j * np.pi * f0 * t)))


# =============================================================================== the studies
def feedforward_figure(config: SimConfig, sweep: Excitation, *, rng: np.random.Generator, design_options: dict,
                       n_wide: int) -> FeedforwardFigure:
    """Figure 3 (paper Sec. 4.1) and the analytic 0.5-100 Hz curves behind the bandwidth rows."""
    study = ev.uncertainty_study(config, sweep, R=PAPER_R, rng=rng, model_errors=FF_ERRORS, noise=(False, True),
                                 q_values=(SIM_Q[0],), u_max_v=U_MAX_V, design_options=design_options,
                                 kinds=("passive", "feedforward"))
    f = np.geomspace(0.5, 100.0, int(n_wide))
    wide: dict[str, np.ndarray] = {"passive": cl.predicted_transmissibility(config, None, f)}
    alpha_hz: dict[str, float] = {}
    for a_hz in (PAPER["alpha_hz"], PAPER["alpha_hz"] / 4):
        opts = dict(design_options, alpha_rad_per_s=2 * math.pi * a_hz)
        d = design_from_plant(config.truth, fs_hz=config.fs_hz, R=PAPER_R, q=SIM_Q[0], **opts)
        cfg = ev.configurations(d, kinds=("feedforward",), u_max_v=U_MAX_V)[0]
        label = f"alpha_{a_hz:g}"
        wide[label] = cl.predicted_transmissibility(config, cfg.controller, f)
        alpha_hz[label] = a_hz
    onset = {k: _onset_hz(f, T, top_hz=100.0 if k == "passive" else ONSET_BAND_TOP_HZ) for k, T in wide.items()}
    return FeedforwardFigure(study, f, wide, alpha_hz, onset)


def identification_figure(run_path: Path, *, band_hz: tuple[float, float],
                          sweep_band_hz: tuple[float, float]) -> tuple[IdentificationFigure, NoiseFigure]:
    """Figures 8 and 9 from the identification run file.

    ``band_hz`` is the fitted band, ``sweep_band_hz`` the band the identification drives covered.
    """
    fit = identify.read_fit_result(run_path)
    prim, prim_flag = identify.read_frf_record(run_path, "primary")
    sec, sec_flag = identify.read_frf_record(run_path, "secondary")
    # the periodic estimator marks only the fitted band as excited; the sweeps drove sweep_band_hz
    lo, hi = sweep_band_hz
    f = np.geomspace(lo, hi, 1200)
    mb_p = model_band(fit, f, channel="primary")
    mb_s = model_band(fit, f, channel="secondary")

    def used(frf: FRF, flagged: np.ndarray) -> np.ndarray:
        return ~flagged & (frf.freq_hz >= lo) & (frf.freq_hz <= hi) & np.isfinite(frf.H)

    used_p, used_s = used(prim, prim_flag), used(sec, sec_flag)
    # largest excess of the measurement over the SDOF fit above the fitted band (coherent lines)
    from .fit import model_response

    def excess(frf: FRF, use: np.ndarray, channel: str) -> tuple[float, float]:
        f = frf.freq_hz
        sel = use & (f > band_hz[1]) & (f >= EXCESS_WINDOW[0] * HIGHER_MODE_HZ) & (f <= EXCESS_WINDOW[1] * HIGHER_MODE_HZ)
        sel &= frf.coherence >= EXCESS_COHERENCE_MIN
        if not sel.any():
            return math.nan, math.nan
        ex = db(frf.H[sel]) - db(model_response(fit, frf.freq_hz[sel], channel=channel))  # type: ignore[arg-type]
        i = int(np.argmax(ex))
        return float(ex[i]), float(frf.freq_hz[sel][i])

    ex_p, ex_s = excess(prim, used_p, "primary"), excess(sec, used_s, "secondary")
    mu = HIGHER_MODE_MASS_RATIO
    fig8 = IdentificationFigure(
        primary=prim, secondary=sec, primary_used=used_p, secondary_used=used_s, fit=fit, fit_freq_hz=f,
        fit_primary=mb_p.H, fit_secondary=mb_s.H, fit_primary_lo=mb_p.mag_lo, fit_primary_hi=mb_p.mag_hi,
        fit_secondary_lo=mb_s.mag_lo, fit_secondary_hi=mb_s.mag_hi, band_hz=band_hz,
        higher_mode_hz=HIGHER_MODE_HZ, coupled_mode_hz=HIGHER_MODE_HZ / math.sqrt(1 - mu),
        excess_db=ex_p[0], excess_hz=ex_p[1], excess_secondary_db=ex_s[0], excess_secondary_hz=ex_s[1])
    acq = identify.read_acq(run_path, rf.find_acq(run_path, "noise"))
    x = np.asarray(acq.channels["payload_acc"], dtype=float)
    stats = characterise_noise(x, acq.fs_hz)
    edges = np.linspace(stats.mean - 4.5 * stats.std, stats.mean + 4.5 * stats.std, 61)
    dens, edges = np.histogram(x, bins=edges, density=True)
    px = np.linspace(edges[0], edges[-1], 400)
    pdf = scipy.stats.norm.pdf(px, loc=stats.mean, scale=stats.std)
    fig9 = NoiseFigure(np.arange(x.size) / acq.fs_hz, x, stats, edges, dens, px, pdf, PAPER["noise_mean"],
                       PAPER["noise_var"])
    return fig8, fig9


def kalman_figure(config: SimConfig, design: Design, design_filtering: Design, *, rng: np.random.Generator,
                  duration_s: float) -> KalmanFigure:
    """Figure 10 (paper Sec. 5.3): 1 V sines at 10 and 25 Hz into the coil of the experiment bench.

    The coil acts ``io_delay_samples`` after it is commanded; the payload reading adds the
    sensor's mean and white noise; each filter runs open loop on the commanded volts and the
    reading (:func:`acc_bench.evaluate.run_observer`).
    """
    fs = config.fs_hz
    n = int(round(duration_s * fs))
    d = int(config.io_delay_samples)
    bench = SimBench(config).discrete_model()
    sp = config.sensors["payload_acc"]
    t = np.arange(n) / fs
    skip = int(round(0.2 * fs))
    traces = []
    for f0 in (10.0, 25.0):
        u = np.sin(2 * np.pi * f0 * t)
        u_act = np.r_[np.zeros(d), u[: n - d]]
        y, _ = simulate_lti(bench.A, bench.B, bench.C, bench.D, np.column_stack([np.zeros(n), u_act]), method="loop")
        truth = y[:, 1]
        z = truth + sp.noise_mean + rng.standard_normal(n) * math.sqrt(sp.noise_var)
        _, zh = ev.run_observer(design, "kalman", u, z)
        _, zf = ev.run_observer(design_filtering, "kalman", u, z)
        s = slice(skip, n)
        ref = _lock_in(truth[s], f0, fs)
        lag = -math.degrees(np.angle(_lock_in(zh[s], f0, fs) / ref))
        lag_f = -math.degrees(np.angle(_lock_in(zf[s], f0, fs) / ref))
        n_show = int(round(4.0 / f0 * fs))
        w = slice(n - n_show, n)
        traces.append(KalmanTrace(f0, t[w], truth[w], z[w], zh[w], zf[w], ev.normalised_error(z[s], truth[s]),
                                  ev.normalised_error(zh[s], truth[s]), ev.normalised_error(zf[s], truth[s]),
                                  lag, lag_f))

    def cpc(dsg: Design) -> float:
        Cd = dsg.observer_model()[2]
        return float((Cd @ dsg.kalman.P_prior @ Cd.T)[0, 0] / dsg.kalman.R[0, 0])

    return KalmanFigure(tuple(traces), float(np.mean(np.diag(design.kalman.Q))),
                        float(np.mean(np.diag(design_filtering.kalman.Q))), float(design.kalman.R[0, 0]),
                        cpc(design), cpc(design_filtering))


def experiment_figure(config_mode: SimConfig, config_no_mode: SimConfig, design: Design, sweep: Excitation, *,
                      rng: np.random.Generator) -> ExperimentFigure:
    """Figure 11 (paper Sec. 5.4): the four configurations on the benches with and without the mode."""
    configs = ev.configurations(design, u_max_v=U_MAX_V)
    fres = design.plant.fn_hz
    e_mode = ev.evaluate_configurations(config_mode, configs, sweep, resonance_hz=fres, noise=True, rng=rng,
                                        n_dense=2)
    e_none = ev.evaluate_configurations(config_no_mode, configs, sweep, resonance_hz=fres, noise=True, rng=rng,
                                        n_dense=2)
    f = np.geomspace(10.0, IDENT_WIDE_STOP_HZ, 900)
    dense_mode = {c.name: cl.predicted_transmissibility(config_mode, c.controller, f) for c in configs}
    dense_none = {c.name: cl.predicted_transmissibility(config_no_mode, c.controller, f) for c in configs}
    noise_rms = {c.name: noise_driven_rms(config_mode, c.controller) for c in configs}
    return ExperimentFigure(e_mode, e_none, f, dense_mode, dense_none, noise_rms, HIGHER_MODE_HZ)


def robustness_figure(config: SimConfig, sweep: Excitation, *, errors: Sequence[float], n_seeds: int, seed: int,
                      design_options: dict) -> RobustnessFigure:
    """Resonance reduction and the 30-65 Hz advantage of the proposed ACC against model error.

    For each error ``e`` the controllers are designed on the truth with k and c scaled by
    ``1 + e`` (the paper's "20 % error" is ``e = -0.2``); each seed draws new sensor noise.
    A loop that diverges (:class:`UnstableError`) or a design refused as unstable gives NaN.
    """
    errs = np.asarray(errors, dtype=float)
    seeds = np.arange(int(n_seeds))
    red_mb = np.full((seeds.size, errs.size), np.nan)
    red_pr = np.full_like(red_mb, np.nan)
    imp = np.full_like(red_mb, np.nan)
    fres = config.truth.fn_hz
    designs: list[tuple[Any, Any] | None] = []
    for e in errs:
        try:
            d = design_from_plant(config.truth.scaled(k_factor=1 + e, c_factor=1 + e), fs_hz=config.fs_hz, R=PAPER_R,
                                  q=SIM_Q[0], **design_options)
            c = ev.configurations(d, kinds=("model_based", "proposed"), u_max_v=U_MAX_V)
            designs.append((c[0], c[1]))
        except (DesignError, UnstableError):
            designs.append(None)
    for i_s in seeds:
        rng = np.random.default_rng([int(seed), 700, int(i_s)])

        def data(cfg: Any, name: str, kind: str) -> ev.TransmissibilityData:
            sw = cl.closed_loop_sweep(config, cfg, sweep, noise=True, rng=rng, method="fast", label=name)
            return ev.TransmissibilityData(name, kind, sw.frf.freq_hz, sw.frf.H, sw.frf.coherence, sw.frf.excited)

        passive = data(None, "passive", "passive")
        for j, pair in enumerate(designs):
            if pair is None:
                continue
            try:
                mb = data(pair[0].controller, "model_based", "model_based")
                pr = data(pair[1].controller, "proposed", "proposed")
            except UnstableError:
                continue
            m = {x.name: x for x in ev.compute_metrics([passive, mb, pr], resonance_hz=fres)}
            red_mb[i_s, j] = m["model_based"].reduction_resonance_db
            red_pr[i_s, j] = m["proposed"].reduction_resonance_db
            imp[i_s, j] = m["proposed"].improvement_30_65_vs_model_based_db
    return RobustnessFigure(errs, seeds, red_mb, red_pr, imp)


def analytic_checks(config: SimConfig, design: Design, *, design_options: dict) -> dict[str, float]:
    """Noise-free linear predictions on the simulation bench behind the table's explanations.

    Keys: ``ff_residual_td`` / ``ff_residual_no_td``: |T_ff / T_passive| at the resonance with
    the TD on and off (the fraction of the base force the feedforward leaves); ``wi_lead_deg``:
    the weak integrators' phase lead ``2 n atan(alpha / omega)`` at the resonance; ``hf_ff_db``,
    ``hf_mb_db``, ``hf_mb_full_db``: mean 20 log10 |T| over 65-100 Hz of feedforward, model-based
    ACC with the paper's observer input (feedback command only) and with the full input;
    ``res_mb_db``, ``res_mb_full_db``: model-based |T| at the resonance, both inputs;
    ``lf_prop_db``, ``lf_mb_db``, ``lf_mb_full_db``: mean 20 log10 |T| over 10-30 Hz.
    """
    fres = np.array([config.truth.fn_hz])
    fhf = np.geomspace(65.0, 100.0, 200)
    full = design_from_plant(design.plant, fs_hz=design.fs_hz, R=design.R, q=float(np.mean(np.diag(design.kalman.Q))),
                             **dict(design_options, observer_input="full"))
    ff_td = ev.configurations(design, kinds=("feedforward",), u_max_v=U_MAX_V)[0].controller
    ff_no = ev.configurations(design, kinds=("feedforward",), u_max_v=U_MAX_V, td_enabled=False)[0].controller
    mb = ev.configurations(design, kinds=("model_based",), u_max_v=U_MAX_V)[0].controller
    mb_full = ev.configurations(full, kinds=("model_based",), u_max_v=U_MAX_V)[0].controller
    prop = ev.configurations(design, kinds=("proposed",), u_max_v=U_MAX_V)[0].controller
    flf = np.geomspace(10.0, 30.0, 200)

    def T(ctl: Any, f: np.ndarray) -> np.ndarray:
        return cl.predicted_transmissibility(config, ctl, f)

    Tp = T(None, fres)[0]
    n_wi, alpha = design.feedforward.n, design.feedforward.alpha_rad_per_s
    return {
        "ff_residual_td": float(abs(T(ff_td, fres)[0] / Tp)),
        "ff_residual_no_td": float(abs(T(ff_no, fres)[0] / Tp)),
        "wi_lead_deg": float(math.degrees(2 * n_wi * math.atan(alpha / (2 * math.pi * fres[0])))),
        "hf_ff_db": float(np.mean(db(T(ff_td, fhf)))),
        "lf_prop_db": float(np.mean(db(T(prop, flf)))),
        "lf_mb_db": float(np.mean(db(T(mb, flf)))),
        "lf_mb_full_db": float(np.mean(db(T(mb_full, flf)))),
        "hf_mb_db": float(np.mean(db(T(mb, fhf)))),
        "hf_mb_full_db": float(np.mean(db(T(mb_full, fhf)))),
        "res_mb_db": float(db(T(mb, fres))[0]),
        "res_mb_full_db": float(db(T(mb_full, fres))[0]),
    }


def compute(settings: Settings = FULL, *, seed: int = 1, protocol_path: Path | str = DEFAULT_PROTOCOL,
            progress: Callable[[str], None] | None = None) -> PaperResults:
    """Run every study of the paper's figures and the robustness figure.

    Parameters
    ----------
    settings : :data:`FULL` or :data:`FAST`.
    seed : root of every random draw (the simulated benches' noise, the sweeps' noise).
    protocol_path : the protocol whose [design] options and [identify] excitations are used; its
        truth, rate, delay and noise are pinned to the paper's (:func:`_pinned_overrides`).
    progress : called with a short message as each stage starts.
    """
    say = progress or (lambda msg: None)
    secs: dict[str, float] = {}
    pinned = _pinned_overrides(seed)
    lp = protocol_mod.load(protocol_path, overrides=pinned)
    p = lp.protocol
    opts = design_kwargs(p.design)
    opts.pop("q", None)
    cfg_sim = dataclasses.replace(identify.sim_config(p), higher_mode_hz=None)
    fs = cfg_sim.fs_hz
    sweep = _sweep(settings.sweep_period_s, settings.sweep_periods, fs)

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        say(name)
        t0 = time.perf_counter()
        out = fn()
        secs[name] = time.perf_counter() - t0
        return out

    fig3 = timed("fig3", lambda: feedforward_figure(cfg_sim, sweep, rng=np.random.default_rng([seed, 3]),
                                                     design_options=opts, n_wide=settings.wide_grid_points))
    sp = cfg_sim.sensors["payload_acc"]
    fig4 = timed("fig4", lambda: ev.estimator_study(cfg_sim, rng=np.random.default_rng([seed, 4]), R=PAPER_R,
                                                    q_values=(SIM_Q[1], SIM_Q[0]), noise_var=sp.noise_var,
                                                    noise_mean=sp.noise_mean, duration_s=settings.estimator_duration_s,
                                                    design_options=opts))
    fig6 = timed("fig6", lambda: ev.uncertainty_study(cfg_sim, sweep, R=PAPER_R, rng=np.random.default_rng([seed, 6]),
                                                      model_errors=ACC_ERRORS, noise=(False, True), q_values=SIM_Q,
                                                      u_max_v=U_MAX_V, design_options=opts))

    # ---- the experiment bench: identify (Fig. 8, 9), then design on the identified model
    wide = [f"identify.primary.f_stop_hz={IDENT_WIDE_STOP_HZ!r}", f"identify.secondary.f_stop_hz={IDENT_WIDE_STOP_HZ!r}",
            f"identify.primary.amplitude_v={IDENT_WIDE_AMPLITUDE_V!r}", "identify.fit.band_hz=[10.0, 100.0]"]
    lp_exp = protocol_mod.load(protocol_path, overrides=pinned + _mode_overrides() + wide
                               + list(settings.identify_overrides))
    band = tuple(float(v) for v in lp_exp.protocol.identify.fit.band_hz)

    def run_ident() -> tuple[IdentificationFigure, NoiseFigure]:
        with tempfile.TemporaryDirectory(prefix="acc_bench_figures_") as tmp:
            run = Path(tmp) / "experiment.h5"
            identify.run_identify(lp_exp, run, force=True, command="figures")
            return identification_figure(run, band_hz=band,  # type: ignore[arg-type]
                                         sweep_band_hz=(10.0, IDENT_WIDE_STOP_HZ))

    fig8, fig9 = timed("fig8+9 (identify)", run_ident)
    cfg_exp = identify.sim_config(lp_exp.protocol)
    cfg_exp_none = dataclasses.replace(cfg_exp, higher_mode_hz=None)
    plant_id = fig8.fit.plant()
    R_id = float(fig9.stats.R)
    d_exp = design_from_plant(plant_id, fs_hz=fs, R=R_id, q=PAPER["q_experiment"], **opts)
    d_filt = design_from_plant(plant_id, fs_hz=fs, R=R_id, q=FILTERING_Q, **opts)
    fig10 = timed("fig10", lambda: kalman_figure(cfg_exp, d_exp, d_filt, rng=np.random.default_rng([seed, 10]),
                                                 duration_s=settings.kalman_duration_s))
    exp_sweep = _sweep(settings.experiment_period_s, settings.experiment_periods, fs)
    fig11 = timed("fig11", lambda: experiment_figure(cfg_exp, cfg_exp_none, d_exp, exp_sweep,
                                                     rng=np.random.default_rng([seed, 11])))
    rob_sweep = _sweep(settings.robust_period_s, settings.robust_periods, fs)
    rob = timed("robustness", lambda: robustness_figure(cfg_sim, rob_sweep, errors=settings.robust_errors,
                                                        n_seeds=settings.robust_seeds, seed=seed, design_options=opts))

    # ---- deterministic quantities of the table
    d_sim = design_from_plant(PAPER_PLANT, fs_hz=fs, R=PAPER_R, q=SIM_Q[0], **opts)
    gains = {float(q): design_from_plant(PAPER_PLANT, fs_hz=fs, R=PAPER_R, q=q, **opts).kalman.K_filter
             for q in (SIM_Q[0], SIM_Q[1], PAPER["q_experiment"])}
    analytic = timed("analytic checks", lambda: analytic_checks(cfg_sim, d_sim, design_options=opts))
    # |1 - (j/(1+j))^(2n)|: the weak integrators' residual at f = alpha / 2 pi
    n_wi = d_sim.feedforward.n
    onset_factor = float(abs(1.0 - (1j / (1.0 + 1j)) ** (2 * n_wi)))
    return PaperResults(settings=settings, seed=int(seed), fig3=fig3, fig4=fig4, fig6=fig6, fig8=fig8, fig9=fig9,
                        fig10=fig10, fig11=fig11, robustness=rob, lqr_paper=d_sim.lqr, design_sim=d_sim,
                        design_experiment=d_exp, kalman_gains=gains, analytic=analytic,
                        ff_onset_factor=onset_factor, seconds=secs)


# =============================================================================== the table
@dataclasses.dataclass(frozen=True)
class ReproRow:
    """One claim of the paper against this run.

    Attributes
    ----------
    id : short key.
    where : the paper's section or figure.
    claim : what the paper says.
    paper : the paper's value as text (a number, or the qualitative claim).
    paper_value : the paper's number (NaN for a qualitative claim).
    ours : our computed value (always finite).
    unit : unit of ``ours`` and ``paper_value``.
    agree : the verdict.
    criterion : the rule used.
    reason : for a difference its mechanism and numbers; for an agreement, context.
    noise_dependent : whether ``ours`` depends on the noise seed (False: deterministic).
    fmt : format of ``ours`` in the Markdown table.
    """

    id: str
    where: str
    claim: str
    paper: str
    paper_value: float
    ours: float
    unit: str
    agree: bool
    criterion: str
    reason: str
    noise_dependent: bool
    fmt: str = ".4g"

    @property
    def verdict(self) -> str:
        return "agree" if self.agree else "differ"

    def as_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("fmt", "agree")}
        d["verdict"] = self.verdict
        return d


def _metric(evaluation: ev.Evaluation, name: str) -> ev.ConfigurationMetrics:
    return evaluation.metric(name)


def reproduction_rows(r: PaperResults) -> tuple[ReproRow, ...]:
    """The reproduction table: one row per number or claim of the paper (module docstring)."""
    rows: list[ReproRow] = []

    def add(*args: Any, **kw: Any) -> None:
        rows.append(ReproRow(*args, **kw))

    fit = r.fig8.fit
    fd = fit.as_dict()
    mode_note = (f"The simulated truth is the paper's value; the unmodelled {HIGHER_MODE_HZ:g} Hz plate mode "
                 "(outside the fitted 10-100 Hz band, row exp_higher_mode) biases the fit by")
    for key, name, unit, fmt in (("k_n_per_m", "stiffness k", "N/m", ".5g"), ("c_ns_per_m", "damping c", "N s/m", ".4g"),
                                 ("ku_n_per_v", "actuator gain k_u", "N/V", ".4g")):
        val, se = fd[key]["value"], fd[key]["stderr"]
        true = getattr(PAPER_PLANT, key)
        rel = 100 * (val - PAPER[key]) / PAPER[key]
        add(f"ident_{key}", "Sec. 5.2, Fig. 8", f"identified {name} (fit of Eq. {4 if key != 'ku_n_per_v' else 39})",
            f"{PAPER[key]:g}", PAPER[key], val, unit, abs(rel) <= 2.0, "|ours - paper| <= 2 % of paper",
            f"{mode_note} {100 * (val - true) / true:+.2f} % ({(val - true) / se:+.0f} standard errors of {se:.2g}).",
            True, fmt)
    fn = fd["fn_hz"]["value"]
    add("fn", "Sec. 5.2, Fig. 8a", "natural frequency about 35 Hz", "about 35", PAPER["fn_hz"], fn, "Hz",
        abs(fn - PAPER["fn_hz"]) <= 1.0, "|ours - 35| <= 1 Hz",
        f"sqrt(k/m)/2pi of the fit; the truth's is {PAPER_PLANT.fn_hz:.2f} Hz.", True, ".4g")
    lqr = r.lqr_paper
    for key, val, dec in (("k1", lqr.k1, 2), ("k2", lqr.k2, 2)):
        add(f"lqr_{key}", "Sec. 4.3", f"LQR gain {key} (Q_l = diag(1000, 1000), R_l = 1)", f"{PAPER[key]:g}",
            PAPER[key], val, "V/m" if key == "k1" else "V s/m", round(val, dec) == round(PAPER[key], dec),
            f"equal when rounded to the paper's {dec} decimals",
            "continuous LQR on the voltage input B = [0, k_u/m]^T of the paper's identified plant "
            f"(deterministic); on our identified plant k2 = {r.design_experiment.lqr.k2:.2f}.", False, ".4g")
    st = r.fig9.stats
    add("noise_mean", "Sec. 5.3, Fig. 9", "accelerometer noise mean", f"{PAPER['noise_mean']:g}", PAPER["noise_mean"],
        st.mean, "m/s^2", abs(st.mean - PAPER["noise_mean"]) <= 3 * st.mean_stderr,
        "|ours - paper| <= 3 standard errors",
        f"measured from the {st.n_samples / st.fs_hz:g} s rest record (stderr {st.mean_stderr:.2g}); the simulated "
        "sensors have the paper's mean, so this checks the noise stage.", True, ".3g")
    add("noise_var", "Sec. 5.3, Fig. 9", "accelerometer noise variance", f"{PAPER['noise_var']:g}", PAPER["noise_var"],
        st.variance, "(m/s^2)^2", abs(st.variance - PAPER["noise_var"]) <= 3 * st.variance_stderr,
        "|ours - paper| <= 3 standard errors", f"stderr {st.variance_stderr:.2g}; R of the experiment's Kalman filter.",
        True, ".3g")
    add("noise_normal", "Sec. 5.3, Fig. 9", "noise approximately normal", "approximately normal", math.nan,
        st.normaltest_p, "p-value", bool(st.normal), f"D'Agostino-Pearson K^2 does not reject at {st.alpha:g}",
        f"skewness {st.skewness:+.3f}, excess kurtosis {st.excess_kurtosis:+.3f}.", True, ".3g")

    # ---- feedforward (Fig. 3)
    f3 = r.fig3
    lab_p, lab_q = "alpha_2", "alpha_0.5"
    on_p, on_q = f3.onset_hz[lab_p], f3.onset_hz[lab_q]
    add("ff_onset", "Sec. 4.1, Fig. 3", "feedforward isolates from about 2 Hz (alpha = 2*2pi rad/s)", "about 2",
        PAPER["alpha_hz"], on_p, "Hz", abs(on_p / PAPER["alpha_hz"] - 1) <= 0.5,
        f"ours within a factor 1.5 of 2 Hz (lowest f above which |T| < 1 up to {ONSET_BAND_TOP_HZ:g} Hz; linear "
        "noise-free prediction, matched model)",
        f"alpha is the corner of the compensation, not the start of isolation: the two n = 2 weak integrators "
        f"leave the residual 1 - (s/(s+alpha))^4 of the base force, whose magnitude at f = alpha/2pi is "
        f"{r.ff_onset_factor:.2f} (> 1: amplification). |T| falls below 1 only at {on_p:.1f} Hz = "
        f"{on_p / PAPER['alpha_hz']:.1f} alpha/2pi; the passive isolator does at {f3.onset_hz['passive']:.1f} Hz.",
        False, ".3g")
    i_res = int(np.argmin(np.abs(f3.wide_freq_hz - PAPER_PLANT.fn_hz)))
    t_res_p, t_res_q = (float(db(f3.wide_T[k][i_res])) for k in (lab_p, lab_q))
    an = r.analytic
    add("ff_alpha", "Sec. 3.1, 4.1", "the cut-off alpha sets where feedforward isolation starts (onset ~ alpha)",
        "onset proportional to alpha (ratio 4 for alpha 2 Hz vs 0.5 Hz)", 4.0, on_p / on_q, "ratio",
        2.5 <= on_p / on_q <= 6.0, "onset(alpha = 2 Hz) / onset(alpha = 0.5 Hz) within 2.5-6",
        f"onset {on_p:.2f} Hz at alpha = 2 Hz and {on_q:.2f} Hz at 0.5 Hz (Fig. 3c). Beyond the paper, alpha also "
        f"sets the resonance residual: |T| at {f3.wide_freq_hz[i_res]:.1f} Hz is {t_res_p:+.1f} dB with alpha = 2 Hz "
        f"and {t_res_q:+.1f} dB with 0.5 Hz, because the weak integrators' phase lead 2n atan(alpha/omega) "
        f"({an['wi_lead_deg']:.1f} deg at 2 Hz) offsets the lag of the TD, the hold and the 1-sample delay: "
        f"without the TD the residual fraction of the base force is {an['ff_residual_no_td']:.3f} instead of "
        f"{an['ff_residual_td']:.3f}.", False, ".3g")
    s3 = f3.study
    means = [s3.case(e, False).metric("feedforward").mean_db_10_100 for e in FF_ERRORS]
    mono = all(b > a for a, b in zip(means, means[1:]))
    add("ff_error_monotone", "Sec. 4.1, Fig. 3a", "larger parameter error, worse feedforward isolation",
        "monotone", math.nan, means[-1] - means[0], "dB", mono,
        "mean |T| over 10-100 Hz increases with each error step (no noise)",
        "mean |T| 10-100 Hz: " + ", ".join(f"{100 * e:g} %: {m:.1f} dB" for e, m in zip(FF_ERRORS, means))
        + "; the value is 20 % minus matched.", False, ".3g")
    d_noise = {}
    scatter = {}
    for e in (0.0, 0.2):
        on, off = s3.case(e, True), s3.case(e, False)
        sel = _lines(on, "feedforward") & _lines(off, "feedforward")
        dd = db(on.T["feedforward"][sel]) - db(off.T["feedforward"][sel])
        d_noise[e], scatter[e] = float(np.mean(dd)), float(np.sqrt(np.mean(dd**2)))
    n_avg = r.settings.sweep_periods - 1
    rms_ff = r.fig11.noise_rms_mps2.get("feedforward", math.nan)
    agree_noise = d_noise[0.0] > 0.5 and d_noise[0.0] > d_noise[0.2]
    add("ff_noise", "Sec. 4.1, Fig. 3b", "sensor noise reduces feedforward isolation, the more the more accurate the model",
        "reduction, larger for the matched model", math.nan, d_noise[0.0], "dB", agree_noise,
        "matched-model mean change (noise on - off, 10-100 Hz) > 0.5 dB and larger than at 20 % error",
        f"mean change {d_noise[0.0]:+.2f} dB matched, {d_noise[0.2]:+.2f} dB at 20 % error. The base sensor's noise "
        f"drives the payload through the feedforward ({rms_ff:.3f} m/s^2 RMS on the experiment bench), but it is "
        f"uncorrelated with the shaker sweep: our periodic FRF averages {n_avg} periods, so the noise adds scatter "
        f"({scatter[0.0]:.2f} dB RMS matched) and no bias. An amplitude ratio taken from single noisy records would "
        "be biased up where |T| is small, i.e. most for the matched model; the paper does not say how its curves "
        "were computed.", True, ".3g")
    c20 = s3.case(0.2, True)
    sel = _lines(c20, "feedforward") & _lines(c20, "passive")
    gain20 = db(c20.T["passive"][sel]) - db(c20.T["feedforward"][sel])
    add("ff_20_wideband", "Sec. 4.1, Fig. 3b", "even at 20 % error feedforward isolates over a wide band",
        "wide-band isolation", math.nan, float(np.mean(gain20)), "dB", bool(np.mean(gain20) > 3 and np.mean(gain20 > 0) > 0.9),
        "mean passive - feedforward over 10-100 Hz > 3 dB and feedforward below passive on > 90 % of lines (noise on)",
        f"feedforward below passive on {100 * np.mean(gain20 > 0):.0f} % of the lines.", True, ".3g")

    # ---- estimator study (Fig. 4)
    s4 = r.fig4
    kf_hi, kf_lo = f"kalman_q{SIM_Q[0]:.0e}", f"kalman_q{SIM_Q[1]:.0e}"
    g10, g25 = (float(abs(PAPER_PLANT.G_ua(np.array([f]))[0])) for f in (10.0, 25.0))
    m10, m25 = s4.get(10.0, 0.0, "luenberger").e_acc_measured, s4.get(25.0, 0.0, "luenberger").e_acc_measured
    add("est_meas_10_25", "Sec. 4.2, Fig. 4", "acceleration measurement error large at 10 Hz, small at 25 Hz",
        "large / small", math.nan, m10 / m25, "ratio", m10 > 2 * m25, "normalised error of the raw reading, 10 Hz > 2 x 25 Hz",
        f"{100 * m10:.1f} % at 10 Hz, {100 * m25:.1f} % at 25 Hz: the same noise against a payload response "
        f"|G_ua| = {g10:.2f} (m/s^2)/V at 10 Hz and {g25:.2f} at 25 Hz (closer to the 35 Hz resonance).", True, ".3g")
    lu10 = s4.get(25.0, 0.1, "luenberger")
    add("est_luenberger_10pct", "Sec. 4.2, Fig. 4", "Luenberger: 10 % model error gives about 10 % velocity/displacement error",
        "about 10", PAPER["luenberger_error_at_10_pct"], 100 * lu10.e_vel, "%", 5.0 <= 100 * lu10.e_vel <= 20.0,
        "velocity error at 10 % error, 25 Hz, within 5-20 %",
        f"displacement {100 * lu10.e_disp:.1f} %; at 10 Hz velocity {100 * s4.get(10.0, 0.1, 'luenberger').e_vel:.1f} %.",
        True, ".3g")
    for f0 in (10.0, 25.0):
        kf, lu = s4.get(f0, 0.2, kf_hi), s4.get(f0, 0.2, "luenberger")
        kf0, lu0 = s4.get(f0, 0.0, kf_hi), s4.get(f0, 0.0, "luenberger")
        add(f"est_kf_tolerant_{f0:g}", f"Sec. 4.2, Fig. 4{'a' if f0 == 10 else 'b'}",
            f"the KF estimates velocity more accurately than the Luenberger observer under model error ({f0:g} Hz)",
            "KF better", math.nan, 100 * kf.e_vel, "%", kf.e_vel < lu.e_vel,
            "KF velocity error < Luenberger's at 20 % error",
            f"20 % error: KF {100 * kf.e_vel:.1f} % vs Luenberger {100 * lu.e_vel:.1f} %; matched: KF "
            f"{100 * kf0.e_vel:.1f} % vs Luenberger {100 * lu0.e_vel:.1f} %. The KF follows the noisy reading: "
            f"model error raises its velocity error by only {100 * (kf.e_vel - kf0.e_vel):.1f} points (Luenberger: "
            f"{100 * (lu.e_vel - lu0.e_vel):.1f}), but it carries a noise floor set by the reading's "
            f"{100 * kf0.e_acc_measured:.1f} % error"
            + ("." if kf.e_vel < lu.e_vel else f", which at {f0:g} Hz (payload response {g10 if f0 == 10 else g25:.2f} "
               "(m/s^2)/V) already equals the Luenberger's model-error-driven error: more tolerant, not more "
               "accurate here."), True, ".3g")
    kfd, lud = s4.get(25.0, 0.2, kf_hi), s4.get(25.0, 0.2, "luenberger")
    add("est_kf_disp", "Sec. 4.2, Fig. 4", "the KF's displacement depends on the model as much as the Luenberger's",
        "as much", math.nan, 100 * kfd.e_disp, "%", 0.67 <= kfd.e_disp / lud.e_disp <= 1.5,
        "KF / Luenberger displacement error at 20 % error, 25 Hz, within 0.67-1.5",
        f"KF {100 * kfd.e_disp:.1f} %, Luenberger {100 * lud.e_disp:.1f} %: displacement is inferred from "
        "acceleration through the model's k/m.", True, ".3g")
    kq = r.kalman_gains
    k_hi, k_lo = kq[SIM_Q[0]], kq[SIM_Q[1]]
    k_rel = float(np.max(np.abs(k_hi - k_lo) / np.abs(k_hi)))
    dmax = max(abs(getattr(s4.get(f, e, kf_hi), a) - getattr(s4.get(f, e, kf_lo), a))
               for f in s4.freqs_hz for e in s4.model_errors for a in ("e_acc", "e_vel", "e_disp"))
    Cn = float(np.linalg.norm(r.design_sim.observer_model()[2]))
    add("est_q_effect", "Sec. 4.2, Fig. 4", "larger q follows the measurement, smaller q (1e-6) the model",
        "q = 1e-3 and 1e-6 differ", math.nan, 100 * dmax, "percentage points", 100 * dmax > 1.0,
        "largest difference between the q = 1e-3 and 1e-6 errors > 1 percentage point",
        f"with Q = q I on states in m and m/s, q |C|^2 = {Cn**2:.2g} q (m/s^2)^2 of predicted-acceleration "
        f"uncertainty per sample against R = {PAPER_R:g}: for q = 1e-6 it is {Cn**2 * 1e-6 / PAPER_R:.0f} R, so "
        f"both filters trust the reading completely and their gains differ by {k_rel:.1e} (relative). The "
        f"paper's q presumably weighted differently scaled states (e.g. mm, or a normalised model).", True, ".3g")
    kf6 = s4.get(10.0, 0.0, kf_lo)
    add("est_q6_matched", "Sec. 4.2, Fig. 4a", "q = 1e-6, matched model: acceleration estimate close to the truth",
        "close to the truth", math.nan, 100 * kf6.e_acc, "%", kf6.e_acc < 0.5 * kf6.e_acc_measured,
        "KF acceleration error < half the raw reading's (10 Hz, matched)",
        f"{100 * kf6.e_acc:.1f} % = the raw reading's {100 * kf6.e_acc_measured:.1f} %: the measurement-dominated "
        f"gain (row est_q_effect) returns the reading itself; filtering starts near q = 1e-12 (Fig. 10's "
        f"q = {FILTERING_Q:g} filter).", True, ".3g")

    # ---- composite control (Fig. 6)
    s6 = r.fig6
    p_hi, p_lo = f"proposed_q{SIM_Q[0]:.0e}", f"proposed_q{SIM_Q[1]:.0e}"
    c0 = s6.case(0.0, False)
    fb_gain = c0.metric(p_hi).reduction_resonance_db - c0.metric("feedforward").reduction_resonance_db
    add("acc_fb_resonance", "Sec. 4.3, Fig. 6", "adding feedback attenuates the resonance beyond feedforward",
        "attenuated", math.nan, fb_gain, "dB", fb_gain > 3.0, "proposed - feedforward reduction at resonance > 3 dB (matched, no noise)",
        f"velocity feedback adds damping: c + k_u k2 = {PAPER_PLANT.c_ns_per_m + PAPER_PLANT.ku_n_per_v * lqr.k2:.0f} N s/m "
        f"against c = {PAPER_PLANT.c_ns_per_m:g}, 20 log10 of the ratio = "
        f"{20 * math.log10(1 + PAPER_PLANT.ku_n_per_v * lqr.k2 / PAPER_PLANT.c_ns_per_m):.1f} dB.", False, ".3g")
    diffs = {(e, nz): s6.case(e, nz).metric(p_hi).reduction_resonance_db - s6.case(e, nz).metric("model_based").reduction_resonance_db
             for e in ACC_ERRORS for nz in (False, True)}
    dq = max(abs(s6.case(e, False).metric(p_hi).reduction_resonance_db - s6.case(e, False).metric(p_lo).reduction_resonance_db)
             for e in ACC_ERRORS)
    dq_noise = max(abs(s6.case(e, True).metric(p_hi).reduction_resonance_db - s6.case(e, True).metric(p_lo).reduction_resonance_db)
                   for e in ACC_ERRORS)
    worst_case = min(diffs, key=diffs.get)
    add("acc_prop_vs_mb", "Sec. 4.3, Fig. 6", "the proposed ACC reduces the resonance more than the model-based ACC",
        "more, in all four cases", math.nan, min(diffs.values()), "dB", min(diffs.values()) > 0,
        "proposed (q = 1e-3) - model-based reduction > 0 in all four panels (value: the smallest)",
        "; ".join(f"{'matched' if e == 0 else '20 %'} {'noise' if nz else 'no noise'}: {v:+.1f} dB"
                  for (e, nz), v in diffs.items()) + "."
        + ("" if min(diffs.values()) > 0 else
           f" The negative case is a noisy one ({worst_case}): at the resonance line the controlled |T| is near "
           f"-30 dB and two identical loops (q = 1e-3 and 1e-6, row acc_q) differ there by {dq_noise:.1f} dB from the "
           f"noise alone, more than the {diffs[(worst_case[0], False)]:+.1f} dB the noise-free case shows."),
        True, ".3g")
    hf = _band_meandb(c0, "model_based", (65.0, 100.0)) - _band_meandb(c0, "feedforward", (65.0, 100.0))
    add("acc_mb_hf", "Sec. 4.3, Fig. 6a", "the model-based ACC is worse than feedforward alone at high frequencies",
        "worse", math.nan, hf, "dB", hf > 0, "model-based - feedforward mean |T| over 65-100 Hz > 0 (matched, no noise)",
        f"the paper's explanation holds here: the Luenberger observer told only the feedback command (the paper's "
        f"approximation) gives {an['hf_mb_db']:.1f} dB over 65-100 Hz against feedforward's {an['hf_ff_db']:.1f} dB; "
        f"told the full input it gives {an['hf_mb_full_db']:.1f} dB (analytic). The approximation helps it at the "
        f"resonance, though: {an['res_mb_db']:.1f} dB vs {an['res_mb_full_db']:.1f} dB with the full input.",
        False, ".3g")
    dn = {k: s6.case(0.2, True).metric(k).mean_db_10_100 - s6.case(0.2, False).metric(k).mean_db_10_100
          for k in ("model_based", p_hi)}
    rms_mb = r.fig11.noise_rms_mps2.get("model_based", math.nan)
    rms_pr = r.fig11.noise_rms_mps2.get("proposed", math.nan)
    add("acc_noise_mb", "Sec. 4.3, Fig. 6c,d", "noise hurts the model-based ACC greatly, the proposed ACC barely (20 % error)",
        "large for model-based, negligible for proposed", math.nan, dn["model_based"], "dB",
        dn["model_based"] > 1.0 and dn["model_based"] > 2 * abs(dn[p_hi]),
        "model-based mean change (noise on - off, 10-100 Hz) > 1 dB and > 2 x the proposed's",
        f"mean change {dn['model_based']:+.2f} dB model-based, {dn[p_hi]:+.2f} dB proposed. The mechanism the "
        f"paper names is present: the sensor noise drives the payload by {rms_mb:.3f} m/s^2 RMS with the model-based "
        f"loop and {rms_pr:.3f} with the proposed ({rms_mb / rms_pr:.1f}x; experiment bench, linear H2 norm). But "
        f"that motion is uncorrelated with the shaker sweep and our periodic FRF averages it out over {n_avg} "
        "periods, so it shows as scatter, not as a higher transmissibility.",
        True, ".3g")
    add("acc_q", "Sec. 4.3, Fig. 6", "q = 1e-3 isolates slightly better than q = 1e-6", "slightly better", math.nan,
        dq, "dB", dq > 0.1, "|reduction(q = 1e-3) - reduction(q = 1e-6)| > 0.1 dB without noise",
        f"identical loops: the two Kalman gains differ by {k_rel:.1e} (row est_q_effect); with noise the two runs "
        f"draw different noise and differ by up to {dq_noise:.1f} dB at the resonance line, which is scatter.",
        False, ".3g")

    # ---- the experiment (Fig. 10, 11)
    kfig = r.fig10
    t10 = next(t for t in kfig.traces if t.freq_hz == 10.0)
    t25 = next(t for t in kfig.traces if t.freq_hz == 25.0)
    ratio = t10.e_estimate / t10.e_measured
    add("kf_filters", "Sec. 5.3, Fig. 10", "the KF (Q = diag(5e-5, 5e-5), R = 0.0057) filters the noisy acceleration",
        "filtered", math.nan, ratio, "error ratio", ratio < 0.7, "KF error / raw reading error at 10 Hz < 0.7",
        f"C P- C^T / R = {kfig.cpc_over_r:.2g}: the prior's predicted-acceleration variance dwarfs the sensor's, the "
        f"posterior acceleration is the reading ({100 * t10.e_estimate:.1f} % vs {100 * t10.e_measured:.1f} %). With "
        f"q = {FILTERING_Q:g} (C P- C^T / R = {kfig.cpc_over_r_filtering:.2g}) the error falls to "
        f"{100 * t10.e_filtering:.1f} % with a phase lag of {t10.lag_filtering_deg:+.1f} deg.", True, ".3g")
    add("kf_no_lag", "Sec. 5.3, Fig. 10", "the KF estimate has no phase delay", "no delay", 0.0, t25.lag_deg, "deg",
        abs(t25.lag_deg) < 5.0, "|lag| of the estimate at 25 Hz < 5 deg",
        f"at 10 Hz {t10.lag_deg:.2f} deg; a current-estimate filter uses z[k] at sample k.", True, ".3g")
    e11 = r.fig11.evaluation
    mff, mmb, mpr, mps = (_metric(e11, n) for n in ("feedforward", "model_based", "proposed", "passive"))
    res_ff = e11.result("feedforward")
    fr = res_ff.sweep.frf
    sel = fr.excited & (fr.freq_hz >= 10) & (fr.freq_hz <= 100)
    below = float(100 * np.mean(db(fr.H[sel]) < 0))
    add("exp_ff_full_range", "Sec. 5.4, Fig. 11", "feedforward isolates over the full frequency range",
        "a certain isolation over the full range", math.nan, below, "% of lines below 0 dB", below >= 95.0,
        "|T_ff| < 0 dB on >= 95 % of the 10-100 Hz lines",
        f"largest |T_ff| {mff.peak_db:.1f} dB at {mff.peak_hz:.1f} Hz.", True, ".3g")
    bump = mff.T_resonance_db - mff.mean_db_10_100
    add("exp_ff_resonance", "Sec. 5.4, Fig. 11", "feedforward cannot fully compensate near the resonance",
        "residual near resonance", math.nan, bump, "dB", bump > 3.0,
        "feedforward |T| at the resonance line minus its 10-100 Hz mean > 3 dB",
        f"the feedforward leaves a fraction {an['ff_residual_td']:.3f} of the base force at the resonance (matched "
        "model: phase left over between the weak integrators' lead and the TD/hold/delay lag; plus model error), and "
        "that residual passes through G_aa, which peaks there.", True, ".3g")
    r30 = e11.result("model_based").sweep.frf
    sel30 = r30.excited & (r30.freq_hz >= 10) & (r30.freq_hz <= 30)
    d30 = float(np.mean(np.abs(db(e11.result("proposed").sweep.frf.H[sel30]) - db(r30.H[sel30]))))
    add("exp_same_below_30", "Sec. 5.4, Fig. 11", "model-based and proposed ACC basically the same below 30 Hz",
        "basically the same", math.nan, d30, "dB", d30 < 2.0, "mean |difference| over 10-30 Hz < 2 dB (measured)",
        f"noise-free prediction, matched model, 10-30 Hz mean |T|: proposed {an['lf_prop_db']:.1f} dB, model-based "
        f"{an['lf_mb_db']:.1f} dB with the paper's observer input and {an['lf_mb_full_db']:.1f} dB with the full "
        "input: the gap is in the loops themselves (observer dynamics), not noise and not the observer-input "
        "approximation.", True, ".3g")
    ff_red, pr_red, mb_red = mff.reduction_resonance_db, mpr.reduction_resonance_db, mmb.reduction_resonance_db
    plant_c = r.design_experiment.plant.c_ns_per_m
    ceff = plant_c + r.design_experiment.plant.ku_n_per_v * r.design_experiment.lqr.k2
    damp_db = 20 * math.log10(ceff / plant_c)
    c20 = s6.case(0.2, True)
    ff20, pr20, mb20 = (c20.metric(n).reduction_resonance_db for n in ("feedforward", p_hi, "model_based"))
    kerr = 100 * abs(r.design_experiment.plant.k_n_per_m - PAPER_PLANT.k_n_per_m) / PAPER_PLANT.k_n_per_m
    why = (f"Our reduction is the feedforward's ({ff_red:.1f} dB: the identified k is within {kerr:.2f} % of the truth "
           f"and the matched feedforward leaves {an['ff_residual_td']:.3f} of the base force) plus the velocity "
           "feedback's damping "
           f"(c + k_u k2 = {ceff:.0f} vs c = {plant_c:.2f} N s/m, {damp_db:.1f} dB; measured {pr_red - ff_red:.1f} dB). "
           f"With the 20 % model error of Fig. 6 the feedforward removes only {ff20:.1f} dB and the ACCs "
           f"{pr20:.1f} dB (proposed) and {mb20:.1f} dB (model-based), close to the paper's; our inference: the "
           "paper's rig compensated its base force about as poorly as a 20 %-wrong model does here.")
    add("exp_reduction_proposed", "Sec. 5.4, Fig. 11", "resonance (35 Hz) reduction, proposed ACC",
        f"{PAPER['reduction_proposed_db']:g}", PAPER["reduction_proposed_db"], pr_red, "dB",
        abs(pr_red - PAPER["reduction_proposed_db"]) <= 2.0, "|ours - paper| <= 2 dB (passive minus controlled |T| at the resonance line)",
        why + f" Controlled |T| there: {mpr.T_resonance_db:.1f} dB.", True, ".3g")
    add("exp_reduction_model_based", "Sec. 5.4, Fig. 11", "resonance (35 Hz) reduction, model-based ACC",
        f"{PAPER['reduction_model_based_db']:g}", PAPER["reduction_model_based_db"], mb_red, "dB",
        abs(mb_red - PAPER["reduction_model_based_db"]) <= 2.0, "|ours - paper| <= 2 dB",
        f"as row exp_reduction_proposed; controlled |T| {mmb.T_resonance_db:.1f} dB.", True, ".3g")
    gain = pr_red - mb_red
    add("exp_reduction_gain", "Sec. 5.4, Fig. 11", "proposed reduces the resonance 3.5 dB more than model-based",
        f"{PAPER['reduction_gain_db']:g}", PAPER["reduction_gain_db"], gain, "dB",
        abs(gain - PAPER["reduction_gain_db"]) <= 1.5, "|ours - paper| <= 1.5 dB",
        f"without the plate mode: {_metric(r.fig11.evaluation_no_mode, 'proposed').reduction_resonance_db - _metric(r.fig11.evaluation_no_mode, 'model_based').reduction_resonance_db:.1f} dB; "
        f"at 20 % model error (Fig. 6d): {pr20 - mb20:.1f} dB.", True, ".3g")
    imp = mpr.improvement_30_65_vs_model_based_db
    add("exp_30_65", "Sec. 5.4, Fig. 11", "over 30-65 Hz the proposed ACC is better by more than 5 dB on average",
        f"> {PAPER['improvement_30_65_db']:g}", PAPER["improvement_30_65_db"], imp, "dB", imp > PAPER["improvement_30_65_db"],
        "model-based minus proposed mean dB over 30-65 Hz > 5 dB",
        f"without the plate mode {_metric(r.fig11.evaluation_no_mode, 'proposed').improvement_30_65_vs_model_based_db:.1f} dB; "
        f"at 20 % model error (Fig. 6d) {c20.metric(p_hi).improvement_30_65_vs_model_based_db:.1f} dB.", True, ".3g")
    gm = mmb.gain_margin_db
    gm0 = _metric(r.fig11.evaluation_no_mode, "model_based").gain_margin_db
    f8 = r.fig8
    add("exp_higher_mode", "Sec. 5.2, Fig. 8a", "the measured primary curve shows other formants (plate/beam modes) the fit ignores",
        "other formants", math.nan, f8.excess_db, "dB", f8.excess_db > 3.0,
        f"measured primary |H| exceeds the SDOF fit by > 3 dB within {EXCESS_WINDOW[0]:g}-{EXCESS_WINDOW[1]:g} x "
        f"the mode frequency, on a line with coherence >= {EXCESS_COHERENCE_MIN:g}",
        f"primary: {f8.excess_db:.1f} dB at {f8.excess_hz:.0f} Hz; secondary: {f8.excess_secondary_db:.1f} dB at "
        f"{f8.excess_secondary_hz:.0f} Hz (mode {HIGHER_MODE_HZ:g} Hz, coupled resonance {f8.coupled_mode_hz:.0f} Hz, "
        f"{100 * HIGHER_MODE_MASS_RATIO:g} % of the mass). Above 100 Hz the primary response is near the sensor noise "
        "(the paper: formants from noise and modes). The mode "
        f"lowers the model-based loop's gain margin from {gm0:.1f} to {gm:.1f} dB "
        f"(proposed: {_metric(r.fig11.evaluation_no_mode, 'proposed').gain_margin_db:.1f} -> {mpr.gain_margin_db:.1f} dB).",
        True, ".3g")
    rb = r.robustness
    with np.errstate(invalid="ignore"):
        worst = float(np.nanmin(rb.reduction_proposed_db - rb.reduction_model_based_db))
    add("robust_prop_vs_mb", "Sec. 4.3 (robustness figure)", "the proposed ACC isolates better than the model-based in uncertain systems",
        "better under uncertainty", math.nan, worst, "dB", worst > 0,
        f"proposed - model-based resonance reduction > 0 for every model error in "
        f"{100 * rb.model_error.min():+.0f}..{100 * rb.model_error.max():+.0f} % and every seed (value: the smallest)",
        f"{rb.model_error.size} errors x {rb.seeds.size} seeds; 30-65 Hz advantage between "
        f"{np.nanmin(rb.improvement_30_65_db):.1f} and {np.nanmax(rb.improvement_30_65_db):.1f} dB.", True, ".3g")
    for row in rows:
        if not math.isfinite(row.ours):
            raise DataError(f"reproduction row {row.id!r}: our value is not finite ({row.ours!r})")
    return tuple(rows)


# =============================================================================== writing
FIGURE_NAMES = ("fig03_feedforward_uncertainty", "fig04_estimation_errors", "fig06_composite_control",
                "fig08_identification", "fig09_accelerometer_noise", "fig10_kalman_estimate",
                "fig11_experiment_transmissibility", "fig_robustness_model_error")


def build_figures(r: PaperResults) -> dict[str, Any]:
    """name -> matplotlib Figure for every figure of the run (nothing saved)."""
    from .plots import paper as pp

    figs = (pp.plot_feedforward_uncertainty(r.fig3), pp.plot_estimation_errors(r.fig4),
            pp.plot_composite_control(r.fig6), pp.plot_identification(r.fig8), pp.plot_noise_record(r.fig9),
            pp.plot_kalman_estimate(r.fig10), pp.plot_experiment(r.fig11), pp.plot_robustness(r.robustness))
    return dict(zip(FIGURE_NAMES, figs))


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|")


def reproduction_markdown(rows: Sequence[ReproRow], r: PaperResults, *, elapsed_s: float | None = None) -> str:
    """The table as Markdown, with a header naming the run."""
    n_agree = sum(row.agree for row in rows)
    head = [
        "# Reproduction of Zhu et al., Actuators 2024, 13, 334, on the simulated bench",
        "",
        f"Written by `python -m acc_bench.figures` ({r.settings.name} variant, seed {r.seed}"
        + (f", {elapsed_s:.0f} s" if elapsed_s is not None else "") + "). Every *ours* value is computed by that run;"
        " the paper's values are the only typed numbers. Truth of both benches: the paper's identified plant "
        f"(m = {PAPER_PLANT.m_kg:g} kg, k = {PAPER_PLANT.k_n_per_m:g} N/m, c = {PAPER_PLANT.c_ns_per_m:g} N s/m, "
        f"k_u = {PAPER_PLANT.ku_n_per_v:g} N/V), 5 kHz, 1 sample I/O delay, sensor noise mean "
        f"{PAPER['noise_mean']:g} m/s^2, variance {PAPER['noise_var']:g} (m/s^2)^2; the experiment bench adds a "
        f"{HIGHER_MODE_HZ:g} Hz plate mode ({100 * HIGHER_MODE_MASS_RATIO:g} % of the mass, "
        f"{100 * HIGHER_MODE_ZETA:g} % damping). See figures/README.md.",
        "",
        f"{n_agree} of {len(rows)} rows agree.",
        "",
        "| # | where | claim | paper | ours | unit | verdict | criterion | reason / note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    body = [f"| {row.id} | {row.where} | {_md_escape(row.claim)} | {_md_escape(row.paper)} | {row.ours:{row.fmt}} | "
            f"{_md_escape(row.unit)} | **{row.verdict}** | {_md_escape(row.criterion)} | {_md_escape(row.reason)} |" for row in rows]
    return "\n".join(head + body) + "\n"


def write_table(rows: Sequence[ReproRow], r: PaperResults, out: Path, *, elapsed_s: float | None = None) -> list[Path]:
    """``reproduction.md`` and ``reproduction.csv`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    md = out / "reproduction.md"
    md.write_text(reproduction_markdown(rows, r, elapsed_s=elapsed_s), encoding="utf-8")
    path = out / "reproduction.csv"
    fields = ("id", "where", "claim", "paper", "paper_value", "ours", "unit", "verdict", "criterion", "reason",
              "noise_dependent")
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for row in rows:
            d = row.as_dict()
            w.writerow({k: (repr(d[k]) if isinstance(d[k], float) else d[k]) for k in fields})
    return [md, path]


def write_figures(figures: Mapping[str, Any], out: Path, *, dpi: int = 130) -> list[Path]:
    """Save each figure as PNG and PDF in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures.items():
        for ext in ("png", "pdf"):
            p = out / f"{name}.{ext}"
            fig.savefig(p, dpi=dpi)
            paths.append(p)
    return paths


@dataclasses.dataclass(frozen=True)
class RunOutput:
    """What :func:`run` produced."""

    results: PaperResults
    rows: tuple[ReproRow, ...]
    paths: tuple[Path, ...]
    elapsed_s: float


def run(out: Path | str, *, fast: bool = False, seed: int = 1, protocol_path: Path | str = DEFAULT_PROTOCOL,
        progress: Callable[[str], None] | None = None) -> RunOutput:
    """Compute everything, then write the figures and the table into ``out``."""
    t0 = time.perf_counter()
    res = compute(FAST if fast else FULL, seed=seed, protocol_path=protocol_path, progress=progress)
    rows = reproduction_rows(res)
    out = Path(out)
    paths = write_figures(build_figures(res), out)
    elapsed = time.perf_counter() - t0
    paths += write_table(rows, res, out, elapsed_s=elapsed)
    return RunOutput(res, rows, tuple(paths), elapsed)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m acc_bench.figures",
                                 description="The paper's figures and the reproduction table, from simulation.")
    ap.add_argument("--out", type=Path, default=Path("figures"), help="output folder (default: figures)")
    ap.add_argument("--fast", action="store_true", help="shorter sweeps and fewer robustness points (same outputs)")
    ap.add_argument("--seed", type=int, default=1, help="root seed of every random draw (default 1)")
    ap.add_argument("--protocol", type=Path, default=DEFAULT_PROTOCOL, help="protocol for [design] and [identify]")
    a = ap.parse_args(argv)
    if a.seed < 0:
        ap.error(f"--seed must be >= 0, got {a.seed}")
    try:
        o = run(a.out, fast=a.fast, seed=a.seed, protocol_path=a.protocol,
                progress=lambda m: print(f"  {m} ...", file=sys.stderr, flush=True))
    except AccBenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    n_agree = sum(r.agree for r in o.rows)
    print(f"{len(o.paths)} files in {a.out}/ ({o.elapsed_s:.1f} s); {n_agree} of {len(o.rows)} claims agree")
    for k, v in o.results.seconds.items():
        print(f"  {k:<20} {v:6.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
