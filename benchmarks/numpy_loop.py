"""The same closed loop in plain NumPy, vectorised over the batch: the baseline a user
would write instead of ipcjax.

HNFTSM and ELM-HNFTSM (hierarchical composition, sat switching, Lyapunov ELM law; Table 2
gains), the plant of eq. (1) integrated with RK4 under zero-order hold, failure freezing
and the RMS / energy metrics, written from the model (docs/model.md) rather than from the
JAX code. ``throughput.py`` checks it against ipcjax to 1e-9 before timing it.
"""

from __future__ import annotations

import numpy as np

G = dict(
    zeta=(1.05, 1.15),
    sigma=(6.0, 1.8),
    delta=(10.0, 7.0),
    Lam=(10.0, 2.0),
    k=(10.0, 10.0),
    mu=1.0,
    phi=0.05,
    eta=70.0,
)
PLANT = dict(m=0.14, M=1.0, L=0.125, g=9.8)


def spow(a, p):
    return np.sign(a) * np.abs(a) ** p


def affine(state, m, M, L, g):
    th, thd = state[2], state[3]
    s, c = np.sin(th), np.cos(th)
    D = M + m * s**2
    f1 = (m * L * thd**2 * s - m * g * s * c) / D
    f2 = ((M + m) * g * s - m * L * thd**2 * s * c) / (L * D)
    return f1, 1.0 / D, f2, -c / (L * D)


def field(state, F, m, M, L, g):
    f1, g1, f2, g2 = affine(state, m, M, L, g)
    return np.stack([state[1], f1 + g1 * F, state[3], f2 + g2 * F])


def control(state, beta, gamma, alpha, elm):
    """``(u, S, d_hat, H)`` for a batch of states ``(4, B)`` (SPEC §3-5)."""
    f1, g1, f2, g2 = affine(state, **PLANT)  # the controller's (nominal) model
    bracket, s = [], []
    for i, (e, ed) in enumerate(((state[0], state[1]), (state[2], state[3]))):
        z, sg, dl, lm = G["zeta"][i], G["sigma"][i], G["delta"][i], G["Lam"][i]
        s.append(e + dl * spow(e, lm) + sg * spow(ed, z))
        bracket.append(-(1.0 + dl * lm * np.abs(e) ** (lm - 1.0)) * spow(ed, 2.0 - z) / (sg * z))
    mu = G["mu"]
    S = s[0] + mu * s[1]
    sw = np.clip(S / G["phi"], -1.0, 1.0)
    g_sum = g1 + mu * g2
    K = G["k"][0] + mu * G["k"][1]
    u = (bracket[0] - f1 + mu * (bracket[1] - f2) - K * sw) / g_sum
    if not elm:
        return u, S, np.zeros_like(u), None, g_sum
    H = 1.0 / (1.0 + np.exp(-(np.einsum("bnk,kb->nb", gamma, state) + alpha)))
    d_hat = np.sum(H * beta, axis=0)
    return u - d_hat, S, d_hat, H, g_sum


def rollout(n_steps, mass_scale, shock, gamma=None, alpha=None, dt=1e-3, theta0=-0.05):
    """Metrics of a batch of rollouts.

    Args:
        n_steps: samples.
        mass_scale: shape (B,), both masses x this.
        shock: ``(amplitude (B,), onset, duration)`` of the rectangular shock, N, s, s.
        gamma, alpha: ELM features, shapes (B, N, 4) and (N, B); None for HNFTSM.
    """
    elm = gamma is not None
    B = mass_scale.shape[0]
    m, M = PLANT["m"] * mass_scale, PLANT["M"] * mass_scale
    L, g = PLANT["L"], PLANT["g"]
    x = np.zeros((4, B))
    x[2] = theta0
    beta = np.zeros((alpha.shape[0], B)) if elm else None
    alive = np.ones(B, bool)
    sum_x = sum_th = sum_u = np.zeros(B)
    n = np.zeros(B)
    amp, onset, dur = shock
    for k in range(n_steps):
        t = k * dt
        w = alive.astype(float)
        sum_x, sum_th, n = sum_x + w * x[0] ** 2, sum_th + w * x[2] ** 2, n + w
        u, S, d_hat, H, g_sum = control(x, beta, gamma, alpha, elm)
        u = np.where(alive, u, 0.0)
        d = np.where((t >= onset) & (t < onset + dur), amp, 0.0)
        sum_u = sum_u + w * u**2
        F = u + d
        k1 = field(x, F, m, M, L, g)
        k2 = field(x + 0.5 * dt * k1, F, m, M, L, g)
        k3 = field(x + 0.5 * dt * k2, F, m, M, L, g)
        k4 = field(x + dt * k3, F, m, M, L, g)
        new = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        fails = alive & ~(np.all(np.isfinite(new), axis=0) & (np.abs(new[2]) <= 1.0))
        keep = ~alive | fails
        x = np.where(keep, x, new)
        if elm:
            beta = np.where(keep, beta, beta + dt * (G["eta"] * g_sum * S) * H)
        alive = alive & ~fails
    w = alive.astype(float)
    sum_x, sum_th, n = sum_x + w * x[0] ** 2, sum_th + w * x[2] ** 2, n + w
    return {
        "rms_x": np.sqrt(sum_x / n),
        "rms_theta": np.sqrt(sum_th / n),
        "control_energy": sum_u * dt,
        "failed": ~alive,
    }
