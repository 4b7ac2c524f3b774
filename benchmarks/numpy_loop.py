"""The closed loop in plain NumPy, vectorised over the batch: an independent reference for
ipcjax, and the baseline a user would write instead of it.

Written from the model (docs/model.md), not from the JAX code:

- the plant solves the 2x2 mass-matrix system of eq. (1) for the accelerations (Cramer's
  rule), where ipcjax uses the control-affine terms f1, g1, f2, g2 of §1;
- every controller of §6 with its Table 2 / §6 gains written out here: HSMC, HNTSM,
  ELM-HNTSM, HNFTSM, ELM-HNFTSM (hierarchical composition, sat switching, Lyapunov ELM
  law) and LQR (its gain from an analytic linearisation and SciPy's Riccati solver);
- the scenarios of §7 (mass scales, rectangular shock, sinusoid, initial angle);
- RK4 under zero-order hold, failure freezing (§2) and the metrics of §8.

``tests/test_reference_loop.py`` runs it against ipcjax for every controller and scenario;
``throughput.py`` times it.
"""

from __future__ import annotations

from fractions import Fraction
from math import ceil

import numpy as np

PLANT = dict(m=0.14, M=1.0, L=0.125, g=9.8)  # Table 1
# Table 2 (SPEC §3), and the LQR weights of SPEC §6
GAINS = {
    "hsmc": dict(c=(4.0, 1.5), k=(10.0, 10.0), mu=1.0, phi=0.05),
    "hntsm": dict(zeta=(1.05, 1.15), sigma=(6.0, 1.8), k=(10.0, 10.0), mu=1.0, phi=0.05),
    "hnftsm": dict(
        zeta=(1.05, 1.15),
        sigma=(6.0, 1.8),
        delta=(10.0, 7.0),
        Lam=(10.0, 2.0),
        k=(10.0, 10.0),
        mu=1.0,
        phi=0.05,
    ),
    "lqr": dict(q=(10.0, 1.0, 100.0, 1.0), r=1.0),
}
GAINS["elm-hntsm"] = {**GAINS["hntsm"], "eta": 70.0}
GAINS["elm-hnftsm"] = {**GAINS["hnftsm"], "eta": 70.0}
CONTROLLERS = tuple(GAINS)
G = GAINS["elm-hnftsm"]  # (kept for the benchmark's SciPy rollout)


def spow(a, p):
    """Signed power ``|a|^p sign(a)``."""
    return np.sign(a) * np.abs(a) ** p


def accelerations(state, F, m, M, L, g):
    """``(xddot, thetaddot)`` from eq. (1) as a linear system in the accelerations:
    ``[[M + m, m L cos], [m L cos, m L^2]] [xdd, thdd] = [F + m L thd^2 sin, m g L sin]``."""
    th, thd = state[2], state[3]
    s, c = np.sin(th), np.cos(th)
    a11, a12, a22 = M + m, m * L * c, m * L * L
    b1, b2 = F + m * L * thd**2 * s, m * g * L * s
    det = a11 * a22 - a12 * a12
    return (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det


def field(state, F, m, M, L, g):
    xdd, thdd = accelerations(state, F, m, M, L, g)
    return np.stack([state[1], xdd, state[3], thdd])


def lqr_gain(q, r, m=0.14, M=1.0, L=0.125, g=9.8):
    """``K`` of ``u = -K x`` on the linearisation at upright, the Jacobian of
    :func:`accelerations` worked out by hand (sin th ~ th, cos th ~ 1, thd^2 ~ 0)."""
    from scipy.linalg import solve_continuous_are

    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 2] = -m * g / M
    A[3, 2] = (M + m) * g / (M * L)
    B = np.array([[0.0], [1.0 / M], [0.0], [-1.0 / (M * L)]])
    P = solve_continuous_are(A, B, np.diag(q), np.array([[r]]))
    return (B.T @ P / r)[0]


def _surface(controller, gains, i, e, ed):
    """``(s_i, a_i)``: sliding variable and bracket of SPEC §3 (a table row each)."""
    if controller == "hsmc":
        c = gains["c"][i]
        return ed + c * e, -c * ed
    z, sg = gains["zeta"][i], gains["sigma"][i]
    reach = -spow(ed, 2.0 - z) / (sg * z)
    if controller.endswith("hntsm"):
        return e + sg * spow(ed, z), reach
    dl, lm = gains["delta"][i], gains["Lam"][i]
    return e + dl * spow(e, lm) + sg * spow(ed, z), (
        1.0 + dl * lm * np.abs(e) ** (lm - 1.0)
    ) * reach


def control(controller, state, beta, gamma, alpha, gains=None):
    """``(u, S, d_hat, H, g_sum)`` for a batch of states ``(4, B)`` (SPEC §3-5); the
    controller models the nominal plant."""
    gains = GAINS[controller] if gains is None else gains
    m, M, L, g = PLANT["m"], PLANT["M"], PLANT["L"], PLANT["g"]
    # the affine terms from the nominal accelerations at F = 0 and F = 1
    f1, f2 = accelerations(state, 0.0, m, M, L, g)
    a1, a2 = accelerations(state, 1.0, m, M, L, g)
    g1, g2 = a1 - f1, a2 - f2
    (s1, b1), (s2, b2) = (
        _surface(controller, gains, i, state[2 * i], state[2 * i + 1]) for i in (0, 1)
    )
    mu = gains["mu"]
    S = s1 + mu * s2
    sw = np.clip(S / gains["phi"], -1.0, 1.0)
    g_sum = g1 + mu * g2
    K = gains["k"][0] + mu * gains["k"][1]
    u = (b1 - f1 + mu * (b2 - f2) - K * sw) / g_sum
    if gamma is None:
        return u, S, np.zeros_like(u), None, g_sum
    H = 1.0 / (1.0 + np.exp(-(np.einsum("bnk,kb->nb", gamma, state) + alpha)))
    d_hat = np.sum(H * beta, axis=0)
    return u - d_hat, S, d_hat, H, g_sum


def rollout(
    controller,
    n_steps,
    *,
    cart_mass_scale=1.0,
    pole_mass_scale=1.0,
    shock=(0.0, 5.0, 1.0),
    periodic=(0.0, 1.0),
    theta0=-0.05,
    gamma=None,
    alpha=None,
    dt=1e-3,
    theta_fail=1.0,
    band_x=0.01,
    band_theta=0.005,
):
    """Metrics of a batch of rollouts (SPEC §8), one entry per rollout.

    Args:
        controller: a name of :data:`CONTROLLERS`.
        n_steps: samples; the horizon is ``n_steps * dt``.
        cart_mass_scale, pole_mass_scale, theta0: the true plant and start, scalars or (B,).
        shock: ``(amplitude, onset, duration)`` of the rectangular shock, N, s, s.
        periodic: ``(amplitude, frequency)`` of ``A sin(omega t)``, N, rad/s.
        gamma, alpha: ELM features, shapes (B, N, 4) and (N, B), for the ELM controllers.
    """
    elm = controller.startswith("elm")
    gains = GAINS[controller]
    B = max(np.size(v) for v in (cart_mass_scale, pole_mass_scale, theta0, shock[0]))
    if elm:
        B = alpha.shape[1]
    M = PLANT["M"] * np.broadcast_to(cart_mass_scale, (B,))
    m = PLANT["m"] * np.broadcast_to(pole_mass_scale, (B,))
    L, g = PLANT["L"], PLANT["g"]
    K_lqr = lqr_gain(gains["q"], gains["r"]) if controller == "lqr" else None
    x = np.zeros((4, B))
    x[2] = theta0
    beta = np.zeros((alpha.shape[0], B)) if elm else None
    alive = np.ones(B, bool)
    n = np.zeros(B)  # state samples folded in
    n_u = np.zeros(B)  # held inputs folded in
    sums = {k: np.zeros(B) for k in ("x", "th", "u", "est", "chat")}
    peaks = {k: np.zeros(B) for k in ("x", "th", "u")}
    last_out = {k: np.full(B, -1.0) for k in ("x", "th")}
    out_now = {k: np.zeros(B, bool) for k in ("x", "th")}
    failure_time = np.full(B, np.nan)
    prev_u = np.zeros(B)
    amp, onset, dur = shock
    first, end = _shock_samples(onset, dur, dt)

    def fold(t, live):
        w = live.astype(float)
        n[:] += w
        for key, v, band in (("x", x[0], band_x), ("th", x[2], band_theta)):
            sums[key] += w * v**2
            peaks[key] = np.where(live, np.maximum(peaks[key], np.abs(v)), peaks[key])
            out = np.abs(v) > band
            last_out[key] = np.where(live & out, t, last_out[key])
            out_now[key] = np.where(live, out, out_now[key])

    for k in range(n_steps):
        t = k * dt
        fold(t, alive | (k == 0))
        if controller == "lqr":
            u, d_hat = -(K_lqr @ x), np.zeros(B)
        else:
            u, S, d_hat, H, g_sum = control(controller, x, beta, gamma, alpha, gains)
        u = np.where(alive, u, 0.0)
        d = np.where((k >= first) & (k < end), amp, 0.0)
        d = d + periodic[0] * np.sin(periodic[1] * t)
        w = alive.astype(float)
        n_u += w
        sums["u"] += w * u**2
        sums["est"] += w * (d_hat - d) ** 2
        if k > 0:
            sums["chat"] += w * np.abs(u - prev_u)
        peaks["u"] = np.where(alive, np.maximum(peaks["u"], np.abs(u)), peaks["u"])
        prev_u = np.where(alive, u, prev_u)
        F = u + d
        k1 = field(x, F, m, M, L, g)
        k2 = field(x + 0.5 * dt * k1, F, m, M, L, g)
        k3 = field(x + 0.5 * dt * k2, F, m, M, L, g)
        k4 = field(x + dt * k3, F, m, M, L, g)
        new = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        ok = np.all(np.isfinite(new), axis=0) & (np.abs(new[2]) <= theta_fail)
        fails = alive & ~ok
        failure_time = np.where(fails, t + dt, failure_time)
        for key, v in (("x", new[0]), ("th", new[2])):  # the failing sample's finite peaks
            with np.errstate(invalid="ignore"):
                counted = fails & np.isfinite(v)
                peaks[key] = np.where(counted, np.maximum(peaks[key], np.abs(v)), peaks[key])
        keep = ~alive | fails
        x = np.where(keep, x, new)
        if elm:
            beta = np.where(keep, beta, beta + dt * (gains["eta"] * g_sum * S) * H)
        alive = alive & ~fails
    fold(n_steps * dt, alive)

    def settling(key):
        settled = alive & ~out_now[key]
        return np.where(settled, np.maximum(last_out[key], 0.0), np.nan)

    return {
        "rms_x": np.sqrt(sums["x"] / n),
        "rms_theta": np.sqrt(sums["th"] / n),
        "control_energy": sums["u"] * dt,
        "max_abs_u": peaks["u"],
        "chattering": sums["chat"],
        "max_abs_x": peaks["x"],
        "max_abs_theta": peaks["th"],
        "settling_time_x": settling("x"),
        "settling_time_theta": settling("th"),
        "estimation_rms": np.sqrt(sums["est"] / n_u) if elm else np.full(B, np.nan),
        "failed": ~alive,
        "failure_time": failure_time,
    }


def _shock_samples(onset, duration, dt):
    """Sample numbers ``first ... end - 1`` that the shock holds: ``onset <= k dt < onset +
    duration`` (SPEC §7) in exact decimal arithmetic, the numbers as written (``0.8 + 0.4``
    is 1.2, not float64's 1.2000000000000002)."""

    def decimal(v):
        return Fraction(repr(float(v)))

    def bounds(onset, duration):
        step = decimal(dt)
        return ceil(decimal(onset) / step), ceil((decimal(onset) + decimal(duration)) / step)

    pairs = np.frompyfunc(bounds, 2, 2)(onset, duration)
    return np.asarray(pairs[0], dtype=np.int64), np.asarray(pairs[1], dtype=np.int64)
