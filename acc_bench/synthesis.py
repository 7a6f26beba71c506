"""Controller synthesis for active composite control (Eqs. 6-35 of the paper).

Pure functions from a :class:`~acc_bench.plant.Plant` (and the noise variance ``R``) to frozen
records: the feedforward (weak integrators), the tracking differentiator (TD), the LQR, the
Kalman filter, the Luenberger observer, the stability analysis, and one :class:`Design` holding
them all with a flat ``to_arrays`` / ``from_arrays`` form for the run file.

Conventions
-----------
* Sample rate ``fs_hz`` (default 5000 Hz), step ``dt_s = 1/fs_hz``.
* Plant state ``x = [y, y']`` (m, m/s); control input in volts through ``k_u`` (N/V); measured
  output the payload acceleration ``z = C x + D u`` (m/s^2), with direct feed-through ``D``.
* Observers are in the *current-estimate* (filter) form: the estimate ``x_hat[k]`` used by the
  LQR at sample ``k`` already contains the measurement ``z[k]``::

      x-[k]    = A_d x_hat[k-1] + B_d v[k-1]                 prediction
      x_hat[k] = x-[k] + K (z[k] - C_d x-[k] - D_d v[k])      correction (filter gain K)

  The *predictor* form ``x-[k+1] = A_d x-[k] + B_d v[k] + L (z[k] - C_d x-[k] - D_d v[k])``
  uses ``L = A_d K`` (python-control's ``dlqe`` returns this ``L``).
* ``u = -K_l x_hat`` (volts) for the feedback, ``u_ff = -G_FFC a_base / k_u`` for the feedforward.

The algebraic loop
------------------
With ``feedthrough="current"`` (the paper's Eq. 11, ``z[k] = C x[k] + D u[k]``) the
measurement the observer compares against depends on ``u[k]``, and ``u[k] = -K_l x_hat[k] + ...``
depends on the estimate being computed.  Substituting ``u_fb = -K_l x_hat`` into the correction
gives a linear equation in ``x_hat``, solved in closed form::

      x_hat = x- + K (z - C x- - D_u u_ff_obs - D_d d_hat + D_u K_l x_hat)
  =>  (I - K D_u K_l) x_hat = x- + K (z - C x- - D_u u_ff_obs - D_d d_hat)

(``D_u = k_u/m`` the volts column of ``D``, ``D_d = 1/m`` the disturbance-force column; ``u_ff_obs``
and ``d_hat`` are zero for ``observer_input="feedback"``).  ``M = (I - K D_u K_l)^-1`` is
precomputed; it exists when ``K_l K D_u != 1`` (checked).  This is a modelling fiction of the
paper's discrete model: a physical ADC sample taken at ``t = kT`` cannot see a DAC value computed
from it.  The causal alternative, ``feedthrough="previous"``, models the sample as taken just
before the DAC update, ``z[k] = C x[k] + D u[k-1]``, and has no algebraic loop; the closed-loop
simulation must use the same timing for its true plant.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path
from typing import Any, Literal

import numpy as np
import scipy.linalg
import scipy.signal

from .errors import DesignError, ProtocolError, UnstableError
from .plant import Plant, discrete_freq_response, zoh

ObserverInput = Literal["feedback", "full"]
ObserverKind = Literal["kalman", "luenberger"]
Mode = Literal["acc", "feedforward", "feedback"]
FFMethod = Literal["foh", "tustin", "zoh"]
GainForm = Literal["continuous", "discrete"]
Feedthrough = Literal["current", "previous"]

#: Default control rate, Hz (the protocol's fs_hz).
DEFAULT_FS_HZ = 5000.0
#: Weak-integrator cut-off, rad/s, and order (paper Sec. 3.1).
PAPER_ALPHA_RAD_PER_S = 2.0 * 2.0 * math.pi
PAPER_N = 2
#: LQR weights (paper Sec. 4.3).
PAPER_Q_L = ((1000.0, 0.0), (0.0, 1000.0))
PAPER_R_L = 1.0
#: Accelerometer noise variance (m/s^2)^2 and Kalman process noise of the experiment (Sec. 5.3).
PAPER_R = 0.0057
PAPER_Q_KF = 5e-5
#: TD speed factor r, m/s^4 (see :func:`tracking_differentiator`).
DEFAULT_TD_R = 1e10
#: TD filter factor h0 in samples (h0 = DEFAULT_TD_H0_SAMPLES / fs_hz).
DEFAULT_TD_H0_SAMPLES = 2.0
#: Luenberger observer: continuous poles this many times faster than the LQR closed loop.
DEFAULT_LUENBERGER_SPEED = 2.0
DEFAULT_LUENBERGER_ZETA = 0.7
#: Initial Kalman covariance P0 = p0 I for the time-varying filter, (m^2, (m/s)^2).
DEFAULT_KALMAN_P0 = 1e-6
#: A discrete design is refused when its spectral radius reaches 1 - this margin.
MARGINAL_TOL = 1e-9

DESIGN_SCHEMA_VERSION = 1


# =============================================================================== validation
def _finite_positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DesignError(f"{name} must be a finite number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise DesignError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _square_matrix(name: str, value: Any, n: int) -> np.ndarray:
    M = np.asarray(value, dtype=float)
    if M.ndim == 0:
        M = M * np.eye(n)
    elif M.ndim == 1 and M.shape[0] == n:
        M = np.diag(M)
    if M.shape != (n, n):
        raise DesignError(f"{name} must be a scalar, a length-{n} diagonal or an {n}x{n} matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise DesignError(f"{name} must be finite, got {M.tolist()}")
    return M


def _check_psd(name: str, M: np.ndarray, *, definite: bool) -> None:
    scale = max(float(np.max(np.abs(M))), 1e-300)
    if not np.allclose(M, M.T, rtol=0, atol=1e-12 * scale):
        raise DesignError(f"{name} must be symmetric, got {M.tolist()}")
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    if definite and not np.all(eig > 1e-12 * scale):
        raise DesignError(f"{name} must be positive definite, got eigenvalues {eig.tolist()}")
    if not definite:
        if np.all(M == 0):
            raise DesignError(f"{name} must not be zero (nothing to weight)")
        if np.any(eig < -1e-12 * scale):
            raise DesignError(f"{name} must be positive semi-definite, got eigenvalues {eig.tolist()}")


def _check_fs(fs_hz: Any) -> float:
    return _finite_positive("fs_hz", fs_hz)


def observability_rank(A: np.ndarray, C: np.ndarray, *, rtol: float = 1e-10) -> tuple[int, float]:
    """Rank and condition number of the observability matrix ``[C; C A; ...]`` (Eq. 25).

    Each row block is scaled to unit norm first (the plant's rows differ by ``k/m`` per power
    of ``A``), so the rank reflects geometry, not units.

    Returns
    -------
    rank : int
    cond : float, ratio of the largest to the smallest singular value (inf if rank deficient).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = A.shape[0]
    rows = []
    block = C
    for _ in range(n):
        norm = np.linalg.norm(block)
        rows.append(block / norm if norm > 0 else block)
        block = block @ A
    O = np.vstack(rows)
    sv = np.linalg.svd(O, compute_uv=False)
    rank = int(np.sum(sv > rtol * sv[0])) if sv[0] > 0 else 0
    cond = float(sv[0] / sv[-1]) if sv[-1] > rtol * sv[0] else math.inf
    return rank, cond


def _require_observable(A: np.ndarray, C: np.ndarray, what: str) -> None:
    rank, _ = observability_rank(A, C)
    if rank < A.shape[0]:
        raise DesignError(f"{what}: the pair (A, C) is not observable (observability rank {rank} < {A.shape[0]})")


# =============================================================================== feedforward
@dataclasses.dataclass(frozen=True)
class Feedforward:
    """Feedforward ``u_ff = -G_FFC(s) a_base / k_u`` with weak integrators (Eqs. 6-9).

    ``G_FFC(s) = H(alpha, n)^2 (c s + k)``, ``H(alpha, n) = (1/s) (s/(s+alpha))^n``, i.e.
    ``G_FFC = (c s + k) s^(2n-2) / (s + alpha)^(2n)`` in N per m/s^2.

    Attributes
    ----------
    num_force, den : continuous ``G_FFC`` polynomial coefficients in s (highest power first),
        N per (m/s^2).
    A_c, B_c, C_c, D_c : continuous state space, input m/s^2, output volts (includes ``-1/k_u``);
        shape (2n, 2n), (2n, 1), (1, 2n), (1, 1).
    A_d, B_d, C_d, D_d : its discrete realisation at ``fs_hz`` by ``method``.
    """

    alpha_rad_per_s: float
    n: int
    method: str
    prewarp_hz: float  # nan when not prewarped
    fs_hz: float
    ku_n_per_v: float
    num_force: np.ndarray
    den: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray
    A_d: np.ndarray
    B_d: np.ndarray
    C_d: np.ndarray
    D_d: np.ndarray

    @property
    def n_states(self) -> int:
        return self.A_d.shape[0]

    def continuous_response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Continuous response, volts per m/s^2: ``-G_FFC(j 2 pi f) / k_u``, shape (n_freq,)."""
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        return -np.polyval(self.num_force, s) / np.polyval(self.den, s) / self.ku_n_per_v

    def discrete_response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Discrete response at ``z = exp(j 2 pi f / fs)``, volts per m/s^2, shape (n_freq,)."""
        return discrete_freq_response(self.A_d, self.B_d, self.C_d, self.D_d, freq_hz, self.fs_hz)[:, 0, 0]

    def disturbance_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Discrete ``d_hat = G_FFC a_base`` (N): the same filter without ``-1/k_u``."""
        g = -self.ku_n_per_v
        return self.A_d, self.B_d, g * self.C_d, g * self.D_d


def _series(s1, s2):
    """State space of ``s2 * s1`` (s1 first): x = [x1, x2]."""
    A1, B1, C1, D1 = s1
    A2, B2, C2, D2 = s2
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1] = A1
    A[n1:, :n1] = B2 @ C1
    A[n1:, n1:] = A2
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def feedforward_design(
    plant: Plant,
    *,
    fs_hz: float = DEFAULT_FS_HZ,
    alpha_rad_per_s: float = PAPER_ALPHA_RAD_PER_S,
    n: int = PAPER_N,
    method: FFMethod = "foh",
    prewarp_hz: float | None = None,
) -> Feedforward:
    """Design the weak-integrator feedforward (Eqs. 6-9) and discretise it.

    Parameters
    ----------
    plant : model the feedforward inverts (its c, k, k_u).
    fs_hz : control rate, Hz.
    alpha_rad_per_s : weak-integrator cut-off alpha, rad/s (paper: 2 * 2 pi).
    n : weak-integrator order (paper: 2), integer >= 1.
    method : discretisation.

        * ``"foh"`` (default): first-order (triangle) hold equivalent. The input is a *sampled*
          acceleration, a smooth signal, not a staircase: the triangle hold models it as
          piecewise linear between samples, which is exact for a ramp and has the frequency
          response ``G_c(j w) sinc^2(w T / 2)`` (plus negligible aliasing for this low-pass):
          relative error ``(w T)^2 / 12``, 5.3e-3 at 200 Hz and 1.3e-3 at 100 Hz at 5 kHz. Poles
          map exactly (``z = exp(p T)``), so the weak-integrator corners stay where designed.
        * ``"tustin"``: bilinear, optionally prewarped at ``prewarp_hz``. Frequency warping
          ``w' = (2/T) tan(w T / 2)`` gives about twice the FOH error for this double-integrator
          like filter (``(w T)^2 / 6``, 1.0e-2 at 200 Hz), exact at the prewarp frequency only.
        * ``"zoh"``: treats the input as a staircase; adds a half-sample delay (phase error
          ``w T / 2`` = 0.126 rad at 200 Hz) that spoils the cancellation. For comparison only.

        The error matters because the feedforward works by cancellation: the residual
        ``|1 - (s/(s+alpha))^(2n)|`` is 0.04 at 200 Hz, so a relative error ``e`` of the
        discrete filter moves the feedforward-only transmissibility by about ``e / 0.04``:
        FOH keeps it within 0.06 dB of the formula over 5-200 Hz, Tustin within 0.5 dB (ideal
        D/A).  A zero-order-held D/A changes the sampled secondary path itself (the
        accelerometer's feed-through sees the held steps; with ``feedthrough="previous"`` one
        more sample of delay): see :func:`feedforward_transmissibility` with ``dac="zoh"``.
    prewarp_hz : Tustin prewarp frequency, Hz (None: none). Ignored by the other methods.

    Returns
    -------
    Feedforward
    """
    fs_hz = _check_fs(fs_hz)
    alpha = _finite_positive("alpha_rad_per_s", alpha_rad_per_s)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise DesignError(f"n (weak-integrator order) must be an integer >= 1, got {n!r}")
    n = int(n)
    if method not in typing.get_args(FFMethod):
        raise DesignError(f"method must be one of {typing.get_args(FFMethod)}, got {method!r}")
    if alpha >= math.pi * fs_hz:
        raise DesignError(f"alpha_rad_per_s={alpha} is above the Nyquist frequency {math.pi * fs_hz} rad/s")
    c, k, ku = plant.c_ns_per_m, plant.k_n_per_m, plant.ku_n_per_v
    dt = 1.0 / fs_hz

    # G_FFC = (c s + k) s^(2n-2) / (s + alpha)^(2n)       (Eq. 9)
    num_force = np.polymul([c, k], np.r_[1.0, np.zeros(2 * n - 2)])
    den = np.poly(np.full(2 * n, -alpha)).real

    # Series realisation, well scaled: (s/(s+alpha))^(2n-2), then (c s + k)/(s + alpha)^2, then -1/k_u.
    # s/(s+alpha) = 1 - alpha/(s+alpha):  x' = -alpha x + a,  y = -alpha x + a
    hp = (np.array([[-alpha]]), np.array([[1.0]]), np.array([[-alpha]]), np.array([[1.0]]))
    # (c s + k)/(s+alpha)^2:  x1' = x2,  x2' = -alpha^2 x1 - 2 alpha x2 + a,  y = k x1 + c x2
    lp = (
        np.array([[0.0, 1.0], [-alpha**2, -2 * alpha]]),
        np.array([[0.0], [1.0]]),
        np.array([[k, c]]),
        np.array([[0.0]]),
    )
    sys_c = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[1.0]]))
    for _ in range(2 * n - 2):
        sys_c = _series(sys_c, hp)
    sys_c = _series(sys_c, lp)
    A_c, B_c, C_c, D_c = sys_c
    C_c = -C_c / ku
    D_c = -D_c / ku

    prewarp = math.nan
    if method == "foh":
        A_d, B_d, C_d, D_d, _ = scipy.signal.cont2discrete((A_c, B_c, C_c, D_c), dt, method="foh")
    elif method == "zoh":
        A_d, B_d, C_d, D_d, _ = scipy.signal.cont2discrete((A_c, B_c, C_c, D_c), dt, method="zoh")
    else:
        dt_eff = dt
        if prewarp_hz is not None:
            prewarp = _finite_positive("prewarp_hz", prewarp_hz)
            if prewarp >= fs_hz / 2:
                raise DesignError(f"prewarp_hz={prewarp} must be below the Nyquist frequency {fs_hz / 2} Hz")
            w0 = 2 * math.pi * prewarp
            # Tustin with s = (w0 / tan(w0 T/2)) (z-1)/(z+1) is the plain bilinear map with this step:
            dt_eff = 2 * math.tan(w0 * dt / 2) / w0
        A_d, B_d, C_d, D_d, _ = scipy.signal.cont2discrete((A_c, B_c, C_c, D_c), dt_eff, method="bilinear")
    return Feedforward(
        alpha_rad_per_s=alpha,
        n=n,
        method=method,
        prewarp_hz=prewarp,
        fs_hz=fs_hz,
        ku_n_per_v=ku,
        num_force=np.asarray(num_force, dtype=float),
        den=np.asarray(den, dtype=float),
        A_c=A_c,
        B_c=B_c,
        C_c=C_c,
        D_c=D_c,
        A_d=np.asarray(A_d, dtype=float),
        B_d=np.asarray(B_d, dtype=float),
        C_d=np.asarray(C_d, dtype=float),
        D_d=np.asarray(D_d, dtype=float),
    )


def feedforward_formula(plant: Plant, freq_hz: np.ndarray, *, alpha_rad_per_s: float, n: int) -> np.ndarray:
    """Feedforward-only transmissibility on the matched model, ``G_aa (1 - (s/(s+alpha))^(2n))``.

    Complex, shape (n_freq,). ``G_aa - G_ua G_FFC / k_u = G_aa (1 - s^2 H^2)`` because
    ``G_fa (c s + k) / s^2 = G_aa``.
    """
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    return plant.G_aa(freq_hz) * (1 - (s / (s + alpha_rad_per_s)) ** (2 * n))


# =============================================================================== tracking differentiator
def fhan(x1: float, x2: float, r: float, h0: float) -> float:
    """Han's time-optimal synthesis function ``fhan(x1, x2, r, h0)`` (EQUATIONS.md, TD).

    ``x1`` the tracking error (m/s^2), ``x2`` its rate (m/s^3); returns the commanded second
    derivative (m/s^4), bounded by ``r``.
    """
    d = r * h0
    d0 = h0 * d
    y = x1 + h0 * x2
    if abs(y) > d0:
        a0 = math.sqrt(d * d + 8.0 * r * abs(y))
        a = x2 + 0.5 * (a0 - d) * (1.0 if y > 0 else -1.0)
    else:
        a = x2 + y / h0
    if abs(a) > d:
        return -r if a > 0 else r
    return -r * a / d


@dataclasses.dataclass(frozen=True)
class TrackingDifferentiator:
    """Han's discrete tracking differentiator on the measured base acceleration.

    ``fh = fhan(x1[k] - v[k], x2[k], r, h0)``, ``x1[k+1] = x1[k] + h x2[k]``,
    ``x2[k+1] = x2[k] + h fh``; the filtered acceleration output at sample ``k`` is the updated
    ``x1[k+1]`` (it depends on ``v`` up to ``k-1``: one sample of latency is inherent in the
    recursion).

    Attributes
    ----------
    r : speed factor, m/s^4 (bound on the commanded d^2 x1/dt^2).
    h0_s : filter factor, s.
    h_s : step, s (``1/fs_hz``).
    """

    r: float
    h0_s: float
    h_s: float

    def linear_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the TD in its linear regime, input ``v``, output ``x1[k+1]``.

        Inside ``|y| <= r h0^2`` and ``|a| <= r h0``, ``fhan = -(x1 - v)/h0^2 - 2 x2/h0``: a
        critically damped second-order low-pass with double pole at ``s = -1/h0``, stepped by
        forward Euler (discrete double pole at ``z = 1 - h/h0``), independent of ``r``.
        """
        h, h0 = self.h_s, self.h0_s
        # x1[k+1] = x1 + h x2 ;  x2[k+1] = x2 + h (-(x1 - v)/h0^2 - 2 x2/h0)
        A = np.array([[1.0, h], [-h / h0**2, 1.0 - 2.0 * h / h0]])
        B = np.array([[0.0], [h / h0**2]])
        # output x1[k+1] = x1[k] + h x2[k]
        C = np.array([[1.0, h]])
        D = np.array([[0.0]])
        return A, B, C, D

    def linear_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear-regime transfer function in z: ``g z / (z - p)^2``, ``p = 1 - h/h0``, ``g = (h/h0)^2``.

        Returns ``(num, den)`` in descending powers of z (``scipy.signal.freqz(num, den)`` form
        after dividing by the leading power).
        """
        p = 1.0 - self.h_s / self.h0_s
        g = (self.h_s / self.h0_s) ** 2
        return np.array([0.0, g, 0.0]), np.array([1.0, -2.0 * p, p * p])

    def linear_response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Linear-regime frequency response at ``z = exp(j 2 pi f h)``, shape (n_freq,)."""
        A, B, C, D = self.linear_ss()
        return discrete_freq_response(A, B, C, D, freq_hz, 1.0 / self.h_s)[:, 0, 0]


def tracking_differentiator(
    *, fs_hz: float = DEFAULT_FS_HZ, r: float = DEFAULT_TD_R, h0_s: float | None = None
) -> TrackingDifferentiator:
    """Choose the TD parameters (the paper gives none).

    In its linear regime the TD is the critically damped low-pass ``1/(1 + s h0)^2`` (stepped by
    Euler, :meth:`TrackingDifferentiator.linear_ss`); ``r`` only sets how large a signal stays
    in that regime.  The feedforward works by cancellation, so the TD's *phase lag* in
    10-100 Hz costs directly: a lag ``phi`` adds a residual of about ``phi`` to the
    feedforward's ``|1 - (s/(s+alpha))^4|`` (0.23 at 35 Hz, 0.08 at 100 Hz).  Its *noise*
    benefit is small where it matters: in 10-100 Hz it cannot remove sensor noise without
    removing the base signal, and above it ``G_aa`` and the double integration in ``G_FFC``
    already attenuate.  Linear regime at fs = 5 kHz, white noise of variance 0.0057 (m/s^2)^2
    (computed by :func:`td_linear_metrics`)::

        h0      -3 dB    phase lag at 35 / 100 Hz    noise variance out (ratio)
        1/fs      -       2.5 /  7.2 deg (1 sample)   0.0057  (1.00)
        2/fs    365 Hz    7.6 / 21.4 deg              0.00106 (0.185)
        3/fs    210 Hz   12.6 / 34.9 deg              0.00059 (0.104)
        5/fs    115 Hz   22.4 / 59.0 deg              0.00032 (0.056)
        10/fs    54 Hz   45.4 / 100  deg              0.00015 (0.026)

    Default ``h0 = 2/fs`` (0.4 ms at 5 kHz): the largest filter factor for which the
    feedforward-only attenuation averaged over 10-100 Hz is not worse than without the TD
    (-17.4 dB against -15.5 dB: part of the TD's lag cancels the weak integrators' phase lead
    ``4 atan(alpha/w)``, better at 35 Hz (-20.3 dB against -12.9 dB), worse at 100 Hz
    (-10.8 dB against -21.9 dB)), while it cuts the white-noise variance to 0.185 of its value
    and keeps the bandwidth at ten times the resonance.  I/O delay and the DAC's zero-order
    hold add lag of the same kind, so on a slow target prefer ``h0 = 1/fs`` or no TD.

    Default ``r = 1e10`` m/s^4: with ``h0 = 2/fs`` at 5 kHz the linear region
    ``|x1 - v + h0 x2| <= r h0^2 = 1600 m/s^2``, ``|fh| <= r`` holds for base accelerations up
    to the order of 10^3 m/s^2 at 200 Hz, so the TD is the linear filter above for every signal
    the bench produces (and the closed-loop prediction can use its linear TF); the
    time-optimal, overshoot-free slewing at rate ``r`` only engages on glitches larger than that.

    Parameters
    ----------
    fs_hz : control rate, Hz (step ``h = 1/fs_hz``).
    r : speed factor, m/s^4, > 0.
    h0_s : filter factor, s, >= 1/fs_hz (None: 2/fs_hz).
    """
    fs_hz = _check_fs(fs_hz)
    r = _finite_positive("r", r)
    h = 1.0 / fs_hz
    h0 = DEFAULT_TD_H0_SAMPLES * h if h0_s is None else _finite_positive("h0_s", h0_s)
    if h0 < h * (1 - 1e-12):
        raise DesignError(f"h0_s={h0} must be >= the step 1/fs_hz = {h} (Euler step of the TD)")
    return TrackingDifferentiator(r=r, h0_s=h0, h_s=h)


@dataclasses.dataclass(frozen=True)
class TDMetrics:
    """Linear-regime figures of a TD: what it does to noise and phase.

    Attributes
    ----------
    freq_hz : frequencies evaluated, Hz, shape (n,).
    gain_db, phase_deg : response at ``freq_hz`` (phase negative = lag), shape (n,).
    f3db_hz : -3 dB bandwidth, Hz (nan if none below Nyquist).
    variance_ratio : output/input variance for white input (sum of the squared impulse response).
    noise_var_in, noise_var_out : white-noise variance in and out, (m/s^2)^2.
    """

    freq_hz: np.ndarray
    gain_db: np.ndarray
    phase_deg: np.ndarray
    f3db_hz: float
    variance_ratio: float
    noise_var_in: float
    noise_var_out: float


def td_linear_metrics(
    td: TrackingDifferentiator, *, freq_hz: np.ndarray = (10.0, 35.0, 100.0), noise_var: float = PAPER_R
) -> TDMetrics:
    """Bandwidth, gain/phase at ``freq_hz`` and white-noise variance reduction of the linear TD."""
    freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    fs_hz = 1.0 / td.h_s
    H = td.linear_response(freq_hz)
    grid = np.linspace(0.0, fs_hz / 2, 200001)[1:]
    mag = np.abs(td.linear_response(grid))
    below = np.nonzero(mag < 1 / math.sqrt(2))[0]
    if below.size:
        i = below[0]
        # linear interpolation of |H| between the bracketing grid points
        f3 = float(np.interp(1 / math.sqrt(2), [mag[i], mag[i - 1]], [grid[i], grid[i - 1]])) if i > 0 else float(grid[0])
    else:
        f3 = math.nan
    # variance ratio of white noise = sum h[k]^2 = trace(C W C^T) + D^2, W = A W A^T + B B^T
    A, B, C, D = td.linear_ss()
    W = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
    ratio = float((C @ W @ C.T + D @ D.T)[0, 0])
    return TDMetrics(
        freq_hz=freq_hz,
        gain_db=20 * np.log10(np.abs(H)),
        phase_deg=np.degrees(np.angle(H)),
        f3db_hz=f3,
        variance_ratio=ratio,
        noise_var_in=float(noise_var),
        noise_var_out=float(noise_var) * ratio,
    )


# =============================================================================== LQR
def lqr_continuous(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous LQR (Eqs. 21-24): minimise ``1/2 int (x^T Q x + u^T R u) dt``, ``u = -K x``.

    Returns
    -------
    K : (m, n) gain, ``K = R^-1 B^T P``.
    P : (n, n) solution of ``A^T P + P A - P B R^-1 B^T P + Q = 0``.
    poles : (n,) closed-loop eigenvalues of ``A - B K``, rad/s.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    Q = _square_matrix("Q_l", Q, A.shape[0])
    R = _square_matrix("R_l", R, B.shape[1])
    _check_psd("Q_l", Q, definite=False)
    _check_psd("R_l", R, definite=True)
    try:
        # A^T P + P A - P B R^-1 B^T P + Q = 0
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"LQR: no stabilising solution of the continuous Riccati equation ({exc})") from None
    # K = R^-1 B^T P
    K = np.linalg.solve(R, B.T @ P)
    poles = np.linalg.eigvals(A - B @ K)
    if not np.all(poles.real < 0):
        raise DesignError(f"LQR: closed loop not stable (poles {poles.tolist()}); is (Q_l, A) detectable?")
    return K, P, poles


def sampled_cost(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discrete weights of the continuous cost for a zero-order-held input (Van Loan).

    ``int_0^T (x^T Q x + u^T R u) dt = x_k^T Q_d x_k + 2 x_k^T N_d u_k + u_k^T R_d u_k``.

    Returns
    -------
    Q_d (n, n), R_d (m, m), N_d (n, m).
    """
    n, m = B.shape
    F = np.zeros((n + m, n + m))
    F[:n, :n] = A
    F[:n, n:] = B
    W = scipy.linalg.block_diag(Q, R)
    M = np.zeros((2 * (n + m), 2 * (n + m)))
    M[: n + m, : n + m] = -F.T
    M[: n + m, n + m :] = W
    M[n + m :, n + m :] = F
    E = scipy.linalg.expm(M * dt_s)
    Phi = E[n + m :, n + m :]
    # int_0^T expm(F t)^T W expm(F t) dt = Phi^T E12
    G = Phi.T @ E[: n + m, n + m :]
    G = 0.5 * (G + G.T)
    return G[:n, :n], G[n:, n:], G[:n, n:]


def lqr_discrete(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR of the sampled continuous cost on the ZOH model.

    ``A_d, B_d = zoh(A, B, dt)``, weights from :func:`sampled_cost`, then
    ``P = A_d^T P A_d - (A_d^T P B_d + N)(R_d + B_d^T P B_d)^-1 (B_d^T P A_d + N^T) + Q_d`` and
    ``K = (R_d + B_d^T P B_d)^-1 (B_d^T P A_d + N^T)``; tends to the continuous gain as dt -> 0.

    Returns
    -------
    K (m, n), P (n, n), poles (n,) eigenvalues of ``A_d - B_d K`` (z-plane).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    Q = _square_matrix("Q_l", Q, A.shape[0])
    R = _square_matrix("R_l", R, B.shape[1])
    _check_psd("Q_l", Q, definite=False)
    _check_psd("R_l", R, definite=True)
    Ad, Bd = zoh(A, B, dt_s)
    Qd, Rd, Nd = sampled_cost(A, B, Q, R, dt_s)
    try:
        P = scipy.linalg.solve_discrete_are(Ad, Bd, Qd, Rd, s=Nd)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"LQR: no stabilising solution of the discrete Riccati equation ({exc})") from None
    # K = (R_d + B_d^T P B_d)^-1 (B_d^T P A_d + N^T)
    K = np.linalg.solve(Rd + Bd.T @ P @ Bd, Bd.T @ P @ Ad + Nd.T)
    poles = np.linalg.eigvals(Ad - Bd @ K)
    return K, P, poles


@dataclasses.dataclass(frozen=True)
class LQRDesign:
    """LQR on the voltage input ``B = [0, k_u/m]^T`` (Eqs. 21-24).

    Attributes
    ----------
    Q_l (2, 2), R_l (1, 1) : weights (state in m, m/s; input in V).
    K_continuous (1, 2) : ``[k1, k2]``, V/m and V/(m/s); S_continuous (2, 2); poles_continuous
        (2,) rad/s.
    K_discrete (1, 2), S_discrete, poles_discrete (z) : discrete LQR at ``fs_hz``
        (:func:`lqr_discrete`).
    poles_sampled (2,) : eigenvalues of ``A_d - B_d K_continuous`` (the continuous gain applied
        at the sample rate).
    gain_form : which gain the controller uses (``"continuous"`` default: the paper's gains).
    """

    Q_l: np.ndarray
    R_l: np.ndarray
    K_continuous: np.ndarray
    S_continuous: np.ndarray
    poles_continuous: np.ndarray
    K_discrete: np.ndarray
    S_discrete: np.ndarray
    poles_discrete: np.ndarray
    poles_sampled: np.ndarray
    gain_form: str
    fs_hz: float

    @property
    def K(self) -> np.ndarray:
        """The gain the controller applies, (1, 2)."""
        return self.K_continuous if self.gain_form == "continuous" else self.K_discrete

    @property
    def k1(self) -> float:
        return float(self.K[0, 0])

    @property
    def k2(self) -> float:
        return float(self.K[0, 1])


def lqr_design(
    plant: Plant,
    *,
    fs_hz: float = DEFAULT_FS_HZ,
    Q_l: Any = PAPER_Q_L,
    R_l: Any = PAPER_R_L,
    gain_form: GainForm = "continuous",
) -> LQRDesign:
    """LQR on the voltage input from the plant model.

    ``gain_form="continuous"`` (default) applies the continuous gains ``[k1, k2]`` at the sample
    rate, as the paper does (its reported 0.06, 29.58 are continuous gains).  Applied at 5 kHz
    they move the closed-loop poles by under 1 % (-93.8 +/- 201.0j to -95.5 +/- 202.4j rad/s,
    the half-sample lag of the held velocity feedback).  The discrete LQR of the same sampled
    cost (``"discrete"``) gives k2 = 29.03 (-1.9 %) and k1 = -143 V/m: the displacement weight
    is nearly irrelevant here (k_u k1 = 0.27 N/m against k = 37400 N/m), and the discrete gain
    uses it to undo the stiffening of that lag, ``k2 T w_n^2 / 2 = 146 V/m``; its poles match
    the continuous design to 4e-5.
    """
    fs_hz = _check_fs(fs_hz)
    if gain_form not in typing.get_args(GainForm):
        raise DesignError(f"gain_form must be one of {typing.get_args(GainForm)}, got {gain_form!r}")
    A, B, _, _ = plant.voltage_ss()
    Q = _square_matrix("Q_l", Q_l, 2)
    R = _square_matrix("R_l", R_l, 1)
    Kc, Sc, pc = lqr_continuous(A, B, Q, R)
    Kd, Sd, pd = lqr_discrete(A, B, Q, R, dt_s=1.0 / fs_hz)
    Ad, Bd = zoh(A, B, 1.0 / fs_hz)
    ps = np.linalg.eigvals(Ad - Bd @ Kc)
    return LQRDesign(
        Q_l=Q, R_l=R, K_continuous=Kc, S_continuous=Sc, poles_continuous=pc.astype(complex),
        K_discrete=Kd, S_discrete=Sd, poles_discrete=pd.astype(complex), poles_sampled=ps.astype(complex),
        gain_form=gain_form, fs_hz=fs_hz,
    )


# =============================================================================== observer model
def observer_model(
    plant: Plant, *, fs_hz: float, observer_input: ObserverInput
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Discrete model the observers run (ZOH of the plant at ``fs_hz``), Eqs. 10-12.

    Inputs ``v``: ``[u_volts]`` for ``observer_input="feedback"``, ``[u_volts, d_force_n]`` for
    ``"full"`` (``d = c y_d' + k y_d`` enters through ``B = [0, 1/m]^T``, ``D = 1/m``).
    Output: payload acceleration, m/s^2.

    Returns
    -------
    A_d (2, 2), B_d (2, n_v), C_d (1, 2), D_d (1, n_v)
    """
    if observer_input not in typing.get_args(ObserverInput):
        raise DesignError(f"observer_input must be one of {typing.get_args(ObserverInput)}, got {observer_input!r}")
    A, B, C, D = plant.full_ss()
    if observer_input == "feedback":
        B, D = B[:, :1], D[:, :1]
    Ad, Bd = zoh(A, B, 1.0 / _check_fs(fs_hz))
    return Ad, Bd, C.copy(), D.copy()


# =============================================================================== Kalman filter
def kalman_steady_state(
    Ad: np.ndarray, Cd: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady-state Kalman filter (current-estimate form) from the discrete Riccati equation.

    ``P- = A P- A^T - A P- C^T (C P- C^T + R)^-1 C P- A^T + Q`` (the limit of Eqs. 14-17).

    Returns
    -------
    K_filter (n, p) : ``P- C^T (C P- C^T + R)^-1``, the correction gain of Eq. 16.
    P_prior (n, n) : ``P-``, the predicted covariance.
    P_post (n, n) : ``(I - K C) P-``, the filtered covariance.
    """
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    n = Ad.shape[0]
    Cd = np.asarray(Cd, dtype=float).reshape(-1, n)
    Q = _square_matrix("Q", Q, n)
    R = _square_matrix("R", R, Cd.shape[0])
    _check_psd("Q", Q, definite=False)
    _check_psd("R", R, definite=True)
    _require_observable(Ad, Cd, "Kalman filter")
    try:
        # dual of the control DARE: a = A^T, b = C^T
        P = scipy.linalg.solve_discrete_are(Ad.T, Cd.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman filter: no stabilising solution of the discrete Riccati equation ({exc})") from None
    P = 0.5 * (P + P.T)
    # K = P- C^T (C P- C^T + R)^-1
    S = Cd @ P @ Cd.T + R
    K = np.linalg.solve(S.T, (P @ Cd.T).T).T
    # P = (I - K C) P-
    Ppost = (np.eye(n) - K @ Cd) @ P
    return K, P, 0.5 * (Ppost + Ppost.T)


def kalman_gain_sequence(
    Ad: np.ndarray, Cd: np.ndarray, Q: np.ndarray, R: np.ndarray, P0: np.ndarray, *, n_steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time-varying Kalman gains (Eqs. 14-17) with the Joseph-form covariance update.

    ``P-[0] = P0`` is the prior covariance at the first sample. For ``k = 0 .. n_steps-1``::

        K[k]    = P-[k] C^T (C P-[k] C^T + R)^-1                   (Eq. 16)
        P[k]    = (I - K C) P-[k] (I - K C)^T + K R K^T             (Eq. 17, Joseph form)
        P-[k+1] = A P[k] A^T + Q                                    (Eq. 15)

    The gains do not depend on the data (linear model), so the kernel can precompute them.

    Returns
    -------
    K (n_steps, n, p), P_prior (n_steps, n, n), P_post (n_steps, n, n)
    """
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    n = Ad.shape[0]
    Cd = np.asarray(Cd, dtype=float).reshape(-1, n)
    Q = _square_matrix("Q", Q, n)
    R = _square_matrix("R", R, Cd.shape[0])
    P = _square_matrix("P0", P0, n)
    _check_psd("P0", P, definite=False)
    if n_steps < 1:
        raise DesignError(f"n_steps must be >= 1, got {n_steps}")
    I = np.eye(n)
    Ks = np.empty((n_steps, n, Cd.shape[0]))
    Pp = np.empty((n_steps, n, n))
    Pf = np.empty((n_steps, n, n))
    for k in range(n_steps):
        Pp[k] = P
        # K = P- C^T (C P- C^T + R)^-1
        S = Cd @ P @ Cd.T + R
        K = np.linalg.solve(S.T, (P @ Cd.T).T).T
        # P = (I - K C) P- (I - K C)^T + K R K^T
        IKC = I - K @ Cd
        Pk = IKC @ P @ IKC.T + K @ R @ K.T
        Ks[k] = K
        Pf[k] = Pk
        # P- = A P A^T + Q
        P = Ad @ Pk @ Ad.T + Q
    return Ks, Pp, Pf


@dataclasses.dataclass(frozen=True)
class KalmanDesign:
    """Discrete Kalman filter on the ZOH plant model, current-estimate form.

    Attributes
    ----------
    Q (2, 2) : process-noise covariance (m^2, (m/s)^2), Eq. 13 / 38.
    R (1, 1) : measurement-noise variance, (m/s^2)^2.
    p0 : initial covariance ``P0 = p0 I`` of the time-varying filter.
    K_filter (2, 1) : steady-state correction gain, ``x_hat = x- + K (z - z-)``.
    L_predictor (2, 1) : ``A_d K_filter``, the predictor-form gain (python-control ``dlqe``).
    P_prior, P_post (2, 2) : steady-state covariances before and after the correction.
    poles (2,) : estimation-error poles, eigenvalues of ``(I - K C) A_d`` (z-plane).
    """

    Q: np.ndarray
    R: np.ndarray
    p0: float
    K_filter: np.ndarray
    L_predictor: np.ndarray
    P_prior: np.ndarray
    P_post: np.ndarray
    poles: np.ndarray

    def gain_sequence(self, Ad: np.ndarray, Cd: np.ndarray, *, rtol: float = 1e-10, max_steps: int = 200_000) -> np.ndarray:
        """Time-varying gains from ``P0 = p0 I`` until they agree with ``K_filter`` to ``rtol``.

        ``rtol`` is relative to ``max |K_filter|``; the Riccati recursion itself settles about
        1e-12 away from the DARE solution (rounding), so do not ask for less than ~1e-11.
        At 5 kHz on the paper's plant the default takes about 10^4 steps (2 s of signal).

        Returns K, shape (n_steps, 2, 1); the last entry is within ``rtol`` of ``K_filter``.
        """
        out = []
        P0 = self.p0 * np.eye(Ad.shape[0])
        chunk = 256
        scale = float(np.max(np.abs(self.K_filter))) or 1.0
        while sum(len(c) for c in out) < max_steps:
            Ks, _, Pf = kalman_gain_sequence(Ad, Cd, self.Q, self.R, P0, n_steps=chunk)
            err = np.max(np.abs(Ks - self.K_filter[None]), axis=(1, 2)) / scale
            done = np.nonzero(err <= rtol)[0]
            if done.size:
                out.append(Ks[: done[0] + 1])
                return np.concatenate(out)
            out.append(Ks)
            P0 = Ad @ Pf[-1] @ Ad.T + self.Q
            chunk = min(chunk * 2, 65536)
        raise DesignError(f"Kalman filter: time-varying gain did not converge to rtol={rtol} in {max_steps} steps")


def kalman_design(
    plant: Plant, *, fs_hz: float = DEFAULT_FS_HZ, R: float, q: Any = PAPER_Q_KF, p0: float = DEFAULT_KALMAN_P0
) -> KalmanDesign:
    """Kalman filter on the plant's discrete model (Eqs. 10-20).

    Parameters
    ----------
    plant : model; the filter gain depends on (A_d, C_d) only, not on the observer input.
    fs_hz : control rate, Hz.
    R : accelerometer noise variance at the control rate, (m/s^2)^2 (paper: 0.0057).
    q : process noise: a scalar ``q`` (``Q = q I``, Eq. 38; paper simulation 1e-3 and 1e-6,
        experiment 5e-5, the default), a length-2 diagonal or a 2x2 matrix.
    p0 : initial covariance ``P0 = p0 I`` for the time-varying filter (m^2 and (m/s)^2;
        1e-6: 1 mm and 1 mm/s standard deviation).

    Notes
    -----
    With states in m and m/s, ``C = [-k/m, -c/m]`` is about ``[-4.9e4, -12.5]`` on the paper's
    plant, so ``Q = q I`` puts ``q |C|^2 = 2.4e9 q`` (m/s^2)^2 of model uncertainty per sample
    on the measurement against ``R = 0.0057``.  For every ``q >= 1e-8`` the filter is therefore
    measurement-dominated and practically the same: ``K = [-2.032e-5, -2.047e-6]`` (4 digits)
    and error poles ``|z| ~ 0`` and 0.999 for q = 1e-8, 1e-6, 5e-5 and 1e-3; the gain starts
    to depend on q only below ~1e-10 (``|z| = 0.97`` double at 1e-14).  The paper's q = 1e-3
    and 1e-6 thus give the same filter in this parametrisation.
    """
    Ad, _, Cd, _ = observer_model(plant, fs_hz=fs_hz, observer_input="feedback")
    Q = _square_matrix("q", q, 2)
    Rm = _square_matrix("R", _finite_positive("R", R), 1)
    p0 = _finite_positive("p0", p0)
    K, Pp, Pf = kalman_steady_state(Ad, Cd, Q, Rm)
    poles = np.linalg.eigvals((np.eye(2) - K @ Cd) @ Ad)
    return KalmanDesign(Q=Q, R=Rm, p0=p0, K_filter=K, L_predictor=Ad @ K, P_prior=Pp, P_post=Pf, poles=poles.astype(complex))


# =============================================================================== Luenberger observer
def luenberger_gain(Ad: np.ndarray, Cd: np.ndarray, poles_z: np.ndarray) -> np.ndarray:
    """Current-estimate observer gain ``K`` placing the eigenvalues of ``(I - K C) A_d``.

    The posterior error obeys ``e[k+1] = (I - K C) A_d e[k]``; ``eig((I - K C) A) =
    eig(A - K (C A))``, a pole placement on the pair ``(A, C A)``, solved on its dual.

    Returns K, shape (n, p).
    """
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    n = Ad.shape[0]
    Cd = np.asarray(Cd, dtype=float).reshape(-1, n)
    poles_z = np.asarray(poles_z, dtype=complex)
    if poles_z.shape != (n,):
        raise DesignError(f"Luenberger: need {n} poles, got {poles_z.shape}")
    if np.any(np.abs(poles_z) >= 1.0):
        raise DesignError(f"Luenberger: requested poles must lie inside the unit circle, got {poles_z.tolist()}")
    _require_observable(Ad, Cd, "Luenberger observer")
    CA = Cd @ Ad
    try:
        res = scipy.signal.place_poles(Ad.T, CA.T, poles_z)
    except ValueError as exc:
        raise DesignError(f"Luenberger: pole placement failed ({exc})") from None
    return np.asarray(res.gain_matrix, dtype=float).T


@dataclasses.dataclass(frozen=True)
class LuenbergerDesign:
    """Luenberger observer by pole placement, current-estimate form (same model as the KF).

    Attributes
    ----------
    speed_factor, zeta : pole rule (see :func:`luenberger_design`).
    poles_continuous (2,) rad/s : target continuous poles; poles (2,) their z = exp(s T).
    K_filter (2, 1), L_predictor (2, 1) : correction gain and ``A_d K_filter``.
    """

    speed_factor: float
    zeta: float
    poles_continuous: np.ndarray
    poles: np.ndarray
    K_filter: np.ndarray
    L_predictor: np.ndarray


def luenberger_design(
    plant: Plant,
    lqr: LQRDesign,
    *,
    fs_hz: float = DEFAULT_FS_HZ,
    speed_factor: float = DEFAULT_LUENBERGER_SPEED,
    zeta: float = DEFAULT_LUENBERGER_ZETA,
) -> LuenbergerDesign:
    """Place the observer poles ``speed_factor`` times faster than the LQR closed loop.

    Continuous target ``s = w_o (-zeta +/- j sqrt(1 - zeta^2))``, ``w_o = speed_factor *
    max |p_LQR|``, mapped by ``z = exp(s T)``.  On the paper's plant the LQR closed loop has
    ``|p| = 222 rad/s`` at damping 0.42 (decay rate 94 1/s).  Faster observer poles mean
    larger gains on the noisy accelerometer and, as for any observer-based state feedback, a
    smaller robustness of the loop (loop broken at the plant input, R = 0.0057, 5 kHz,
    zeta = 0.7)::

        speed   observer |p|   gain margin   phase margin   min|1+L|   velocity-estimate noise
        1.5     333 rad/s      10.9 dB       62.6 deg       0.65       0.64e-4 m/s rms
        2       444 rad/s       7.1 dB       51.5 deg       0.52       1.0e-4
        3       666 rad/s       4.5 dB       42.4 deg       0.38       2.0e-4
        4       888 rad/s       3.4 dB       38.5 deg       0.31       3.2e-4
        8       1775 rad/s      1.8 dB       32.1 deg       0.18       9.5e-4

    Default (2, 0.7): the error decays at 0.7 * 444 = 311 1/s, 3.3 times faster than the LQR
    closed loop (so the LQR acts on converged estimates), while the gain margin stays above
    6 dB and the phase margin above 45 deg, which the 20 % model-error cases need; the 0.7
    damping avoids a resonant noise peak.  A slower observer trusts the model more, which is
    the Luenberger's weakness under model error (the comparison the paper makes).
    """
    fs_hz = _check_fs(fs_hz)
    speed = _finite_positive("speed_factor", speed_factor)
    zeta = _finite_positive("zeta", zeta)
    if zeta >= 1.0:
        raise DesignError(f"zeta must be < 1 (a complex pair), got {zeta}")
    w_cl = float(np.max(np.abs(lqr.poles_continuous)))
    w_o = speed * w_cl
    s = w_o * np.array([-zeta + 1j * math.sqrt(1 - zeta**2), -zeta - 1j * math.sqrt(1 - zeta**2)])
    if w_o * math.sqrt(1 - zeta**2) >= math.pi * fs_hz:
        raise DesignError(f"Luenberger: observer poles at {w_o / (2 * math.pi):.1f} Hz are above the Nyquist frequency")
    z = np.exp(s / fs_hz)
    Ad, _, Cd, _ = observer_model(plant, fs_hz=fs_hz, observer_input="feedback")
    K = luenberger_gain(Ad, Cd, z)
    return LuenbergerDesign(speed_factor=speed, zeta=zeta, poles_continuous=s, poles=z, K_filter=K, L_predictor=Ad @ K)


# =============================================================================== controller as a linear system
def _mode_flags(mode: str) -> tuple[bool, bool]:
    if mode not in typing.get_args(Mode):
        raise DesignError(f"mode must be one of {typing.get_args(Mode)}, got {mode!r}")
    return mode in ("acc", "feedforward"), mode in ("acc", "feedback")


@dataclasses.dataclass(frozen=True)
class ControllerStructure:
    """What one controller configuration contains, and where each block sits in its state.

    ``slices`` maps block name (``"td"``, ``"ff"``, ``"dhat"``, ``"obs"``, ``"vprev"``) to its
    slice of the state vector; absent blocks are not in the state.  The order is the same in
    :func:`controller_ss` and in :class:`acc_bench.controller.ACCController.state`.
    """

    use_ff: bool
    use_fb: bool
    use_td: bool
    use_dhat: bool
    use_vprev: bool
    n_v: int
    slices: dict[str, slice]
    n_states: int


def controller_structure(design: "Design", *, mode: Mode, td_enabled: bool) -> ControllerStructure:
    """State layout of the controller for ``mode`` and ``td_enabled`` (see :class:`ControllerStructure`)."""
    use_ff, use_fb = _mode_flags(mode)
    use_td = bool(td_enabled) and use_ff
    full = design.observer_input == "full"
    use_dhat = full and use_fb
    use_vprev = design.feedthrough == "previous" and use_fb
    n_v = 2 if full else 1
    nf = design.feedforward.n_states
    sizes = [("td", 2 if use_td else 0), ("ff", nf if use_ff else 0), ("dhat", nf if use_dhat else 0),
             ("obs", 2 if use_fb else 0), ("vprev", n_v if use_vprev else 0)]
    slices, i = {}, 0
    for name, size in sizes:
        if size:
            slices[name] = slice(i, i + size)
            i += size
    return ControllerStructure(use_ff, use_fb, use_td, use_dhat, use_vprev, n_v, slices, i)


def algebraic_loop_matrix(design: "Design", K: np.ndarray) -> np.ndarray:
    """``M = (I - K D_u K_l)^-1`` resolving the feed-through loop (module docstring).

    Raises DesignError when ``I - K D_u K_l`` is singular (``K_l K D_u = 1``).
    """
    Du = design.plant.ku_n_per_v / design.plant.m_kg
    Kl = design.lqr.K
    G = np.eye(2) - K @ (Du * Kl)
    det = float(np.linalg.det(G))
    if abs(det) < 1e-12:
        raise DesignError(f"algebraic loop z[k] <-> u[k] has no solution: det(I - K D K_l) = {det:.3g}")
    return np.linalg.inv(G)


def controller_ss(
    design: "Design", *, observer: ObserverKind, mode: Mode = "acc", td_enabled: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Discrete state space of the controller: inputs ``[a_base_meas, a_payload_meas]`` (m/s^2),
    output volts; no saturation.  The TD enters in its linear regime (exact while
    ``|x1 - v + h0 x2| <= r h0^2`` and ``|fhan| <= r``).

    Every signal is built as a row map over ``[x; w]`` (states, inputs) in the order of
    :func:`controller_structure`; the kernel in ``controller.py`` computes the same per sample.

    Returns
    -------
    A (n, n), B (n, 2), C (1, n), D (1, 2)
    """
    st = controller_structure(design, mode=mode, td_enabled=td_enabled)
    n = st.n_states
    nw = n + 2
    iab, iz = n, n + 1

    def unit(i: int) -> np.ndarray:
        r = np.zeros(nw)
        r[i] = 1.0
        return r

    def block(name: str) -> np.ndarray:
        sl = st.slices[name]
        E = np.zeros((sl.stop - sl.start, nw))
        E[:, sl] = np.eye(sl.stop - sl.start)
        return E

    nxt: dict[str, np.ndarray] = {}
    ab = unit(iab)
    u = np.zeros(nw)
    u_ff = np.zeros(nw)
    if st.use_ff:
        if st.use_td:
            At, Bt, Ct, _ = design.td.linear_ss()
            xt = block("td")
            # x_td[k+1] = A_td x_td + B_td a_b ;  a_f = C_td x_td  (= x1[k+1])
            nxt["td"] = At @ xt + Bt @ ab[None]
            a_f = (Ct @ xt)[0]
        else:
            a_f = ab
        ff = design.feedforward
        xf = block("ff")
        # x_ff[k+1] = A_f x_ff + B_f a_f ;  u_ff = C_f x_ff + D_f a_f
        nxt["ff"] = ff.A_d @ xf + ff.B_d @ a_f[None]
        u_ff = (ff.C_d @ xf + ff.D_d @ a_f[None])[0]
        u = u + u_ff
    if st.use_fb:
        Ad, Bd, Cd, Dd = design.observer_model()
        K = design.observer_gain(observer)
        Kl = design.lqr.K
        xo = block("obs")
        d = np.zeros(nw)
        if st.use_dhat:
            Ah, Bh, Ch, Dh = design.feedforward.disturbance_ss()
            xd = block("dhat")
            # d_hat = G_FFC a_base (raw measured base acceleration)
            nxt["dhat"] = Ah @ xd + Bh @ ab[None]
            d = (Ch @ xd + Dh @ ab[None])[0]
        v_ff = u_ff if design.observer_input == "full" else np.zeros(nw)
        if design.feedthrough == "current":
            # innovation without the u_fb term: z - C x- - D_u v_ff - D_d d_hat
            innov0 = unit(iz) - (Cd @ xo)[0] - Dd[0, 0] * v_ff
            if st.use_dhat:
                innov0 = innov0 - Dd[0, 1] * d
            M = algebraic_loop_matrix(design, K)
            # x_hat = M (x- + K innov0)
            xhat = M @ (xo + K @ innov0[None])
        else:
            xv = block("vprev")
            # innovation with the previous model input: z - C x- - D v[k-1]
            innov = unit(iz) - (Cd @ xo)[0] - (Dd @ xv)[0]
            xhat = xo + K @ innov[None]
        # u_fb = -K_l x_hat
        u_fb = -(Kl @ xhat)[0]
        u = u + u_fb
        u_obs = u_fb + v_ff
        vin = np.vstack([u_obs, d]) if st.n_v == 2 else u_obs[None]
        # x-[k+1] = A_d x_hat + B_d v
        nxt["obs"] = Ad @ xhat + Bd @ vin
        if st.use_vprev:
            nxt["vprev"] = vin
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    for name, sl in st.slices.items():
        A[sl] = nxt[name][:, :n]
        B[sl] = nxt[name][:, n:]
    return A, B, u[None, :n], u[None, n:]


def plant_secondary_response(plant: Plant, freq_hz: np.ndarray, *, fs_hz: float, timing: Feedthrough) -> np.ndarray:
    """Sampled volts -> payload-acceleration response of the ZOH plant, shape (n_freq,).

    ``timing="current"``: ``z[k] = C x[k] + D u[k]``; ``"previous"``: ``z[k] = C x[k] + D u[k-1]``.
    """
    A, B, C, D = plant.voltage_ss()
    Ad, Bd = zoh(A, B, 1.0 / fs_hz)
    G = discrete_freq_response(Ad, Bd, C, np.zeros_like(D), freq_hz, fs_hz)[:, 0, 0]
    zinv = np.exp(-2j * np.pi * np.asarray(freq_hz, dtype=float) / fs_hz)
    return G + D[0, 0] * (zinv if timing == "previous" else 1.0)


def closed_loop_ss(
    design: "Design",
    *,
    observer: ObserverKind,
    mode: Mode = "acc",
    td_enabled: bool = True,
    plant: Plant | None = None,
    plant_timing: Feedthrough | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Whole discrete closed loop: ZOH plant + controller (observer, LQR, feedforward, TD).

    Parameters
    ----------
    plant : the true plant (default: the design's model).
    plant_timing : when the true accelerometer is sampled (default: the design's
        ``feedthrough``); ``"current"`` solves ``u = g (C_c x_c + D_cz (C_p x_p + ...))`` with
        ``g = 1 / (1 - D_cz D_pu)``.

    Returns
    -------
    (A, B, C, D) with state ``[x_plant (2), x_controller, (u_prev)]``, inputs
    ``[d_force_n, a_base_meas, n_payload]`` (the base force through the spring and damper,
    treated as zero-order held; the base accelerometer signal fed to the controller; additive
    payload-accelerometer noise) and outputs ``[a_payload_true, u_volts]``.
    """
    plant = design.plant if plant is None else plant
    timing = design.feedthrough if plant_timing is None else plant_timing
    if timing not in typing.get_args(Feedthrough):
        raise DesignError(f"plant_timing must be one of {typing.get_args(Feedthrough)}, got {timing!r}")
    Ac, Bc, Cc, Dc = controller_ss(design, observer=observer, mode=mode, td_enabled=td_enabled)
    Ap_c, Bp_c, Cp, Dp = plant.full_ss()
    Ap, Bp = zoh(Ap_c, Bp_c, 1.0 / design.fs_hz)
    nc = Ac.shape[0]
    prev = timing == "previous"
    nx = 2 + nc + (1 if prev else 0)
    nw = nx + 3
    # row maps over [x_p, x_c, (u_prev), d, a_b, n]
    xp = np.zeros((2, nw)); xp[:, :2] = np.eye(2)
    xc = np.zeros((nc, nw)); xc[:, 2:2 + nc] = np.eye(nc)
    w_d = np.zeros(nw); w_d[nx] = 1.0
    w_ab = np.zeros(nw); w_ab[nx + 1] = 1.0
    w_n = np.zeros(nw); w_n[nx + 2] = 1.0
    Dcb, Dcz = Dc[0, 0], Dc[0, 1]
    Dpu, Dpd = Dp[0, 0], Dp[0, 1]
    if prev:
        up = np.zeros(nw); up[2 + nc] = 1.0
        # z = C_p x_p + D_pu u[k-1] + D_pd d + n
        z = (Cp @ xp)[0] + Dpu * up + Dpd * w_d + w_n
        u = (Cc @ xc)[0] + Dcb * w_ab + Dcz * z
    else:
        den = 1.0 - Dcz * Dpu
        if abs(den) < 1e-12:
            raise DesignError("closed loop: algebraic loop 1 - D_cz D_pu = 0 has no solution")
        # (1 - D_cz D_pu) u = C_c x_c + D_cb a_b + D_cz (C_p x_p + D_pd d + n)
        u = ((Cc @ xc)[0] + Dcb * w_ab + Dcz * ((Cp @ xp)[0] + Dpd * w_d + w_n)) / den
        z = (Cp @ xp)[0] + Dpu * u + Dpd * w_d + w_n
    rows = [Ap @ xp + Bp[:, :1] @ u[None] + Bp[:, 1:] @ w_d[None], Ac @ xc + Bc[:, :1] @ w_ab[None] + Bc[:, 1:] @ z[None]]
    if prev:
        rows.append(u[None])
    X = np.vstack(rows)
    a_true = z - w_n
    Y = np.vstack([a_true, u])
    return X[:, :nx], X[:, nx:], Y[:, :nx], Y[:, nx:]


def controller_response(
    design: "Design", freq_hz: np.ndarray, *, observer: ObserverKind, mode: Mode = "acc", td_enabled: bool = True
) -> np.ndarray:
    """Controller frequency response, volts per m/s^2, shape (n_freq, 2): columns from the base
    and the payload accelerometer."""
    A, B, C, D = controller_ss(design, observer=observer, mode=mode, td_enabled=td_enabled)
    if A.shape[0] == 0:
        return np.broadcast_to(D.astype(complex), (len(np.atleast_1d(freq_hz)), 2)).copy()
    return discrete_freq_response(A, B, C, D, freq_hz, design.fs_hz)[:, 0, :]


def loop_gain(
    design: "Design", freq_hz: np.ndarray, *, observer: ObserverKind, plant: Plant | None = None,
    plant_timing: Feedthrough | None = None,
) -> np.ndarray:
    """Loop gain broken at the plant input, ``L = -K_fb(z) P_u(z)``, shape (n_freq,).

    ``K_fb`` is the controller's payload-accelerometer-to-volts response, ``P_u`` the sampled
    secondary path; the closed loop is stable iff ``1 + L`` has the right winding, and the
    margins are read from ``L`` in the usual negative-feedback convention.
    """
    plant = design.plant if plant is None else plant
    timing = design.feedthrough if plant_timing is None else plant_timing
    K = controller_response(design, freq_hz, observer=observer, mode="feedback", td_enabled=False)[:, 1]
    P = plant_secondary_response(plant, freq_hz, fs_hz=design.fs_hz, timing=timing)
    return -K * P


@dataclasses.dataclass(frozen=True)
class Margins:
    """Classical margins of a loop gain on a dense grid.

    gain_margin_db at gm_freq_hz (the phase crossover nearest to 0 dB; inf if none),
    phase_margin_deg at pm_freq_hz (the gain crossover with the smallest margin; inf if none),
    modulus_margin = min |1 + L| at mm_freq_hz.
    """

    gain_margin_db: float
    gm_freq_hz: float
    phase_margin_deg: float
    pm_freq_hz: float
    modulus_margin: float
    mm_freq_hz: float


def loop_margins(L: np.ndarray, freq_hz: np.ndarray) -> Margins:
    """Gain, phase and modulus margins of ``L`` sampled on an increasing grid ``freq_hz``.

    Phase crossovers are sign changes of ``Im L`` with ``Re L < 0``; gain crossovers sign
    changes of ``|L| - 1``; both located by linear interpolation between grid points.
    """
    L = np.asarray(L, dtype=complex)
    f = np.asarray(freq_hz, dtype=float)
    im = L.imag
    gm_db, gm_f = math.inf, math.nan
    idx = np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (im[:-1] != im[1:]))[0]
    for i in idx:
        t = im[i] / (im[i] - im[i + 1])
        Lc = L[i] + t * (L[i + 1] - L[i])
        if Lc.real < 0:
            g = -20 * math.log10(abs(Lc))
            if abs(g) < abs(gm_db):
                gm_db, gm_f = g, float(f[i] + t * (f[i + 1] - f[i]))
    pm, pm_f = math.inf, math.nan
    mag = np.abs(L) - 1.0
    idx = np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]
    for i in idx:
        t = mag[i] / (mag[i] - mag[i + 1])
        ph = np.angle(L[i]) + t * np.angle(L[i + 1] / L[i])
        p = math.degrees((ph + 2 * math.pi) % (2 * math.pi) - math.pi)
        if abs(p) < abs(pm):
            pm, pm_f = p, float(f[i] + t * (f[i + 1] - f[i]))
    one = np.abs(1 + L)
    j = int(np.argmin(one))
    return Margins(float(gm_db), gm_f, float(pm), pm_f, float(one[j]), float(f[j]))


def default_grid(fs_hz: float, n: int = 20001) -> np.ndarray:
    """Log grid from 0.01 Hz to Nyquist, Hz (dense enough for a 1 %-damped 35 Hz mode)."""
    return np.geomspace(0.01, fs_hz / 2, n)


# =============================================================================== stability analysis
@dataclasses.dataclass(frozen=True)
class StabilityReport:
    """Stability of one configuration (observer, mode) closed around a plant.

    Attributes
    ----------
    observer, mode, td_enabled : configuration analysed.
    plant : the plant the loop is closed around.
    observability_rank, observability_cond : of the design model's continuous pair (A, C) (Eq. 25).
    observability_rank_d : of its discrete pair (A_d, C_d).
    eigenvalues : (n,) of the whole discrete closed loop (plant ZOH, observer, LQR, feedforward, TD).
    spectral_radius : max |eigenvalue|.
    observer_poles, lqr_poles : (2,) z-plane eigenvalues of the observer error and of
        ``A_d - B_d K_l``.
    gain_margin_db, gm_freq_hz, phase_margin_deg, pm_freq_hz, modulus_margin, mm_freq_hz :
        margins of the feedback loop broken at the plant input (:func:`loop_gain`).
    stable : spectral_radius < 1 - MARGINAL_TOL.
    """

    observer: str
    mode: str
    td_enabled: bool
    plant: Plant
    observability_rank: int
    observability_cond: float
    observability_rank_d: int
    eigenvalues: np.ndarray
    spectral_radius: float
    observer_poles: np.ndarray
    lqr_poles: np.ndarray
    gain_margin_db: float
    gm_freq_hz: float
    phase_margin_deg: float
    pm_freq_hz: float
    modulus_margin: float
    mm_freq_hz: float
    stable: bool

    @property
    def label(self) -> str:
        return f"{self.observer}_{self.mode}"


def stability_analysis(
    design: "Design",
    *,
    observer: ObserverKind,
    mode: Mode = "acc",
    td_enabled: bool = True,
    plant: Plant | None = None,
    plant_timing: Feedthrough | None = None,
    freq_hz: np.ndarray | None = None,
) -> StabilityReport:
    """Observability, closed-loop eigenvalues, spectral radius and margins of one configuration."""
    plant = design.plant if plant is None else plant
    # observability of the model the observers run (Eq. 25), continuous and discrete
    rank, cond = observability_rank(design.plant.A, design.plant.C)
    Ad, Bd, Cd, _ = design.observer_model()
    rank_d, _ = observability_rank(Ad, Cd)
    A, _, _, _ = closed_loop_ss(
        design, observer=observer, mode=mode, td_enabled=td_enabled, plant=plant, plant_timing=plant_timing
    )
    eig = np.linalg.eigvals(A) if A.size else np.zeros(0, dtype=complex)
    rho = float(np.max(np.abs(eig))) if eig.size else 0.0
    K = design.observer_gain(observer)
    obs_poles = np.linalg.eigvals((np.eye(2) - K @ Cd) @ Ad)
    lqr_poles = np.linalg.eigvals(Ad - Bd[:, :1] @ design.lqr.K)
    f = default_grid(design.fs_hz) if freq_hz is None else np.asarray(freq_hz, dtype=float)
    if _mode_flags(mode)[1]:
        m = loop_margins(loop_gain(design, f, observer=observer, plant=plant, plant_timing=plant_timing), f)
    else:
        m = Margins(math.inf, math.nan, math.inf, math.nan, 1.0, math.nan)
    return StabilityReport(
        observer=observer, mode=mode, td_enabled=bool(td_enabled), plant=plant,
        observability_rank=rank, observability_cond=cond, observability_rank_d=rank_d,
        eigenvalues=eig.astype(complex), spectral_radius=rho,
        observer_poles=obs_poles.astype(complex), lqr_poles=lqr_poles.astype(complex),
        gain_margin_db=m.gain_margin_db, gm_freq_hz=m.gm_freq_hz, phase_margin_deg=m.phase_margin_deg,
        pm_freq_hz=m.pm_freq_hz, modulus_margin=m.modulus_margin, mm_freq_hz=m.mm_freq_hz,
        stable=bool(rho < 1.0 - MARGINAL_TOL),
    )


def check_stability(report: StabilityReport, *, allow_unstable: bool = False) -> StabilityReport:
    """Refuse an unstable or marginal design (spectral radius >= 1 - 1e-9) with UnstableError.

    Also refuses an unobservable plant (DesignError). Returns the report when accepted.
    """
    if report.observability_rank < 2 or report.observability_rank_d < 2:
        raise DesignError(
            f"{report.label}: plant not observable from the payload accelerometer "
            f"(rank {report.observability_rank} continuous, {report.observability_rank_d} discrete, need 2)"
        )
    if not report.stable and not allow_unstable:
        i = int(np.argmax(np.abs(report.eigenvalues)))
        zp = complex(report.eigenvalues[i])
        word = "unstable" if report.spectral_radius >= 1.0 else "marginally stable"
        raise UnstableError(
            f"{report.label} closed loop is {word}: spectral radius {report.spectral_radius:.9f} >= 1 - {MARGINAL_TOL:g} "
            f"(pole z = {zp.real:.6f}{zp.imag:+.6f}j); use allow_unstable to keep it"
        )
    return report


# =============================================================================== the design record
@dataclasses.dataclass(frozen=True)
class Design:
    """Everything the ACC kernel needs, from one plant model at one control rate.

    Attributes
    ----------
    plant : the model designed on (the identified plant).
    fs_hz : control rate, Hz.
    R : accelerometer noise variance used, (m/s^2)^2.
    observer_input : ``"feedback"`` (the paper's approximation: the observer sees only the LQR
        command) or ``"full"`` (LQR command + feedforward volts + the measured disturbance force
        ``d_hat = (c s + k) H(alpha, n)^2 a_base`` from the *raw* base acceleration).

        In the nominal case ``d_hat`` and ``-k_u u_ff`` are the same filter applied to the same
        signal, except that ``u_ff`` sees the TD output: with the TD bypassed they are
        identical, the total force on the observer model ``k_u (u_fb + u_ff) + d_hat`` equals
        ``k_u u_fb``, and the paper's approximation is *exact* (a test holds the two kernels
        equal).  The forms differ only by ``G_FFC (1 - TD) a_base``, the TD's lag and filtering:
        ``|1 - TD|`` is 0.04, 0.13 and 0.37 at 10, 35 and 100 Hz with the default TD, so with the
        TD on, the "full" observer is told about a residual force of that relative size which
        the "feedback" one attributes to model error.  Neither form knows the part of the true
        base force the weak integrators drop below alpha, nor model error in c and k.
    feedthrough : ``"current"`` (paper, ``z[k] = C x[k] + D u[k]``, algebraic loop solved in
        closed form) or ``"previous"`` (``z[k] = C x[k] + D u[k-1]``, causal sampling).
    feedforward, td, lqr, kalman, luenberger : the parts.
    stability : reports for the ``"acc"`` mode with each observer, closed around ``plant``.
    """

    plant: Plant
    fs_hz: float
    R: float
    observer_input: str
    feedthrough: str
    feedforward: Feedforward
    td: TrackingDifferentiator
    lqr: LQRDesign
    kalman: KalmanDesign
    luenberger: LuenbergerDesign
    stability: tuple[StabilityReport, ...] = ()

    @property
    def dt_s(self) -> float:
        return 1.0 / self.fs_hz

    def observer_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A_d, B_d, C_d, D_d) of the observers for this design's ``observer_input``."""
        return observer_model(self.plant, fs_hz=self.fs_hz, observer_input=self.observer_input)  # type: ignore[arg-type]

    def observer_gain(self, observer: ObserverKind) -> np.ndarray:
        """Steady-state current-estimate gain (2, 1) of ``observer``."""
        if observer == "kalman":
            return self.kalman.K_filter
        if observer == "luenberger":
            return self.luenberger.K_filter
        raise DesignError(f"observer must be one of {typing.get_args(ObserverKind)}, got {observer!r}")

    def stability_for(self, observer: ObserverKind, mode: Mode = "acc") -> StabilityReport:
        for rep in self.stability:
            if rep.observer == observer and rep.mode == mode:
                return rep
        raise DesignError(f"no stability report for observer={observer!r}, mode={mode!r} in this design")

    def to_arrays(self) -> dict[str, Any]:
        """Flat ``{"group/name": value}`` of numpy arrays, floats, ints, bools and strings.

        Keys use ``/`` so h5py writes them as groups.  ``model/*`` (the observers' discrete
        model) and ``schema_version`` are informational: :meth:`from_arrays` checks the version
        and ignores ``model/``.
        """
        out: dict[str, Any] = {"schema_version": DESIGN_SCHEMA_VERSION}
        _flatten(self, "", out)
        Ad, Bd, Cd, Dd = self.observer_model()
        out.update({"model/A_d": Ad, "model/B_d": Bd, "model/C_d": Cd, "model/D_d": Dd})
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, Any]) -> "Design":
        """Rebuild a Design written by :meth:`to_arrays` (values as read back, e.g. by h5py)."""
        version = arrays.get("schema_version")
        if version is None or int(np.asarray(version)) != DESIGN_SCHEMA_VERSION:
            raise DesignError(f"design arrays: schema_version {version!r} is not {DESIGN_SCHEMA_VERSION}")
        try:
            return _unflatten(cls, arrays, "")
        except KeyError as exc:
            raise DesignError(f"design arrays: missing key {exc.args[0]!r}") from None


def _flatten(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        key = prefix + f.name
        if dataclasses.is_dataclass(v):
            _flatten(v, key + "/", out)
        elif isinstance(v, tuple):
            out[key + "/count"] = len(v)
            for i, item in enumerate(v):
                _flatten(item, f"{key}/{i}/", out)
        elif isinstance(v, dict):
            continue
        elif isinstance(v, np.ndarray):
            out[key] = v.copy()
        elif isinstance(v, (bool, np.bool_)):
            out[key] = bool(v)
        elif isinstance(v, str):
            out[key] = v
        elif isinstance(v, (int, np.integer)):
            out[key] = int(v)
        else:
            out[key] = float(v)


def _unflatten(cls: type, arrays: dict[str, Any], prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        key = prefix + f.name
        if dataclasses.is_dataclass(t):
            kwargs[f.name] = _unflatten(t, arrays, key + "/")
        elif typing.get_origin(t) is tuple:
            item_t = typing.get_args(t)[0]
            count = int(np.asarray(arrays[key + "/count"])) if key + "/count" in arrays else 0
            kwargs[f.name] = tuple(_unflatten(item_t, arrays, f"{key}/{i}/") for i in range(count))
        elif typing.get_origin(t) is dict:
            continue
        else:
            v = arrays[key]
            if t is np.ndarray:
                kwargs[f.name] = np.array(v)
            elif t is bool:
                kwargs[f.name] = bool(np.asarray(v))
            elif t is int:
                kwargs[f.name] = int(np.asarray(v))
            elif t is str:
                v = v.decode() if isinstance(v, bytes) else v
                kwargs[f.name] = str(v.item() if isinstance(v, np.ndarray) else v)
            else:
                kwargs[f.name] = float(np.asarray(v))
    return cls(**kwargs)


def design_from_plant(
    plant: Plant,
    *,
    fs_hz: float = DEFAULT_FS_HZ,
    R: float,
    q: Any = PAPER_Q_KF,
    Q_l: Any = PAPER_Q_L,
    R_l: Any = PAPER_R_L,
    gain_form: GainForm = "continuous",
    alpha_rad_per_s: float = PAPER_ALPHA_RAD_PER_S,
    n: int = PAPER_N,
    ff_method: FFMethod = "foh",
    prewarp_hz: float | None = None,
    td_r: float = DEFAULT_TD_R,
    td_h0_s: float | None = None,
    observer_input: ObserverInput = "feedback",
    feedthrough: Feedthrough = "current",
    luenberger_speed: float = DEFAULT_LUENBERGER_SPEED,
    luenberger_zeta: float = DEFAULT_LUENBERGER_ZETA,
    kalman_p0: float = DEFAULT_KALMAN_P0,
    allow_unstable: bool = False,
) -> Design:
    """Design feedforward, TD, LQR, Kalman filter and Luenberger observer from one plant.

    The parameters are those of :func:`feedforward_design`, :func:`tracking_differentiator`,
    :func:`lqr_design`, :func:`kalman_design` and :func:`luenberger_design`.  The closed loop
    (mode ``"acc"``) with each observer is analysed around the model itself and refused by
    :func:`check_stability` unless ``allow_unstable``.

    Raises
    ------
    DesignError : a bad parameter, weight or an unobservable pair.
    UnstableError : an unstable or marginal closed loop (unless ``allow_unstable``).
    """
    if not isinstance(plant, Plant):
        raise DesignError(f"plant must be a Plant, got {type(plant).__name__}")
    fs_hz = _check_fs(fs_hz)
    R = _finite_positive("R", R)
    if feedthrough not in typing.get_args(Feedthrough):
        raise DesignError(f"feedthrough must be one of {typing.get_args(Feedthrough)}, got {feedthrough!r}")
    if observer_input not in typing.get_args(ObserverInput):
        raise DesignError(f"observer_input must be one of {typing.get_args(ObserverInput)}, got {observer_input!r}")
    ff = feedforward_design(plant, fs_hz=fs_hz, alpha_rad_per_s=alpha_rad_per_s, n=n, method=ff_method, prewarp_hz=prewarp_hz)
    td = tracking_differentiator(fs_hz=fs_hz, r=td_r, h0_s=td_h0_s)
    lqr = lqr_design(plant, fs_hz=fs_hz, Q_l=Q_l, R_l=R_l, gain_form=gain_form)
    kf = kalman_design(plant, fs_hz=fs_hz, R=R, q=q, p0=kalman_p0)
    lu = luenberger_design(plant, lqr, fs_hz=fs_hz, speed_factor=luenberger_speed, zeta=luenberger_zeta)
    design = Design(
        plant=plant, fs_hz=fs_hz, R=R, observer_input=observer_input, feedthrough=feedthrough,
        feedforward=ff, td=td, lqr=lqr, kalman=kf, luenberger=lu,
    )
    for obs in ("kalman", "luenberger"):
        algebraic_loop_matrix(design, design.observer_gain(obs))  # type: ignore[arg-type]
    reports = tuple(stability_analysis(design, observer=obs, mode="acc") for obs in ("kalman", "luenberger"))
    for rep in reports:
        check_stability(rep, allow_unstable=allow_unstable)
    return dataclasses.replace(design, stability=reports)


# =============================================================================== frequency responses for reports
def feedforward_transmissibility(
    design: Design,
    freq_hz: np.ndarray,
    *,
    plant: Plant | None = None,
    dac: Literal["ideal", "zoh"] = "ideal",
    td_enabled: bool = False,
) -> np.ndarray:
    """Feedforward-only transmissibility, base to payload acceleration, shape (n_freq,).

    ``T = G_aa(j w) + P(w) F(e^{j w T}) [TD(e^{j w T})]`` with the discrete feedforward ``F``
    (volts per m/s^2) and the secondary path ``P``: ``G_ua(j w)`` for an ideal D/A
    (``dac="ideal"``: isolates the discretisation of the feedforward) or the sampled ZOH path
    (``dac="zoh"``, timing from the design's ``feedthrough``).  The primary path is continuous:
    a sinusoidal base motion below Nyquist reaches the sampled payload accelerometer as
    ``G_aa(j w)``.
    """
    plant = design.plant if plant is None else plant
    f = np.asarray(freq_hz, dtype=float)
    F = design.feedforward.discrete_response(f)
    if td_enabled:
        F = F * design.td.linear_response(f)
    if dac == "ideal":
        P = plant.G_ua(f)
    elif dac == "zoh":
        P = plant_secondary_response(plant, f, fs_hz=design.fs_hz, timing=design.feedthrough)  # type: ignore[arg-type]
    else:
        raise DesignError(f"dac must be 'ideal' or 'zoh', got {dac!r}")
    return plant.G_aa(f) + P * F


@dataclasses.dataclass(frozen=True)
class DesignResponse:
    """Frequency responses of a design, for :func:`acc_bench.plots.synthesis.plot_design_bode`.

    All complex arrays have shape (n_freq,); controllers in volts per m/s^2.

    Attributes
    ----------
    freq_hz : Hz.
    ff_continuous, ff_discrete, ff_with_td : feedforward (base accelerometer to volts).
    fb_kalman, fb_luenberger : feedback controller (payload accelerometer to volts).
    loop_kalman, loop_luenberger : loop gain broken at the plant input (:func:`loop_gain`).
    margins_kalman, margins_luenberger : their margins.
    """

    freq_hz: np.ndarray
    fs_hz: float
    ff_continuous: np.ndarray
    ff_discrete: np.ndarray
    ff_with_td: np.ndarray
    fb_kalman: np.ndarray
    fb_luenberger: np.ndarray
    loop_kalman: np.ndarray
    loop_luenberger: np.ndarray
    margins_kalman: Margins
    margins_luenberger: Margins


def design_response(design: Design, *, freq_hz: np.ndarray | None = None, plant: Plant | None = None) -> DesignResponse:
    """Compute the responses drawn by the design Bode figure (default grid 0.1 Hz to Nyquist).

    Margins are always computed on the dense :func:`default_grid`.
    """
    f = np.geomspace(0.1, design.fs_hz / 2, 2000) if freq_hz is None else np.asarray(freq_hz, dtype=float)
    dense = default_grid(design.fs_hz)
    ff_d = design.feedforward.discrete_response(f)
    out = {}
    for obs in ("kalman", "luenberger"):
        out[f"fb_{obs}"] = controller_response(design, f, observer=obs, mode="feedback", td_enabled=False)[:, 1]
        out[f"loop_{obs}"] = loop_gain(design, f, observer=obs, plant=plant)
        out[f"margins_{obs}"] = loop_margins(loop_gain(design, dense, observer=obs, plant=plant), dense)
    return DesignResponse(
        freq_hz=f, fs_hz=design.fs_hz, ff_continuous=design.feedforward.continuous_response(f), ff_discrete=ff_d,
        ff_with_td=ff_d * design.td.linear_response(f), **out,
    )


# =============================================================================== plant parameter files
_PLANT_REQUIRED = ("m_kg", "k_n_per_m", "c_ns_per_m", "ku_n_per_v", "noise_var_m2_per_s4")
_PLANT_OPTIONAL = {
    "fs_hz": float,
    "noise_mean_m_per_s2": float,
    "kalman_q": float,
    "kalman_q_sim": list,
    "description": str,
    "source": str,
}


def load_plant_file(path: str | Path) -> tuple[Plant, float, dict[str, Any]]:
    """Read a plant parameter file (TOML), e.g. ``data/paper_plant.toml``.

    Required keys: ``m_kg``, ``k_n_per_m``, ``c_ns_per_m``, ``ku_n_per_v`` and
    ``noise_var_m2_per_s4`` (the accelerometer noise variance R).  Optional keys are returned in
    ``extras``: ``fs_hz``, ``noise_mean_m_per_s2``, ``kalman_q``, ``kalman_q_sim`` (list),
    ``description``, ``source``.

    Returns
    -------
    (plant, R, extras)

    Raises
    ------
    ProtocolError : unreadable TOML, an unknown or missing key, or a bad value (naming the key
        and the file).
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read plant file ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{path}: not valid TOML ({exc})") from None
    for key in data:
        if key not in _PLANT_REQUIRED and key not in _PLANT_OPTIONAL:
            allowed = ", ".join(list(_PLANT_REQUIRED) + list(_PLANT_OPTIONAL))
            raise ProtocolError(f"{path}: unknown key {key!r} (allowed: {allowed})")
    for key in _PLANT_REQUIRED:
        if key not in data:
            raise ProtocolError(f"{path}: missing key {key!r}")
    vals = {}
    for key in _PLANT_REQUIRED:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ProtocolError(f"{path}: {key} must be a finite number > 0, got {v!r}")
        vals[key] = float(v)
    extras: dict[str, Any] = {}
    for key, typ in _PLANT_OPTIONAL.items():
        if key not in data:
            continue
        v = data[key]
        if typ is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ProtocolError(f"{path}: {key} must be a finite number, got {v!r}")
            if key in ("fs_hz", "kalman_q") and v <= 0:
                raise ProtocolError(f"{path}: {key} must be > 0, got {v!r}")
            v = float(v)
        elif typ is list:
            if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in v):
                raise ProtocolError(f"{path}: {key} must be a list of numbers > 0, got {v!r}")
            v = [float(x) for x in v]
        elif not isinstance(v, str):
            raise ProtocolError(f"{path}: {key} must be a string, got {v!r}")
        extras[key] = v
    plant = Plant(vals["m_kg"], vals["k_n_per_m"], vals["c_ns_per_m"], vals["ku_n_per_v"])
    return plant, vals["noise_var_m2_per_s4"], extras
