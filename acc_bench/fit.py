"""Grey-box fits of the isolator's FRFs with honest uncertainty (Eqs. 4 and 39 of the paper).

Models
------
Primary channel, base to payload acceleration, continuous time (both ends are sampled
continuous signals, so no hold is involved), Eq. 4::

    G_aa(s) = (c s + k) / (m s^2 + c s + k)                      parameters k, c (m known)

Secondary channel, controller volts to payload acceleration, Eq. 39, with a known I/O delay of
``delay_samples`` samples at ``fs_hz``::

    G_ua(s) = k_u s^2 / (m s^2 + c s + k) * exp(-s delay_samples / fs_hz)

With ``model="zoh"`` (the default) the secondary channel is the zero-order-hold discrete
equivalent of :meth:`acc_bench.plant.Plant.voltage_ss` at ``fs_hz``, evaluated at
``z = exp(j 2 pi f / fs)``, with the sampled output ``a[k] = C x[k] + D u[k - d]``: a DAC drives
the voice coil with a staircase.  Because G_ua has direct feed-through (D = k_u/m), the hold
does not simply add half a sample of lag: ``G_zoh ~ G e^{-sT/2} + D (1 - e^{-sT/2})``, and the
relative difference is largest below resonance where |G_ua| is small (fs = 5 kHz, paper plant:
0.078 rad at 10 Hz, 0.022 rad at 35 Hz, 0.008 rad at 100 Hz).  Fitting the continuous model to
such data biases k, c and k_u by many standard errors; see tests/test_fit.py.

Weighting convention
--------------------
``sigma[i]`` is the standard deviation of the *complex* FRF value at line ``i``,
``sigma^2 = E|H_meas - H_true|^2``, with circular noise: real and imaginary parts each have the
standard deviation ``sigma / sqrt(2)``.  The fit minimises the sum of squares of::

    r = [Re(H_meas - H_model), Im(H_meas - H_model)] / (sigma / sqrt(2))

so with the right model and the right sigma the ``2 n`` entries are N(0, 1) and
``chi2 = sum r^2 ~ chi2(2 n - p)``.  Because sigma is absolute the covariance is
``(J^T J)^-1`` (J the Jacobian of r in physical units) without rescaling; pass
``scale_by_chi2=True`` when sigma is only relative (then the covariance is multiplied by the
reduced chi2).  95 % intervals are ``value +- 1.96 stderr`` (normal approximation of the
linearised estimator).

Parameters are optimised as ``log(theta / theta_start)`` (positive, scale free) with
:func:`scipy.optimize.least_squares`, from starting values taken from the data.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
import scipy.optimize
import scipy.stats

from .errors import DataError
from .plant import Plant, discrete_freq_response, zoh

__all__ = [
    "FitResult",
    "ModelBand",
    "fit_primary",
    "fit_secondary",
    "fit_joint",
    "primary_response",
    "secondary_response",
    "model_response",
    "model_band",
    "runs_test",
    "Z95",
]

#: Two-sided 95 % normal quantile used for every ``ci95`` in this module.
Z95 = 1.959963984540054

ALL_NAMES = ("k_n_per_m", "c_ns_per_m", "ku_n_per_v")
ALL_UNITS = ("N/m", "N s/m", "N/V")
EXCLUSION_REASONS = ("dc", "band", "not_excited", "flagged", "coherence", "mask")
_LOG_BOUND = 15.0  # parameters may move by at most exp(15) ~ 3e6 from their start


# ====================================================================== records
@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of a grey-box FRF fit.

    Attributes
    ----------
    channel : "primary", "secondary" or "joint".
    names : parameter names, a subset of ("k_n_per_m", "c_ns_per_m", "ku_n_per_v") in that order.
        A secondary fit also lists the fixed k and c (see ``fitted``).
    values : (p,) parameter values in ``units``.
    stderr : (p,) standard errors, sqrt(diag(covariance)).
    covariance : (p, p) covariance in physical units.
    ci95 : (p, 2) ``value -+ 1.96 stderr``.
    units : (p,) units of ``names``.
    derived : {"fn_hz": {...}, "zeta": {...}}, each with value, stderr (delta method) and ci95.
    n_lines_used : number of frequency lines in the fit (all channels).
    excluded : lines left out, per reason (dc, band, not_excited, flagged, coherence, mask).
    chi2_red : chi2 / dof.
    dof : 2 * n_lines_used - number of fitted parameters.
    diagnostics : residual diagnostics (see :func:`fit_primary`).
    band_hz : frequency band used, (lo, hi) or None; a dict per channel for a joint fit.
    model : "continuous" or "zoh" (of the secondary channel; the primary is always continuous).
    m_kg : the known payload mass, kg.
    fs_hz, delay_samples : sample rate and I/O delay of the secondary model (None for primary).
    fitted : names estimated from this data (the others were fixed).
    correlation : (p, p) correlation matrix.
    scale_by_chi2 : whether the covariance was multiplied by ``chi2_red``.
    """

    channel: str
    names: tuple[str, ...]
    values: np.ndarray
    stderr: np.ndarray
    covariance: np.ndarray
    ci95: np.ndarray
    units: tuple[str, ...]
    derived: dict
    n_lines_used: int
    excluded: dict[str, int]
    chi2_red: float
    dof: int
    diagnostics: dict
    band_hz: Any
    model: str
    m_kg: float
    fs_hz: float | None = None
    delay_samples: float | None = None
    fitted: tuple[str, ...] = ()
    correlation: np.ndarray | None = None
    scale_by_chi2: bool = False

    def value(self, name: str) -> float:
        """Value of parameter ``name`` (one of :attr:`names`)."""
        return float(self.values[self._index(name)])

    def _index(self, name: str) -> int:
        if name not in self.names:
            raise DataError(f"fit result has no parameter {name!r}; it has {self.names}")
        return self.names.index(name)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """``{"k_n_per_m": {"value", "stderr", "ci95": [lo, hi]}, ..., "fn_hz": ..., "zeta": ...}``."""
        out: dict[str, dict[str, Any]] = {}
        for i, name in enumerate(self.names):
            out[name] = {
                "value": float(self.values[i]),
                "stderr": float(self.stderr[i]),
                "ci95": [float(self.ci95[i, 0]), float(self.ci95[i, 1])],
            }
        for name in ("fn_hz", "zeta"):
            if name in self.derived:
                d = self.derived[name]
                out[name] = {"value": d["value"], "stderr": d["stderr"], "ci95": list(d["ci95"])}
        return out

    def summary(self) -> dict[str, Any]:
        """Scalars describing the fit (channel, model, chi2, lines), JSON-ready."""
        return {
            "channel": self.channel,
            "model": self.model,
            "fitted": list(self.fitted),
            "n_lines_used": self.n_lines_used,
            "excluded": dict(self.excluded),
            "chi2_red": self.chi2_red,
            "dof": self.dof,
            "chi2_range95": list(self.diagnostics.get("chi2_red_range95", (math.nan, math.nan))),
            "chi2_red_expected": self.diagnostics.get("chi2_red_expected", 1.0),
            "covariance_factor": self.diagnostics.get("covariance_factor", 1.0),
            "scale_by_chi2": self.scale_by_chi2,
            "m_kg": self.m_kg,
            "fs_hz": self.fs_hz,
            "delay_samples": self.delay_samples,
        }

    def plant(self, m_kg: float | None = None, *, ku_n_per_v: float | None = None) -> Plant:
        """The identified :class:`~acc_bench.plant.Plant`.

        ``m_kg`` defaults to the mass used in the fit.  ``ku_n_per_v`` defaults to the fitted
        value; a primary-only fit has none and uses ``ku_n_per_v`` or 1.0.
        """
        m = self.m_kg if m_kg is None else float(m_kg)
        if "ku_n_per_v" in self.names:
            ku = self.value("ku_n_per_v") if ku_n_per_v is None else float(ku_n_per_v)
        else:
            ku = 1.0 if ku_n_per_v is None else float(ku_n_per_v)
        return Plant(
            m_kg=m,
            k_n_per_m=self.value("k_n_per_m"),
            c_ns_per_m=self.value("c_ns_per_m"),
            ku_n_per_v=ku,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class ModelBand:
    """A fitted model response and its confidence band, for plotting.

    Attributes
    ----------
    freq_hz : (n,) frequencies, Hz.
    H : (n,) complex model response at the fitted parameters.
    mag : (n,) ``|H|``.
    mag_lo, mag_hi : (n,) band of ``|H|`` (same units as H).
    phase_deg : (n,) ``angle(H)`` in degrees, in (-180, 180].
    phase_lo_deg, phase_hi_deg : (n,) band of the phase, degrees, continuous around phase_deg.
    level : confidence level (0.95).
    method : "linear" (delta method) or "sample" (Monte-Carlo draws from the covariance).
    channel : "primary" or "secondary".
    """

    freq_hz: np.ndarray
    H: np.ndarray
    mag: np.ndarray
    mag_lo: np.ndarray
    mag_hi: np.ndarray
    phase_deg: np.ndarray
    phase_lo_deg: np.ndarray
    phase_hi_deg: np.ndarray
    level: float
    method: str
    channel: str


# ====================================================================== model responses
def _s(freq_hz: np.ndarray) -> np.ndarray:
    return 2j * np.pi * np.asarray(freq_hz, dtype=float)


def primary_response(freq_hz: np.ndarray, *, m_kg: float, k_n_per_m: float, c_ns_per_m: float) -> np.ndarray:
    """G_aa = (c s + k) / (m s^2 + c s + k) at ``s = j 2 pi f`` (Eq. 4); (n,) complex, (m/s^2)/(m/s^2)."""
    G, _ = _primary(np.asarray(freq_hz, dtype=float), m_kg, np.array([k_n_per_m, c_ns_per_m, 1.0]), jac=False)
    return G


def secondary_response(
    freq_hz: np.ndarray,
    *,
    m_kg: float,
    k_n_per_m: float,
    c_ns_per_m: float,
    ku_n_per_v: float,
    fs_hz: float | None,
    delay_samples: float = 0.0,
    model: Literal["continuous", "zoh"] = "zoh",
) -> np.ndarray:
    """Secondary channel volts -> payload acceleration, (n,) complex, (m/s^2)/V (Eq. 39).

    ``continuous``: ``k_u s^2 / (m s^2 + c s + k) exp(-s d / fs)``; ``zoh``: the zero-order-hold
    equivalent of ``Plant.voltage_ss()`` at ``fs_hz`` times ``z^-d`` (d = delay_samples).
    """
    _check_model(model)
    ctx = _Context(m_kg=float(m_kg), fs_hz=fs_hz, delay_samples=float(delay_samples), model=model)
    _check_context(ctx, need_fs=model == "zoh" or delay_samples != 0)
    theta = np.array([k_n_per_m, c_ns_per_m, ku_n_per_v], dtype=float)
    G, _ = _secondary(np.asarray(freq_hz, dtype=float), ctx, theta, jac=False)
    return G


@dataclasses.dataclass(frozen=True)
class _Context:
    m_kg: float
    fs_hz: float | None
    delay_samples: float
    model: str


def _primary(f: np.ndarray, m: float, theta: np.ndarray, *, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """G_aa and dG_aa/d[k, c, ku] (n, 3)."""
    k, c = float(theta[0]), float(theta[1])
    s = _s(f)
    # D = m s^2 + c s + k,  G = (c s + k) / D   (Eq. 4)
    D = m * s**2 + c * s + k
    G = (c * s + k) / D
    if not jac:
        return G, None
    dG = np.zeros((f.size, 3), dtype=complex)
    # dG/dk = m s^2 / D^2,  dG/dc = m s^3 / D^2
    dG[:, 0] = m * s**2 / D**2
    dG[:, 1] = m * s**3 / D**2
    return G, dG


def _secondary_zoh_core(f: np.ndarray, ctx: _Context, k: float, c: float, ku: float, *, jac: bool = False) -> np.ndarray:
    """ZOH response of ``Plant.voltage_ss()``: (n,) complex, or (n, 3) [G, dG/dk, dG/dc] with ``jac``.

    The sensitivities come from the same discretisation of the system augmented with its
    parameter sensitivities: the staircase input does not depend on k or c, so the sampled
    ``dy/dtheta`` is the ZOH equivalent of ``x_theta' = A x_theta + A_theta x``,
    ``y_theta = C x_theta + C_theta x`` (exact, no finite differences).
    """
    plant = Plant(m_kg=ctx.m_kg, k_n_per_m=float(k), c_ns_per_m=float(c), ku_n_per_v=float(ku))
    A, B, C, D = plant.voltage_ss()
    dt = 1.0 / ctx.fs_hz
    if not jac:
        # A_d = expm(A dt), B_d = int_0^dt expm(A t) dt B; y[k] = C x[k] + D u[k] (staircase input)
        Ad, Bd = zoh(A, B, dt)
        return discrete_freq_response(Ad, Bd, C, D, f, ctx.fs_hz)[:, 0, 0]
    m = ctx.m_kg
    # dA/dk = [[0, 0], [-1/m, 0]], dA/dc = [[0, 0], [0, -1/m]]; dC/dk = [-1/m, 0], dC/dc = [0, -1/m]
    Ak = np.array([[0.0, 0.0], [-1.0 / m, 0.0]])
    Ac = np.array([[0.0, 0.0], [0.0, -1.0 / m]])
    Ck, Cc = Ak[1:, :], Ac[1:, :]
    Z2, Z12 = np.zeros((2, 2)), np.zeros((1, 2))
    # X = [x, x_k, x_c]:  X' = [[A, 0, 0], [A_k, A, 0], [A_c, 0, A]] X + [B; 0; 0] u
    Aa = np.block([[A, Z2, Z2], [Ak, A, Z2], [Ac, Z2, A]])
    Ba = np.vstack([B, np.zeros((4, 1))])
    # [y, y_k, y_c] = [[C, 0, 0], [C_k, C, 0], [C_c, 0, C]] X + [D; 0; 0] u
    Ca = np.block([[C, Z12, Z12], [Ck, C, Z12], [Cc, Z12, C]])
    Da = np.vstack([D, np.zeros((2, 1))])
    Ad, Bd = zoh(Aa, Ba, dt)
    return discrete_freq_response(Ad, Bd, Ca, Da, f, ctx.fs_hz)[:, :, 0]


def _secondary(f: np.ndarray, ctx: _Context, theta: np.ndarray, *, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """G_ua (with delay) and dG_ua/d[k, c, ku] (n, 3)."""
    k, c, ku = (float(v) for v in theta)
    s = _s(f)
    m = ctx.m_kg
    # I/O delay exp(-s d / fs) = z^-d at z = exp(s / fs)
    delay = np.exp(-s * (ctx.delay_samples / ctx.fs_hz)) if ctx.delay_samples else np.ones(f.size, dtype=complex)
    if ctx.model == "continuous":
        D = m * s**2 + c * s + k
        G0 = s**2 / D
        G = ku * G0 * delay
        if not jac:
            return G, None
        dG = np.empty((f.size, 3), dtype=complex)
        # dG/dk = -k_u s^2 / D^2,  dG/dc = -k_u s^3 / D^2,  dG/dk_u = s^2 / D   (times the delay)
        dG[:, 0] = -ku * s**2 / D**2 * delay
        dG[:, 1] = -ku * s**3 / D**2 * delay
        dG[:, 2] = G0 * delay
        return G, dG
    if not jac:
        return _secondary_zoh_core(f, ctx, k, c, ku) * delay, None
    out = _secondary_zoh_core(f, ctx, k, c, ku, jac=True) * delay[:, None]
    G = out[:, 0]
    dG = np.empty((f.size, 3), dtype=complex)
    dG[:, 0] = out[:, 1]
    dG[:, 1] = out[:, 2]
    # G is linear in k_u: dG/dk_u = G / k_u
    dG[:, 2] = G / ku
    return G, dG


def _response(channel: str, f: np.ndarray, ctx: _Context, theta: np.ndarray, *, jac: bool):
    if channel == "primary":
        return _primary(f, ctx.m_kg, theta, jac=jac)
    return _secondary(f, ctx, theta, jac=jac)


# ====================================================================== input handling
@dataclasses.dataclass(frozen=True)
class _Lines:
    """The lines of one channel selected for the fit."""

    channel: str
    freq_hz: np.ndarray
    H: np.ndarray
    sigma: np.ndarray  # complex std; ones when unknown
    sigma_known: bool
    n_total: int
    excluded: dict[str, int]
    band_hz: tuple[float, float] | None


def _get(obj: Any, name: str) -> Any:
    if isinstance(obj, Mapping):
        return obj.get(name)
    return getattr(obj, name, None)


def _unpack(source: Any, label: str) -> dict[str, Any]:
    """FRF-like object, mapping or (freq_hz, H[, sigma]) tuple -> dict of arrays."""
    if isinstance(source, (tuple, list)) and not isinstance(source, np.ndarray):
        if len(source) not in (2, 3):
            raise DataError(f"{label} must be an FRF-like object, a mapping or (freq_hz, H, sigma); got a tuple of {len(source)}")
        out = {"freq_hz": source[0], "H": source[1], "sigma": source[2] if len(source) == 3 else None}
        return out
    if _get(source, "H") is None or _get(source, "freq_hz") is None:
        raise DataError(f"{label} has no freq_hz and H: pass an FRF record, a mapping or (freq_hz, H, sigma)")
    return {name: _get(source, name) for name in ("freq_hz", "H", "sigma", "coherence", "excited", "flagged", "mask")}


def _bool_mask(value: Any, n: int, name: str, label: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise DataError(f"{label}: {name} must have shape ({n},) like freq_hz, got {arr.shape}")
    return arr.astype(bool)


def _check_band(band_hz: Any, label: str) -> tuple[float, float] | None:
    if band_hz is None:
        return None
    try:
        lo, hi = (float(v) for v in band_hz)
    except (TypeError, ValueError):
        raise DataError(f"{label}: band_hz must be (lo, hi) in Hz, got {band_hz!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise DataError(f"{label}: band_hz must satisfy 0 <= lo < hi, got {band_hz!r}")
    return lo, hi


def _select(
    channel: str,
    data: dict[str, Any],
    *,
    band_hz: tuple[float, float] | None,
    coherence_min: float,
    sigma_floor_rel: float,
) -> _Lines:
    """Validate one channel and keep the lines the fit may use.

    A line is counted once, under the first reason in ``EXCLUSION_REASONS`` that removes it.
    """
    label = f"{channel} FRF"
    f = np.asarray(data["freq_hz"], dtype=float)
    if f.ndim != 1 or f.size == 0:
        raise DataError(f"{label}: freq_hz must be a non-empty 1-D array, got shape {f.shape}")
    n = f.size
    if not np.all(np.isfinite(f)):
        raise DataError(f"{label}: freq_hz has {int(np.sum(~np.isfinite(f)))} non-finite values")
    H = np.asarray(data["H"])
    if H.shape != (n,):
        raise DataError(f"{label}: H must have shape ({n},) like freq_hz, got {H.shape}")
    H = H.astype(complex)
    sigma_known = data.get("sigma") is not None
    if sigma_known:
        sigma = np.asarray(data["sigma"], dtype=float)
        if sigma.shape == ():
            sigma = np.full(n, float(sigma))
        if sigma.shape != (n,):
            raise DataError(f"{label}: sigma must have shape ({n},) like freq_hz, got {sigma.shape}")
    else:
        sigma = np.ones(n)
    coh = data.get("coherence")
    if coh is not None:
        coh = np.asarray(coh, dtype=float)
        if coh.shape != (n,):
            raise DataError(f"{label}: coherence must have shape ({n},) like freq_hz, got {coh.shape}")
    excited = _bool_mask(data.get("excited"), n, "excited", label)
    flagged = _bool_mask(data.get("flagged"), n, "flagged", label)
    mask = _bool_mask(data.get("mask"), n, "mask", label)

    keep = np.ones(n, dtype=bool)
    excluded: dict[str, int] = {}

    def drop(reason: str, bad: np.ndarray) -> None:
        hit = keep & bad
        excluded[reason] = int(np.sum(hit))
        keep[hit] = False

    drop("dc", f <= 0)
    drop("band", np.zeros(n, bool) if band_hz is None else (f < band_hz[0]) | (f > band_hz[1]))
    drop("not_excited", np.zeros(n, bool) if excited is None else ~excited)
    drop("flagged", np.zeros(n, bool) if flagged is None else flagged)
    if coh is None or coherence_min <= 0:
        drop("coherence", np.zeros(n, bool))
    else:
        with np.errstate(invalid="ignore"):
            drop("coherence", ~(np.isfinite(coh) & (coh >= coherence_min)))
    drop("mask", np.zeros(n, bool) if mask is None else ~mask)

    n_used = int(np.sum(keep))
    if n_used == 0:
        reasons = ", ".join(f"{r} {c}" for r, c in excluded.items() if c)
        raise DataError(f"{label}: all {n} lines excluded ({reasons})")
    Hu, su, fu = H[keep], sigma[keep], f[keep]
    bad_H = ~np.isfinite(Hu)
    if np.any(bad_H):
        raise DataError(
            f"{label}: H is NaN or infinite at {int(np.sum(bad_H))} selected lines (first at {fu[bad_H][0]:g} Hz)"
        )
    if sigma_floor_rel > 0:
        su = np.maximum(su, sigma_floor_rel * np.abs(Hu))
    bad_s = ~(np.isfinite(su) & (su > 0))
    if np.any(bad_s):
        raise DataError(
            f"{label}: sigma must be finite and > 0 at every selected line; {int(np.sum(bad_s))} are not "
            f"(first at {fu[bad_s][0]:g} Hz; noise-free data? set sigma_floor_rel)"
        )
    order = np.argsort(fu, kind="stable")
    return _Lines(
        channel=channel,
        freq_hz=fu[order],
        H=Hu[order],
        sigma=su[order],
        sigma_known=sigma_known,
        n_total=n,
        excluded=excluded,
        band_hz=band_hz,
    )


def _check_model(model: str) -> None:
    if model not in ("continuous", "zoh"):
        raise DataError(f"model must be 'continuous' or 'zoh', got {model!r}")


def _check_context(ctx: _Context, *, need_fs: bool) -> None:
    if not (math.isfinite(ctx.m_kg) and ctx.m_kg > 0):
        raise DataError(f"m_kg must be a finite mass > 0, got {ctx.m_kg!r}")
    if need_fs:
        if ctx.fs_hz is None or not (math.isfinite(ctx.fs_hz) and ctx.fs_hz > 0):
            raise DataError(f"fs_hz must be a finite sample rate > 0, got {ctx.fs_hz!r}")
    if not (math.isfinite(ctx.delay_samples) and ctx.delay_samples >= 0):
        raise DataError(f"delay_samples must be finite and >= 0, got {ctx.delay_samples!r}")


def _check_options(coherence_min: float, sigma_floor_rel: float) -> None:
    if not (0 <= coherence_min <= 1):
        raise DataError(f"coherence_min must be in [0, 1], got {coherence_min!r}")
    if not (math.isfinite(sigma_floor_rel) and sigma_floor_rel >= 0):
        raise DataError(f"sigma_floor_rel must be >= 0, got {sigma_floor_rel!r}")


def _mass(m_kg: Any) -> float:
    try:
        m = float(m_kg)
    except (TypeError, ValueError):
        raise DataError(f"m_kg must be a number, got {m_kg!r}") from None
    if not (math.isfinite(m) and m > 0):
        raise DataError(f"m_kg must be a finite mass > 0, got {m_kg!r}")
    return m


# ====================================================================== residuals and solver
def _residuals(lines: Sequence[_Lines], ctx: _Context, theta: np.ndarray) -> np.ndarray:
    parts = []
    for ln in lines:
        G, _ = _response(ln.channel, ln.freq_hz, ctx, theta, jac=False)
        # r = (H_meas - H_model) / (sigma / sqrt 2), real and imaginary parts stacked
        z = (ln.H - G) / (ln.sigma / math.sqrt(2.0))
        parts += [z.real, z.imag]
    return np.concatenate(parts)


def _jacobian(lines: Sequence[_Lines], ctx: _Context, theta: np.ndarray, free: Sequence[int]) -> np.ndarray:
    """d r / d theta[free] in physical units, (2 N, len(free))."""
    parts = []
    for ln in lines:
        _, dG = _response(ln.channel, ln.freq_hz, ctx, theta, jac=True)
        d = -dG[:, list(free)] / (ln.sigma[:, None] / math.sqrt(2.0))
        parts += [d.real, d.imag]
    return np.concatenate(parts, axis=0)


def _run_least_squares(lines, ctx, theta_start: np.ndarray, free: Sequence[int]):
    free = list(free)
    ref = theta_start[free].copy()

    def theta_of(p: np.ndarray) -> np.ndarray:
        th = theta_start.copy()
        th[free] = ref * np.exp(p)
        return th

    def fun(p: np.ndarray) -> np.ndarray:
        return _residuals(lines, ctx, theta_of(p))

    def jac(p: np.ndarray) -> np.ndarray:
        th = theta_of(p)
        # chain rule: d r / d p_i = d r / d theta_i * theta_i   (theta_i = ref_i exp(p_i))
        return _jacobian(lines, ctx, th, free) * th[free][None, :]

    res = scipy.optimize.least_squares(
        fun,
        np.zeros(len(free)),
        jac=jac,
        bounds=(-_LOG_BOUND, _LOG_BOUND),
        method="trf",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=200,
    )
    return theta_of(res.x), res


def _fit(
    lines: Sequence[_Lines],
    ctx: _Context,
    candidates: Sequence[np.ndarray],
    free: Sequence[int],
    *,
    fallback: Callable[[], list[np.ndarray]] | None = None,
) -> tuple[np.ndarray, dict]:
    """Least squares from the best candidates; returns theta (3,) and solver info.

    Candidates are tried in order of their starting cost.  When the best run ends with a
    chi2 beyond its 99.9 % point (or sigma is unknown) the other candidates, then those of
    ``fallback()``, are run too and the lowest cost wins: cheap insurance against a local
    minimum from a poor start.
    """
    n_res = sum(2 * ln.freq_hz.size for ln in lines)
    dof = n_res - len(free)
    sigma_known = all(ln.sigma_known for ln in lines)
    threshold = float(scipy.stats.chi2.ppf(0.999, dof)) if sigma_known else -1.0
    best_theta, best_res, tried, available = None, None, 0, 0
    batches = [list(candidates)]
    while batches:
        batch = batches.pop(0)
        available += len(batch)
        start_costs = []
        for th in batch:
            r = _residuals(lines, ctx, th)
            start_costs.append(float(r @ r) if np.all(np.isfinite(r)) else math.inf)
        for idx in np.argsort(start_costs):
            if not math.isfinite(start_costs[idx]):
                continue
            theta, res = _run_least_squares(lines, ctx, np.asarray(batch[idx], dtype=float), free)
            tried += 1
            if best_res is None or res.cost < best_res.cost:
                best_theta, best_res = theta, res
            if 2 * best_res.cost <= threshold:
                break
        if fallback is not None and (best_res is None or 2 * best_res.cost > threshold):
            batches.append(fallback())
            fallback = None
    if best_res is None:
        raise DataError("no usable starting point: the model is not finite at any candidate start")
    info = {
        "nfev": int(best_res.nfev),
        "status": int(best_res.status),
        "message": str(best_res.message),
        "starts_tried": tried,
        "starts_available": available,
    }
    return best_theta, info


def _covariance(J: np.ndarray, theta_free: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """(J^T J)^-1 computed on relative parameters (columns scaled by theta) via the SVD."""
    Js = J * theta_free[None, :]
    _, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    if sv.size == 0 or sv[-1] <= sv[0] * 1e-10:
        cond = math.inf if sv.size == 0 or sv[-1] == 0 else float(sv[0] / sv[-1])
        raise DataError(
            f"parameters {tuple(names)} are not identifiable from the selected lines "
            f"(Jacobian condition number {cond:.3g}): widen band_hz around the resonance"
        )
    # cov_rel = V diag(1/s^2) V^T = (Js^T Js)^-1
    cov_rel = (Vt.T / sv**2) @ Vt
    return cov_rel * np.outer(theta_free, theta_free)


# ====================================================================== diagnostics
def runs_test(values: np.ndarray) -> dict[str, float]:
    """Wald-Wolfowitz runs test on the signs of ``values`` taken in order (zeros dropped).

    Few runs (z << 0) means residuals of one sign cluster along frequency: a systematic model
    error (an unmodelled mode, a wrong delay); many runs (z >> 0) an alternating pattern.
    Returns n_pos, n_neg, runs, expected, z and the two-sided normal p_value (NaN when all
    values have one sign).
    """
    x = np.asarray(values, dtype=float)
    sgn = np.sign(x[x != 0])
    n1 = int(np.sum(sgn > 0))
    n2 = int(np.sum(sgn < 0))
    n = n1 + n2
    runs = int(1 + np.sum(sgn[1:] != sgn[:-1])) if n else 0
    out = {"n_pos": n1, "n_neg": n2, "runs": runs, "expected": math.nan, "z": math.nan, "p_value": math.nan}
    if n1 == 0 or n2 == 0 or n < 3:
        return out
    # E[R] = 2 n1 n2 / n + 1,  Var[R] = 2 n1 n2 (2 n1 n2 - n) / (n^2 (n - 1))
    mu = 2.0 * n1 * n2 / n + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n**2 * (n - 1.0))
    out["expected"] = mu
    if var > 0:
        z = (runs - mu) / math.sqrt(var)
        out["z"] = z
        out["p_value"] = float(2 * scipy.stats.norm.sf(abs(z)))
    return out


def _lag1(x: np.ndarray) -> dict[str, float]:
    """Lag-1 autocorrelation along frequency and its z-score (N(0, 1/n) for white residuals)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    den = float(x @ x)
    if x.size < 3 or den == 0:
        return {"r1": math.nan, "z": math.nan}
    r1 = float(x[1:] @ x[:-1]) / den
    return {"r1": r1, "z": r1 * math.sqrt(x.size)}


def _chi2_block(chi2: float, dof: int) -> dict[str, Any]:
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], dof) / dof
    return {
        "chi2": chi2,
        "dof": dof,
        "chi2_red": chi2 / dof,
        "chi2_red_range95": (float(lo), float(hi)),
        "chi2_p_value": float(scipy.stats.chi2.sf(chi2, dof)),
    }


def _diagnostics(lines: Sequence[_Lines], ctx: _Context, theta: np.ndarray, n_free: int) -> dict[str, Any]:
    per_channel: dict[str, Any] = {}
    worst = None
    chi2_total = 0.0
    for ln in lines:
        G, _ = _response(ln.channel, ln.freq_hz, ctx, theta, jac=False)
        # normalised complex residual z = (H - G) / sigma, E|z|^2 = 1
        z = (ln.H - G) / ln.sigma
        re, im = math.sqrt(2.0) * z.real, math.sqrt(2.0) * z.imag
        chi2 = float(re @ re + im @ im)
        chi2_total += chi2
        i = int(np.argmax(np.abs(z)))
        w = {"channel": ln.channel, "freq_hz": float(ln.freq_hz[i]), "abs_residual": float(abs(z[i])), "index": i}
        if worst is None or w["abs_residual"] > worst["abs_residual"]:
            worst = w
        per_channel[ln.channel] = {
            "n_lines": int(ln.freq_hz.size),
            "chi2": chi2,
            "chi2_red_lines": chi2 / (2 * ln.freq_hz.size),
            "runs_real": runs_test(re),
            "runs_imag": runs_test(im),
            "lag1_real": _lag1(re),
            "lag1_imag": _lag1(im),
            "worst_line": w,
            "excluded": dict(ln.excluded),
            "freq_hz": ln.freq_hz,
            "residual": z,
        }
    n_res = sum(2 * ln.freq_hz.size for ln in lines)
    dof = n_res - n_free
    out = _chi2_block(chi2_total, dof)
    lo, hi = out["chi2_red_range95"]
    out["consistent"] = bool(lo <= out["chi2_red"] <= hi)
    out["worst_line"] = worst
    out["channels"] = per_channel
    if len(lines) == 1:
        only = per_channel[lines[0].channel]
        for key in ("runs_real", "runs_imag", "lag1_real", "lag1_imag", "freq_hz", "residual"):
            out[key] = only[key]
    return out


# ====================================================================== starting values
def _levy_primary(ln: _Lines, m: float) -> np.ndarray | None:
    """Equation-error start: (1 - G) k + (1 - G) s c = G m s^2, weighted by 1/sigma, linear in k, c."""
    s = _s(ln.freq_hz)
    G = ln.H
    w = 1.0 / ln.sigma
    A = np.stack([(1 - G) * w, (1 - G) * s * w], axis=1)
    b = G * m * s**2 * w
    Ar = np.concatenate([A.real, A.imag])
    br = np.concatenate([b.real, b.imag])
    try:
        sol, *_ = np.linalg.lstsq(Ar, br, rcond=None)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(sol)) or np.any(sol <= 0):
        return None
    return np.array([sol[0], sol[1], 1.0])


def _peak_primary(ln: _Lines, m: float) -> np.ndarray:
    """Resonance start: the |G_aa| peak gives fn; its height T gives zeta = 1 / (2 sqrt(T^2 - 1))."""
    mag = np.abs(ln.H)
    i = int(np.argmax(mag))
    fn = float(ln.freq_hz[i])
    T = float(mag[i])
    zeta = 1.0 / (2.0 * math.sqrt(T**2 - 1.0)) if T > 1.05 else 0.3
    zeta = min(max(zeta, 1e-4), 2.0)
    wn = 2 * math.pi * fn
    return np.array([m * wn**2, 2 * zeta * m * wn, 1.0])


def _grid_primary(ln: _Lines, ctx: _Context) -> np.ndarray:
    """Best point of a coarse (fn, zeta) grid spanning the band, by weighted cost."""
    f = ln.freq_hz
    fn_grid = np.geomspace(max(f[0] / 2, 1e-3), f[-1] * 2, 48)
    zeta_grid = np.array([0.003, 0.01, 0.03, 0.1, 0.3, 1.0])
    FN, ZE = np.meshgrid(fn_grid, zeta_grid, indexing="ij")
    wn = 2 * np.pi * FN.ravel()
    k = ctx.m_kg * wn**2
    c = 2 * ZE.ravel() * ctx.m_kg * wn
    s = _s(f)[None, :]
    G = (c[:, None] * s + k[:, None]) / (ctx.m_kg * s**2 + c[:, None] * s + k[:, None])
    cost = np.sum(np.abs((ln.H[None, :] - G) / ln.sigma[None, :]) ** 2, axis=1)
    j = int(np.argmin(cost))
    return np.array([k[j], c[j], 1.0])


def _primary_candidates(ln: _Lines, ctx: _Context, x0: Any) -> list[np.ndarray]:
    cands = []
    if x0 is not None:
        x = np.asarray(x0, dtype=float).ravel()
        if x.size != 2 or not np.all(np.isfinite(x)) or np.any(x <= 0):
            raise DataError(f"x0 must be (k_n_per_m, c_ns_per_m) > 0, got {x0!r}")
        cands.append(np.array([x[0], x[1], 1.0]))
    levy = _levy_primary(ln, ctx.m_kg)
    if levy is not None:
        cands.append(levy)
    cands.append(_peak_primary(ln, ctx.m_kg))
    return cands


def _ku_linear(ln: _Lines, ctx: _Context, k: float, c: float, *, strict: bool = False) -> float:
    """k_u minimising the weighted residual with k, c fixed (the model is linear in k_u).

    ``strict``: a non-positive optimum raises (reversed polarity); otherwise a start value from
    the high-frequency asymptote is returned.
    """
    F, _ = _secondary(ln.freq_hz, ctx, np.array([k, c, 1.0]), jac=False)
    w = 1.0 / ln.sigma**2
    # k_u = Re(sum w F* H) / sum w |F|^2
    num = float(np.sum(w * (np.conj(F) * ln.H).real))
    den = float(np.sum(w * np.abs(F) ** 2))
    if den > 0 and num > 0:
        return num / den
    if strict:
        raise DataError(
            f"secondary FRF: the least-squares k_u is {num / den if den > 0 else math.nan:.3g} N/V (<= 0): "
            "voice-coil or accelerometer polarity reversed, or a wrong delay_samples"
        )
    # fall back to the high-frequency asymptote |G_ua| -> k_u / m
    top = ln.freq_hz >= np.quantile(ln.freq_hz, 0.8)
    return max(float(np.median(np.abs(ln.H[top]))) * ctx.m_kg, 1e-12)


# ====================================================================== assembling the record
def _derived(names: Sequence[str], values: np.ndarray, cov: np.ndarray, m: float) -> dict[str, dict]:
    k = float(values[names.index("k_n_per_m")])
    c = float(values[names.index("c_ns_per_m")])
    fn = math.sqrt(k / m) / (2 * math.pi)
    zeta = c / (2 * math.sqrt(k * m))
    g_fn = np.zeros(len(names))
    g_ze = np.zeros(len(names))
    # fn = sqrt(k/m) / 2 pi: dfn/dk = fn / (2 k);  zeta = c / (2 sqrt(k m)): dz/dk = -z/(2k), dz/dc = z/c
    g_fn[names.index("k_n_per_m")] = fn / (2 * k)
    g_ze[names.index("k_n_per_m")] = -zeta / (2 * k)
    g_ze[names.index("c_ns_per_m")] = zeta / c
    out = {}
    for name, val, g in (("fn_hz", fn, g_fn), ("zeta", zeta, g_ze)):
        se = math.sqrt(max(float(g @ cov @ g), 0.0))
        out[name] = {"value": val, "stderr": se, "ci95": (val - Z95 * se, val + Z95 * se)}
    return out


def _record(
    *,
    channel: str,
    names: tuple[str, ...],
    fitted: tuple[str, ...],
    values: np.ndarray,
    cov: np.ndarray,
    lines: Sequence[_Lines],
    diagnostics: dict,
    ctx: _Context,
    band_hz: Any,
    model: str,
    scale: bool,
) -> FitResult:
    stderr = np.sqrt(np.clip(np.diag(cov), 0, None))
    ci95 = np.stack([values - Z95 * stderr, values + Z95 * stderr], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, np.where(stderr > 0, 1.0, 0.0))
    excluded = {r: sum(ln.excluded.get(r, 0) for ln in lines) for r in EXCLUSION_REASONS}
    units = tuple(ALL_UNITS[ALL_NAMES.index(n)] for n in names)
    return FitResult(
        channel=channel,
        names=names,
        values=values,
        stderr=stderr,
        covariance=cov,
        ci95=ci95,
        units=units,
        derived=_derived(names, values, cov, ctx.m_kg),
        n_lines_used=int(sum(ln.freq_hz.size for ln in lines)),
        excluded=excluded,
        chi2_red=float(diagnostics["chi2_red"]),
        dof=int(diagnostics["dof"]),
        diagnostics=diagnostics,
        band_hz=band_hz,
        model=model,
        m_kg=ctx.m_kg,
        fs_hz=None if channel == "primary" else ctx.fs_hz,
        delay_samples=None if channel == "primary" else ctx.delay_samples,
        fitted=fitted,
        correlation=corr,
        scale_by_chi2=scale,
    )


def _need_lines(lines: Sequence[_Lines], n_free: int) -> None:
    n = sum(ln.freq_hz.size for ln in lines)
    if n < n_free:
        raise DataError(f"only {n} frequency lines left for {n_free} parameters: widen band_hz or relax the line selection")


def _data_from_args(freq_hz: Any, H: Any, sigma: Any, extra: dict[str, Any], label: str) -> dict[str, Any]:
    """Arrays, or an FRF-like object in ``freq_hz`` (explicit keyword arrays win over its attributes)."""
    if H is None and freq_hz is not None and not isinstance(freq_hz, (np.ndarray, list, tuple)):
        data = _unpack(freq_hz, label)
        if sigma is not None:
            data["sigma"] = sigma
    else:
        if H is None:
            raise DataError(f"{label}: H is required with freq_hz arrays")
        data = {"freq_hz": freq_hz, "H": H, "sigma": sigma}
    for key, val in extra.items():
        if val is not None:
            data[key] = val
    return data


# ====================================================================== public fits
def fit_primary(
    freq_hz: Any,
    H: np.ndarray | None = None,
    sigma: np.ndarray | None = None,
    *,
    m_kg: float,
    coherence: np.ndarray | None = None,
    excited: np.ndarray | None = None,
    flagged: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    band_hz: tuple[float, float] | None = None,
    coherence_min: float = 0.0,
    x0: tuple[float, float] | None = None,
    scale_by_chi2: bool = False,
    sigma_floor_rel: float = 0.0,
) -> FitResult:
    """Fit k and c of the primary channel G_aa = (c s + k)/(m s^2 + c s + k) (Eq. 4), m known.

    Parameters
    ----------
    freq_hz : (n,) frequency lines, Hz; or an FRF-like object with attributes ``freq_hz``, ``H``,
        ``sigma``, ``coherence`` and optionally ``excited``, ``flagged`` (then H, sigma may be omitted).
    H : (n,) complex measured transmissibility, (m/s^2)/(m/s^2).
    sigma : (n,) standard deviation of the complex H per line (module docstring), same units.
        ``None`` means unknown: unit weights and ``scale_by_chi2=True``.
    m_kg : payload mass, kg, > 0.
    coherence : (n,) ordinary coherence; lines with ``coherence < coherence_min`` (or NaN) are left out.
    excited : (n,) bool, False for lines the excitation did not drive (left out).
    flagged : (n,) bool, True for lines to leave out (e.g. contaminated by a clipped channel).
    mask : (n,) bool, False for further lines to leave out.
    band_hz : (lo, hi) inclusive band in Hz; lines at f <= 0 are always left out.
    coherence_min : in [0, 1]; 0 disables the coherence criterion.
    x0 : optional start (k_n_per_m, c_ns_per_m); tried along with the data-based starts
        (equation-error least squares, resonance peak; a coarse fn-zeta grid when the best of
        them ends with an implausible chi2).
    scale_by_chi2 : multiply the covariance by the reduced chi2 (use when sigma is relative).
    sigma_floor_rel : lower bound on sigma as a fraction of |H| (0 = none).

    Returns
    -------
    FitResult
        names ("k_n_per_m", "c_ns_per_m"); derived fn_hz, zeta; ``diagnostics`` has chi2,
        chi2_red with its 95 % range for the dof (``chi2_red_range95``), its p-value,
        ``consistent``, runs tests and lag-1 autocorrelations of the real and imaginary
        normalised residuals along frequency, the worst line, the residuals
        ``(H - G) / sigma`` and the solver's information.

    Raises
    ------
    DataError
        NaN in H or bad sigma at a selected line, every line excluded, fewer lines than
        parameters, non-positive m_kg, unidentifiable parameters.
    """
    m = _mass(m_kg)
    _check_options(coherence_min, sigma_floor_rel)
    band = _check_band(band_hz, "primary FRF")
    ctx = _Context(m_kg=m, fs_hz=None, delay_samples=0.0, model="continuous")
    data = _data_from_args(freq_hz, H, sigma, {"coherence": coherence, "excited": excited, "flagged": flagged, "mask": mask}, "primary FRF")
    ln = _select("primary", data, band_hz=band, coherence_min=coherence_min, sigma_floor_rel=sigma_floor_rel)
    free = (0, 1)
    _need_lines([ln], len(free))
    scale = bool(scale_by_chi2 or not ln.sigma_known)
    theta, info = _fit([ln], ctx, _primary_candidates(ln, ctx, x0), free, fallback=lambda: [_grid_primary(ln, ctx)])
    J = _jacobian([ln], ctx, theta, free)
    names = ALL_NAMES[:2]
    cov = _covariance(J, theta[list(free)], names)
    diag = _diagnostics([ln], ctx, theta, len(free))
    diag["solver"] = info
    if scale:
        cov = cov * diag["chi2_red"]
    return _record(
        channel="primary", names=names, fitted=names, values=theta[:2].copy(), cov=cov, lines=[ln],
        diagnostics=diag, ctx=ctx, band_hz=band, model="continuous", scale=scale,
    )


def fit_secondary(
    freq_hz: Any,
    H: np.ndarray | None = None,
    sigma: np.ndarray | None = None,
    *,
    m_kg: float,
    k_n_per_m: float | None = None,
    c_ns_per_m: float | None = None,
    kc_covariance: np.ndarray | None = None,
    primary: FitResult | None = None,
    fs_hz: float,
    delay_samples: float = 0.0,
    model: Literal["continuous", "zoh"] = "zoh",
    coherence: np.ndarray | None = None,
    excited: np.ndarray | None = None,
    flagged: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    band_hz: tuple[float, float] | None = None,
    coherence_min: float = 0.0,
    scale_by_chi2: bool = False,
    sigma_floor_rel: float = 0.0,
) -> FitResult:
    """Fit k_u of the secondary channel (Eq. 39) with k and c fixed.

    With k and c fixed the model is ``k_u F(f)``, linear in k_u, so the weighted least-squares
    estimate is closed form: ``k_u = Re(sum w F* H) / sum w |F|^2``, ``w = 1/sigma^2``.

    G_ua = k_u s^2 / (m s^2 + c s + k) exp(-s delay_samples / fs_hz), or its zero-order-hold
    equivalent at ``fs_hz`` for ``model="zoh"`` (module docstring).

    Parameters
    ----------
    freq_hz, H, sigma, coherence, excited, flagged, mask, band_hz, coherence_min,
    scale_by_chi2, sigma_floor_rel : as in :func:`fit_primary`; H in (m/s^2)/V.
    m_kg : payload mass, kg.
    k_n_per_m, c_ns_per_m : the fixed stiffness (N/m) and damping (N s/m), or give ``primary``.
    kc_covariance : (2, 2) covariance of (k, c) to propagate into k_u, or None (k, c exact).
    primary : a primary :class:`FitResult`, supplying k, c and their covariance.
    fs_hz : sample rate of the DAC/ADC, Hz.
    delay_samples : known I/O delay in samples (may be fractional), >= 0.
    model : "zoh" (DAC staircase, default) or "continuous".

    Returns
    -------
    FitResult
        names ("k_n_per_m", "c_ns_per_m", "ku_n_per_v"), ``fitted == ("ku_n_per_v",)``.  The
        covariance holds the given (k, c) block and k_u's variance
        ``(J_u^T J_u)^-1 + S Sigma_kc S^T`` with ``S = d k_u_hat / d(k, c) = -(J_u^T J_u)^-1 J_u^T J_kc``;
        ``diagnostics["ku_stderr_statistical"]`` is the first term alone.
    """
    m = _mass(m_kg)
    _check_model(model)
    _check_options(coherence_min, sigma_floor_rel)
    if primary is not None:
        k_n_per_m = primary.value("k_n_per_m") if k_n_per_m is None else k_n_per_m
        c_ns_per_m = primary.value("c_ns_per_m") if c_ns_per_m is None else c_ns_per_m
        if kc_covariance is None:
            idx = [primary.names.index("k_n_per_m"), primary.names.index("c_ns_per_m")]
            kc_covariance = primary.covariance[np.ix_(idx, idx)]
    for name, val in (("k_n_per_m", k_n_per_m), ("c_ns_per_m", c_ns_per_m)):
        if val is None or not (math.isfinite(float(val)) and float(val) > 0):
            raise DataError(f"fit_secondary needs {name} > 0 (or primary=FitResult), got {val!r}")
    cov_kc = np.zeros((2, 2)) if kc_covariance is None else np.asarray(kc_covariance, dtype=float)
    if cov_kc.shape != (2, 2) or not np.all(np.isfinite(cov_kc)):
        raise DataError(f"kc_covariance must be a finite (2, 2) array, got shape {cov_kc.shape}")
    band = _check_band(band_hz, "secondary FRF")
    ctx = _Context(m_kg=m, fs_hz=None if fs_hz is None else float(fs_hz), delay_samples=float(delay_samples), model=model)
    _check_context(ctx, need_fs=True)
    data = _data_from_args(freq_hz, H, sigma, {"coherence": coherence, "excited": excited, "flagged": flagged, "mask": mask}, "secondary FRF")
    ln = _select("secondary", data, band_hz=band, coherence_min=coherence_min, sigma_floor_rel=sigma_floor_rel)
    _need_lines([ln], 1)
    scale = bool(scale_by_chi2 or not ln.sigma_known)
    k, c = float(k_n_per_m), float(c_ns_per_m)
    # G_ua is linear in k_u: the weighted least-squares optimum is closed form
    theta = np.array([k, c, _ku_linear(ln, ctx, k, c, strict=True)])
    info = {"method": "linear least squares (G_ua is linear in k_u)"}
    J_all = _jacobian([ln], ctx, theta, (0, 1, 2))
    Ju, Jkc = J_all[:, 2:], J_all[:, :2]
    var_stat = _covariance(Ju, theta[2:], ("ku_n_per_v",))
    diag = _diagnostics([ln], ctx, theta, 1)
    diag["solver"] = info
    if scale:
        var_stat = var_stat * diag["chi2_red"]
    # S = d ku_hat / d(k, c) = -(Ju^T Ju)^-1 Ju^T J_kc  (Gauss-Newton sensitivity of the optimum)
    S = -np.linalg.solve(Ju.T @ Ju, Ju.T @ Jkc)  # (1, 2)
    cov = np.zeros((3, 3))
    cov[:2, :2] = cov_kc
    cov[2:, :2] = S @ cov_kc
    cov[:2, 2:] = (S @ cov_kc).T
    # var(ku) = statistical + propagated from (k, c)
    cov[2, 2] = var_stat[0, 0] + float((S @ cov_kc @ S.T)[0, 0])
    diag["ku_stderr_statistical"] = math.sqrt(var_stat[0, 0])
    diag["ku_sensitivity_kc"] = S.ravel()
    return _record(
        channel="secondary", names=ALL_NAMES, fitted=("ku_n_per_v",), values=theta.copy(), cov=cov, lines=[ln],
        diagnostics=diag, ctx=ctx, band_hz=band, model=model, scale=scale,
    )


def fit_joint(
    *,
    primary: Any,
    secondary: Any,
    m_kg: float,
    fs_hz: float,
    delay_samples: float = 0.0,
    model: Literal["continuous", "zoh"] = "zoh",
    band_hz: tuple[float, float] | None = None,
    primary_band_hz: tuple[float, float] | None = None,
    secondary_band_hz: tuple[float, float] | None = None,
    coherence_min: float = 0.0,
    x0: tuple[float, float, float] | None = None,
    scale_by_chi2: bool = False,
    sigma_floor_rel: float = 0.0,
) -> FitResult:
    """Fit k, c and k_u to both channels at once, sharing k and c (Eqs. 4 and 39).

    Parameters
    ----------
    primary, secondary : FRF-like objects (attributes freq_hz, H, sigma, coherence, optional
        excited, flagged), mappings with those keys, or (freq_hz, H, sigma) tuples.  sigma is
        required for both: it weighs the channels against each other.
    m_kg, fs_hz, delay_samples, model : as in :func:`fit_secondary` (the primary channel is
        always continuous).
    band_hz : band for both channels; ``primary_band_hz`` / ``secondary_band_hz`` override it.
    coherence_min, scale_by_chi2, sigma_floor_rel : as in :func:`fit_primary`.
    x0 : optional start (k_n_per_m, c_ns_per_m, ku_n_per_v).

    Returns
    -------
    FitResult
        channel "joint", names ("k_n_per_m", "c_ns_per_m", "ku_n_per_v"), all fitted;
        ``excluded`` sums both channels (per channel in ``diagnostics["channels"]``);
        ``band_hz`` is {"primary": ..., "secondary": ...}.
    """
    m = _mass(m_kg)
    _check_model(model)
    _check_options(coherence_min, sigma_floor_rel)
    ctx = _Context(m_kg=m, fs_hz=None if fs_hz is None else float(fs_hz), delay_samples=float(delay_samples), model=model)
    _check_context(ctx, need_fs=True)
    bands = {
        "primary": _check_band(primary_band_hz if primary_band_hz is not None else band_hz, "primary FRF"),
        "secondary": _check_band(secondary_band_hz if secondary_band_hz is not None else band_hz, "secondary FRF"),
    }
    lines = []
    for name, src in (("primary", primary), ("secondary", secondary)):
        data = _unpack(src, f"{name} FRF")
        if data.get("sigma") is None:
            raise DataError(f"fit_joint needs absolute sigma for the {name} FRF: it weighs the two channels against each other")
        lines.append(_select(name, data, band_hz=bands[name], coherence_min=coherence_min, sigma_floor_rel=sigma_floor_rel))
    p_ln, s_ln = lines
    _need_lines(lines, 3)
    if p_ln.freq_hz.size < 2:
        raise DataError(f"primary FRF: {p_ln.freq_hz.size} line(s) left, need at least 2 to share k and c")
    free = (0, 1, 2)
    cands = []
    if x0 is not None:
        x = np.asarray(x0, dtype=float).ravel()
        if x.size != 3 or not np.all(np.isfinite(x)) or np.any(x <= 0):
            raise DataError(f"x0 must be (k_n_per_m, c_ns_per_m, ku_n_per_v) > 0, got {x0!r}")
        cands.append(x.copy())
    # start: k, c from the primary channel alone, k_u linear given them
    p_cands = _primary_candidates(p_ln, ctx, None)
    th_p, _ = _fit([p_ln], ctx, p_cands, (0, 1), fallback=lambda: [_grid_primary(p_ln, ctx)])

    def with_ku(ths: Sequence[np.ndarray]) -> list[np.ndarray]:
        return [np.array([th[0], th[1], _ku_linear(s_ln, ctx, float(th[0]), float(th[1]))]) for th in ths]

    cands += with_ku([th_p])
    theta, info = _fit(lines, ctx, cands, free, fallback=lambda: with_ku(p_cands + [_grid_primary(p_ln, ctx)]))
    J = _jacobian(lines, ctx, theta, free)
    cov = _covariance(J, theta, ALL_NAMES)
    diag = _diagnostics(lines, ctx, theta, len(free))
    diag["solver"] = info
    scale = bool(scale_by_chi2)
    if scale:
        cov = cov * diag["chi2_red"]
    return _record(
        channel="joint", names=ALL_NAMES, fitted=ALL_NAMES, values=theta.copy(), cov=cov, lines=lines,
        diagnostics=diag, ctx=ctx, band_hz=bands, model=model, scale=scale,
    )


# ====================================================================== model curves and bands
def _fit_channel(fit: FitResult, channel: str | None) -> str:
    if fit.channel in ("primary", "secondary"):
        if channel not in (None, fit.channel):
            raise DataError(f"a {fit.channel} fit has no {channel!r} channel")
        return fit.channel
    if channel not in ("primary", "secondary"):
        raise DataError(f"a joint fit needs channel='primary' or 'secondary', got {channel!r}")
    return channel


def _fit_context(fit: FitResult) -> _Context:
    return _Context(
        m_kg=fit.m_kg,
        fs_hz=fit.fs_hz,
        delay_samples=0.0 if fit.delay_samples is None else float(fit.delay_samples),
        model=fit.model if fit.channel != "primary" else "continuous",
    )


def _theta_full(fit: FitResult, values: np.ndarray) -> np.ndarray:
    th = np.array([1.0, 1.0, 1.0])
    for i, name in enumerate(fit.names):
        th[ALL_NAMES.index(name)] = values[i]
    return th


def model_response(fit: FitResult, freq_hz: np.ndarray, *, channel: Literal["primary", "secondary"] | None = None) -> np.ndarray:
    """The fitted model at ``freq_hz`` (n,) complex; ``channel`` is needed for a joint fit."""
    ch = _fit_channel(fit, channel)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    G, _ = _response(ch, f, _fit_context(fit), _theta_full(fit, fit.values), jac=False)
    return G


def model_band(
    fit: FitResult,
    freq_hz: np.ndarray,
    *,
    channel: Literal["primary", "secondary"] | None = None,
    level: float = 0.95,
    method: Literal["linear", "sample"] = "linear",
    n_samples: int = 2000,
    rng: np.random.Generator | None = None,
) -> ModelBand:
    """Confidence band of the fitted model's magnitude and phase at ``freq_hz``.

    ``linear``: delta method, ``|G| +- z sqrt(g^T Sigma g)`` with ``g = d|G|/dtheta =
    Re(conj(G) dG/dtheta) / |G|``, and the phase likewise with ``g = Im(dG/dtheta / G)``;
    ``z`` the two-sided normal quantile of ``level``.  ``sample``: ``n_samples`` parameter
    draws from N(values, covariance) (``rng`` required; draws with a non-positive parameter are
    dropped) and the central ``level`` percentiles of |G| and of the phase relative to the fit.
    """
    if not (0 < level < 1):
        raise DataError(f"level must be in (0, 1), got {level!r}")
    if method not in ("linear", "sample"):
        raise DataError(f"method must be 'linear' or 'sample', got {method!r}")
    ch = _fit_channel(fit, channel)
    ctx = _fit_context(fit)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    theta = _theta_full(fit, fit.values)
    cols = [ALL_NAMES.index(n) for n in fit.names]
    G, dG = _response(ch, f, ctx, theta, jac=True)
    mag = np.abs(G)
    phase = np.angle(G)
    if np.any(mag == 0):
        raise DataError("model_band: the model is zero at some frequency (f = 0 for the secondary channel); leave it out")
    if method == "linear":
        z = float(scipy.stats.norm.ppf(0.5 + level / 2))
        g = dG[:, cols]
        g_mag = (np.conj(G)[:, None] * g).real / mag[:, None]
        g_ph = (g / G[:, None]).imag
        cov = fit.covariance
        sd_mag = np.sqrt(np.clip(np.einsum("ni,ij,nj->n", g_mag, cov, g_mag), 0, None))
        sd_ph = np.sqrt(np.clip(np.einsum("ni,ij,nj->n", g_ph, cov, g_ph), 0, None))
        mag_lo, mag_hi = np.clip(mag - z * sd_mag, 0, None), mag + z * sd_mag
        ph_lo, ph_hi = phase - z * sd_ph, phase + z * sd_ph
    else:
        if rng is None:
            raise DataError("model_band(method='sample') needs rng=np.random.Generator")
        if n_samples < 10:
            raise DataError(f"n_samples must be >= 10, got {n_samples!r}")
        draws = rng.multivariate_normal(fit.values, fit.covariance, size=int(n_samples), method="eigh")
        draws = draws[np.all(draws > 0, axis=1)]
        if draws.shape[0] < 10:
            raise DataError("model_band: fewer than 10 draws with positive parameters; the covariance is too wide")
        Gs = np.stack([_response(ch, f, ctx, _theta_full(fit, d), jac=False)[0] for d in draws])
        q = [50 * (1 - level), 50 * (1 + level)]
        mag_lo, mag_hi = np.percentile(np.abs(Gs), q, axis=0)
        rel = np.angle(Gs / G[None, :])
        d_lo, d_hi = np.percentile(rel, q, axis=0)
        ph_lo, ph_hi = phase + d_lo, phase + d_hi
    return ModelBand(
        freq_hz=f,
        H=G,
        mag=mag,
        mag_lo=mag_lo,
        mag_hi=mag_hi,
        phase_deg=np.degrees(phase),
        phase_lo_deg=np.degrees(ph_lo),
        phase_hi_deg=np.degrees(ph_hi),
        level=float(level),
        method=method,
        channel=ch,
    )


def account_for_estimated_sigma(fit: FitResult, sigma_dof: float | None) -> FitResult:
    """Correct a fit's covariance for weights that are themselves estimates.

    When each line's ``sigma`` is a sample estimate with ``nu`` real degrees of freedom (the
    periodic FRF estimator: ``nu = 2 (P - 1)`` for ``P`` periods), the weights ``1/sigma^2`` are
    too large on average by ``nu / (nu - 2)`` (the mean of an inverse chi-square), and their
    scatter adds to the estimator's variance.  To first order, with ``W_i = w_i u_i`` and
    ``u_i ~ nu / chi2_nu``::

        cov(theta_hat) ~ E[u^2] / E[u]^2 (J^T W J)^-1 = (nu - 2) / (nu - 4) (J^T W J)^-1
        (J^T W_hat J)^-1 ~ (nu - 2) / nu (J^T W J)^-1

    so the covariance the Jacobian gives is too small by ``nu / (nu - 4)`` (1.4 for 8 periods)
    and the reduced chi-square of a correct model is ``nu / (nu - 2)``, not 1.  This scales the
    covariance, standard errors, intervals and derived quantities by that factor and records it
    (``diagnostics["sigma_dof"]``, ``["covariance_factor"]``, ``["chi2_red_expected"]``);
    the chi-square consistency range is moved by ``nu / (nu - 2)``.  Measured on the paper bench
    over 50 seeds (benchmarks/bench_identify.py): std of the normalised errors of c and k_u fell
    from 1.15 and 1.11 to about 1.
    """
    if sigma_dof is None or not math.isfinite(sigma_dof):
        return fit
    nu = float(sigma_dof)
    if nu <= 4:
        raise DataError(f"sigma estimated with {nu:g} degrees of freedom: need more than 4 (use at least 4 periods after the transient)")
    factor = nu / (nu - 4)
    chi2_factor = nu / (nu - 2)
    cov = fit.covariance * factor
    stderr = np.sqrt(np.diag(cov))
    ci95 = np.column_stack([fit.values - Z95 * stderr, fit.values + Z95 * stderr])
    derived = dict(fit.derived)
    if "k_n_per_m" in fit.names and "c_ns_per_m" in fit.names:
        derived = _derived(list(fit.names), fit.values, cov, fit.m_kg)
    diag = dict(fit.diagnostics)
    lo, hi = diag.get("chi2_red_range95", (math.nan, math.nan))
    diag["chi2_red_range95"] = (lo * chi2_factor, hi * chi2_factor)
    diag["consistent"] = bool(lo * chi2_factor <= fit.chi2_red <= hi * chi2_factor)
    diag.update({"sigma_dof": nu, "covariance_factor": factor, "chi2_red_expected": chi2_factor})
    return dataclasses.replace(fit, covariance=cov, stderr=stderr, ci95=ci95, derived=derived, diagnostics=diag)
