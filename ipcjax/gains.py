"""Controller gains: a pytree with the paper's Table 2 defaults, checked at construction.

Each two-element field holds ``(cart, pendulum)`` = subsystem ``(1, 2)`` of the paper.
All fields are traced by the simulator, so ``jax.grad`` with respect to any gain works and
a batch of gains can be ``vmap``-ed (give every field a leading batch axis).
"""

from __future__ import annotations

import numpy as np

from ipcjax._validation import check, is_concrete, pytree_dataclass

__all__ = ["Gains"]

_PAIRS = ("zeta", "sigma", "delta", "Lambda", "k", "c")


@pytree_dataclass
class Gains:
    """Sliding-mode, ELM and LQR gains.

    Attributes:
        zeta: NTSM/NFTSM exponents ``(zeta1, zeta2)``, eq. (25): ``1 < zeta_i < 2``.
        sigma: velocity weights ``(sigma1, sigma2)`` of eqs. (23)-(24), ``> 0``.
        delta: fast-terminal weights ``(delta1, delta2)`` of eqs. (23)-(24), ``> 0``.
        Lambda: fast-terminal exponents, eq. (25): ``Lambda_i > zeta_i``.
        k: reaching gains ``(k1, k2)`` of eq. (34), ``> 0``; the hierarchical law uses
            ``K = k1 + mu k2`` (SPEC §4).
        c: HSMC slopes ``(c1, c2)`` of eq. (55), ``> 0``.
        mu: second-level weight of eq. (26), ``> 0``.
        phi: boundary-layer width of ``sat(S/phi)`` (Remark 2; SPEC §3 default 0.05), ``> 0``.
        eta: ELM adaptation gain (paper §4: 70), ``> 0``.
        lqr_q: diagonal of the LQR state weight ``Q`` for ``[x, xdot, theta, thetadot]``, ``>= 0``.
        lqr_r: LQR input weight ``R``, ``> 0`` (1/N^2).
    """

    zeta: tuple = (1.05, 1.15)
    sigma: tuple = (6.0, 1.8)
    delta: tuple = (10.0, 7.0)
    Lambda: tuple = (10.0, 2.0)
    k: tuple = (10.0, 10.0)
    c: tuple = (4.0, 1.5)
    mu: float = 1.0
    phi: float = 0.05
    eta: float = 70.0
    lqr_q: tuple = (10.0, 1.0, 100.0, 1.0)
    lqr_r: float = 1.0

    def __post_init__(self):
        for name in _PAIRS:
            value = getattr(self, name)
            if is_concrete(value):
                arr = np.asarray(value, dtype=float)
                if arr.shape[-1:] != (2,):
                    raise ValueError(f"{name} = {value!r}: must have 2 values (cart, pendulum)")
                object.__setattr__(self, name, arr)
        if is_concrete(self.lqr_q):
            q = np.asarray(self.lqr_q, dtype=float)
            if q.shape[-1:] != (4,):
                raise ValueError(f"lqr_q = {self.lqr_q!r}: must have 4 values")
            object.__setattr__(self, "lqr_q", q)
        if not is_concrete(tuple(getattr(self, f) for f in self.__dataclass_fields__)):
            return
        for i in (0, 1):
            n = i + 1
            zeta_i = self.zeta[..., i]
            check(f"zeta_{n}", zeta_i, lambda v: (v > 1) & (v < 2), "in (1, 2) (eq. 25)")
            lam = np.asarray(self.Lambda[..., i])
            check(
                f"Lambda_{n}",
                lam,
                lambda v, z=zeta_i: v > z,
                f"> zeta_{n} = {np.max(zeta_i):g} (eq. 25)",
            )
            for name in ("sigma", "delta", "k", "c"):
                check(f"{name}_{n}", getattr(self, name)[..., i], lambda v: v > 0, "> 0")
        check("mu", self.mu, lambda v: v > 0, "> 0 (eq. 26)")
        check("phi", self.phi, lambda v: v > 0, "> 0 (boundary-layer width)")
        check("eta", self.eta, lambda v: v > 0, "> 0 (ELM adaptation gain)")
        check("lqr_q", self.lqr_q, lambda v: v >= 0, ">= 0")
        check("lqr_r", self.lqr_r, lambda v: v > 0, "> 0")
