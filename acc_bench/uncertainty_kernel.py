"""Compiled inner loops of :mod:`acc_bench.uncertainty`: per draw and line, the closed-loop
transmissibility, its metrics and histogram; per draw and grid point, the loop gain's margins.

Both stream over the lines (or grid points) and keep nothing per line but the histogram counts,
so a chunk of draws needs O(draws) memory.  The arithmetic is numpy's (no fast-math); the tests
hold them to the numpy forms (:func:`acc_bench.uncertainty.batched_margins`,
:func:`acc_bench.closedloop.closed_loop_response`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def line_metrics(mu, rs, ru, ds, du, z, zd, gsb, K, i_res, b30, b10, h_lo, h_step, T_out, values, hist):  # pragma: no cover - compiled
    """Transmissibility metrics of N draws x n_cfg configurations on F lines.

    Parameters
    ----------
    mu : complex (N, n) discrete poles of each draw's bench.
    rs, ru : complex (N, n) residues shaker->payload and coil->payload
        (``G_p(z) = sum_j r_j / (z - mu_j) + d``).
    ds, du : (N,) direct feed-through shaker->payload and coil->payload.
    z, zd : complex (F,) ``e^{j omega T}`` and the delay ``z^-d`` on the lines.
    gsb : complex (F,) shaker->base response with the delay (independent of the draw).
    K : complex (n_cfg, F, 2) controller responses (zero for passive).
    i_res : the resonance line; b30, b10 : (F,) bool band masks.
    T_out : complex (n_cfg, N, F) written when its first axis is n_cfg (pass shape (0, 0, 0) to skip).
    values : (n_cfg, N, 4) out: T at the resonance line (dB), mean 30-65, mean 10-100, peak 10-100 (dB).
    h_lo, h_step : first histogram edge and bin width, dB.
    hist : int64 (n_cfg, F, n_bins) in/out counts of 20 log10 |T| in bins ``h_lo + h_step [k, k + 1)``;
        values outside (and -inf) land in the end bins, NaN in the last.

    With the base not feeling the coil (``G_u,base = 0``) the loop ``(I - G_u K) y = G_s`` gives
    ``y_b = G_s,b`` and ``y_p = (G_s,p + G_u,p K_b G_s,b) / (1 - G_u,p K_p)``; ``T = y_p / y_b``.
    """
    N, n = mu.shape
    F = z.shape[0]
    nc = K.shape[0]
    nb = hist.shape[2]
    store = T_out.shape[0] == nc
    n30 = 0
    n10 = 0
    for f in range(F):
        if b30[f]:
            n30 += 1
        if b10[f]:
            n10 += 1
    for i in range(N):
        for c in range(nc):
            values[c, i, 0] = np.nan
            values[c, i, 1] = 0.0
            values[c, i, 2] = 0.0
            values[c, i, 3] = -np.inf
        for f in range(F):
            zf = z[f]
            gs = ds[i] + 0j
            gu = du[i] + 0j
            for j in range(n):
                # 1 / (z - mu) = conj(z - mu) / |z - mu|^2
                w = zf - mu[i, j]
                inv = w.conjugate() * (1.0 / (w.real * w.real + w.imag * w.imag))
                gs += rs[i, j] * inv
                gu += ru[i, j] * inv
            gs *= zd[f]
            gu *= zd[f]
            yb = gsb[f]
            ryb = 1.0 / yb
            for c in range(nc):
                kb = K[c, f, 0]
                kp = K[c, f, 1]
                # T = y_p / y_b = (G_s,p / y_b + G_u,p K_b) / (1 - G_u,p K_p)
                T = (gs * ryb + gu * kb) / (1.0 - gu * kp)
                if store:
                    T_out[c, i, f] = T
                a2 = T.real * T.real + T.imag * T.imag
                tdb = 10.0 * math.log10(a2) if a2 > 0 else -np.inf
                if f == i_res:
                    values[c, i, 0] = tdb
                if b30[f]:
                    values[c, i, 1] += tdb
                if b10[f]:
                    values[c, i, 2] += tdb
                    if tdb > values[c, i, 3]:  # noqa: PLR1730 - NaN leaves the peak as it is
                        values[c, i, 3] = tdb
                if math.isnan(tdb) or tdb == np.inf:
                    k = nb - 1
                elif tdb == -np.inf:
                    k = 0
                else:
                    k = min(max(int(math.floor((tdb - h_lo) / h_step)), 0), nb - 1)
                hist[c, f, k] += 1
        for c in range(nc):
            values[c, i, 1] = values[c, i, 1] / n30 if n30 else np.nan
            values[c, i, 2] = values[c, i, 2] / n10 if n10 else np.nan
            if n10 == 0:
                values[c, i, 3] = np.nan


@njit(cache=True)
def _sign(x):  # pragma: no cover - compiled
    return 1.0 if x > 0 else (-1.0 if x < 0 else (0.0 if x == 0 else np.nan))


@njit(cache=True)
def _loop_gain_at(f, fs, delay, mu, r, d, pc, rc, dc):  # pragma: no cover - compiled
    """``L = -K_z(z) z^-d G_u,p(z)`` of one draw at one frequency, exactly, both factors from
    their poles and residues (``G = d + sum r / (z - mu)``, ``K_z = d_c + sum r_c / (z - p_c)``)."""
    w = 2.0 * math.pi * f / fs
    z = complex(math.cos(w), math.sin(w))
    zd = complex(math.cos(w * delay), -math.sin(w * delay))
    P = d + 0j
    for j in range(mu.shape[0]):
        P += r[j] / (z - mu[j])
    K = dc + 0j
    for j in range(pc.shape[0]):
        K += rc[j] / (z - pc[j])
    return -K * zd * P


@njit(cache=True)
def loop_margins(mu, r, d, z, zd, Kz, freq_hz, fs, delay, pc, rc, dc, out):  # pragma: no cover - compiled
    """Gain (dB), phase (deg), modulus margins of ``L = -K_z(z) z^-d G_u,p(z)`` per draw.

    mu, r : complex (N, n) poles and residues of the coil->payload path; d : (N,) its feed-through;
    z, zd : complex (G,) grid points and delays; Kz : complex (n_fb, G) the controllers on the
    grid; pc, rc, dc : complex (n_fb, m), (n_fb, m), (n_fb,) each controller's payload path in
    modal form (zero-padded residues) for the exact evaluation; out : (n_fb, N, 3).

    The rules of :func:`acc_bench.synthesis.loop_margins` (phase crossovers are sign changes of
    Im L with Re L < 0, the gain margin the one nearest 0 dB; gain crossovers sign changes of
    |L| - 1, the phase margin the smallest), but each crossover found on the grid is then
    located by 24 bisections of the exact L in log frequency (no interpolation error near a
    sharp mode); the modulus margin min |1 + L| is refined by golden-section search over the
    two grid intervals beside the grid's minimum.
    """
    N, n = mu.shape
    G = z.shape[0]
    nfb = Kz.shape[0]
    two_pi = 2.0 * math.pi
    for i in range(N):
        for c in range(nfb):
            gm = np.inf
            pm = np.inf
            mm2 = np.inf
            g_mm = 0
            Lp = 0j
            ap2 = 0.0
            for g in range(G):
                zg = z[g]
                P = d[i] + 0j
                for j in range(n):
                    w = zg - mu[i, j]
                    P += r[i, j] * w.conjugate() * (1.0 / (w.real * w.real + w.imag * w.imag))
                L = -Kz[c, g] * zd[g] * P
                w = 1.0 + L
                one2 = w.real * w.real + w.imag * w.imag
                if one2 < mm2:
                    mm2 = one2
                    g_mm = g
                a2 = L.real * L.real + L.imag * L.imag
                if g > 0:
                    ph_x = _sign(Lp.imag) != _sign(L.imag) and Lp.imag != L.imag
                    g_x = _sign(ap2 - 1.0) != _sign(a2 - 1.0)
                    for kind in range(2):
                        if (kind == 0 and not ph_x) or (kind == 1 and not g_x):
                            continue
                        lo = math.log(freq_hz[g - 1])
                        hi = math.log(freq_hz[g])
                        s_lo = _sign(Lp.imag) if kind == 0 else _sign(ap2 - 1.0)
                        Lm = L
                        for _ in range(24):
                            mid = 0.5 * (lo + hi)
                            Lm = _loop_gain_at(math.exp(mid), fs, delay, mu[i], r[i], d[i], pc[c], rc[c], dc[c])
                            v = Lm.imag if kind == 0 else Lm.real * Lm.real + Lm.imag * Lm.imag - 1.0
                            if _sign(v) == s_lo:
                                lo = mid
                            else:
                                hi = mid
                        if kind == 0:
                            if Lm.real < 0:
                                gg = -20.0 * math.log10(abs(Lm))
                                if abs(gg) < abs(gm):
                                    gm = gg
                        else:
                            ph = math.atan2(Lm.imag, Lm.real)
                            p = math.degrees((ph + two_pi) % two_pi - math.pi)
                            if abs(p) < abs(pm):
                                pm = p
                Lp = L
                ap2 = a2
            # golden-section search of |1 + L|^2 in log f around the grid's minimum
            lo = math.log(freq_hz[max(g_mm - 1, 0)])
            hi = math.log(freq_hz[min(g_mm + 1, G - 1)])
            gr = 0.6180339887498949
            x1 = hi - gr * (hi - lo)
            x2 = lo + gr * (hi - lo)
            w1 = 1.0 + _loop_gain_at(math.exp(x1), fs, delay, mu[i], r[i], d[i], pc[c], rc[c], dc[c])
            w2 = 1.0 + _loop_gain_at(math.exp(x2), fs, delay, mu[i], r[i], d[i], pc[c], rc[c], dc[c])
            f1 = w1.real * w1.real + w1.imag * w1.imag
            f2 = w2.real * w2.real + w2.imag * w2.imag
            for _ in range(30):
                if f1 < f2:
                    hi = x2
                    x2, f2 = x1, f1
                    x1 = hi - gr * (hi - lo)
                    w1 = 1.0 + _loop_gain_at(math.exp(x1), fs, delay, mu[i], r[i], d[i], pc[c], rc[c], dc[c])
                    f1 = w1.real * w1.real + w1.imag * w1.imag
                else:
                    lo = x1
                    x1, f1 = x2, f2
                    x2 = lo + gr * (hi - lo)
                    w2 = 1.0 + _loop_gain_at(math.exp(x2), fs, delay, mu[i], r[i], d[i], pc[c], rc[c], dc[c])
                    f2 = w2.real * w2.real + w2.imag * w2.imag
            mm2 = min(mm2, f1, f2)
            out[c, i, 0] = gm
            out[c, i, 1] = pm
            out[c, i, 2] = math.sqrt(mm2)
