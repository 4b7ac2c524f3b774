"""The paper's five hierarchical sliding-mode controllers and an LQR baseline (SPEC §4-6).

A controller is *structure* (:class:`ControllerSpec`, static, chosen before tracing) plus
*parameters* (:class:`~ipcjax.gains.Gains`, the controller's plant model, the ELM features:
all traced). :func:`control` is the pure law ``(state, ELM state) -> (u, S, d_hat, rate)``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ipcjax import elm
from ipcjax.gains import Gains
from ipcjax.plant import PlantParams, affine_terms
from ipcjax.surfaces import SurfaceLaw, equivalent_control, psi, surface

__all__ = [
    "CONTROLLERS",
    "ControllerSpec",
    "ControlOutput",
    "control",
]

# name -> (surface law, uses the ELM estimator); SPEC §6.
CONTROLLERS: dict[str, tuple[SurfaceLaw | None, bool]] = {
    "hsmc": ("hsmc", False),
    "hntsm": ("hntsm", False),
    "elm-hntsm": ("hntsm", True),
    "hnftsm": ("hnftsm", False),
    "elm-hnftsm": ("hnftsm", True),
    "lqr": (None, False),
}
COMPOSITIONS = ("hierarchical", "paper")
ELM_LAWS = ("lyapunov", "paper")
SWITCHINGS = ("sat", "sign")

Composition = Literal["hierarchical", "paper"]
ElmLaw = Literal["lyapunov", "paper"]
Switching = Literal["sat", "sign"]


def _one_of(label, value, allowed):
    if value not in allowed:
        raise ValueError(f"{label} = {value!r}: must be one of {', '.join(allowed)}")


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """Static structure of a controller (hashable; part of the jit cache key).

    Attributes:
        name: one of :data:`CONTROLLERS`.
        composition: ``"hierarchical"`` (SPEC §4 default) or ``"paper"`` (eqs. 27-29, 34).
        elm_law: ``"lyapunov"`` (SPEC §5 default) or ``"paper"`` (eqs. 37, 38, 41).
        switching: ``"sat"`` (``sat(S/phi)``, Remark 2) or ``"sign"`` (eq. 34 as printed).
        n_hidden: ELM hidden nodes ``N`` (paper: 20).
    """

    name: str = "elm-hnftsm"
    composition: Composition = "hierarchical"
    elm_law: ElmLaw = "lyapunov"
    switching: Switching = "sat"
    n_hidden: int = 20

    def __post_init__(self):
        _one_of("controller", self.name, tuple(CONTROLLERS))
        _one_of("composition", self.composition, COMPOSITIONS)
        _one_of("elm_law", self.elm_law, ELM_LAWS)
        _one_of("switching", self.switching, SWITCHINGS)
        if not (isinstance(self.n_hidden, int) and self.n_hidden >= 1):
            raise ValueError(f"n_hidden = {self.n_hidden!r}: must be an integer >= 1")

    @property
    def law(self) -> SurfaceLaw | None:
        return CONTROLLERS[self.name][0]

    @property
    def uses_elm(self) -> bool:
        return CONTROLLERS[self.name][1]


class ControlOutput(NamedTuple):
    u: jax.Array  # control force, N
    S: jax.Array  # second-level sliding variable, eq. (26) (nan for LQR)
    d_hat: jax.Array  # ELM estimate of the matched force disturbance, N (0 without ELM)
    elm_rate: jax.Array  # beta_hat_dot = elm_rate * H (0 without ELM)
    H: jax.Array  # ELM hidden-layer output, shape (N,) (zeros without ELM)


def control(
    spec: ControllerSpec,
    gains: Gains,
    model: PlantParams,
    state: jax.Array,
    x_ref: jax.Array,
    features: elm.ElmFeatures,
    elm_state: elm.ElmState,
    lqr_k: jax.Array,
) -> ControlOutput:
    """The control force for one sample.

    Args:
        spec: controller structure.
        gains: gains (traced).
        model: the controller's plant model (nominal unless it knows the plant, SPEC §1).
        state: measured state ``[x, xdot, theta, thetadot]``.
        x_ref: cart set-point, m (``theta_d = 0``; references are constant, so
            ``yddot_d = 0`` in eq. 33).
        features, elm_state: the ELM network (ignored without ELM).
        lqr_k: LQR gain, shape (4,) (ignored unless ``spec.name == "lqr"``).
    """
    dtype = state.dtype
    zero = jnp.zeros((), dtype)
    n = features.alpha.shape[0]
    if spec.law is None:
        error = state - jnp.stack([x_ref, zero, zero, zero])
        return ControlOutput(
            -elm.ordered_sum(lqr_k * error),
            jnp.full((), jnp.nan, dtype),
            zero,
            zero,
            jnp.zeros(n, dtype),
        )

    e = (state[0] - x_ref, state[2])
    edot = (state[1], state[3])
    terms = affine_terms(model, state)
    f, g = (terms.f1, terms.f2), (terms.g1, terms.g2)
    s1, s2 = (surface(spec.law, gains, i, e[i], edot[i]) for i in (0, 1))
    mu = gains.mu
    S = s1.s + mu * s2.s  # eq. (26)
    switch = jnp.clip(S / gains.phi, -1.0, 1.0) if spec.switching == "sat" else jnp.sign(S)
    g_sum = g[0] + mu * g[1]  # = (1 - mu cos(theta)/L) / D, SPEC §4

    if spec.composition == "hierarchical":
        # g1 (u - ueq1) + mu g2 (u - ueq2) = -K sw, with g_i ueq_i = a_i - f_i (SPEC §4).
        K = gains.k[0] + mu * gains.k[1]
        u_smc = (s1.a - f[0] + mu * (s2.a - f[1]) - K * switch) / g_sum
    else:
        # Eqs. (27)-(29), (33)-(34) as printed: two equivalent controls, one input.
        u_smc = (
            equivalent_control(s1.a, f[0], g[0])
            - gains.k[0] / g[0] * switch
            + equivalent_control(s2.a, f[1], g[1])
            - gains.k[1] / g[1] * switch
        )

    if not spec.uses_elm:
        return ControlOutput(u_smc, S, zero, zero, jnp.zeros(n, dtype))

    H = elm.hidden(features, state)
    out = elm.estimate(elm_state, H)
    if spec.elm_law == "lyapunov":
        d_hat = out  # a force (SPEC §5)
        rate = gains.eta * g_sum * S
    else:
        d_hat = out / g[0]  # eqs. (37)-(38): u_est = -(H . beta_hat) / g1
        rate = gains.eta * psi(spec.law, gains, 0, edot[0]) * jnp.abs(S)  # eq. (41)
    return ControlOutput(u_smc - d_hat, S, d_hat, rate, H)
