"""Closed-loop simulation of the bench with the ACC controller, and its analytic prediction.

The loop, per sample ``k`` (the conventions of :meth:`acc_bench.daq.sim.SimBench.playrec`)::

    u_eff[k]  = [v_shaker[k - d], u_coil[k - d]]         both DAC outputs act d samples late
    y[k]      = C x[k] + D u_eff[k]                       true [base_acc, payload_acc], m/s^2
    m[k]      = ADC(y[k] + mean + white noise)            clipped at +-adc_range, quantised
    u_c[k]    = controller.step(m_base[k], m_payload[k])  volts (its own u_max_v limit inside)
    u_coil[k] = clip(u_c[k], +-dac_range_v)               the DAC
    x[k+1]    = A x[k] + B u_eff[k]                       the ZOH bench (bench.discrete_model)  

with ``d = config.io_delay_samples``.  For ``d >= 1`` the loop is causal.  For ``d = 0`` the
sample ``y[k]`` sees the coil value computed from it (the paper's ``z[k] = C x[k] + D u[k]``):
the algebraic loop is solved per sample by fixed-point iteration of ``u -> controller(ADC(y(u)))``
started from the previous coil value, to ``|du| <= 1e-14 |u|``.  Its contraction factor is the
feed-through gain ``D_cz D_pu`` of controller and plant (4e-4 for the Kalman filter, 0.1 for
the Luenberger observer on the paper's bench); a loop with ``|D_cz D_pu| >= 0.9`` is refused.
Without saturation, ADC clipping or quantisation the iteration converges to the unique linear
solution; with saturation to ``sat(u_linear)`` (the only fixed point when ``D_cz D_pu < 1``).
The bench's base does not feel the coil (the table is much heavier than the payload), so the
TD, feedforward and ``d_hat`` inputs do not change during the iteration.

Two kernels run the same loop: ``method="reference"`` steps :meth:`ACCController.step` in
Python; ``method="fast"`` is a numba-compiled copy of the controller arithmetic (same operation
order, no fast-math), built from :meth:`ACCController.export`.  They agree to rounding (the
tests hold them to 1e-9, with and without saturation).

Divergence: every sample the true payload acceleration is compared with a physical bound
(``min(1e6, 1e3 x`` the drive-implied base level ``shaker_gain x max |v_shaker|``) m/s^2) and
the controller output with ``1e3 x dac_range_v``; non-finite values fail both.  Every
``check_block_samples`` (1000) samples every plant and controller state must be finite and the
observer's acceleration estimate ``|C x-|`` within the same bound (a controller whose output is
clipped can diverge inside while its output stays bounded), and the fraction of samples with the
coil saturated or an ADC overloaded must not exceed ``saturation_stop_fraction`` (a diverging
loop that saturates the coil or clips the accelerometer becomes a bounded limit cycle and would
not trip the bounds).  Any failure stops the run with
:class:`~acc_bench.errors.UnstableError`, whose ``record`` attribute holds the finite samples
before the stop (status ``"diverged"``; the coil is then at 0 V).  No array with inf or NaN is
ever returned.

The analytic prediction (:func:`closed_loop_response`) interconnects the bench's discrete model
(with its direct feed-through), the delay ``z^-d`` and the controller's :meth:`linear_ss` in the
z-domain.  The TD enters through its linear-regime model (``linear_ss`` includes it): exact
while ``|x1 - v + h0 x2| <= r h0^2`` and ``|a| <= r h0``; the simulation counts the samples
where that fails (``n_td_nonlinear``).  With the default ``r = 1e10`` m/s^4 that never happens
on 10-100 Hz sweeps at the bench's levels.  The measured transmissibility is payload over base
from a shaker sweep, so the prediction is ``T = G_sh->payload,cl / G_sh->base,cl``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from typing import Literal

import numpy as np

from .bench import SimConfig, continuous_model, discrete_model, flicker_noise
from .controller import ACCController
from .errors import DataError, DesignError, UnstableError
from .frf import FRF, periodic_frf
from .plant import discrete_freq_response
from .signals import Excitation
from .synthesis import Margins, algebraic_loop_matrix, default_grid, loop_margins

Method = Literal["fast", "reference"]

#: Largest |payload acceleration| ever accepted, m/s^2.
ACC_BOUND_MAX_MPS2 = 1e6
#: Divergence bound as a multiple of the drive-implied base acceleration.
ACC_BOUND_FACTOR = 1e3
#: Divergence bound on the controller output as a multiple of the DAC range.
U_BOUND_FACTOR = 1e3
#: Fixed-point iteration of the d = 0 algebraic loop: relative tolerance and iteration cap
#: (the compiled kernel has the same two numbers written in).
LOOP_RTOL = 1e-14
LOOP_MAX_ITER = 200
#: Largest accepted feed-through loop gain |D_cz D_pu| for d = 0.
LOOP_MAX_CONTRACTION = 0.9

_STOP_REASONS = {0: "", 1: "|payload acceleration| beyond the bound", 2: "|controller output| beyond the bound",
                 3: "coil saturated or ADC overloaded",
                 4: "a state not finite or the observer's |acceleration estimate| beyond the bound"}


# =============================================================================== the record
@dataclasses.dataclass(frozen=True)
class ClosedLoopRecord:
    """One closed-loop run on the (simulated) bench.

    All arrays have shape (n_samples,) and are read-only; sample ``k`` is at ``t = k / fs_hz``.

    Attributes
    ----------
    fs_hz : sample rate, Hz.
    label : configuration name.
    base_acc_mps2, payload_acc_mps2 : the two accelerometer readings (noise, ADC), m/s^2.
    base_acc_true_mps2, payload_acc_true_mps2 : the true accelerations, m/s^2.
    shaker_v : shaker drive after the DAC clip (commanded at k, acting at k + d), V.
    coil_v : voice-coil DAC output (controller output after both limits; commanded at k,
        acting at k + d), V.
    n_saturated : coil samples at a limit (controller ``u_max_v`` or DAC range).
    n_overload_base, n_overload_payload : ADC readings at or beyond the range.
    n_td_nonlinear : samples where the TD left its linear regime (the prediction is then inexact).
    n_loop_unconverged : d = 0 samples whose algebraic-loop iteration hit the cap.
    status : ``"complete"`` or ``"diverged"`` (only on ``UnstableError.record``).
    stop_time_s : time of the stop (NaN when complete).
    reason : why it stopped ("" when complete).
    io_delay_samples, u_limit_v : the loop's delay and effective coil limit (inf: none).
    noise : sensor noise simulated.
    method : kernel used.
    """

    fs_hz: float
    label: str
    base_acc_mps2: np.ndarray
    payload_acc_mps2: np.ndarray
    base_acc_true_mps2: np.ndarray
    payload_acc_true_mps2: np.ndarray
    shaker_v: np.ndarray
    coil_v: np.ndarray
    n_saturated: int
    n_overload_base: int
    n_overload_payload: int
    n_td_nonlinear: int
    n_loop_unconverged: int
    status: str
    stop_time_s: float
    reason: str
    io_delay_samples: int
    u_limit_v: float
    noise: bool
    method: str

    def __post_init__(self) -> None:
        for f in ("base_acc_mps2", "payload_acc_mps2", "base_acc_true_mps2", "payload_acc_true_mps2", "shaker_v", "coil_v"):
            arr = getattr(self, f)
            # read-only float arrays are kept (simulate hands over read-only views); anything
            # else is copied, so the record never aliases a caller's writable array
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.ndim == 1 and not arr.flags.writeable):
                arr = np.array(arr, dtype=float)
                arr.flags.writeable = False
            object.__setattr__(self, f, arr)

    @property
    def n_samples(self) -> int:
        return int(self.coil_v.shape[0])

    def time_s(self) -> np.ndarray:
        """(n_samples,) sample times, s."""
        return np.arange(self.n_samples) / self.fs_hz

    def flags(self) -> dict[str, int]:
        """The counters, e.g. for a run file's attributes."""
        return {"n_saturated": self.n_saturated, "n_overload_base": self.n_overload_base,
                "n_overload_payload": self.n_overload_payload, "n_td_nonlinear": self.n_td_nonlinear,
                "n_loop_unconverged": self.n_loop_unconverged}


# =============================================================================== kernel parameters
# float parameters (indices into fp; the compiled kernel reads the same positions)
(_F_R, _F_H0, _F_H, _F_DF, _F_DH, _F_C0, _F_C1, _F_DU, _F_DD, _F_A00, _F_A01, _F_A10, _F_A11, _F_BU0, _F_BU1,
 _F_BD0, _F_BD1, _F_KL0, _F_KL1, _F_UMAX, _F_DAC, _F_RNG_B, _F_RNG_P, _F_LSB_B, _F_LSB_P, _F_BOUND_A, _F_BOUND_U,
 _F_SAT_FRAC, _F_ULIM) = range(29)
_NF = 29
# integer parameters
(_I_CTL, _I_FF, _I_TD, _I_FB, _I_DHAT, _I_CUR, _I_FULL, _I_DELAY, _I_NF, _I_NSEQ, _I_BLOCK, _I_HALF_B,
 _I_HALF_P) = range(13)
_NI = 13
# stats: n_done, n_sat, n_td_nl, n_over_b, n_over_p, reason, n_unconverged
_NS = 7


@dataclasses.dataclass(frozen=True)
class _Setup:
    Ap: np.ndarray
    Bp: np.ndarray
    Cp: np.ndarray
    Dp: np.ndarray
    # the coil-driven subsystem (states the coil reaches) for the fast kernel's superposition
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    fp: np.ndarray
    ip: np.ndarray
    Af: np.ndarray
    Bf: np.ndarray
    Cf: np.ndarray
    Ch: np.ndarray
    gains: np.ndarray


def _gain_row(design, K: np.ndarray, current: bool) -> list[float]:
    """(k0, k1, m00, m01, m10, m11, mk0, mk1): the controller's constants for one gain K (2, 1)."""
    K = np.asarray(K, dtype=float).reshape(2, 1)
    if current:
        M = algebraic_loop_matrix(design, K)
        MK = M @ K
        return [float(K[0, 0]), float(K[1, 0]), float(M[0, 0]), float(M[0, 1]), float(M[1, 0]), float(M[1, 1]),
                float(MK[0, 0]), float(MK[1, 0])]
    return [float(K[0, 0]), float(K[1, 0]), 1.0, 0.0, 0.0, 1.0, float(K[0, 0]), float(K[1, 0])]


def _check_inputs(config: SimConfig, controller: ACCController | None) -> None:
    if not isinstance(config, SimConfig):
        raise DataError(f"config must be a bench.SimConfig, got {type(config).__name__}")
    if controller is not None:
        if not isinstance(controller, ACCController):
            raise DesignError(f"controller must be an ACCController or None, got {type(controller).__name__}")
        fs_d = controller.design.fs_hz
        if not math.isclose(fs_d, config.fs_hz, rel_tol=1e-12):
            raise DesignError(f"the design is for fs_hz={fs_d:g} Hz but the bench runs at fs_hz={config.fs_hz:g} Hz")


def _setup(config: SimConfig, controller: ACCController | None, v_sh: np.ndarray, *, check_block_samples: int,
           saturation_stop_fraction: float | None) -> _Setup:
    model = discrete_model(config)
    d = int(config.io_delay_samples)
    fp = np.zeros(_NF)
    ip = np.zeros(_NI, dtype=np.int64)
    nf = 0
    Af = np.zeros((1, 1))
    Bf = np.zeros(1)
    Cf = np.zeros(1)
    Ch = np.zeros(1)
    gains = np.zeros((1, 8))
    u_max = math.inf
    if controller is not None:
        ex = controller.export()
        use_ff = ex["mode"] in ("acc", "feedforward")
        use_fb = ex["mode"] in ("acc", "feedback")
        full = ex["observer_input"] == "full"
        current = ex["feedthrough"] == "current"
        ip[_I_CTL] = 1
        ip[_I_FF] = int(use_ff)
        ip[_I_TD] = int(bool(ex["td_enabled"]) and use_ff)
        ip[_I_FB] = int(use_fb)
        ip[_I_DHAT] = int(full and use_fb)
        ip[_I_CUR] = int(current)
        ip[_I_FULL] = int(full)
        Af = np.ascontiguousarray(ex["ff_A"], dtype=float)
        nf = Af.shape[0]
        Bf = np.ascontiguousarray(ex["ff_B"][:, 0], dtype=float)
        Cf = np.ascontiguousarray(ex["ff_C"][0], dtype=float)
        Ch = np.ascontiguousarray(ex["dhat_C"][0], dtype=float)
        fp[_F_R], fp[_F_H0], fp[_F_H] = ex["td_r"], ex["td_h0_s"], ex["td_h_s"]
        fp[_F_DF] = float(ex["ff_D"][0, 0])
        fp[_F_DH] = float(ex["dhat_D"][0, 0])
        Ad, Bd, Cd, Dd = ex["obs_A"], ex["obs_B"], ex["obs_C"], ex["obs_D"]
        fp[_F_C0], fp[_F_C1] = float(Cd[0, 0]), float(Cd[0, 1])
        fp[_F_DU] = float(Dd[0, 0])
        fp[_F_DD] = float(Dd[0, 1]) if full else 0.0
        fp[_F_A00], fp[_F_A01], fp[_F_A10], fp[_F_A11] = (float(v) for v in np.asarray(Ad).ravel())
        fp[_F_BU0], fp[_F_BU1] = float(Bd[0, 0]), float(Bd[1, 0])
        fp[_F_BD0], fp[_F_BD1] = (float(Bd[0, 1]), float(Bd[1, 1])) if full else (0.0, 0.0)
        fp[_F_KL0], fp[_F_KL1] = float(ex["lqr_K"][0, 0]), float(ex["lqr_K"][0, 1])
        u_max = float(ex["u_max_v"]) if math.isfinite(ex["u_max_v"]) else math.inf
        rows = []
        if "obs_K_sequence" in ex and use_fb:
            rows = [_gain_row(controller.design, K, current) for K in ex["obs_K_sequence"]]
        rows.append(_gain_row(controller.design, ex["obs_K"], current))
        gains = np.array(rows, dtype=float)
        ip[_I_NSEQ] = len(rows) - 1
        if d == 0 and use_fb:
            # D_cz = du/dz = -K_l (M K) (current) or -K_l K (previous); the worst over the gain sequence
            kz = -(fp[_F_KL0] * gains[:, 6] + fp[_F_KL1] * gains[:, 7])
            beta = float(kz[np.argmax(np.abs(kz))]) * float(model.D[1, 1])
            if not abs(beta) < LOOP_MAX_CONTRACTION:
                raise DesignError(
                    f"io_delay_samples=0: the feed-through loop gain D_cz D_pu = {beta:.3g} is not below "
                    f"{LOOP_MAX_CONTRACTION}; the per-sample algebraic loop cannot be solved (use a delay >= 1)")
    ip[_I_DELAY] = d
    ip[_I_NF] = nf
    ip[_I_BLOCK] = int(check_block_samples)
    sb, spl = config.sensors["base_acc"], config.sensors["payload_acc"]
    fp[_F_UMAX] = u_max
    fp[_F_DAC] = float(config.dac_range_v)
    fp[_F_ULIM] = min(u_max, float(config.dac_range_v))
    fp[_F_RNG_B], fp[_F_RNG_P] = sb.adc_range, spl.adc_range
    fp[_F_LSB_B] = sb.lsb or 0.0
    fp[_F_LSB_P] = spl.lsb or 0.0
    ip[_I_HALF_B] = 2 ** (sb.adc_bits - 1) if sb.adc_bits else 0
    ip[_I_HALF_P] = 2 ** (spl.adc_bits - 1) if spl.adc_bits else 0
    level = config.shaker_gain_mps2_per_v * (float(np.max(np.abs(v_sh))) if v_sh.size else 0.0)
    noise_level = max(6.0 * math.sqrt(s.noise_var) + abs(s.noise_mean) for s in (sb, spl))
    fp[_F_BOUND_A] = min(ACC_BOUND_MAX_MPS2, ACC_BOUND_FACTOR * max(level, noise_level, 1e-3))
    fp[_F_BOUND_U] = U_BOUND_FACTOR * float(config.dac_range_v)
    fp[_F_SAT_FRAC] = math.inf if saturation_stop_fraction is None else float(saturation_stop_fraction)
    P = _coil_states(continuous_model(config))
    c = np.ascontiguousarray
    return _Setup(c(model.A), c(model.B), c(model.C), c(model.D),
                  c(model.A[np.ix_(P, P)]), c(model.B[P, 1]), c(model.C[:, P]), c(model.D[:, 1]),
                  fp, ip, Af, Bf, Cf, Ch, c(gains))


def _coil_states(model) -> list[int]:
    """Indices of the bench states the coil input reaches (graph of the continuous A, B).

    The shaker, amplifier and base states do not feel the payload (the table is much heavier),
    so the fast kernel superposes the shaker-driven response, computed first, and the response
    of this small subsystem to the coil, computed in the loop.
    """
    A, B = model.A, model.B
    reach = set(np.nonzero(B[:, 1])[0].tolist())
    grow = True
    while grow:
        new = {i for i in range(A.shape[0]) for j in reach if A[i, j] != 0.0} - reach
        reach |= new
        grow = bool(new)
    return sorted(reach)


# =============================================================================== the compiled kernel
_nb_adc = None
_nb_post = None
_nb_filter = None


def _define_helpers() -> None:
    """The kernel's compiled helpers, as module globals (a closure over compiled functions
    would defeat numba's on-disk cache; globals and integer constants do not)."""
    global _nb_adc, _nb_post, _nb_filter
    if _nb_adc is not None:
        return
    import numba

    @numba.njit(cache=True, nogil=True, inline="always")
    def filt(Af, Bf, Cf, Df, x, xn, v, nf):  # pragma: no cover - compiled
        # out = C x + D v ;  x = A x + B v  (the feedforward and d_hat filters share A, B)
        out = Df * v
        for i in range(nf):
            out += Cf[i] * x[i]
        for i in range(nf):
            acc = 0.0
            for j in range(nf):
                acc += Af[i, j] * x[j]
            xn[i] = acc + Bf[i] * v
        for i in range(nf):
            x[i] = xn[i]
        return out

    @numba.njit(cache=True, nogil=True, inline="always")
    def adc(x, rng_, lsb, half):  # pragma: no cover - compiled
        # clip at +-range (flagged), then quantise to the LSB (round half to even, as numpy)
        over = abs(x) >= rng_
        x = min(max(x, -rng_), rng_)
        if lsb > 0.0:
            q = np.rint(x / lsb)
            q = min(max(q, -float(half)), float(half) - 1.0)
            x = q * lsb
        return x, over

    @numba.njit(cache=True, nogil=True, inline="always")
    def post(c0, c1, du, dd, kl0, kl1, umax, g0, g1, m00, m01, m10, m11, mk0, mk1, cur, xo0, xo1, vu, vd, z, u_ff,
             v_ff, dh):  # pragma: no cover - compiled
        # correction, LQR and output limit, in the operation order of ACCController.step
        if cur:
            # x_hat = M x- + M K (z - C x- - D_u v_ff - D_d d)
            innov0 = z - c0 * xo0 - c1 * xo1 - du * v_ff - dd * dh
            xh0 = m00 * xo0 + m01 * xo1 + mk0 * innov0
            xh1 = m10 * xo0 + m11 * xo1 + mk1 * innov0
        else:
            # x_hat = x- + K (z - C x- - D v[k-1])
            innov = z - c0 * xo0 - c1 * xo1 - du * vu - dd * vd
            xh0 = xo0 + g0 * innov
            xh1 = xo1 + g1 * innov
        # u_fb = -K_l x_hat ;  u = sat(u_ff + u_fb)
        u_fb = -(kl0 * xh0 + kl1 * xh1)
        u = u_ff + u_fb
        if umax < np.inf:
            u_sat = min(max(u, -umax), umax)
            if cur and u_sat != u:
                # saturated: redo the correction with the known input (ACCController.step)
                u_obs_sat = u_sat - (u_ff - v_ff)
                innov = z - c0 * xo0 - c1 * xo1 - du * u_obs_sat - dd * dh
                xh0 = xo0 + g0 * innov
                xh1 = xo1 + g1 * innov
            u = u_sat
        return u, xh0, xh1

    _nb_adc, _nb_post, _nb_filter = adc, post, filt


_fast_kernels: dict[tuple[int, int], object] = {}


def _get_fast_kernel(n_plant: int, n_ff: int):
    """The numba-compiled closed loop for ``n_plant`` bench and ``n_ff`` feedforward states.

    The sizes are compile-time constants of each kernel (the small matrix loops unroll); each
    is compiled on first use and cached on disk.
    """
    key = (int(n_plant), int(n_ff))
    if key in _fast_kernels:
        return _fast_kernels[key]
    import numba

    _define_helpers()
    NX, NF = key

    @numba.njit(cache=True, nogil=True)
    def kernel(Ap, Bp, Cp, Dp, y_sb, y_sp, n_b, n_p, fp, ip, Af, Bf, Cf, Ch, G, out, stats):  # pragma: no cover
        # Ap (NX, NX), Bp (NX,), Cp (2, NX), Dp (2,): the coil-driven subsystem; y_sb, y_sp the
        # shaker-driven true base and payload accelerations (superposition: the bench is linear)
        n = y_sb.shape[0]
        nx = NX
        has_ctl = ip[0] == 1
        use_ff = ip[1] == 1
        use_td = ip[2] == 1
        use_fb = ip[3] == 1
        use_dhat = ip[4] == 1
        cur = ip[5] == 1
        full = ip[6] == 1
        d = ip[7]
        nf = NF
        nseq = ip[9]
        block = ip[10]
        half_b = ip[11]
        half_p = ip[12]
        r = fp[0]
        h0 = fp[1]
        h = fp[2]
        inv_h0 = 1.0 / h0 if h0 > 0.0 else 0.0
        inv_d = 1.0 / (r * h0) if r * h0 > 0.0 else 0.0
        Df = fp[3]
        Dh = fp[4]
        c0 = fp[5]
        c1 = fp[6]
        du = fp[7]
        dd = fp[8]
        kl0 = fp[17]
        kl1 = fp[18]
        g0 = G[0, 0]
        g1 = G[0, 1]
        m00 = G[0, 2]
        m01 = G[0, 3]
        m10 = G[0, 4]
        m11 = G[0, 5]
        mk0 = G[0, 6]
        mk1 = G[0, 7]
        i_ring = 0
        to_check = block
        a00 = fp[9]
        a01 = fp[10]
        a10 = fp[11]
        a11 = fp[12]
        bu0 = fp[13]
        bu1 = fp[14]
        bd0 = fp[15]
        bd1 = fp[16]
        umax = fp[19]
        dac = fp[20]
        rng_b = fp[21]
        rng_p = fp[22]
        lsb_b = fp[23]
        lsb_p = fp[24]
        bound_a = fp[25]
        bound_u = fp[26]
        sat_frac = fp[27]
        ulim = fp[28]
        x = np.zeros(nx)
        xn = np.zeros(nx)
        m = max(nf, 1)
        xf = np.zeros(m)
        xfn = np.zeros(m)
        xd = np.zeros(m)
        xdn = np.zeros(m)
        ring = np.zeros(max(d, 1))
        x1 = 0.0
        x2 = 0.0
        xo0 = 0.0
        xo1 = 0.0
        vu = 0.0
        vd = 0.0
        u_prev = 0.0
        n_sat = 0
        n_tdnl = 0
        n_ob = 0
        n_op = 0
        n_unc = 0
        sat_block = 0
        reason = 0
        done = n
        for k in range(n):
            uc = ring[i_ring] if d > 0 else u_prev
            # y = y_shaker + C_c x_c + D_c u_coil   (base row, payload row)
            yb0 = y_sb[k]
            for j in range(nx):
                yb0 += Cp[0, j] * x[j]
            yp0 = y_sp[k]
            for j in range(nx):
                yp0 += Cp[1, j] * x[j]
            yb = yb0 + Dp[0] * uc
            yp = yp0 + Dp[1] * uc
            mb, ob = _nb_adc(yb + n_b[k], rng_b, lsb_b, half_b)
            mp, op = _nb_adc(yp + n_p[k], rng_p, lsb_p, half_p)
            u = 0.0
            if has_ctl:
                ab = mb
                u_ff = 0.0
                v_ff = 0.0
                dh = 0.0
                xh0 = 0.0
                xh1 = 0.0
                if k <= nseq:
                    # time-varying gains (row nseq is the steady state)
                    g0 = G[k, 0]
                    g1 = G[k, 1]
                    m00 = G[k, 2]
                    m01 = G[k, 3]
                    m10 = G[k, 4]
                    m11 = G[k, 5]
                    mk0 = G[k, 6]
                    mk1 = G[k, 7]
                if use_ff:
                    if use_td:
                        # fh = fhan(x1 - v, x2, r, h0)
                        dd_ = r * h0
                        y = (x1 - ab) + h0 * x2
                        if abs(y) > dd_ * h0:
                            a0 = np.sqrt(dd_ * dd_ + 8.0 * r * abs(y))
                            a = x2 + 0.5 * (a0 - dd_) * (1.0 if y > 0.0 else -1.0)
                            n_tdnl += 1
                        else:
                            # y / h0 as a product with the reciprocal (off the loop's division latency;
                            # equal to the controller's quotient within one rounding)
                            a = x2 + y * inv_h0
                        if abs(a) > dd_:
                            fh = -r if a > 0.0 else r
                            if abs(y) <= dd_ * h0:
                                n_tdnl += 1
                        else:
                            fh = -r * a * inv_d
                        # x1[k+1] = x1 + h x2 ;  x2[k+1] = x2 + h fh
                        x1n = x1 + h * x2
                        x2 = x2 + h * fh
                        x1 = x1n
                        a_f = x1
                    else:
                        a_f = ab
                    # u_ff = C_f x_f + D_f a_f ;  x_f = A_f x_f + B_f a_f
                    u_ff = _nb_filter(Af, Bf, Cf, Df, xf, xfn, a_f, nf)
                if not use_fb:
                    u = u_ff
                    if umax < np.inf:
                        u = min(max(u, -umax), umax)
                else:
                    if use_dhat:
                        # d_hat = C_h x_d + D_h a_b ;  x_d = A_f x_d + B_f a_b
                        dh = _nb_filter(Af, Bf, Ch, Dh, xd, xdn, ab, nf)
                    if full:
                        v_ff = u_ff
                    u, xh0, xh1 = _nb_post(c0, c1, du, dd, kl0, kl1, umax, g0, g1, m00, m01, m10, m11, mk0, mk1, cur,
                                           xo0, xo1, vu, vd, mp, u_ff, v_ff, dh)
                if d == 0:
                    # algebraic loop: iterate u -> controller(ADC(y(u))) to a fixed point
                    uc = u_prev
                    it = 0
                    while True:
                        ud = min(max(u, -dac), dac)
                        if abs(ud - uc) <= 1e-14 * abs(ud) or it >= 200:
                            if it >= 200:
                                n_unc += 1
                            break
                        uc = ud
                        yb = yb0 + Dp[0] * uc
                        yp = yp0 + Dp[1] * uc
                        mb, ob = _nb_adc(yb + n_b[k], rng_b, lsb_b, half_b)
                        mp, op = _nb_adc(yp + n_p[k], rng_p, lsb_p, half_p)
                        if use_fb:
                            u, xh0, xh1 = _nb_post(c0, c1, du, dd, kl0, kl1, umax, g0, g1, m00, m01, m10, m11, mk0,
                                                   mk1, cur, xo0, xo1, vu, vd, mp, u_ff, v_ff, dh)
                        it += 1
                if use_fb:
                    # x-[k+1] = A_d x_hat + B_d [u_obs, d]
                    u_obs = u - (u_ff - v_ff)
                    xo0n = a00 * xh0 + a01 * xh1 + bu0 * u_obs + bd0 * dh
                    xo1n = a10 * xh0 + a11 * xh1 + bu1 * u_obs + bd1 * dh
                    xo0 = xo0n
                    xo1 = xo1n
                    vu = u_obs
                    vd = dh
            # divergence: the true payload acceleration and the controller output
            if not abs(yp) <= bound_a:
                reason = 1
                done = k
                break
            if not abs(u) <= bound_u:
                reason = 2
                done = k
                break
            ud = min(max(u, -dac), dac)
            if abs(u) >= ulim:
                n_sat += 1
                sat_block += 1
            elif ob or op:
                sat_block += 1
            if d > 0:
                ring[i_ring] = ud
                i_ring += 1
                if i_ring == d:
                    i_ring = 0
            else:
                uc = ud
            u_prev = ud
            if ob:
                n_ob += 1
            if op:
                n_op += 1
            out[0, k] = mb
            out[1, k] = mp
            out[2, k] = yb
            out[3, k] = yp
            out[4, k] = ud
            # x_c[k+1] = A_c x_c + B_c u_coil
            for i in range(nx):
                acc = 0.0
                for j in range(nx):
                    acc += Ap[i, j] * x[j]
                xn[i] = acc + Bp[i] * uc
            for i in range(nx):
                x[i] = xn[i]
            to_check -= 1
            if to_check == 0:
                # per block: every state finite, the observer's acceleration estimate bounded
                ok = abs(x1) < np.inf and abs(x2) < np.inf and abs(c0 * xo0 + c1 * xo1) <= bound_a
                for i in range(nx):
                    ok = ok and abs(x[i]) < np.inf
                for i in range(nf):
                    ok = ok and abs(xf[i]) < np.inf and abs(xd[i]) < np.inf
                if not ok:
                    reason = 4
                    done = k + 1
                    break
                if sat_block > sat_frac * block:
                    reason = 3
                    done = k + 1
                    break
                sat_block = 0
                to_check = block
        stats[0] = done
        stats[1] = n_sat
        stats[2] = n_tdnl
        stats[3] = n_ob
        stats[4] = n_op
        stats[5] = reason
        stats[6] = n_unc

    _fast_kernels[key] = kernel
    return kernel


_shaker_kernels: dict[int, object] = {}


def _get_shaker_kernel(n_plant: int):
    """Compiled response of the whole bench to the (delayed) shaker drive alone, coil at 0 V."""
    if n_plant in _shaker_kernels:
        return _shaker_kernels[n_plant]
    import numba

    NX = int(n_plant)

    @numba.njit(cache=True, nogil=True)
    def shaker(Ap, Bp, Cp, Dp, v_sh, d, y_sb, y_sp):  # pragma: no cover - compiled
        x = np.zeros(NX)
        xn = np.zeros(NX)
        for k in range(v_sh.shape[0]):
            ush = v_sh[k - d] if k >= d else 0.0
            # y = C x + D [u_sh, 0] ;  x[k+1] = A x + B [u_sh, 0]
            yb = 0.0
            yp = 0.0
            for j in range(NX):
                yb += Cp[0, j] * x[j]
                yp += Cp[1, j] * x[j]
            y_sb[k] = yb + Dp[0, 0] * ush
            y_sp[k] = yp + Dp[1, 0] * ush
            for i in range(NX):
                acc = 0.0
                for j in range(NX):
                    acc += Ap[i, j] * x[j]
                xn[i] = acc + Bp[i, 0] * ush
            for i in range(NX):
                x[i] = xn[i]

    _shaker_kernels[NX] = shaker
    return shaker


# =============================================================================== the reference kernel
def _td_nonlinear(ctl: ACCController, ab: float) -> bool:
    """Whether the TD leaves its linear regime on this sample (fhan's two thresholds)."""
    x1, x2 = ctl.state[ctl.state_layout["td"]]
    td = ctl.design.td
    r, h0 = td.r, td.h0_s
    dd = r * h0
    y = (x1 - ab) + h0 * x2
    if abs(y) > dd * h0:
        return True
    return abs(x2 + y / h0) > dd


def _reference(st: _Setup, controller: ACCController | None, v_sh: np.ndarray, n_b: np.ndarray, n_p: np.ndarray,
               out: np.ndarray, stats: np.ndarray) -> None:
    """The loop in Python around ACCController.step (the operation order of the fast kernel)."""
    A, B, C, D = st.Ap.tolist(), st.Bp.tolist(), st.Cp.tolist(), st.Dp.tolist()
    fp, ip = st.fp, st.ip
    nx = len(A)
    d = int(ip[_I_DELAY])
    dac, ulim = float(fp[_F_DAC]), float(fp[_F_ULIM])
    rng_b, rng_p, lsb_b, lsb_p = (float(fp[i]) for i in (_F_RNG_B, _F_RNG_P, _F_LSB_B, _F_LSB_P))
    half_b, half_p = int(ip[_I_HALF_B]), int(ip[_I_HALF_P])
    bound_a, bound_u, sat_frac = float(fp[_F_BOUND_A]), float(fp[_F_BOUND_U]), float(fp[_F_SAT_FRAC])
    block = int(ip[_I_BLOCK])
    c0, c1 = float(fp[_F_C0]), float(fp[_F_C1])
    use_td = controller is not None and bool(ip[_I_TD])
    loop0 = controller is not None and d == 0

    def adc(v: float, rg: float, lsb: float, half: int) -> tuple[float, bool]:
        over = abs(v) >= rg
        v = min(max(v, -rg), rg)
        if lsb > 0.0:
            q = float(np.rint(v / lsb))
            q = min(max(q, -float(half)), float(half) - 1.0)
            v = q * lsb
        return v, over

    ctl = None
    if controller is not None:
        ctl = copy.copy(controller)  # step() rebinds its state, so a shallow copy is independent
        ctl.reset()
    x = [0.0] * nx
    ring = [0.0] * max(d, 1)
    u_prev = 0.0
    n_sat = n_tdnl = n_ob = n_op = n_unc = sat_block = reason = 0
    n = v_sh.shape[0]
    done = n
    vs, nbl, npl = v_sh.tolist(), n_b.tolist(), n_p.tolist()
    for k in range(n):
        ush = vs[k - d] if k >= d else 0.0
        uc = ring[k % d] if d > 0 else u_prev
        # y = C x + D u_eff
        yb = 0.0
        for j in range(nx):
            yb += C[0][j] * x[j]
        yb += D[0][0] * ush
        yp0 = 0.0
        for j in range(nx):
            yp0 += C[1][j] * x[j]
        yp0 += D[1][0] * ush
        yb += D[0][1] * uc
        yp = yp0 + D[1][1] * uc
        mb, ob = adc(yb + nbl[k], rng_b, lsb_b, half_b)
        mp, op = adc(yp + npl[k], rng_p, lsb_p, half_p)
        u = 0.0
        if ctl is not None:
            if use_td and _td_nonlinear(ctl, mb):
                n_tdnl += 1
            if loop0:
                # d = 0: step copies of the controller until the coil value is a fixed point
                trial = copy.copy(ctl)
                u = trial.step(mb, mp)
                uc = u_prev
                it = 0
                while True:
                    ud = min(max(u, -dac), dac)
                    if abs(ud - uc) <= LOOP_RTOL * abs(ud) or it >= LOOP_MAX_ITER:
                        if it >= LOOP_MAX_ITER:
                            n_unc += 1
                        break
                    uc = ud
                    yb = 0.0
                    for j in range(nx):
                        yb += C[0][j] * x[j]
                    yb += D[0][0] * ush
                    yb += D[0][1] * uc
                    yp = yp0 + D[1][1] * uc
                    mb, ob = adc(yb + nbl[k], rng_b, lsb_b, half_b)
                    mp, op = adc(yp + npl[k], rng_p, lsb_p, half_p)
                    trial = copy.copy(ctl)
                    u = trial.step(mb, mp)
                    it += 1
                ctl = trial
            else:
                u = ctl.step(mb, mp)
        if not abs(yp) <= bound_a:
            reason, done = 1, k
            break
        if not abs(u) <= bound_u:
            reason, done = 2, k
            break
        ud = min(max(u, -dac), dac)
        if abs(u) >= ulim:
            n_sat += 1
            sat_block += 1
        elif ob or op:
            sat_block += 1
        if d > 0:
            ring[k % d] = ud
        else:
            uc = ud
        u_prev = ud
        n_ob += int(ob)
        n_op += int(op)
        out[0, k], out[1, k], out[2, k], out[3, k], out[4, k] = mb, mp, yb, yp, ud
        # x[k+1] = A x + B [u_sh, u_coil]
        xn = []
        for i in range(nx):
            acc = 0.0
            for j in range(nx):
                acc += A[i][j] * x[j]
            acc += B[i][0] * ush
            acc += B[i][1] * uc
            xn.append(acc)
        x = xn
        if (k + 1) % block == 0:
            # per block: every state finite, the observer's acceleration estimate bounded
            ok = all(abs(v) < math.inf for v in x)
            if ctl is not None:
                xs = ctl.state
                ok = ok and bool(np.all(np.abs(xs) < math.inf))
                if "obs" in ctl.state_layout:
                    xo0, xo1 = xs[ctl.state_layout["obs"]]
                    ok = ok and abs(c0 * xo0 + c1 * xo1) <= bound_a
            if not ok:
                reason, done = 4, k + 1
                break
            if sat_block > sat_frac * block:
                reason, done = 3, k + 1
                break
            sat_block = 0
    stats[:] = (done, n_sat, n_tdnl, n_ob, n_op, reason, n_unc)


# =============================================================================== simulate
def sensor_noise(config: SimConfig, n_samples: int, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Additive noise of both accelerometers, ``mean + white N(0, var) [+ flicker]``, m/s^2.

    Returns ``(noise_base, noise_payload)``, each (n_samples,); the base channel is drawn first.
    """
    out = []
    for name in ("base_acc", "payload_acc"):
        sc = config.sensors[name]
        e = rng.standard_normal(n_samples) * math.sqrt(sc.noise_var)
        if sc.flicker_corner_hz is not None and sc.noise_var > 0 and n_samples > 1:
            e = e + flicker_noise(n_samples, config.fs_hz, noise_var=sc.noise_var, corner_hz=sc.flicker_corner_hz, rng=rng)
        out.append(e + sc.noise_mean)
    return out[0], out[1]


def simulate(
    config: SimConfig,
    controller: ACCController | None,
    shaker_v: np.ndarray,
    *,
    noise: bool = True,
    rng: np.random.Generator | None = None,
    method: Method = "fast",
    label: str = "",
    check_block_samples: int = 1000,
    saturation_stop_fraction: float | None = 0.5,
) -> ClosedLoopRecord:
    """Run the closed loop on the simulated bench (the module docstring gives the loop).

    Parameters
    ----------
    config : the true bench (plant, shaker, sensors, delay, DAC range); may differ from the
        model the controller was designed on.  Dropouts and stuck sensors are not simulated.
    controller : the controller, or None for the passive bench (coil at 0 V).  A copy is reset
        and run; the caller's object is not changed.
    shaker_v : (n_samples,) shaker drive, V (clipped at ``config.dac_range_v``).
    noise : simulate the sensor noise (mean, white, flicker as configured); False for none.
    rng : generator of the noise (required when ``noise``).
    method : ``"fast"`` (compiled) or ``"reference"`` (Python, ACCController.step).
    label : configuration name, for the record and the error messages.
    check_block_samples : block length of the state and saturation checks, samples.
    saturation_stop_fraction : stop when in more than this fraction of a block's samples the coil
        is saturated or an ADC overloaded (None: never).

    Returns
    -------
    ClosedLoopRecord

    Raises
    ------
    UnstableError : the loop diverged (``err.record`` holds the samples before the stop).
    DesignError : a controller designed for another sample rate, or an unsolvable d = 0 loop.
    DataError : a bad drive or option.
    """
    _check_inputs(config, controller)
    if method not in typing.get_args(Method):
        raise DataError(f"method must be one of {typing.get_args(Method)}, got {method!r}")
    v = np.asarray(shaker_v, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise DataError(f"shaker_v must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise DataError("shaker_v must be finite (NaN or inf in the drive)")
    if (isinstance(check_block_samples, bool) or not isinstance(check_block_samples, (int, np.integer))
            or check_block_samples < 1):
        raise DataError(f"check_block_samples must be an integer >= 1, got {check_block_samples!r}")
    if saturation_stop_fraction is not None and not (0.0 <= saturation_stop_fraction <= 1.0):
        raise DataError(f"saturation_stop_fraction must be in [0, 1] or None, got {saturation_stop_fraction!r}")
    if noise and not isinstance(rng, np.random.Generator):
        raise DataError(f"noise=True needs rng, a numpy.random.Generator, got {rng!r}")
    n = v.shape[0]
    v = np.ascontiguousarray(np.clip(v, -config.dac_range_v, config.dac_range_v))
    if noise:
        n_b, n_p = sensor_noise(config, n, rng=rng)
    else:
        n_b = n_p = np.zeros(n)
    st = _setup(config, controller, v, check_block_samples=int(check_block_samples),
                saturation_stop_fraction=saturation_stop_fraction)
    out = np.zeros((5, n))
    stats = np.zeros(_NS, dtype=np.int64)
    if method == "fast":
        y_sb, y_sp = np.empty(n), np.empty(n)
        _get_shaker_kernel(st.Ap.shape[0])(st.Ap, st.Bp, st.Cp, st.Dp, v, int(config.io_delay_samples), y_sb, y_sp)
        kernel = _get_fast_kernel(st.Ac.shape[0], int(st.ip[_I_NF]))
        kernel(st.Ac, st.Bc, st.Cc, st.Dc, y_sb, y_sp, n_b, n_p, st.fp, st.ip, st.Af, st.Bf, st.Cf, st.Ch, st.gains,
               out, stats)
    else:
        _reference(st, controller, v, n_b, n_p, out, stats)
    done, n_sat, n_tdnl, n_ob, n_op, reason, n_unc = (int(s) for s in stats)
    stopped = reason != 0
    out.flags.writeable = False
    v.flags.writeable = False
    rec = ClosedLoopRecord(
        fs_hz=float(config.fs_hz), label=label,
        base_acc_mps2=out[0, :done], payload_acc_mps2=out[1, :done],
        base_acc_true_mps2=out[2, :done], payload_acc_true_mps2=out[3, :done],
        shaker_v=v[:done], coil_v=out[4, :done],
        n_saturated=n_sat, n_overload_base=n_ob, n_overload_payload=n_op, n_td_nonlinear=n_tdnl,
        n_loop_unconverged=n_unc, status="diverged" if stopped else "complete",
        stop_time_s=done / config.fs_hz if stopped else math.nan, reason=_STOP_REASONS[reason],
        io_delay_samples=int(config.io_delay_samples), u_limit_v=float(st.fp[_F_ULIM]), noise=bool(noise),
        method=method,
    )
    if stopped:
        what = _describe(controller, label)
        if reason == 3:
            msg = (f"closed loop stopped at t = {rec.stop_time_s:.3f} s ({what}): the coil was saturated or an ADC "
                   f"overloaded in more than {100 * saturation_stop_fraction:.0f} % of a {check_block_samples}-sample "
                   f"block (a saturated limit cycle or a gross overload); coil output set to 0 V")
        else:
            bound = st.fp[_F_BOUND_U] if reason == 2 else st.fp[_F_BOUND_A]
            unit = "V" if reason == 2 else "m/s^2"
            msg = (f"closed loop diverged at t = {rec.stop_time_s:.3f} s ({what}): {_STOP_REASONS[reason]} "
                   f"{bound:.3g} {unit} or not finite; coil output set to 0 V")
        err = UnstableError(msg)
        err.record = rec  # type: ignore[attr-defined]
        raise err
    return rec


def _describe(controller: ACCController | None, label: str) -> str:
    if controller is None:
        core = "passive"
    else:
        core = f"{controller.observer} observer, mode {controller.mode}, TD {'on' if controller.td_enabled else 'off'}"
    return f"configuration {label!r}: {core}" if label else f"configuration {core}"


# =============================================================================== linear closed loop
def _controller_ss(controller: ACCController) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    A, B, C, D = controller.linear_ss()
    return np.asarray(A, float), np.asarray(B, float), np.asarray(C, float), np.asarray(D, float)


def closed_loop_ss(
    config: SimConfig, controller: ACCController | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear discrete closed loop (no saturation, no ADC, TD in its linear regime).

    State ``[x_bench, shaker delay line (d), coil delay line (d), x_controller]``; inputs
    ``[v_shaker, noise_base, noise_payload]`` (V, m/s^2, m/s^2); outputs ``[base_meas,
    payload_meas, base_true, payload_true, coil_v]``.  Equals :func:`simulate` to rounding while
    no limit is reached.

    Returns (A, B, C, D) of shapes (n, n), (n, 3), (5, n), (5, 3).
    """
    _check_inputs(config, controller)
    model = discrete_model(config)
    Ap, Bp, Cp, Dp = model.A, model.B, model.C, model.D
    nx = Ap.shape[0]
    d = int(config.io_delay_samples)
    if controller is None:
        Ac, Bc, Cc, Dc = np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.zeros((1, 2))
    else:
        Ac, Bc, Cc, Dc = _controller_ss(controller)
    nc = Ac.shape[0]
    n = nx + 2 * d + nc
    nw = n + 3
    i_sh, i_co, i_c = nx, nx + d, nx + 2 * d

    def rows(i0: int, m: int) -> np.ndarray:
        E = np.zeros((m, nw))
        E[:, i0:i0 + m] = np.eye(m)
        return E

    def unit(i: int) -> np.ndarray:
        e = np.zeros(nw)
        e[i] = 1.0
        return e

    xp, xc = rows(0, nx), rows(i_c, nc)
    v, nb, npay = unit(n), unit(n + 1), unit(n + 2)
    uctl = (Cc @ xc)[0] if nc else np.zeros(nw)
    # the DAC values acting now: the oldest entries of the delay lines
    ush = v if d == 0 else unit(i_sh + d - 1)
    # y = C x + D u_eff, first without the coil term
    yb0 = Cp[0] @ xp + Dp[0, 0] * ush
    yp0 = Cp[1] @ xp + Dp[1, 0] * ush
    Dcb, Dcz = Dc[0, 0], Dc[0, 1]
    if d == 0:
        # u = C_c x_c + D_cb (yb0 + D_bu u + n_b) + D_cz (yp0 + D_pu u + n_p), solved for u
        den = 1.0 - Dcz * Dp[1, 1] - Dcb * Dp[0, 1]
        if abs(den) < 1e-12:
            raise DesignError("closed loop: the d = 0 algebraic loop 1 - D_cz D_pu = 0 has no solution")
        u = (uctl + Dcb * (yb0 + nb) + Dcz * (yp0 + npay)) / den
        uc = u
    else:
        uc = unit(i_co + d - 1)
    yb = yb0 + Dp[0, 1] * uc
    yp = yp0 + Dp[1, 1] * uc
    mb, mp = yb + nb, yp + npay
    if d > 0:
        u = uctl + Dcb * mb + Dcz * mp
    # x[k+1] = A x + B u_eff
    nxt = [Ap @ xp + np.outer(Bp[:, 0], ush) + np.outer(Bp[:, 1], uc)]
    if d > 0:
        # line[0][k+1] = input[k],  line[j][k+1] = line[j-1][k]
        for src, i0 in ((v, i_sh), (u, i_co)):
            line = np.zeros((d, nw))
            line[0] = src
            line[1:] = rows(i0, d)[:-1]
            nxt.append(line)
    if nc:
        nxt.append(Ac @ xc + np.outer(Bc[:, 0], mb) + np.outer(Bc[:, 1], mp))
    X = np.vstack(nxt)
    Y = np.vstack([mb, mp, yb, yp, u])
    return X[:, :n], X[:, n:], Y[:, :n], Y[:, n:]


@dataclasses.dataclass(frozen=True)
class ClosedLoopResponse:
    """Analytic closed-loop frequency responses from the shaker drive (noise free, linear).

    Attributes
    ----------
    freq_hz : (n,) Hz.
    base_per_v, payload_per_v : complex (n,), (m/s^2)/V, accelerations per shaker volt.
    coil_per_v : complex (n,), coil volts per shaker volt.
    T : complex (n,), predicted transmissibility ``payload_per_v / base_per_v``.
    """

    freq_hz: np.ndarray
    base_per_v: np.ndarray
    payload_per_v: np.ndarray
    coil_per_v: np.ndarray
    T: np.ndarray

    @property
    def T_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.T))


def closed_loop_response(config: SimConfig, controller: ACCController | None, freq_hz: np.ndarray) -> ClosedLoopResponse:
    """Closed-loop responses of one configuration on the true bench, in the z-domain.

    With ``G(z)`` the bench's discrete model (outputs ``[base, payload]``, inputs ``[shaker,
    coil]``, direct feed-through kept), ``K(z)`` the controller's ``linear_ss`` (inputs the two
    readings) and the delay ``z^-d`` on both DAC outputs::

        y = z^-d (G_sh v + G_u u),  u = K y   ->   (I - z^-d G_u K) y = z^-d G_sh v
        T = y_payload / y_base

    Parameters
    ----------
    freq_hz : (n,) frequencies, Hz, in [0, Nyquist).
    """
    _check_inputs(config, controller)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if f.ndim != 1 or not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(f >= config.fs_hz / 2):
        raise DataError(f"freq_hz must be finite, >= 0 and below Nyquist {config.fs_hz / 2:g} Hz")
    model = discrete_model(config)
    G = discrete_freq_response(model.A, model.B, model.C, model.D, f, config.fs_hz)  # (n, 2 out, 2 in)
    zd = np.exp(-2j * np.pi * f * int(config.io_delay_samples) / config.fs_hz)
    Gs = G[:, :, 0] * zd[:, None]
    Gu = G[:, :, 1] * zd[:, None]
    if controller is None:
        y = Gs
        u = np.zeros(f.shape, dtype=complex)
    else:
        A, B, C, D = _controller_ss(controller)
        if A.shape[0] == 0:
            K = np.broadcast_to(D.astype(complex), (f.size, 1, 2))
        else:
            K = discrete_freq_response(A, B, C, D, f, config.fs_hz)  # (n, 1, 2)
        # (I - G_u K) y = G_s v
        M = np.eye(2)[None] - Gu[:, :, None] * K
        y = np.linalg.solve(M, Gs[:, :, None])[:, :, 0]
        u = (K @ y[:, :, None])[:, 0, 0]
    return ClosedLoopResponse(freq_hz=f, base_per_v=y[:, 0], payload_per_v=y[:, 1], coil_per_v=u, T=y[:, 1] / y[:, 0])


def predicted_transmissibility(config: SimConfig, controller: ACCController | None, freq_hz: np.ndarray) -> np.ndarray:
    """Predicted base-to-payload transmissibility, complex (n,) (see :func:`closed_loop_response`)."""
    return closed_loop_response(config, controller, freq_hz).T


# =============================================================================== stability of the loop
@dataclasses.dataclass(frozen=True)
class LoopStability:
    """Stability of one configuration on the true bench.

    Attributes
    ----------
    spectral_radius : max |eigenvalue| of :func:`closed_loop_ss` (linear regime).
    stable : spectral_radius < 1.
    margins : of the feedback loop broken at the coil input, ``L = -K_z z^-d G_u,payload``
        (:func:`acc_bench.synthesis.loop_margins`; None without feedback).
    """

    spectral_radius: float
    stable: bool
    margins: Margins | None


def loop_gain(config: SimConfig, controller: ACCController, freq_hz: np.ndarray) -> np.ndarray:
    """Loop gain broken at the coil input on the true bench, ``L = -K_z(z) z^-d G_u,payload(z)``, (n,).

    ``K_z`` is the controller's response from the payload reading (volts per m/s^2), ``G_u,payload``
    the bench's coil-to-payload response with its feed-through; negative-feedback convention.
    """
    _check_inputs(config, controller)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    model = discrete_model(config)
    Gu = discrete_freq_response(model.A, model.B[:, 1:], model.C[1:], model.D[1:, 1:], f, config.fs_hz)[:, 0, 0]
    A, B, C, D = _controller_ss(controller)
    if A.shape[0]:
        Kz = discrete_freq_response(A, B[:, 1:], C, D[:, 1:], f, config.fs_hz)[:, 0, 0]
    else:
        Kz = np.full(f.shape, D[0, 1], dtype=complex)
    zd = np.exp(-2j * np.pi * f * int(config.io_delay_samples) / config.fs_hz)
    return -Kz * zd * Gu


def loop_stability(
    config: SimConfig, controller: ACCController | None, *, freq_hz: np.ndarray | None = None
) -> LoopStability:
    """Spectral radius of the linear closed loop and, with feedback, its margins (dense grid)."""
    A, _, _, _ = closed_loop_ss(config, controller)
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    margins = None
    if controller is not None and controller.mode in ("acc", "feedback"):
        f = default_grid(config.fs_hz) if freq_hz is None else np.asarray(freq_hz, dtype=float)
        margins = loop_margins(loop_gain(config, controller, f), f)
    return LoopStability(spectral_radius=rho, stable=bool(rho < 1.0), margins=margins)


# =============================================================================== closed-loop sweep
@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A closed-loop shaker sweep and the transmissibility measured from it.

    Attributes
    ----------
    label : configuration name.
    frf : payload over base reading from :func:`acc_bench.frf.periodic_frf` (lines in the sweep
        band are ``excited``).
    record : the run.
    rms_payload_mps2 : RMS of the payload reading over the analysed periods, mean removed.
    rms_payload_true_mps2 : the same for the true payload acceleration.
    rms_base_mps2 : RMS of the base reading over the analysed periods, mean removed.
    """

    label: str
    frf: FRF
    record: ClosedLoopRecord
    rms_payload_mps2: float
    rms_payload_true_mps2: float
    rms_base_mps2: float


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - np.mean(x)) ** 2)))


def sweep_from_record(record: ClosedLoopRecord, *, period_samples: int, n_transient_periods: int = 1,
                      band_hz: tuple[float, float] | None = None) -> SweepResult:
    """Transmissibility (payload/base) and RMS levels of a periodic-sweep record."""
    frf = periodic_frf(record.base_acc_mps2, record.payload_acc_mps2, record.fs_hz, period_samples=period_samples,
                       n_transient_periods=n_transient_periods, band_hz=band_hz, h_unit="(m/s^2)/(m/s^2)")
    N = int(period_samples)
    P = record.n_samples // N
    used = slice(int(n_transient_periods) * N, P * N)
    return SweepResult(label=record.label, frf=frf, record=record,
                       rms_payload_mps2=_rms(record.payload_acc_mps2[used]),
                       rms_payload_true_mps2=_rms(record.payload_acc_true_mps2[used]),
                       rms_base_mps2=_rms(record.base_acc_mps2[used]))


def closed_loop_sweep(
    config: SimConfig,
    controller: ACCController | None,
    sweep: Excitation,
    *,
    noise: bool = True,
    rng: np.random.Generator | None = None,
    n_transient_periods: int = 1,
    method: Method = "fast",
    label: str = "",
    saturation_stop_fraction: float | None = 0.5,
) -> SweepResult:
    """Drive the shaker with a periodic sweep in closed loop; payload/base with coherence, RMS.

    Parameters
    ----------
    sweep : a periodic excitation (``period_samples`` set, e.g. :func:`signals.log_sweep` with
        ``n_periods >= n_transient_periods + 2``) at ``config.fs_hz``.
    n_transient_periods : leading periods dropped (the loop's transient).
    Other parameters as :func:`simulate`.
    """
    if not isinstance(sweep, Excitation) or sweep.period_samples is None:
        raise DataError("sweep must be a periodic signals.Excitation (period_samples set)")
    if not math.isclose(sweep.fs_hz, config.fs_hz, rel_tol=1e-12):
        raise DataError(f"sweep is at fs_hz={sweep.fs_hz:g} Hz but the bench runs at {config.fs_hz:g} Hz")
    if sweep.n_periods < n_transient_periods + 2:
        raise DataError(f"sweep has {sweep.n_periods} periods; need n_transient_periods + 2 = {n_transient_periods + 2}")
    rec = simulate(config, controller, sweep.signal, noise=noise, rng=rng, method=method, label=label,
                   saturation_stop_fraction=saturation_stop_fraction)
    return sweep_from_record(rec, period_samples=sweep.period_samples, n_transient_periods=n_transient_periods,
                             band_hz=sweep.band_hz)
