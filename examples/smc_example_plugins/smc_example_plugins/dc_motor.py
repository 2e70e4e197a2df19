"""A DC motor with a gear, viscous and Coulomb friction, input in volts: the plant ``dc_motor``.

Everything at the output shaft (gear ratio N, motor constant k, so K = N k in N m/A and V s/rad)::

    L di/dt = V - R i - K omega                       (armature; L = 0: the first-order reduction i = (V - K omega)/R)
    J domega/dt = K i - b omega - T_c sign(omega) - T_load,     J = J_load + N^2 J_rotor
    dtheta/dt = omega

with Coulomb friction T_c: at rest the shaft stays at rest while the torque on it, |K i - T_load|, is at most
T_c (no Stribeck peak). The shaft has no end stops. The input V is clamped to +-``supply_v``.

Closed forms (the tests check them): under a constant V from rest, with L = 0, the speed rises as
``omega(t) = omega_ss (1 - exp(-t / tau))`` with ``tau = J / (b + K^2/R)`` and
``omega_ss = (K V / R - T_c - T_load) / (b + K^2 / R)`` (when ``K V / R > T_c + T_load``; the shaft stays at rest
otherwise); with L > 0 the same steady speed and the current ``i_ss = (b omega_ss + T_c + T_load) / K``.

Integration, ``substeps`` per control period of 1 ms, the input held: with L = 0 each substep is the exact
solution of the linear ODE for the friction's sign at its start (so the closed form above holds to rounding); a
reversal inside a substep stops the shaft at the instant the speed crosses zero (exact), the rest of the substep at
rest. With L > 0 each substep is the implicit midpoint rule on (omega, i) (A-stable, second order; it keeps the
steady state exactly); a reversal stops the shaft at the substep's end.

The nominal model a law uses is the first-order reduction without friction or load:
``theta'' = -(b + K^2/R)/J theta' + K/(R J) V``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from smc_msgs_py.schema import ParamSet, param
from smc_plant_sim.kernel_plant import KernelPlant

__all__ = ["DcMotor", "DcMotorParams", "dc_motor_measure", "dc_motor_step"]

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}


@dataclass(frozen=True)
class DcMotorParams(ParamSet):
    """A small geared DC motor (24 V, 50 mN m/A, 20:1), at the output shaft."""

    resistance_ohm: float = param(2.0, lo=1.0e-3, hi=1.0e3, unit="ohm", doc="armature resistance R")
    inductance_h: float = param(0.5e-3, lo=0.0, hi=10.0, unit="H",
                                doc="armature inductance L (0: the first-order reduction)")
    motor_constant_nm_per_a: float = param(0.05, lo=1.0e-6, hi=10.0, unit="N m/A",
                                           doc="motor torque constant k (= back-EMF constant, V s/rad) at the motor")
    gear_ratio: float = param(20.0, lo=1.0, hi=1.0e4, unit="1", doc="gear ratio N (motor turns per output turn)")
    rotor_inertia_kg_m2: float = param(2.0e-5, lo=1.0e-9, hi=10.0, unit="kg m^2", doc="rotor inertia J_rotor")
    load_inertia_kg_m2: float = param(1.0e-3, lo=0.0, hi=1.0e3, unit="kg m^2", doc="load inertia at the output")
    viscous_nm_s_per_rad: float = param(1.0e-3, lo=0.0, hi=1.0e3, unit="N m s/rad", doc="viscous friction b")
    coulomb_nm: float = param(0.05, lo=0.0, hi=1.0e3, unit="N m", doc="Coulomb friction T_c at the output")
    load_torque_nm: float = param(0.0, lo=-1.0e3, hi=1.0e3, unit="N m",
                                  doc="external load torque T_load (run-time condition)")
    supply_v: float = param(24.0, lo=0.1, hi=1.0e3, unit="V", doc="supply voltage: the input clamp")
    initial_position_rad: float = param(0.0, lo=-1.0e3, hi=1.0e3, unit="rad", doc="angle at reset (at rest)")
    substeps: int = param(2, lo=1, hi=1000, unit="1", doc="integration substeps per millisecond")

    def torque_constant(self) -> Any:
        """K = N k at the output (N m/A)."""
        return self.gear_ratio * self.motor_constant_nm_per_a

    def inertia(self) -> Any:
        """J = J_load + N^2 J_rotor at the output (kg m^2)."""
        return self.load_inertia_kg_m2 + self.gear_ratio**2 * self.rotor_inertia_kg_m2

    def damping(self) -> Any:
        """b + K^2/R (N m s/rad): viscous and back-EMF damping of the first-order reduction."""
        k = self.torque_constant()
        return self.viscous_nm_s_per_rad + k * k / self.resistance_ohm


# the constants vector (DcMotor.constant_columns)
C_N, C_H, C_R, C_L, C_K, C_INV_J, C_B, C_TC, C_LOAD, C_VMAX, C_A, C_E, C_PHI = range(13)
N_C = 13
# the state: angle, speed, current, the applied voltage, the motor torque at the output
X_THETA, X_OMEGA, X_I, X_V, X_TORQUE = range(5)


@njit(**_JIT)
def _reduced(x: np.ndarray, v: float, c: np.ndarray) -> None:
    """One substep of the first-order reduction (L = 0), exact for the friction's sign at its start."""
    theta, w = x[X_THETA], x[X_OMEGA]
    k, r, inv_j, tc, load = c[C_K], c[C_R], c[C_INV_J], c[C_TC], c[C_LOAD]
    if w == 0.0:
        drive = k * v / r - load  # the torque on the shaft at rest
        if abs(drive) <= tc:
            x[X_I] = v / r
            x[X_TORQUE] = k * v / r
            return
        sgn = 1.0 if drive > 0.0 else -1.0
    else:
        sgn = 1.0 if w > 0.0 else -1.0
    a = c[C_A]
    w_inf = (k * v / r - tc * sgn - load) * inv_j / a
    w1 = w_inf + (w - w_inf) * c[C_E]
    th1 = theta + w_inf * c[C_H] + (w - w_inf) * c[C_PHI]
    if w1 * sgn < 0.0:  # the speed crosses zero inside the substep: stop there (exactly) and rest
        t_stop = math.log((w_inf - w) / w_inf) / a
        th1 = theta + w_inf * t_stop + w / a
        w1 = 0.0
    x[X_THETA], x[X_OMEGA] = th1, w1
    x[X_I] = (v - k * w1) / r
    x[X_TORQUE] = k * x[X_I]


@njit(**_JIT)
def _armature(x: np.ndarray, v: float, c: np.ndarray) -> None:
    """One substep with the armature's inductance: the implicit midpoint rule on (omega, i)."""
    h, r, ind, k, inv_j, b = c[C_H], c[C_R], c[C_L], c[C_K], c[C_INV_J], c[C_B]
    tc, load = c[C_TC], c[C_LOAD]
    w, i = x[X_OMEGA], x[X_I]
    g = 0.5 * h / ind
    if w == 0.0:
        i_rest = (i * (1.0 - g * r) + 2.0 * g * v) / (1.0 + g * r)  # the current with the shaft held
        drive = k * i_rest - load
        if abs(drive) <= tc:
            x[X_I] = i_rest
            x[X_TORQUE] = k * i_rest
            return
        sgn = 1.0 if drive > 0.0 else -1.0
    else:
        sgn = 1.0 if w > 0.0 else -1.0
    f = 0.5 * h * inv_j
    # (I - h A / 2) (w1, i1) = (I + h A / 2) (w, i) + h u, A = [[-b/J, K/J], [-K/L, -R/L]]
    m11, m12, m21, m22 = 1.0 + f * b, -f * k, g * k, 1.0 + g * r
    rhs1 = w + f * (-b * w + k * i) + 2.0 * f * (-tc * sgn - load)
    rhs2 = i + g * (-k * w - r * i) + 2.0 * g * v
    det = m11 * m22 - m12 * m21
    w1 = (rhs1 * m22 - m12 * rhs2) / det
    i1 = (m11 * rhs2 - m21 * rhs1) / det
    if w1 * sgn < 0.0:
        w1 = 0.0
    x[X_THETA] = x[X_THETA] + 0.5 * h * (w + w1)
    x[X_OMEGA], x[X_I] = w1, i1
    x[X_TORQUE] = k * i1


@njit(**_JIT)
def dc_motor_step(x: np.ndarray, u: float, c: np.ndarray) -> None:
    """One period of the motor with ``u`` (V) held, clamped to the supply: ``x`` in place."""
    vmax = c[C_VMAX]
    v = vmax if u > vmax else (-vmax if u < -vmax else u)
    x[X_V] = v
    reduced = c[C_L] == 0.0
    for _ in range(int(c[C_N])):
        if reduced:
            _reduced(x, v, c)
        else:
            _armature(x, v, c)


@njit(**_JIT)
def dc_motor_measure(x: np.ndarray, c: np.ndarray) -> float:
    """The output angle (rad), as an ideal encoder reads it."""
    return x[X_THETA]


class DcMotor(KernelPlant):
    """The plant ``dc_motor``: one joint (``shaft``), input the armature voltage (module docstring)."""

    name = "dc_motor"
    params_type = DcMotorParams
    param_sets: ClassVar[dict[str, ParamSet]] = {
        "nominal": DcMotorParams(),
        "first_order": DcMotorParams(inductance_h=0.0),
    }
    joint_names: ClassVar[tuple[str, ...]] = ("shaft",)
    inputs: ClassVar[tuple[str, ...]] = ("armature_voltage",)
    input_unit = "voltage"
    state_names: ClassVar[tuple[str, ...]] = ("theta", "omega", "current", "applied_voltage", "motor_torque")
    velocity_index = X_OMEGA
    effort_index = X_TORQUE
    n_constants = N_C
    CONDITIONS: ClassVar[tuple[str, ...]] = ("load_torque_nm",)
    controller_defaults: ClassVar[dict[str, Any]] = {"diff_lipschitz": 1.0e5}
    # smc tune's default --vary: a load of +-50 mN m, Coulomb friction from 20 to 100 mN m, and the controller's
    # model of R off by +-20 %
    operating_ranges: ClassVar[tuple[str, ...]] = ("load_torque_nm=uniform(-0.05,0.05)", "coulomb_nm=uniform(0.02,0.1)",
                                                   "controller.model.resistance_ohm=uniform(1.6,2.4)")
    kernel_step = staticmethod(dc_motor_step)
    kernel_measure = staticmethod(dc_motor_measure)
    params: DcMotorParams

    def constant_columns(self, dt_s: float) -> dict[int, Any]:
        p = self.params
        n = np.maximum(1.0, np.ceil(np.asarray(p.substeps) * dt_s / 1.0e-3 - 1.0e-9))
        h = dt_s / n
        j = p.inertia()
        a = p.damping() / j  # 1/tau of the reduction (b + K^2/R > 0: K > 0)
        e = np.exp(-a * h)
        return {C_N: n, C_H: h, C_R: p.resistance_ohm, C_L: p.inductance_h, C_K: p.torque_constant(),
                C_INV_J: 1.0 / j, C_B: p.viscous_nm_s_per_rad, C_TC: p.coulomb_nm, C_LOAD: p.load_torque_nm,
                C_VMAX: p.supply_v, C_A: a, C_E: e, C_PHI: -np.expm1(-a * h) / a}

    def initial_state(self) -> tuple[Any, ...]:
        return (self.params.initial_position_rad, 0.0, 0.0, 0.0, 0.0)

    def input_limit(self) -> Any:
        return self.params.supply_v

    def linear_model(self, params: ParamSet) -> tuple[Any, Any, Any, Any]:
        assert isinstance(params, DcMotorParams)
        j = params.inertia()
        return 0.0, params.damping() / j, 0.0, params.torque_constant() / (params.resistance_ohm * j)
