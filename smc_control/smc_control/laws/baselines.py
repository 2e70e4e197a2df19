"""Baseline laws: PID (any plant), backstepping (the SEA) and a constant command.

* :class:`Pid` ("pid"): u_j = -(kp e_j + kd e_j') + I_j - kv (q_c' - q_j') per controlled joint j,
  e = q - r, e' from the base pipeline's Levant differentiator, I the integral term (command
  units), with anti-windup: ``"back_calculation"`` (Astrom & Hagglund): I' = -ki e + (u_sat - u_raw)/T_t;
  ``"conditional"``: I' = -ki e, frozen while the command is saturated and integrating would push
  it further; ``"none"``. |I| is also clamped to ``integral_limit`` (a last-resort bound). The
  integrator is stepped by explicit Euler once the saturated command is known (the base's
  ``_after_saturation`` hook; the bumpless-transfer offset is not part of u_raw there).
  The kv term damps the relative velocity to the first measured joint that is not controlled,
  q_c (the SEA: the spring deflection rate theta_m' - theta_l'; its velocity from a Levant
  differentiator with the ``ControllerConfig`` settings); on plants whose joints are all
  controlled it is absent. It is needed on the SEA: with B_m = B_l = 0 (Case 1) a PID on the load
  angle alone destabilizes the spring mode for every gain (a test checks the poles).
  Default gains, the SEA Case 1 baseline (``docs/sea_and_spherical.md``): the (kp, ki, kd, kv) that
  maximize the smallest decay rate of the five closed-loop poles of Case 1 linearized at theta = 0
  (Nelder-Mead): kp = 211.8 N m/rad, ki = 629.1 N m/(rad s), kd = 29.96 N m s/rad, kv = 146.9 N m s/rad,
  poles about -10.6 +- 4j (twice) and -49.3 1/s. Give other gains for other plants.
* :class:`Backstepping` ("backstepping"): see its docstring; it follows the SEA-law contract of
  :mod:`smc_control.laws.pbsmc` (``position = (theta_l, theta_m)``, same velocity estimators).
* :class:`Constant` ("constant"): u_j = ``u`` on every controlled joint (open loop; identification,
  tests), still saturated by the base.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_control.differentiator import LevantDifferentiator
from smc_control.laws.base import Law, LawContext, LawOutput, StepData
from smc_control.laws.pbsmc import SeaEstimatorParams, SeaLaw
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.plants.base import Vector

__all__ = [
    "Backstepping",
    "BacksteppingParams",
    "Constant",
    "ConstantParams",
    "Pid",
    "PidParams",
    "backstepping_gains",
]

@dataclass(frozen=True)
class PidParams(ParamSet):
    """PID gains (command units: N m or V per rad) and anti-windup settings."""

    kp: float = param(211.8, lo=0.0, hi=1.0e9, unit="cmd/rad", doc="proportional gain")
    ki: float = param(629.1, lo=0.0, hi=1.0e12, unit="cmd/(rad s)", doc="integral gain")
    kd: float = param(29.96, lo=0.0, hi=1.0e7, unit="cmd s/rad", doc="derivative gain")
    kv: float = param(146.9, lo=0.0, hi=1.0e7, unit="cmd s/rad",
                      doc="damping of the relative velocity to the first non-controlled joint (SEA: deflection rate)")
    antiwindup: str = param("back_calculation", choices=("back_calculation", "conditional", "none"),
                            doc="integrator anti-windup scheme")
    tracking_time_s: float = param(0.1, lo=1.0e-6, hi=1.0e3, unit="s",
                                   doc="back-calculation time constant T_t (Astrom: about sqrt(T_i T_d))")
    integral_limit: float = param(1.0e6, lo=0.0, hi=1.0e12, unit="cmd", doc="hard bound of |I|")


class Pid(Law):
    """PID on each controlled joint's error, derivative from the differentiator, with anti-windup."""

    name = "pid"
    params_type = PidParams
    params: PidParams

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        self._coupled: int | None = None
        self._coupled_diff: LevantDifferentiator | None = None
        self._coupled_v: Any = 0.0
        super().__init__(params, context=context, batch=batch)

    def _reset_law(self) -> None:
        self._integral: list[Any] = [self.ops.full(0.0) for _ in range(self.context.n_joints)]
        if self._coupled_diff is not None:
            self._coupled_diff.initialized = False

    @property
    def integral(self) -> tuple[Any, ...]:
        """The integral terms I_j (command units)."""
        return tuple(self._integral)

    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """As :meth:`Law.step`; a non-controlled joint in ``position`` gets the kv damping."""
        if self._coupled_diff is None and self.params.kv != 0.0:
            joints = self.context.joints or ()
            free = [i for i in range(len(position)) if i not in joints]
            if free:
                cfg = self.context.config
                self._coupled = free[0]
                self._coupled_diff = LevantDifferentiator(order=max(cfg.diff_order, 2), lipschitz=cfg.diff_lipschitz,
                                                          ops=self.ops)
        if self._coupled_diff is not None and self._coupled is not None and dt_s > 0.0:
            self._coupled_v = self._coupled_diff.update(position[self._coupled], dt_s)[1]
        return super().step(t_s, position, reference, dt_s)

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        p = self.params
        u = [-(p.kp * e + p.kd * de) + i for e, de, i in zip(data.e, data.de, self._integral, strict=True)]
        if self._coupled_diff is not None:
            u = [uj - p.kv * (self._coupled_v - dq) for uj, dq in zip(u, data.dq, strict=True)]
        return tuple(u), {"integral": tuple(self._integral)}

    def _after_saturation(self, data: StepData, raw: Vector, command: Vector) -> None:
        p = self.params
        ops = self.ops
        dt = data.dt_s
        out = []
        for e, i, ur, us in zip(data.e, self._integral, raw, command, strict=True):
            rate = -p.ki * e
            if p.antiwindup == "back_calculation":
                rate = rate + (us - ur) / p.tracking_time_s
            elif p.antiwindup == "conditional":
                pushing = ((ur > us) & (rate > 0.0)) | ((ur < us) & (rate < 0.0))
                rate = ops.where(pushing, 0.0 * rate, rate)
            out.append(ops.clip(i + dt * rate, -p.integral_limit, p.integral_limit))
        self._integral = out


def backstepping_gains(c: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """(k0, k1, k2, k3) with s^4 + k3 s^3 + k2 s^2 + k1 s + k0 = det(sI - A), A the backstepping
    closed loop [[-c1, 1, 0, 0], [-1, -c2, 1, 0], [0, -1, -c3, 1], [0, 0, -1, -c4]].

    Tridiagonal determinant recurrence: D_0 = 1, D_1 = s + c1, D_k = (s + c_k) D_(k-1) + D_(k-2)."""
    d_prev, d = np.array([1.0]), np.array([1.0, c[0]])
    for ck in c[1:]:
        d_prev, d = d, np.polyadd(np.polymul([1.0, ck], d), d_prev)
    return float(d[4]), float(d[3]), float(d[2]), float(d[1])


@dataclass(frozen=True)
class BacksteppingParams(SeaEstimatorParams):
    """Backstepping gains c1..c4 (1/s) and the SEA-law estimator settings (as PBSMC's)."""

    c1: float = param(25.0, lo=1.0e-3, hi=1.0e4, unit="1/s", doc="step-1 gain (load angle error)")
    c2: float = param(25.0, lo=1.0e-3, hi=1.0e4, unit="1/s", doc="step-2 gain (load velocity)")
    c3: float = param(25.0, lo=1.0e-3, hi=1.0e4, unit="1/s", doc="step-3 gain (load acceleration)")
    c4: float = param(25.0, lo=1.0e-3, hi=1.0e4, unit="1/s", doc="step-4 gain (load jerk)")


class Backstepping(SeaLaw):
    """Backstepping position control of the SEA load (relative degree 4), on the normal form.

    Coordinates: xi_i = y^(i-1) - x1d^(i-1), i = 1..4, with y = x1 and y'', y''' from the nominal
    model (as in ``pbsmc.sea_law_step``); y'''' = Phi(x) + a_l1 a_m3 u, where
    Phi = a_l1 (a_m1 (x1 - x3) - a_m2 x4 - y'') - a_l2 y''' - a_l3 (cos x1 y'' - sin x1 x2^2).
    The four steps (virtual controls alpha_i, errors z_1 = xi_1, z_(i+1) = xi_(i+1) - alpha_i):

        alpha_1 = -c1 z1,                    z1' = -c1 z1 + z2
        alpha_2 = -z1 - c2 z2 + c1 z1' ...   z2' = -z1 - c2 z2 + z3
        alpha_3 = ...                        z3' = -z2 - c3 z3 + z4
        v = x1d'''' + (...)                  z4' = -z3 - c4 z4

    so V = 1/2 sum z_i^2 has V' = -sum c_i z_i^2. z = T xi is linear (T unit lower triangular),
    so the law is v = x1d'''' - k . xi with the coefficients k of det(sI - A)
    (:func:`backstepping_gains`), and u = (v - Phi) / (a_l1 a_m3). Default c_i = 25 1/s (an
    equal-bandwidth rule): poles at -25 +- 0.62j and -25 +- 1.62j, |s| = 25 rad/s, the load-loop
    frequency of the PBSMC's boundary layer, with the same torque limit and the same estimators.
    """

    name = "backstepping"
    params_type = BacksteppingParams
    params: BacksteppingParams
    law_id = 1
    reported = ("v",)

    def _gains(self) -> dict[int, Any]:
        p = self.params
        if any(isinstance(c, np.ndarray) for c in (p.c1, p.c2, p.c3, p.c4)):
            raise ParameterError("backstepping: c1..c4 must be one value for the whole batch")
        self.k = backstepping_gains((p.c1, p.c2, p.c3, p.c4))
        return dict(enumerate(self.k))


@dataclass(frozen=True)
class ConstantParams(ParamSet):
    """The open-loop command."""

    u: float = param(0.0, lo=-1.0e6, hi=1.0e6, unit="cmd", doc="command on every controlled joint (V or N m)")


class Constant(Law):
    """Open-loop constant command u (identification and tests); saturated by the base."""

    name = "constant"
    params_type = ConstantParams
    params: ConstantParams

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        return tuple(self.params.u + 0.0 * e for e in data.e), {}
