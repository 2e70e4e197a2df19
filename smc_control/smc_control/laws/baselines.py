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
from numba import njit

from smc_control.kernels import SURFACE_IDS, batch_inputs, hand_over, kernel_rows, levant, sliding
from smc_control.laws.base import Law, LawContext, LawOutput, check_period
from smc_control.laws.pbsmc import SEA_BACKSTEPPING, SeaEstimatorParams, SeaLaw
from smc_control.laws.second_order import SlidingModeLaw
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.kernels.common import JIT, clip
from smc_plant_sim.plants.base import Vector

__all__ = [
    "Backstepping",
    "BacksteppingParams",
    "Constant",
    "ConstantParams",
    "Pid",
    "PidParams",
    "backstepping_gains",
    "pid_rows",
    "pid_step",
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


# -- the compiled kernel of the PID ----------------------------------------------------------------------------
# state of one joint: its differentiator (z_0..z_5, a started flag: smc_control.kernels.levant), the integral I,
# the bumpless-transfer offset, the last command, a transfer pending (smc_control.kernels.hand_over); the row after
# the joints' holds the differentiator of the coupled (non-controlled) joint
I_Z, I_INTEGRAL, I_OFFSET = 0, 7, 8
PID_NS = 11
(K_ORDER, K_DG, K_SURFACE, K_LAM, K_KP, K_KI, K_KD, K_KV, K_AW, K_TT, K_LIMIT, K_LO, K_HI, K_TAU) = (
    0, 1, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18)
PID_NK = 19
PID_BACK_CALCULATION, PID_CONDITIONAL, PID_NO_ANTIWINDUP = 0, 1, 2
"""The PID's anti-windup schemes (``p[K_AW]``)."""
_PID_ANTIWINDUP = {"back_calculation": PID_BACK_CALCULATION, "conditional": PID_CONDITIONAL,
                   "none": PID_NO_ANTIWINDUP}


@njit(**JIT)
def pid_step(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float, v_c: float, coupled: bool,
             dt: float) -> tuple[float, float, float, bool, float]:
    """One period of the PID on one joint (``st`` its row, in place): the measured position ``q``, the reference
    and its two derivatives, the coupled joint's velocity estimate ``v_c`` (used when ``coupled``). Returns
    (command, s, s', saturated, the integral term of this period)."""
    levant(st, I_Z, int(p[K_ORDER]), q, dt, p, K_DG)
    z1 = st[I_Z + 1]
    e, de = st[I_Z] - r0, z1 - r1
    s, ds = sliding(int(p[K_SURFACE]), p[K_LAM], e, de, st[I_Z + 2] - r2)
    integral = st[I_INTEGRAL]
    raw = -(p[K_KP] * e + p[K_KD] * de) + integral
    if coupled:
        raw = raw - p[K_KV] * (v_c - z1)
    lo, hi = p[K_LO], p[K_HI]
    cmd, total = hand_over(st, I_OFFSET, raw, dt, lo, hi, p[K_TAU])
    rate = -p[K_KI] * e  # the integrator, once the saturated command is known (without the transfer offset)
    if p[K_AW] == PID_BACK_CALCULATION:
        rate = rate + (cmd - raw) / p[K_TT]
    elif p[K_AW] == PID_CONDITIONAL and ((raw > cmd and rate > 0.0) or (raw < cmd and rate < 0.0)):
        rate = 0.0 * rate
    st[I_INTEGRAL] = clip(integral + dt * rate, -p[K_LIMIT], p[K_LIMIT])
    st[I_OFFSET + 1] = cmd
    return cmd, s, ds, (total < lo) or (total > hi), integral


@njit(**JIT)
def pid_rows(st: np.ndarray, p: np.ndarray, q: np.ndarray, ref: np.ndarray, coupled: bool, dt: float,
             out: np.ndarray) -> None:
    """One period of the PID on every joint and, for a batch, every scenario: ``st`` (B, n + 1, PID_NS), ``p``
    (B, PID_NK), ``q`` (B, n + 1) the joints' measured positions then the coupled joint's (unused unless
    ``coupled``), ``ref`` (B, n, 3), ``out`` (B, n, 5) as :func:`pid_step` returns."""
    n = ref.shape[1]
    for b in range(st.shape[0]):
        v_c = 0.0
        if coupled:
            levant(st[b, n], I_Z, int(p[b, K_ORDER]), q[b, n], dt, p[b], K_DG)
            v_c = st[b, n, I_Z + 1]
        for j in range(n):
            r = ref[b, j]
            cmd, s, ds, sat, integral = pid_step(st[b, j], p[b], q[b, j], r[0], r[1], r[2], v_c, coupled, dt)
            out[b, j, 0], out[b, j, 1], out[b, j, 2] = cmd, s, ds
            out[b, j, 3], out[b, j, 4] = 1.0 if sat else 0.0, integral


class Pid(Law):
    """PID on each controlled joint's error, derivative from the differentiator, with anti-windup; every period
    is one call of the compiled :func:`pid_step` per joint (and scenario of a batch)."""

    name = "pid"
    params_type = PidParams
    params: PidParams
    transfer_column = I_OFFSET

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        self._coupled: int | None = None
        super().__init__(params, context=context, batch=batch)
        self._p = self._kernel_params()

    def _kernel_params(self) -> np.ndarray:
        p = self.params
        cfg = self.context.config
        cols: dict[int, Any] = {K_ORDER: self.diff_order, K_SURFACE: SURFACE_IDS[cfg.surface], K_LAM: cfg.lambda_per_s,
                                K_KP: p.kp, K_KI: p.ki, K_KD: p.kd, K_KV: p.kv, K_AW: _PID_ANTIWINDUP[p.antiwindup],
                                K_TT: p.tracking_time_s, K_LIMIT: p.integral_limit, K_LO: self.context.u_min,
                                K_HI: self.context.u_max, K_TAU: cfg.transfer_tau_s}
        cols.update({K_DG + i: g for i, g in enumerate(self.diff_gains)})
        return kernel_rows(cols, PID_NK, self.batch)

    def reset(self) -> None:
        rows = self.context.n_joints + 1
        self._st = np.zeros((rows, PID_NS) if self.batch is None else (self.batch, rows, PID_NS))
        self._rows = list(self._st) if self.batch is None else []  # row views, as the nodes' path passes them

    @property
    def integral(self) -> tuple[Any, ...]:
        """The integral terms I_j (command units)."""
        return tuple(self._state(j, I_INTEGRAL) for j in range(self.context.n_joints))

    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """As :meth:`Law.step`; a non-controlled joint in ``position`` gets the kv damping."""
        check_period(dt_s)
        joints = self.context.joints or ()
        if self._coupled is None and self.params.kv != 0.0:
            free = [i for i in range(len(position)) if i not in joints]
            self._coupled = free[0] if free else None
        c = self._coupled
        n = len(joints)
        if self.batch is None:  # the nodes' path: floats, one kernel call per joint
            st, p = self._st, self._p
            v_c = 0.0
            if c is not None:
                levant(self._rows[n], I_Z, self.diff_order, float(position[c]), dt_s, p, K_DG)
                v_c = st[n, I_Z + 1]
            rows = []
            for j in range(n):
                r = reference[j]
                nr = len(r)
                rows.append(pid_step(self._rows[j], p, float(position[joints[j]]), r[0], r[1] if nr > 1 else 0.0,
                                     r[2] if nr > 2 else 0.0, v_c, c is not None, dt_s))
            if n == 1:
                cmd, s, ds, sat, integral = rows[0]
                return LawOutput((cmd,), (s,), (ds,), (sat,), {"integral": (integral,)})
            cols = list(zip(*rows, strict=True))
            return LawOutput(cols[0], cols[1], cols[2], cols[3], {"integral": cols[4]})
        q, ref = batch_inputs(self.batch, position, (*joints, joints[0] if c is None else c), reference, 3)
        out = np.empty((self.batch, n, 5))
        pid_rows(self._st, self._p, q, ref, c is not None, dt_s, out)
        per = out.transpose(2, 1, 0)
        return LawOutput(tuple(per[0]), tuple(per[1]), tuple(per[2]), tuple(per[3] > 0.0), {"integral": tuple(per[4])})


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
    law_id = SEA_BACKSTEPPING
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


class Constant(SlidingModeLaw):
    """Open-loop constant command u (identification and tests); saturated like every law's."""

    name = "constant"
    reaching = "constant"
    uses_model = False
    params_type = ConstantParams
    params: ConstantParams

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self.params.u, 0.0, 0.0
