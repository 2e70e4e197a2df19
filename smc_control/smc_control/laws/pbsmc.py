"""Passivity-based twisting sliding mode control of seed 002 (laws 5 and 8), for the SEA.

Simulator contract (the SEA laws here and ``baselines.Backstepping``): ``step(t, position, ...)``
takes EVERY measured joint position of the SEA, ``position = (theta_l, theta_m)`` (rad), as
``SeaPlant.measure().position`` gives them (the motor angle at index ``motor_index``, 1). The
command is the motor torque (N m), saturated by the base to the context's limits (the plant's
+-50 N m). ``LawOutput.sliding`` is s1 = e1 = theta_l - x1d and its rate, whatever the
``ControllerConfig.surface`` (the law's own surfaces are s1 = e1 and s3 = e3, both reported in
``gains``). Velocities: see :class:`SeaLaw`.

The law (estimates x1..x4, coefficients a_l*, a_m* from
:class:`~smc_plant_sim.plants.sea.SeaNominalModel`, sigma a switching function):

    s1 = x1 - x1d
    x3d = x1 + (a_l2 x2 + a_l3 sin x1 + x1d'' - alpha_l (sigma_l(s1) + r sigma_l(s1'))) / a_l1   (5)
    s3 = x3 - x3d
    u = (-a_m1 x1 + a_m1 x3 + a_m2 x4 + x3d'' - alpha_m (sigma_m(s3) + r sigma_m(s3'))) / a_m3   (8)

with r = r2/r1 = 0.5 (twisting with r2 = r1/2). Modelling choices, documented:

* Remark 1: in (5) sign is replaced by tanh(s/phi) (widths ``phi_l_rad``, ``phi_l_dot_rad_s``),
  so x3d can be differentiated twice. x3d' and x3d'' are computed in closed form by the chain
  rule along the nominal model: x1'' = a_l1 (x3 - x1) - a_l2 x2 - a_l3 sin x1 and
  x1''' = a_l1 (x4 - x2) - a_l2 x1'' - a_l3 cos(x1) x2 (the disturbance d_l is unknown to the
  law and left out). The reference's fourth derivative is taken from ``reference[0][4]`` when
  the trajectory gives it, else by a backward difference of x1d''' (its weight is 1/a_l1).
* The outer law (8) uses tanh too by default (``outer_switch = "tanh"``, widths ``phi_m_rad``,
  ``phi_m_dot_rad_s``); ``"sign"`` is the literal reading. With the +-50 N m limit the literal
  law is a relay on s3 alone: J_m alpha_m r = 1600 N m >> 50 N m, so the s3' term can never
  change the sign of the saturated command and the twisting's damping is lost.
* Inside the boundary layers the loops are linear, s'' = -(alpha/phi) s - (r alpha/phi_dot) s':
  the default widths give the load loop omega = 25 rad/s, zeta = 0.9 (below the spring mode,
  53 rad/s) and the motor loop omega = 100 rad/s, zeta = 0.9 (4x faster: the cascade needs it).
  Outside the layers (large errors) the law is the paper's twisting with gains alpha_l, alpha_m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from smc_control.differentiator import differentiator_gains
from smc_control.kernels import batch_inputs, hand_over, kernel_rows, levant
from smc_control.laws.base import Law, LawContext, LawOutput, check_period, padded
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.kernels.common import JIT, sign
from smc_plant_sim.plants.base import Vector
from smc_plant_sim.plants.sea import SeaNominalModel

__all__ = ["PassivityBasedTwisting", "PbsmcParams", "SeaLaw", "boundary_layer_dynamics", "sea_law_step"]


def boundary_layer_dynamics(alpha: float, phi: float, phi_dot: float, ratio: float = 0.5) -> tuple[float, float]:
    """(omega rad/s, zeta) of s'' = -(alpha/phi) s - (ratio alpha/phi_dot) s', the smoothed twisting
    inside its boundary layers."""
    w = math.sqrt(alpha / phi)
    return w, ratio * alpha / phi_dot / (2.0 * w)


# -- the compiled kernel of the SEA laws ------------------------------------------------------------------------
# state vector: the load and motor differentiators (z_0..z_5 and a started flag each, smc_control.kernels.levant),
# the extended-state observers (p, v, d of the load and of the motor, a started flag), the previous x1d''' (for
# x1d'''' by a backward difference) and its flag, the bumpless-transfer offset, the last command, a transfer pending
S_ZL, S_ZM, S_OLP, S_OLV, S_OLD, S_OMP, S_OMV, S_OMD, S_OBS, S_R3, S_R3_INIT, S_OFFSET, S_U_PREV, S_TRANSFER = (
    0, 7, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25)
SEA_NS = 26
# parameter vector: the law (SEA_PBSMC, SEA_BACKSTEPPING), the differentiators' orders and gains, the observers, the
# nominal model's coefficients, the output limits, the transfer time, then the law's own gains (from Q_K)
(Q_LAW, Q_NL, Q_NM, Q_GL, Q_GM, Q_OBS, Q_L1, Q_L2, Q_L3, Q_AL1, Q_AL2, Q_AL3, Q_AM1, Q_AM2, Q_AM3, Q_LO, Q_HI, Q_TAU,
 Q_K) = (0, 1, 2, 3, 9, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28)
SEA_NQ = Q_K + 8
SEA_PBSMC, SEA_BACKSTEPPING = 0, 1
"""The SEA laws of :func:`sea_law_step` (``p[Q_LAW]``; a subclass's ``law_id``)."""


@njit(**JIT)
def _observer(st: np.ndarray, i: int, y: float, accel: float, dt: float, l1: float, l2: float, l3: float) -> None:
    """One explicit step of an extended-state observer (p, v, d at ``st[i:i + 3]``; :class:`SeaLaw`)."""
    e = y - st[i]
    acc = accel + st[i + 2]
    st[i] = st[i] + dt * (st[i + 1] + l1 * e) + 0.5 * dt * dt * acc
    st[i + 1] = st[i + 1] + dt * (acc + l2 * e)
    st[i + 2] = st[i + 2] + dt * l3 * e


@njit(**JIT)
def sea_law_step(st: np.ndarray, p: np.ndarray, y_l: float, y_m: float, r0: float, r1: float, r2: float, r3: float,
                 r4: float, nr: int, dt: float) -> tuple[float, float, float, bool, float, float, float, float, float]:
    """One period of a SEA law (``st`` in place) from the measured load and motor angles and the reference x1d and
    its derivatives (``nr`` of them given; x1d'''' by a backward difference when ``nr`` < 5). Returns (command,
    s1, s1', saturated, and the law's reported signals: PBSMC s1, s3, x3d, x2, x4; backstepping v)."""
    levant(st, S_ZM, int(p[Q_NM]), y_m, dt, p, Q_GM)
    levant(st, S_ZL, int(p[Q_NL]), y_l, dt, p, Q_GL)
    if nr < 5:
        r4 = 0.0 * r3 if st[S_R3_INIT] == 0.0 else (r3 - st[S_R3]) / dt
    st[S_R3], st[S_R3_INIT] = r3, 1.0
    observer = p[Q_OBS] > 0.0
    if observer:
        if st[S_OBS] == 0.0:  # start from the differentiators (zero velocity on a cold start)
            st[S_OLP], st[S_OLV], st[S_OLD] = y_l, 0.0 * y_l + st[S_ZL + 1], 0.0 * y_l
            st[S_OMP], st[S_OMV], st[S_OMD] = y_m, 0.0 * y_m + st[S_ZM + 1], 0.0 * y_m
            st[S_OBS] = 1.0
        x1, x2, x3, x4 = y_l, st[S_OLV], y_m, st[S_OMV]
    else:
        x1, x2, x3, x4 = st[S_ZL], st[S_ZL + 1], st[S_ZM], st[S_ZM + 1]
    al1, al2, al3, am1, am2, am3 = p[Q_AL1], p[Q_AL2], p[Q_AL3], p[Q_AM1], p[Q_AM2], p[Q_AM3]
    sin1, cos1 = math.sin(x1), math.cos(x1)
    # x1'' and x1''' along the nominal model without disturbance
    ddx1 = al1 * (x3 - x1) - al2 * x2 - al3 * sin1
    dddx1 = al1 * (x4 - x2) - al2 * ddx1 - al3 * cos1 * x2
    s1, ds1 = x1 - r0, x2 - r1
    k = p[Q_K:]
    if p[Q_LAW] == SEA_PBSMC:  # the inner law (5) with tanh (Remark 1) and its two derivatives, the outer law (8)
        alpha_l, alpha_m, ratio, wa, wb = k[0], k[1], k[2], k[3], k[4]
        dds1, ddds1 = ddx1 - r2, dddx1 - r3
        ta, tb = math.tanh(s1 * wa), math.tanh(ds1 * wb)
        sa, sb = 1.0 - ta * ta, 1.0 - tb * tb
        da, db = ds1 * wa, dds1 * wb
        g = alpha_l * (ta + ratio * tb)
        dg = alpha_l * (sa * da + ratio * sb * db)
        ddg = alpha_l * (sa * (dds1 * wa - 2.0 * ta * da * da) + ratio * sb * (ddds1 * wb - 2.0 * tb * db * db))
        inv = 1.0 / al1
        x3d = x1 + (al2 * x2 + al3 * sin1 + r2 - g) * inv
        dx3d = x2 + (al2 * ddx1 + al3 * cos1 * x2 + r3 - dg) * inv
        ddx3d = ddx1 + (al2 * dddx1 + al3 * (cos1 * ddx1 - sin1 * x2 * x2) + r4 - ddg) * inv
        s3, ds3 = x3 - x3d, x4 - dx3d
        sw = sign(s3) + ratio * sign(ds3) if k[5] > 0.0 else math.tanh(s3 / k[6]) + ratio * math.tanh(ds3 / k[7])
        raw = (am1 * (x3 - x1) + am2 * x4 + ddx3d - alpha_m * sw) / am3
        report = (s1, s3, x3d, x2, x4)
    else:  # backstepping on the normal form: v = x1d'''' - k . xi, u = (v - Phi) / (a_l1 a_m3)
        phi = al1 * (am1 * (x1 - x3) - am2 * x4 - ddx1) - al2 * dddx1 - al3 * (cos1 * ddx1 - sin1 * x2 * x2)
        v = r4 - k[0] * (x1 - r0) - k[1] * (x2 - r1) - k[2] * (ddx1 - r2) - k[3] * (dddx1 - r3)
        raw = (v - phi) / (al1 * am3)
        report = (v, 0.0, 0.0, 0.0, 0.0)
    lo, hi = p[Q_LO], p[Q_HI]
    cmd, total = hand_over(st, S_OFFSET, raw, dt, lo, hi, p[Q_TAU])
    if observer:  # advance the observers over the coming period with the command just decided
        _observer(st, S_OLP, x1, al1 * (x3 - x1) - al2 * x2 - al3 * sin1, dt, p[Q_L1], p[Q_L2], p[Q_L3])
        _observer(st, S_OMP, x3, am1 * (x1 - x3) - am2 * x4 + am3 * cmd, dt, p[Q_L1], p[Q_L2], p[Q_L3])
    st[S_U_PREV] = cmd
    return cmd, s1, ds1, (total < lo) or (total > hi), report[0], report[1], report[2], report[3], report[4]


@njit(**JIT)
def sea_law_rows(st: np.ndarray, p: np.ndarray, y: np.ndarray, ref: np.ndarray, nr: int, dt: float,
                 out: np.ndarray) -> None:
    """:func:`sea_law_step` for every scenario of a batch: ``st`` (B, 1, SEA_NS), ``p`` (B, SEA_NQ), ``y`` (B, 2) the
    load and motor angles, ``ref`` (B, 1, 5), ``out`` (B, 9)."""
    for b in range(st.shape[0]):
        r = ref[b, 0]
        cmd, s1, ds1, sat, g0, g1, g2, g3, g4 = sea_law_step(st[b, 0], p[b], y[b, 0], y[b, 1], r[0], r[1], r[2],
                                                             r[3], r[4], nr, dt)
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = cmd, s1, ds1, 1.0 if sat else 0.0
        out[b, 4], out[b, 5], out[b, 6], out[b, 7], out[b, 8] = g0, g1, g2, g3, g4


class SeaLaw(Law):
    """Base of the SEA laws that need the motor angle too (see the module docstring's contract); every period is
    one call of the compiled :func:`sea_law_step` (a batch: one call per scenario, from Python).

    Velocity estimates (``velocity_source``): ``"observer"`` (default) runs a model-aided linear extended-state
    observer per mass (Han; Gao 2003) with the nominal model's known acceleration, fed with the measured angles
    and the law's own saturated command (the plant must apply that command: the law's limits are the plant's
    torque limits):

        p' = v + l1 (y - p),   v' = accel + d + l2 (y - p),   d' = l3 (y - p),
        l1 = 3 w_o, l2 = 3 w_o^2, l3 = w_o^3  (error poles at -w_o, bandwidth ``observer_bandwidth_rad_s``),

    one explicit step per period (stable for w_o dt < 1; 0.25 by default), started from the differentiators. A
    linear observer rather than a sliding-mode one: the discrete super-twisting or Levant differentiator chatters
    in v by about 1.1 L dt per period, which the SEA laws' high gains turn into torque chattering.
    ``"differentiator"`` is the model-free reading of Remark 2: Levant differentiators on the two measured angles
    (``ControllerConfig.diff_*`` for the load, the law's ``motor_diff_*`` for the motor). Positions are the
    measured angles in observer mode and the differentiators' z0 otherwise.

    Subclasses set ``law_id`` (the kernel's branch), :meth:`_gains` and :meth:`_report`.
    """

    needs_model = True
    model: SeaNominalModel
    transfer_column = S_OFFSET
    law_id: ClassVar[int]
    reported: ClassVar[tuple[str, ...]]
    """Names of the signals the kernel reports (its last five outputs, in order)."""

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        if not isinstance(context.model, SeaNominalModel):
            raise ParameterError(f"law {self.name} needs the SEA's nominal model (plant 'sea')")
        if context.n_joints != 1:
            raise ParameterError(f"law {self.name} controls one joint (the SEA load), not {context.n_joints}")
        self.model = context.model
        super().__init__(params, context=context, batch=batch)
        self._p = self._kernel_params()

    def _gains(self) -> dict[int, Any]:
        """The law's own gains: index (from ``Q_K``) -> value."""
        raise NotImplementedError

    def _kernel_params(self) -> np.ndarray:
        p: Any = self.params
        cfg = self.context.config
        m = self.model
        w = p.observer_bandwidth_rad_s
        cols: dict[int, Any] = {Q_LAW: self.law_id, Q_NL: self.diff_order, Q_NM: p.motor_diff_order,
                                Q_OBS: float(p.velocity_source == "observer"), Q_L1: 3.0 * w, Q_L2: 3.0 * w * w,
                                Q_L3: w * w * w, Q_AL1: m.a_l1, Q_AL2: m.a_l2, Q_AL3: m.a_l3, Q_AM1: m.a_m1,
                                Q_AM2: m.a_m2, Q_AM3: m.a_m3, Q_LO: self.context.u_min, Q_HI: self.context.u_max,
                                Q_TAU: cfg.transfer_tau_s}
        cols.update({Q_GL + i: g for i, g in enumerate(self.diff_gains)})
        cols.update({Q_GM + i: g for i, g in enumerate(differentiator_gains(p.motor_diff_order,
                                                                              p.motor_diff_lipschitz))})
        cols.update({Q_K + i: v for i, v in self._gains().items()})
        return kernel_rows(cols, SEA_NQ, self.batch)

    def _orders(self) -> tuple[int, int]:
        """The orders of the load and motor differentiators."""
        return self.diff_order, self.params.motor_diff_order  # type: ignore[attr-defined]

    def reset(self) -> None:
        self._st = np.zeros((1, SEA_NS) if self.batch is None else (self.batch, 1, SEA_NS))
        self._row0 = self._st[0]

    def export_estimates(self) -> list[tuple[Any, ...]]:
        """The load and motor differentiators' states (z_0..z_order each)."""
        return [tuple(self._state(0, first + i) for i in range(order + 1))
                for first, order in zip((S_ZL, S_ZM), self._orders(), strict=True)]

    def load_estimates(self, estimates: list[tuple[Any, ...]]) -> None:
        """The load's (and, when given, the motor's) differentiator states; other counts are ignored."""
        if len(estimates) not in (1, 2):
            return
        for first, z in zip((S_ZL, S_ZM), estimates, strict=False):
            for i in range(6):
                self._st[..., 0, first + i] = z[i] if i < len(z) else 0.0
            self._st[..., 0, first + 6] = 1.0

    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """``position`` = (theta_l, theta_m) in rad; ``reference[0]`` = (x1d and 3 or 4 derivatives)."""
        mi: int = self.params.motor_index  # type: ignore[attr-defined]
        if len(position) <= mi:
            raise ValueError(f"law {self.name}: position needs (theta_l, theta_m), got {len(position)} component(s)")
        check_period(dt_s)
        nr = len(reference[0])
        if self.batch is None:
            out: Any = sea_law_step(self._row0, self._p, float(position[self._joint0]), float(position[mi]),
                                    *padded(reference, 5)[0], nr, dt_s)
        else:
            y, ref = batch_inputs(self.batch, position, (self._joint0, mi), reference, 5)
            rows = np.empty((self.batch, 9))
            sea_law_rows(self._st, self._p, y, ref, nr, dt_s, rows)
            out = list(rows.T)
            out[3] = out[3] > 0.0
        gains = {name: (value,) for name, value in zip(self.reported, out[4:], strict=False)}
        return LawOutput((out[0],), (out[1],), (out[2],), (out[3],), gains)


@dataclass(frozen=True)
class SeaEstimatorParams(ParamSet):
    """How the SEA laws (PBSMC, backstepping) get the velocities they need from measured positions."""

    motor_index: int = param(1, lo=0, hi=16, doc="index of theta_m in the measured position vector")
    velocity_source: str = param("observer", choices=("observer", "differentiator"),
                                 doc="velocity estimates: model-aided extended-state observers or differentiators")
    observer_bandwidth_rad_s: float = param(250.0, lo=1.0, hi=1.0e5, unit="rad/s",
                                            doc="extended-state observers' bandwidth w_o (w_o dt < 1)")
    motor_diff_order: int = param(2, lo=1, hi=5, doc="order of the motor-angle differentiator (differentiator mode)")
    motor_diff_lipschitz: float = param(2.0e4, lo=1.0e-6, hi=1.0e9, unit="rad/s^(order+1)",
                                        doc="motor-angle differentiator constant L (differentiator mode)")


@dataclass(frozen=True)
class PbsmcParams(SeaEstimatorParams):
    """Gains of the dual-loop passivity-based twisting law (seed 002, Table 1) and its estimators."""

    alpha_l: float = param(3000.0, lo=0.0, hi=1.0e7, unit="rad/s^2", doc="inner (load) twisting gain alpha_l")
    alpha_m: float = param(2000.0, lo=0.0, hi=1.0e7, unit="rad/s^2", doc="outer (motor) twisting gain alpha_m")
    twist_ratio: float = param(0.5, lo=0.0, hi=0.999, doc="r2/r1 of both twisting terms (paper: 0.5)")
    phi_l_rad: float = param(4.8, lo=1.0e-6, hi=1.0e3, unit="rad", doc="tanh width on s1 in x3d (Remark 1)")
    phi_l_dot_rad_s: float = param(33.3, lo=1.0e-6, hi=1.0e4, unit="rad/s", doc="tanh width on s1' in x3d")
    outer_switch: str = param("tanh", choices=("tanh", "sign"), doc="switching function of the outer law (8)")
    phi_m_rad: float = param(0.2, lo=1.0e-6, hi=1.0e3, unit="rad", doc="tanh width on s3 in u")
    phi_m_dot_rad_s: float = param(5.56, lo=1.0e-6, hi=1.0e4, unit="rad/s", doc="tanh width on s3' in u")


class PassivityBasedTwisting(SeaLaw):
    """Seed 002's PBSMC: inner twisting law (5) for the virtual motor angle, outer twisting law (8)."""

    name = "pbsmc"
    params_type = PbsmcParams
    params: PbsmcParams
    law_id = SEA_PBSMC
    reported = ("s1", "s3", "x3d", "dtheta_l_hat", "dtheta_m_hat")

    def _gains(self) -> dict[int, Any]:
        p = self.params
        return dict(enumerate((p.alpha_l, p.alpha_m, p.twist_ratio, 1.0 / p.phi_l_rad, 1.0 / p.phi_l_dot_rad_s,
                               float(p.outer_switch == "sign"), p.phi_m_rad, p.phi_m_dot_rad_s)))
