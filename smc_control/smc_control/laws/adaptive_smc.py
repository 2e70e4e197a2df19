"""Adaptive (fuzzy gain-scheduled) sliding mode control of seed 000, eqs. 31-48.

Per controlled joint j, on the seed's surface S_j = e_j' + lambda e_j (``ControllerConfig``
surface ``s2``, lambda = ``lambda_per_s``), with the nominal model q'' = f(q, q') + G(q) u of
any :class:`~smc_plant_sim.plants.base.NominalModel` plant (the spherical motor: G = H^-1):

    a_j = r_j'' - lambda e_j' - k_s S_j - K_j(S_j) - k_sw sat(S_j / phi)
    u   = G^-1 (a - f)          (``model.input_for_accel(q, q', a - f)``; on the spherical motor
                                 u = H (a + H^-1 (B.. + C..)), the equivalent control of eq. 17)
    K_j = theta_j^T zeta_j(S_j)                                                   (eq. 40)

so that S_j' = -k_s S_j - K_j - k_sw sat(S_j/phi) + Delta_j (Delta: what the model misses).

Membership functions (a documented choice; the seed names them without giving them):
``n_sets`` Gaussian sets mu_i(S) = exp(-((S - c_i)/sigma)^2) with centres c_i evenly spaced over
[-s_range, s_range] and sigma = the spacing, normalised zeta_i = mu_i / sum mu (eq. 41). S is
clipped to [-s_range, s_range] before the memberships are evaluated, so sum mu >= exp(-1/4) and
the normalisation never divides by ~0 (outside the range the outermost set dominates anyway).

Adaptation (``adaptation``):

* ``"signed"`` (default; the seed's eq. 44 read literally): theta_j' = gamma S_j zeta_j(S_j), and
  K_j enters as a signed corrective acceleration: the sets learn Delta_j as a function of S_j
  (V = 1/2 S^2 + 1/(2 gamma) |theta* - theta|^2 then has V' = S (e_m - k_s S), eqs. 46-48).
  theta is projected on the box |theta_i| <= ``theta_max``.
* ``"magnitude"``: K_j >= 0 is a switching gain, the corrective term is K_j sat(S_j/phi) and
  theta_j' = gamma |S_j| zeta_j(S_j) (gains only grow where S is large), projected on
  [0, theta_max]. The usual adaptive-gain SMC reading.

Both are stepped by explicit Euler once per period, after the command is computed, and frozen
on a joint whose raw command is beyond the output limits (S then does not answer the command:
adapting would only wind theta up, the adaptive analogue of integrator anti-windup).
Units: K, theta, k_sw in rad/s^2 (an acceleration: the law is written before G^-1, so it is the
same on torque and voltage plants); gamma in 1/s per unit of S (S in rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_control.kernels import LS, MAX_SETS
from smc_control.laws.second_order import SlidingModeLaw
from smc_msgs_py.schema import ParameterError, ParamSet, param

__all__ = ["AdaptiveSmc", "AdaptiveSmcParams", "membership_centres"]


@dataclass(frozen=True)
class AdaptiveSmcParams(ParamSet):
    """Gains, fuzzy sets and adaptation of the adaptive SMC."""

    k_s_per_s: float = param(10.0, lo=0.0, hi=1.0e5, unit="1/s", doc="linear gain on S (the seed's lambda S term)")
    n_sets: int = param(5, lo=2, hi=15, doc="number of Gaussian membership functions over S")
    s_range: float = param(2.0, lo=1.0e-6, hi=1.0e6, unit="rad/s", doc="the sets' centres span [-s_range, s_range]")
    gamma: float = param(50.0, lo=0.0, hi=1.0e9, unit="1/s per rad/s", doc="adaptation rate gamma")
    theta_max: float = param(200.0, lo=0.0, hi=1.0e9, unit="rad/s^2", doc="projection bound of every theta_i")
    theta0: float = param(0.0, lo=-1.0e9, hi=1.0e9, unit="rad/s^2", doc="initial theta_i")
    adaptation: str = param("signed", choices=("signed", "magnitude"), doc="reading of the adaptation law")
    boundary_width: float = param(0.05, lo=1.0e-9, hi=1.0e6, unit="rad/s", doc="phi of sat(S/phi)")
    k_switch: float = param(0.0, lo=0.0, hi=1.0e9, unit="rad/s^2", doc="fixed switching gain k_sw")

    def check(self) -> None:
        if self.adaptation == "magnitude" and self.theta0 < 0.0:
            raise ParameterError(f"AdaptiveSmcParams: theta0 = {self.theta0!r} must be >= 0 with adaptation=magnitude")


def membership_centres(n_sets: int, s_range: float) -> tuple[list[float], float]:
    """(centres, sigma): n_sets centres evenly spaced over [-s_range, s_range], sigma = spacing."""
    spacing = 2.0 * s_range / (n_sets - 1)
    return [-s_range + i * spacing for i in range(n_sets)], spacing


class AdaptiveSmc(SlidingModeLaw):
    """Seed 000's adaptive SMC: equivalent control from the nominal model, fuzzy-scheduled gain."""

    name = "adaptive_smc"
    reaching = "adaptive_smc"
    params_type = AdaptiveSmcParams
    params: AdaptiveSmcParams
    needs_model = True
    surfaces = ("s2",)
    reported = ("K",)

    def adaptive_constants(self) -> tuple[Any, ...]:
        p = self.params
        if not isinstance(p.s_range, float):
            raise ParameterError("adaptive_smc: s_range must be one value for the whole batch")
        _centres, sigma = membership_centres(p.n_sets, p.s_range)
        return (p.k_s_per_s, p.n_sets, p.s_range, 1.0 / sigma, p.gamma, p.theta_max,
                float(p.adaptation == "magnitude"), p.boundary_width, p.k_switch, sigma)

    def _reset_states(self) -> None:
        p = self.params
        self._st[..., LS.THETA:LS.THETA + MAX_SETS] = 0.0
        theta0 = np.asarray(p.theta0)[..., None, None] if self.batch else p.theta0
        self._st[..., LS.THETA:LS.THETA + p.n_sets] = theta0

    @property
    def theta(self) -> list[list[Any]]:
        """The adapted weights theta_i per joint."""
        return [[self._state(j, LS.THETA + i) for i in range(self.params.n_sets)]
                for j in range(self.context.n_joints)]

    def memberships(self, s: float) -> list[float]:
        """zeta(S): the normalised memberships of S (they sum to 1)."""
        p = self.params
        centres, sigma = membership_centres(p.n_sets, p.s_range)
        sc = min(max(s, -p.s_range), p.s_range)
        mu = [math.exp(-((sc - c) / sigma) ** 2) for c in centres]
        return [m / sum(mu) for m in mu]
