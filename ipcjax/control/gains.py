"""Controller parameters, one pytree per family, with the paper's Table 2 defaults.

Every field is a scalar traced leaf named in the parameter space as ``gains.<field>``
(``gains.k1``, ``gains.zeta2``, ``gains.eta`` ...); index 1 is the cart subsystem, 2 the
pendulum, as in the paper. The eq. (25) rules are checked when a user constructs one:
``1 < zeta_i < 2``, ``Lambda_i > zeta_i``, every other gain positive.

The family fixes the first-level surface (SPEC §3): :meth:`surface` and :meth:`psi` give
subsystem ``i``'s sliding variable, bracket and ``psi_i``; the hierarchical composition
and the switching are shared by all of them (:mod:`ipcjax.control.smc`).

Units follow from the default hierarchical law (SPEC §4): ``S = s1 + mu s2`` is a length,
and ``K sat(S/phi)`` an acceleration of the cart.
"""

from __future__ import annotations

from ipcjax._pytree import Constraint, interval, nonnegative, param, positive, pytree_dataclass
from ipcjax.control import surfaces
from ipcjax.control.surfaces import Surface

__all__ = [
    "HsmcGains",
    "HntsmGains",
    "HnftsmGains",
    "ElmHntsmGains",
    "ElmHnftsmGains",
    "LqrGains",
]

_SUB = {1: "cart", 2: "pendulum"}
_ERR = {1: "m", 2: "rad"}


def _k(i: int):
    unit = "m/s^2" if i == 1 else "rad/s^2"
    return param(
        10.0, unit, f"reaching gain of the {_SUB[i]} subsystem (K = k1 + mu k2, eq. 34)", positive()
    )


def _zeta(i: int, default: float):
    return param(
        default,
        "1",
        f"velocity exponent of the {_SUB[i]} surface (eqs. 23-24)",
        interval(1.0, 2.0, "eq. 25"),
    )


def _sigma(i: int, default: float):
    return param(
        default,
        f"s^zeta{i} {_ERR[i]}^(1-zeta{i})",
        f"velocity weight of the {_SUB[i]} surface (eqs. 23-24)",
        positive(),
    )


def _delta(i: int, default: float):
    return param(
        default,
        f"{_ERR[i]}^(1-Lambda{i})",
        f"fast-terminal weight of the {_SUB[i]} surface (eqs. 23-24)",
        positive(),
    )


def _Lambda(i: int, default: float):
    return param(
        default,
        "1",
        f"fast-terminal exponent of the {_SUB[i]} surface (eqs. 23-24)",
        positive("> zeta, eq. 25"),
    )


def _mu():
    return param(
        1.0, "m/rad", "weight of the pendulum surface in S = s1 + mu s2 (eq. 26)", positive()
    )


def _phi(unit: str = "m"):
    return param(0.05, unit, "boundary-layer width of sat(S/phi) (Remark 2; SPEC §3)", positive())


def _eta():
    return param(70.0, "kg^2/s^3", "ELM adaptation gain (paper §4: 70)", positive())


def _lambda_above_zeta(i: int) -> Constraint:
    return Constraint(f"Lambda{i}", f"zeta{i}", "eq. 25")


@pytree_dataclass
class HsmcGains:
    """HSMC (eq. 55): linear surfaces ``s_i = edot_i + c_i e_i``."""

    prefix = "gains."

    c1: float = param(4.0, "1/s", "slope of the cart surface (eq. 55)", positive())
    c2: float = param(1.5, "1/s", "slope of the pendulum surface (eq. 55)", positive())
    k1: float = _k(1)
    k2: float = _k(2)
    mu: float = _mu()
    phi: float = _phi("m/s")

    def surface(self, i: int, e, edot) -> Surface:
        return surfaces.hsmc(e, edot, (self.c1, self.c2)[i])

    def psi(self, i: int, edot):
        del i
        return surfaces.hsmc_psi(edot)


@pytree_dataclass
class HntsmGains:
    """HNTSM (eq. 56 corrected, SPEC §3): ``s_i = e_i + sigma_i edot_i^[zeta_i]``."""

    prefix = "gains."

    zeta1: float = _zeta(1, 1.05)
    zeta2: float = _zeta(2, 1.15)
    sigma1: float = _sigma(1, 6.0)
    sigma2: float = _sigma(2, 1.8)
    k1: float = _k(1)
    k2: float = _k(2)
    mu: float = _mu()
    phi: float = _phi()

    def surface(self, i: int, e, edot) -> Surface:
        return surfaces.hntsm(e, edot, (self.zeta1, self.zeta2)[i], (self.sigma1, self.sigma2)[i])

    def psi(self, i: int, edot):
        return surfaces.terminal_psi(
            edot, (self.zeta1, self.zeta2)[i], (self.sigma1, self.sigma2)[i]
        )


@pytree_dataclass
class HnftsmGains:
    """HNFTSM (eqs. 23-24): ``s_i = e_i + delta_i e_i^[Lambda_i] + sigma_i edot_i^[zeta_i]``."""

    prefix = "gains."
    constraints = (_lambda_above_zeta(1), _lambda_above_zeta(2))

    zeta1: float = _zeta(1, 1.05)
    zeta2: float = _zeta(2, 1.15)
    sigma1: float = _sigma(1, 6.0)
    sigma2: float = _sigma(2, 1.8)
    delta1: float = _delta(1, 10.0)
    delta2: float = _delta(2, 7.0)
    Lambda1: float = _Lambda(1, 10.0)
    Lambda2: float = _Lambda(2, 2.0)
    k1: float = _k(1)
    k2: float = _k(2)
    mu: float = _mu()
    phi: float = _phi()

    def surface(self, i: int, e, edot) -> Surface:
        return surfaces.hnftsm(
            e,
            edot,
            (self.zeta1, self.zeta2)[i],
            (self.sigma1, self.sigma2)[i],
            (self.delta1, self.delta2)[i],
            (self.Lambda1, self.Lambda2)[i],
        )

    def psi(self, i: int, edot):
        return surfaces.terminal_psi(
            edot, (self.zeta1, self.zeta2)[i], (self.sigma1, self.sigma2)[i]
        )


@pytree_dataclass
class ElmHntsmGains(HntsmGains):
    """HNTSM gains and the ELM adaptation gain (SPEC §5)."""

    eta: float = _eta()


@pytree_dataclass
class ElmHnftsmGains(HnftsmGains):
    """HNFTSM gains and the ELM adaptation gain (SPEC §5)."""

    eta: float = _eta()


@pytree_dataclass
class LqrGains:
    """LQR weights (SPEC §6): minimise ``int x'Qx + r u^2 dt``, ``Q = diag(q)``."""

    prefix = "gains."

    q_x: float = param(10.0, "1/m^2", "LQR state weight on x", nonnegative())
    q_xdot: float = param(1.0, "s^2/m^2", "LQR state weight on xdot", nonnegative())
    q_theta: float = param(100.0, "1/rad^2", "LQR state weight on theta", nonnegative())
    q_thetadot: float = param(1.0, "s^2/rad^2", "LQR state weight on thetadot", nonnegative())
    r: float = param(1.0, "1/N^2", "LQR input weight R", positive())

    @property
    def q(self) -> tuple:
        return (self.q_x, self.q_xdot, self.q_theta, self.q_thetadot)
