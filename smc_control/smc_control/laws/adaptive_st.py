"""Adaptive-gain super-twisting: Shtessel, Taleb, Plestan, Automatica 48 (2012) 759-769.

The super-twisting law of :class:`~smc_control.laws.second_order.SuperTwisting` on s2,

    u = u_eq + G^-1 (-alpha |s|^(1/2) sign s) + w,   w' = G^-1 (-beta sign s),

with gains adapted on line because the disturbance bounds are unknown. The project's
reading of the paper (its eqs. for the adaptation and Theorem 1):

    alpha' = omega1 sqrt(gamma1 / 2) sign(|s| - mu)   if alpha > alpha_m
    alpha' = eta                                       if alpha <= alpha_m
    beta   = 2 eps alpha + lambda + 4 eps^2            ("paper" rule)

omega1, gamma1, eps, lambda, eta > 0 are design constants; mu > 0 is the width of the
real sliding band: alpha grows while |s| > mu and shrinks once |s| < mu, so the gains do
not stay overestimated. Only the product omega1 sqrt(gamma1/2), the adaptation rate,
matters to the law (the paper keeps both for its Lyapunov proof). The "paper" rule for
beta is not dimensionally homogeneous (4 eps^2): it is kept as printed; the
"proportional" rule beta = 2 eps alpha is the simplified reading (the project brief's).

Choices of this implementation (documented in ``docs/laws.md``):

* alpha is kept in [alpha_m, alpha_max] (the lower bound is the paper's, reached through
  the eta branch; the upper bound is a safety ceiling the paper does not have).
* Adaptation is Euler-integrated after the command of the period is known, and frozen
  (no increase) while the command saturates: a saturated actuator cannot reduce |s|
  faster, and letting alpha grow there only winds the gain up.
* The integrator w has the same anti-windup choices as super-twisting.

Units as :class:`~smc_control.laws.second_order.SuperTwistingParams`: with a model alpha
in (rad/s^2)/(rad/s)^(1/2) and beta in rad/s^3; without a model in command units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_control.kernels import LS
from smc_control.laws.second_order import ANTIWINDUP_MODES, SuperTwisting
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.plants.base import Vector

__all__ = ["BETA_RULES", "AdaptiveSuperTwisting", "AdaptiveSuperTwistingParams"]

BETA_RULES = ("paper", "proportional")


@dataclass(frozen=True)
class AdaptiveSuperTwistingParams(ParamSet):
    """Adaptation constants (defaults sized for the EGR valve with its nominal model on s2)."""

    alpha0: float = param(100.0, lo=0.0, hi=1.0e9, unit="(rad/s^2)/(rad/s)^0.5 (model)",
                          doc="initial alpha (the gain of |s|^(1/2) sign s)")
    alpha_min: float = param(30.0, lo=1.0e-9, hi=1.0e9, unit="as alpha0", doc="lower bound alpha_m of alpha")
    alpha_max: float = param(250.0, lo=1.0e-9, hi=1.0e9, unit="as alpha0", doc="safety ceiling of alpha")
    omega1: float = param(1000.0, lo=0.0, hi=1.0e9, unit="(as alpha0)/s",
                          doc="adaptation gain omega1 (rate omega1 sqrt(gamma1/2))")
    gamma1: float = param(2.0, lo=0.0, hi=1.0e9, doc="adaptation constant gamma1 of the Lyapunov design")
    mu: float = param(1.0, lo=0.0, hi=1.0e6, unit="rad/s (units of s)",
                      doc="sliding band: alpha grows while |s| > mu, shrinks below")
    eta: float = param(10.0, lo=1.0e-9, hi=1.0e9, unit="(as alpha0)/s", doc="growth rate of alpha at alpha_m")
    eps: float = param(25.0, lo=1.0e-9, hi=1.0e9, unit="(rad/s)^0.5/s (model)", doc="beta = 2 eps alpha (+ ...)")
    beta_lambda: float = param(100.0, lo=0.0, hi=1.0e12, unit="rad/s^3 (model)",
                               doc="the paper's lambda in beta = 2 eps alpha + lambda + 4 eps^2")
    beta_rule: str = param("paper", choices=BETA_RULES,
                           doc="paper: beta = 2 eps alpha + lambda + 4 eps^2; proportional: beta = 2 eps alpha")
    freeze_when_saturated: bool = param(True, doc="do not increase alpha while the command saturates")
    antiwindup: str = param("clamp", choices=ANTIWINDUP_MODES, doc="anti-windup of the integrator w")

    def check(self) -> None:
        lo, a0, hi = (np.asarray(v) for v in (self.alpha_min, self.alpha0, self.alpha_max))
        if np.any(lo > hi):
            raise ParameterError(
                f"AdaptiveSuperTwistingParams: alpha_min = {self.alpha_min} exceeds alpha_max = {self.alpha_max}"
            )
        if np.any(a0 < lo) or np.any(a0 > hi):
            raise ParameterError(
                f"AdaptiveSuperTwistingParams: alpha0 = {self.alpha0} must lie in "
                f"[alpha_min, alpha_max] = [{self.alpha_min}, {self.alpha_max}]"
            )


class AdaptiveSuperTwisting(SuperTwisting):
    """Super-twisting on s2 with the gains adapted as Shtessel, Taleb and Plestan (2012)."""

    name = "adaptive_super_twisting"
    reaching = "adaptive_super_twisting"
    params_type = AdaptiveSuperTwistingParams  # type: ignore[assignment]
    params: AdaptiveSuperTwistingParams  # type: ignore[assignment]
    reported = ("alpha", "beta")

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return 0.0, 0.0, 0.0

    def reported_gains(self) -> dict[str, Any]:
        return {}

    def adaptive_constants(self) -> tuple[Any, ...]:
        p = self.params
        offset = p.beta_lambda + 4.0 * p.eps**2 if p.beta_rule == "paper" else 0.0
        return (p.omega1 * (p.gamma1 / 2.0) ** 0.5, 2.0 * p.eps, offset, p.alpha_min, p.alpha_max, p.mu, p.eta,
                float(p.freeze_when_saturated))

    def _reset_states(self) -> None:
        self._st[..., LS.ALPHA] = np.asarray(self.params.alpha0)[..., None] if self.batch else self.params.alpha0

    @property
    def alpha(self) -> Vector:
        """The adapted alpha per joint."""
        return tuple(self._state(j, LS.ALPHA) for j in range(self.context.n_joints))
