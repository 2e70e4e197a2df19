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
from dataclasses import dataclass, replace
from typing import Any

from smc_control.differentiator import LevantDifferentiator
from smc_control.laws.base import Law, LawContext, LawOutput, StepData
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.backend import Ops, ops_for
from smc_plant_sim.plants.base import Vector
from smc_plant_sim.plants.sea import SeaNominalModel

__all__ = [
    "ExtendedStateObserver",
    "PassivityBasedTwisting",
    "PbsmcParams",
    "SeaLaw",
    "SeaSignals",
        "boundary_layer_dynamics",
    "sea_load_derivatives",
]


@dataclass(frozen=True)
class SeaSignals:
    """One step's SEA state estimates (rad, rad/s) and the load's model-based derivatives."""

    x1: Any
    x2: Any
    x3: Any
    x4: Any
    ddx1: Any
    """x1'' from the nominal model (rad/s^2)."""
    dddx1: Any
    """x1''' from the nominal model (rad/s^3)."""
    ref: tuple[Any, Any, Any, Any, Any]
    """x1d and its first four derivatives."""


def sea_load_derivatives(model: SeaNominalModel, x1: Any, x2: Any, x3: Any, x4: Any, *, ops: Ops) -> tuple[Any, Any]:
    """(x1'', x1''') of the load along the nominal model without disturbance (rad/s^2, rad/s^3)."""
    ddx1 = model.a_l1 * (x3 - x1) - model.a_l2 * x2 - model.a_l3 * ops.sin(x1)
    dddx1 = model.a_l1 * (x4 - x2) - model.a_l2 * ddx1 - model.a_l3 * ops.cos(x1) * x2
    return ddx1, dddx1


def boundary_layer_dynamics(alpha: float, phi: float, phi_dot: float, ratio: float = 0.5) -> tuple[float, float]:
    """(omega rad/s, zeta) of s'' = -(alpha/phi) s - (ratio alpha/phi_dot) s', the smoothed twisting
    inside its boundary layers."""
    w = math.sqrt(alpha / phi)
    return w, ratio * alpha / phi_dot / (2.0 * w)


class ExtendedStateObserver:
    """Model-aided linear extended-state observer of one mechanical coordinate (Han; Gao 2003).

    With the measured position y, the model's known acceleration ``accel`` and the lumped unknown
    acceleration d as a third state (constant between updates):

        p' = v + l1 (y - p),   v' = accel + d + l2 (y - p),   d' = l3 (y - p),
        l1 = 3 w_o, l2 = 3 w_o^2, l3 = w_o^3  (error poles at -w_o, bandwidth ``w_o`` rad/s).

    One explicit step per control period (stable for w_o dt < 1; 0.25 by default); p, v, d are
    floats or (B,) arrays. A linear observer rather than a sliding-mode one: the discrete
    super-twisting or Levant differentiator chatters in v by about 1.1 L dt per period, which the
    SEA laws' high gains turn into torque chattering.
    """

    def __init__(self, bandwidth_rad_s: Any, ops: Ops) -> None:
        self.ops = ops
        w = bandwidth_rad_s
        self.l1, self.l2, self.l3 = 3.0 * w, 3.0 * w * w, w * w * w
        self.p: Any = 0.0
        self.v: Any = 0.0
        self.d: Any = 0.0
        self.initialized = False

    def reset(self, y: Any, v: Any = 0.0) -> None:
        self.p, self.v, self.d = y, 0.0 * y + v, 0.0 * y
        self.initialized = True

    def update(self, y: Any, accel: Any, dt_s: float) -> None:
        """Advance one period from the sample y (rad) with the known acceleration ``accel`` (rad/s^2)."""
        e = y - self.p
        acc = accel + self.d
        self.p = self.p + dt_s * (self.v + self.l1 * e) + 0.5 * dt_s * dt_s * acc
        self.v = self.v + dt_s * (acc + self.l2 * e)
        self.d = self.d + dt_s * self.l3 * e


class SeaLaw(Law):
    """Base of the SEA laws that need the motor angle too (see the module docstring's contract).

    Velocity estimates (``velocity_source``): ``"observer"`` (default) runs an extended-state observer
    per mass with the nominal model's known acceleration, fed with the measured angles and the
    law's own saturated command (the plant must apply that command: the law's limits are the
    plant's torque limits); ``"differentiator"`` is the model-free reading of Remark 2: Levant
    differentiators on the two measured angles (the base pipeline's, ``ControllerConfig.diff_*``,
    for the load; the law's ``motor_diff_*`` one for the motor). Positions are the measured angles
    in observer mode and the differentiators' z0 otherwise.

    Subclass params must define ``motor_index``, ``velocity_source``, ``observer_bandwidth_rad_s``,
    ``motor_diff_order`` and ``motor_diff_lipschitz``.
    """

    needs_model = True
    model: SeaNominalModel

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        if not isinstance(context.model, SeaNominalModel):
            raise ParameterError(f"law {self.name} needs the SEA's nominal model (plant 'sea')")
        if context.n_joints != 1:
            raise ParameterError(f"law {self.name} controls one joint (the SEA load), not {context.n_joints}")
        self.model = context.model
        p: Any = params if params is not None else self.params_type()
        ops = ops_for(batch)
        self._motor_diff = LevantDifferentiator(order=p.motor_diff_order, lipschitz=p.motor_diff_lipschitz, ops=ops)
        self._obs_l = ExtendedStateObserver(p.observer_bandwidth_rad_s, ops)
        self._obs_m = ExtendedStateObserver(p.observer_bandwidth_rad_s, ops)
        self._use_observer = p.velocity_source == "observer"
        self._pos: Vector = ()
        self._motor_est: tuple[Any, ...] = (0.0, 0.0)
        self._x_now: tuple[Any, Any, Any, Any] = (0.0, 0.0, 0.0, 0.0)
        self._r3_prev: Any = None
        self._s1: Any = 0.0
        self._ds1: Any = 0.0
        super().__init__(p, context=context, batch=batch)

    def _reset_law(self) -> None:
        self._motor_diff.initialized = False
        self._obs_l.initialized = False
        self._obs_m.initialized = False
        self._r3_prev = None
        self._reset_sea_law()

    def _reset_sea_law(self) -> None:
        """Reset the subclass's own states."""

    def export_estimates(self) -> list[tuple[Any, ...]]:
        return [*super().export_estimates(), self._motor_diff.state()]

    def warm_start(self, command: Vector, estimates: list[tuple[Any, ...]] | None = None) -> None:
        if estimates is not None and len(estimates) == len(self.diffs) + 1:
            self._motor_diff.load_state(estimates[-1])
            estimates = estimates[:-1]
        elif estimates is not None and len(estimates) != len(self.diffs):
            estimates = None
        super().warm_start(command, estimates)

    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """``position`` = (theta_l, theta_m) in rad; ``reference[0]`` = (x1d and 3 or 4 derivatives)."""
        mi: int = self.params.motor_index  # type: ignore[attr-defined]
        if len(position) <= mi:
            raise ValueError(f"law {self.name}: position needs (theta_l, theta_m), got {len(position)} component(s)")
        self._pos = position
        if dt_s > 0.0:  # always run: it seeds the observers (cold start, warm start) and is exported
            self._motor_est = self._motor_diff.update(position[mi], dt_s)
        out = super().step(t_s, position, reference, dt_s)
        return replace(out, sliding=(self._s1,), sliding_rate=(self._ds1,))

    def _states(self, data: StepData) -> tuple[Any, Any, Any, Any]:
        """(x1, x2, x3, x4): load and motor angle (rad) and velocity (rad/s) estimates."""
        if not self._use_observer:
            return data.q[0], data.dq[0], self._motor_est[0], self._motor_est[1]
        joints = self.context.joints or (0,)
        y_l, y_m = self._pos[joints[0]], self._pos[self.params.motor_index]  # type: ignore[attr-defined]
        if not self._obs_l.initialized:  # start from the differentiators (zero velocity on a cold start)
            self._obs_l.reset(y_l, data.dq[0])
            self._obs_m.reset(y_m, self._motor_est[1])
        return y_l, self._obs_l.v, y_m, self._obs_m.v

    def _signals(self, data: StepData) -> SeaSignals:
        r = data.ref[0]
        r_pad = [r[i] if len(r) > i else 0.0 for i in range(4)]
        if len(r) > 4:
            r4 = r[4]
        elif self._r3_prev is None:
            r4 = 0.0 * r_pad[3]
        else:
            r4 = (r_pad[3] - self._r3_prev) / data.dt_s
        self._r3_prev = r_pad[3]
        x1, x2, x3, x4 = self._states(data)
        self._x_now = (x1, x2, x3, x4)
        ddx1, dddx1 = sea_load_derivatives(self.model, x1, x2, x3, x4, ops=self.ops)
        self._s1, self._ds1 = x1 - r_pad[0], x2 - r_pad[1]
        return SeaSignals(x1, x2, x3, x4, ddx1, dddx1, (r_pad[0], r_pad[1], r_pad[2], r_pad[3], r4))

    def _after_saturation(self, data: StepData, raw: Vector, command: Vector) -> None:
        """Advance the observers over the coming period with the command just decided."""
        if not self._use_observer:
            return
        m = self.model
        x1, x2, x3, x4 = self._x_now
        acc_l = m.a_l1 * (x3 - x1) - m.a_l2 * x2 - m.a_l3 * self.ops.sin(x1)
        acc_m = m.a_m1 * (x1 - x3) - m.a_m2 * x4 + m.a_m3 * command[0]
        self._obs_l.update(x1, acc_l, data.dt_s)
        self._obs_m.update(x3, acc_m, data.dt_s)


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

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        ops = self.ops
        p = self.params
        m = self.model
        sg = self._signals(data)
        x1, x2, x3, x4 = sg.x1, sg.x2, sg.x3, sg.x4
        r0, r1, r2, r3, r4 = sg.ref
        s1, ds1, dds1, ddds1 = x1 - r0, x2 - r1, sg.ddx1 - r2, sg.dddx1 - r3
        k = p.twist_ratio
        # inner law (5) with tanh (Remark 1) and its first two time derivatives
        wa, wb = 1.0 / p.phi_l_rad, 1.0 / p.phi_l_dot_rad_s
        ta, tb = ops.tanh(s1 * wa), ops.tanh(ds1 * wb)
        sa, sb = 1.0 - ta * ta, 1.0 - tb * tb
        da, db = ds1 * wa, dds1 * wb
        g = p.alpha_l * (ta + k * tb)
        dg = p.alpha_l * (sa * da + k * sb * db)
        ddg = p.alpha_l * (sa * (dds1 * wa - 2.0 * ta * da * da) + k * sb * (ddds1 * wb - 2.0 * tb * db * db))
        sin1, cos1 = ops.sin(x1), ops.cos(x1)
        inv = 1.0 / m.a_l1
        x3d = x1 + (m.a_l2 * x2 + m.a_l3 * sin1 + r2 - g) * inv
        dx3d = x2 + (m.a_l2 * sg.ddx1 + m.a_l3 * cos1 * x2 + r3 - dg) * inv
        ddx3d = sg.ddx1 + (m.a_l2 * sg.dddx1 + m.a_l3 * (cos1 * sg.ddx1 - sin1 * x2 * x2) + r4 - ddg) * inv
        # outer law (8)
        s3, ds3 = x3 - x3d, x4 - dx3d
        if p.outer_switch == "sign":
            sw = ops.sign(s3) + k * ops.sign(ds3)
        else:
            sw = ops.tanh(s3 / p.phi_m_rad) + k * ops.tanh(ds3 / p.phi_m_dot_rad_s)
        u = (m.a_m1 * (x3 - x1) + m.a_m2 * x4 + ddx3d - p.alpha_m * sw) / m.a_m3
        gains = {"s1": (s1,), "s3": (s3,), "x3d": (x3d,), "dtheta_l_hat": (x2,), "dtheta_m_hat": (x4,)}
        return (u,), gains
