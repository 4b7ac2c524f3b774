"""The same closed loop in numba, parallel over the batch: the strongest plain-CPU
alternative a user would write (``pip install -e ".[bench]"``).

One rollout per ``prange`` iteration, every sample of it in registers; the formulas are
those of ``numpy_loop.py`` (HNFTSM and ELM-HNFTSM, hierarchical law, sat switching,
Lyapunov ELM law, RK4 under zero-order hold, failure freezing).
"""

from __future__ import annotations

import math

import numba
import numpy as np

ZETA = (1.05, 1.15)
SIGMA = (6.0, 1.8)
DELTA = (10.0, 7.0)
LAM = (10.0, 2.0)
K1, K2, MU, PHI, ETA = 10.0, 10.0, 1.0, 0.05, 70.0
M0, MM0, L0, G0 = 0.14, 1.0, 0.125, 9.8


@numba.njit(inline="always", fastmath=False)
def _spow(a, p):
    return math.copysign(abs(a) ** p, a) if a != 0.0 else 0.0


@numba.njit(inline="always")
def _affine(th, thd, m, M, L, g):
    s, c = math.sin(th), math.cos(th)
    D = M + m * s * s
    f1 = (m * L * thd * thd * s - m * g * s * c) / D
    f2 = ((M + m) * g * s - m * L * thd * thd * s * c) / (L * D)
    return f1, 1.0 / D, f2, -c / (L * D)


@numba.njit(inline="always")
def _field(x, F, m, M, L, g, out):
    f1, g1, f2, g2 = _affine(x[2], x[3], m, M, L, g)
    out[0] = x[1]
    out[1] = f1 + g1 * F
    out[2] = x[3]
    out[3] = f2 + g2 * F


@numba.njit(parallel=True)
def rollout(n_steps, mass_scale, amp, onset, dur, gamma, alpha, elm, dt=1e-3, theta0=-0.05):
    """``(rms_x, rms_theta, control_energy, failed)`` of a batch; ``gamma`` (B, N, 4) and
    ``alpha`` (N, B) are ignored unless ``elm``."""
    B = mass_scale.shape[0]
    nh = alpha.shape[0]
    rms_x = np.empty(B)
    rms_th = np.empty(B)
    energy = np.empty(B)
    failed = np.zeros(B, np.bool_)
    for b in numba.prange(B):
        m, M, L, g = M0 * mass_scale[b], MM0 * mass_scale[b], L0, G0
        x = np.array([0.0, 0.0, theta0, 0.0])
        beta = np.zeros(nh)
        H = np.empty(nh)
        k1, k2, k3, k4, tmp = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
        a = np.empty(2)
        s = np.empty(2)
        sx = sth = su = 0.0
        n = 0.0
        alive = True
        for k in range(n_steps):
            t = k * dt
            if alive:
                sx += x[0] * x[0]
                sth += x[2] * x[2]
                n += 1.0
            f1, g1, f2, g2 = _affine(x[2], x[3], M0, MM0, L0, G0)  # nominal model
            for i in range(2):
                e, ed = (x[0], x[1]) if i == 0 else (x[2], x[3])
                z, sg, dl, lm = ZETA[i], SIGMA[i], DELTA[i], LAM[i]
                s[i] = e + dl * _spow(e, lm) + sg * _spow(ed, z)
                a[i] = -(1.0 + dl * lm * abs(e) ** (lm - 1.0)) * _spow(ed, 2.0 - z) / (sg * z)
            S = s[0] + MU * s[1]
            sw = min(1.0, max(-1.0, S / PHI))
            g_sum = g1 + MU * g2
            u = (a[0] - f1 + MU * (a[1] - f2) - (K1 + MU * K2) * sw) / g_sum
            if elm:
                d_hat = 0.0
                for j in range(nh):
                    z = alpha[j, b]
                    for q in range(4):
                        z += gamma[b, j, q] * x[q]
                    H[j] = 1.0 / (1.0 + math.exp(-z))
                    d_hat += H[j] * beta[j]
                u -= d_hat
            if not alive:
                u = 0.0
            d = amp[b] if (t >= onset and t < onset + dur) else 0.0
            if alive:
                su += u * u
            F = u + d
            _field(x, F, m, M, L, g, k1)
            for q in range(4):
                tmp[q] = x[q] + 0.5 * dt * k1[q]
            _field(tmp, F, m, M, L, g, k2)
            for q in range(4):
                tmp[q] = x[q] + 0.5 * dt * k2[q]
            _field(tmp, F, m, M, L, g, k3)
            for q in range(4):
                tmp[q] = x[q] + dt * k3[q]
            _field(tmp, F, m, M, L, g, k4)
            if alive:
                ok = True
                for q in range(4):
                    tmp[q] = x[q] + dt / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
                    ok = ok and math.isfinite(tmp[q])
                if ok and abs(tmp[2]) <= 1.0:
                    if elm:
                        for j in range(nh):
                            beta[j] += dt * (ETA * g_sum * S) * H[j]
                    for q in range(4):
                        x[q] = tmp[q]
                else:
                    alive = False
        if alive:
            sx += x[0] * x[0]
            sth += x[2] * x[2]
            n += 1.0
        rms_x[b] = math.sqrt(sx / n)
        rms_th[b] = math.sqrt(sth / n)
        energy[b] = su * dt
        failed[b] = not alive
    return rms_x, rms_th, energy, failed
