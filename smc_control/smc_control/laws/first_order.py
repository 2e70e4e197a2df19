"""Classical (first-order) sliding-mode control with equivalent control, seed 000 eq. 17.

    u = u_eq - G^-1 K sw(s / phi),   s = de + lambda e  (surface s2 only)

With a nominal model, u_eq = G^-1 (-f(q, dq) + r'' - lambda de) cancels the known part
of s' = f + G u - r'' + lambda de (seed 000 eqs. 14-17 written with the project's
``NominalModel``: H^-1 and the B, C terms are inside ``drift``/``input_for_accel``), and
K is an acceleration of s (rad/s^2) mapped by G^-1. Without a model u = -K sw(s / phi)
with K in command units (V or N m). Reaching condition: s s' <= -eta |s| holds if
K exceeds the bound of the residual disturbance on s' (times 1/Km for an uncertain gain).

Surface s1 (s = e) is refused: its relative degree is 2, and a first-order law on it
(u = -K sign e) only makes the error oscillate, it never reaches e = e' = 0.

Switching function ``sw`` (a modelling choice, parameter ``switching``):
``sign`` (the seed's sgn: ideal sliding, chattering of order K dt at 1 kHz),
``sat`` (clip(s/phi, -1, 1): a boundary layer of width phi; inside it the law is the
linear feedback -K s / phi, so the steady |s| is about phi d / K for a disturbance d),
``tanh`` (a smooth boundary layer of the same width). The default is ``sat``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from smc_control.kernels import SWITCHING_IDS
from smc_control.laws.second_order import SlidingModeLaw
from smc_msgs_py.schema import ParamSet, param

__all__ = ["SWITCHING", "FirstOrderSmc", "FirstOrderSmcParams"]

SWITCHING = ("sign", "sat", "tanh")


@dataclass(frozen=True)
class FirstOrderSmcParams(ParamSet):
    """Gains of the first-order SMC (defaults for the EGR valve with its nominal model on s2).

    K/phi = 80 1/s is the linear gain inside the boundary layer: well below the 2/dt
    stability limit of the sampled loop at 1 kHz.
    """

    gain: float = param(400.0, lo=0.0, hi=1.0e9, unit="rad/s^2 (model)",
                        doc="switching gain K: acceleration of s2 with a model, command units (V, N m) without")
    switching: str = param("sat", choices=SWITCHING, doc="switching function: sign, sat or tanh of s/phi")
    boundary_layer: float = param(5.0, lo=1.0e-12, hi=1.0e6, unit="rad/s",
                                  doc="boundary-layer width phi, in units of s (rad/s on s2); unused by sign")


class FirstOrderSmc(SlidingModeLaw):
    """First-order sliding mode ``smc``: u = u_eq - G^-1 K sw(s / phi) on s2."""

    name = "smc"
    reaching = "first_order"
    params_type = FirstOrderSmcParams
    surfaces = ("s2",)
    params: FirstOrderSmcParams

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        p = self.params
        return p.gain, 1.0 / p.boundary_layer, SWITCHING_IDS[p.switching]

    def reported_gains(self) -> dict[str, Any]:
        return {"gain": self.params.gain, "boundary_layer": self.params.boundary_layer}
