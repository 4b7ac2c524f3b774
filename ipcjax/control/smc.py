"""Hierarchical sliding-mode control with an optional ELM estimator (SPEC §3-5).

One factory, :func:`hierarchical_smc`, makes all five of the paper's controllers: the
first-level surfaces come from the gains family (:mod:`ipcjax.control.gains`), and the
second level, the switching and the ELM compensation are shared here.

- ``composition="hierarchical"`` (SPEC §4 default): the reaching law imposed on the
  bracketed derivative of ``S = s1 + mu s2``,
  ``u_smc = (g1 ueq1 + mu g2 ueq2 - K sw) / (g1 + mu g2)``, ``K = k1 + mu k2``.
- ``composition="paper"``: eqs. (27)-(29), (34) as printed,
  ``u = ueq1 - (k1/g1) sw + ueq2 - (k2/g2) sw``.
- ``switching``: ``sw = sat(S/phi)`` (Remark 2) or ``sign(S)`` (eq. 34 as printed).
- ``elm_law``: ``None`` (no estimator), ``"lyapunov"`` (SPEC §5 default:
  ``u = u_smc - d_hat``, ``beta_dot = eta (g1 + mu g2) S H``) or ``"paper"`` (eqs. 37, 38,
  41: ``u_est = -(H . beta)/g1``, ``beta_dot = eta psi1 |S| H``).
"""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp

from ipcjax.control import elm
from ipcjax.control.base import ControlInfo, Controller, Model
from ipcjax.control.surfaces import equivalent_control
from ipcjax.model.plant import affine_terms

__all__ = [
    "COMPOSITIONS",
    "ELM_LAWS",
    "SWITCHINGS",
    "hierarchical_smc",
]

COMPOSITIONS = ("hierarchical", "paper")
ELM_LAWS = ("lyapunov", "paper")
SWITCHINGS = ("sat", "sign")

Composition = Literal["hierarchical", "paper"]
ElmLaw = Literal["lyapunov", "paper"]
Switching = Literal["sat", "sign"]


def hierarchical_smc(
    composition: Composition = "hierarchical",
    switching: Switching = "sat",
    elm_law: ElmLaw | None = None,
    n_hidden: int = 20,
) -> Controller:
    """A hierarchical SMC controller; its gains pytree chooses the surfaces.

    Args:
        composition: how the two surfaces make one input (see the module docstring).
        switching: ``"sat"`` or ``"sign"``.
        elm_law: ``None`` for no ELM estimator, else ``"lyapunov"`` or ``"paper"``.
        n_hidden: ELM hidden nodes ``N`` (paper: 20).

    Returns:
        A :class:`~ipcjax.control.base.Controller` whose state is ``()`` without an ELM and
        the :class:`~ipcjax.control.elm.ElmState` with one.
    """

    def init(gains, model: Model, key):
        del gains
        if elm_law is None:
            return ()
        dtype = model.dt.dtype
        return elm.init(key, n_hidden, 4, dtype)

    def step(gains, model: Model, state, x, t):
        del t
        ref = model.reference
        e = (x[0] - ref[0], x[2] - ref[2])
        edot = (x[1] - ref[1], x[3] - ref[3])
        terms = affine_terms(model.plant, x)
        f, g = (terms.f1, terms.f2), (terms.g1, terms.g2)
        s1, s2 = (gains.surface(i, e[i], edot[i]) for i in (0, 1))
        mu = gains.mu
        S = s1.s + mu * s2.s  # eq. (26)
        switch = jnp.clip(S / gains.phi, -1.0, 1.0) if switching == "sat" else jnp.sign(S)
        g_sum = g[0] + mu * g[1]  # = (1 - mu cos(theta)/L) / D, SPEC §4

        if composition == "hierarchical":
            # g1 (u - ueq1) + mu g2 (u - ueq2) = -K sw, with g_i ueq_i = a_i - f_i (SPEC §4).
            K = gains.k1 + mu * gains.k2
            u_smc = (s1.a - f[0] + mu * (s2.a - f[1]) - K * switch) / g_sum
        else:
            # Eqs. (27)-(29), (33)-(34) as printed: two equivalent controls, one input.
            u_smc = (
                equivalent_control(s1.a, f[0], g[0])
                - gains.k1 / g[0] * switch
                + equivalent_control(s2.a, f[1], g[1])
                - gains.k2 / g[1] * switch
            )

        if elm_law is None:
            return u_smc, state, ControlInfo(S, jnp.zeros_like(S))

        H = elm.hidden(state, x)
        out = elm.estimate(state, H)
        if elm_law == "lyapunov":
            d_hat = out  # a force (SPEC §5)
            rate = gains.eta * g_sum * S
        else:
            d_hat = out / g[0]  # eqs. (37)-(38): u_est = -(H . beta_hat) / g1
            rate = gains.eta * gains.psi(0, edot[0]) * jnp.abs(S)  # eq. (41)
        return u_smc - d_hat, elm.update(state, H, rate, model.dt), ControlInfo(S, d_hat)

    return Controller(
        init=init,
        step=step,
        estimates_disturbance=elm_law is not None,
        quick_init=True,
        block_layout=None if elm_law is None else elm.lanes_last,
    )
