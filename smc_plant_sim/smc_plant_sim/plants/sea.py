"""Series elastic actuator of seed 002 (Zhang et al., Actuators 2025, 14(2), 87), section 2.

State (x1, x2, x3, x4) = (theta_l, dtheta_l, theta_m, dtheta_m) in rad and rad/s; input u
the motor torque (N m), clamped to +-``torque_limit_nm`` (the paper's +-50 N m):

    J_l x2' = -K_s (x1 - x3) - B_l x2 - G_l sin(x1) + zeta_l(t) + J_l dE(t)
    J_m x4' =  K_s (x1 - x3) - B_m x4 + u + zeta_m(t)

G_l = m_l g L is a parameter of its own: the paper prints G_l = 8.2 N m (Case 1) and 7.2 N m
(Case 2) with the same m_l = 1.7 kg and L = 0.5 m (m_l g L would be 8.34 N m), so the printed
G_l is taken, not recomputed. x1 = 0 is the load hanging straight down (gravity restoring).

Modelling choices (not in the paper, documented here and in ``docs/sea_and_spherical.md``):

* Disturbances zeta_l(t), zeta_m(t): the paper plots them (its Figures 2e,f) without giving
  formulas. The default is a *reconstruction*: bounded smooth sinusoids
  zeta_l = A_l sin(2 pi f_l t), zeta_m = A_m cos(2 pi f_m t) with A_l = A_m = 1 N m,
  f_l = 0.5 Hz, f_m = 1 Hz (Assumption 1 of the paper: bounded). ``enable_disturbance``
  switches both off.
* External disturbance dE = 10 sin(2 pi t) rad/s^2 added to the load acceleration x2'
  (the paper's eq. 24, "introduced into x2 of Equation (2)"); flag ``enable_de``, default off.
* Integration: classical RK4 on the smooth ODE, ``substeps`` per control period with u held
  (zero-order hold). The fastest mode is the spring mode sqrt(K_s (1/J_l + 1/J_m)) = 53 rad/s
  for Case 1, so with dt = 1 ms and 2 substeps h * omega = 0.026: RK4's error is negligible.
* Initial state: the load at ``theta_l0_rad`` at rest, the motor at the static equilibrium
  theta_m0 = theta_l0 + G_l sin(theta_l0) / K_s (spring balancing gravity).
* Measurement: positions (rad) through :class:`smc_plant_sim.sensor.Sensor` (encoder counts per revolution,
  seeded Gaussian noise ``noise_std_rad``, a delay in samples; ideal by default: the paper is a simulation and
  states no sensor, docs/sensor.md); velocities are
  the true ones (a law that follows the paper's Remark 2 does not use them); effort is
  (spring torque on the load K_s (x3 - x1), applied motor torque u) in N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, param, replace
from smc_plant_sim.kernels import sea as sk
from smc_plant_sim.plants.base import InputMode, Measurement, NominalModel, Plant, SubstepConstants, Vector
from smc_plant_sim.sensor import Sensor, SensorParams

__all__ = ["SEA_PARAM_SETS", "SeaNominalModel", "SeaParams", "SeaPlant", "sea_params"]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class SeaParams(SensorParams):
    """Physical and simulation parameters of the SEA (defaults: the paper's Case 1, Table 1)."""

    j_m_kgm2: float = param(1.6, lo=1.0e-4, hi=1.0e3, unit="kg m^2", doc="motor-side inertia J_m")
    b_m_nms: float = param(0.0, lo=0.0, hi=1.0e3, unit="N m s/rad", doc="motor viscous damping B_m")
    j_l_kgm2: float = param(0.54, lo=1.0e-4, hi=1.0e3, unit="kg m^2", doc="load-side inertia J_l")
    b_l_nms: float = param(0.0, lo=0.0, hi=1.0e3, unit="N m s/rad", doc="load viscous damping B_l")
    k_s_nm_rad: float = param(1126.0, lo=1.0e-3, hi=1.0e6, unit="N m/rad", doc="spring stiffness K_s")
    g_l_nm: float = param(8.2, lo=0.0, hi=1.0e4, unit="N m", doc="gravity torque amplitude G_l = m_l g L")
    torque_limit_nm: float = param(50.0, lo=1.0e-3, hi=1.0e5, unit="N m", doc="motor torque limit (symmetric)")
    enable_disturbance: bool = param(True, doc="apply the reconstructed disturbances zeta_l(t), zeta_m(t)")
    dist_load_nm: float = param(1.0, lo=0.0, hi=1.0e3, unit="N m", doc="amplitude A_l of zeta_l = A_l sin(2 pi f_l t)")
    dist_load_hz: float = param(0.5, lo=0.0, hi=1.0e3, unit="Hz", doc="frequency f_l of zeta_l")
    dist_motor_nm: float = param(1.0, lo=0.0, hi=1.0e3, unit="N m", doc="amplitude A_m of zeta_m = A_m cos(2 pi f_m t)")
    dist_motor_hz: float = param(1.0, lo=0.0, hi=1.0e3, unit="Hz", doc="frequency f_m of zeta_m")
    enable_de: bool = param(False, doc="add the external disturbance dE = A sin(2 pi f t) to the load acceleration")
    de_amplitude_rad_s2: float = param(10.0, lo=0.0, hi=1.0e4, unit="rad/s^2", doc="amplitude of dE (paper: 10)")
    de_hz: float = param(1.0, lo=0.0, hi=1.0e3, unit="Hz", doc="frequency of dE (paper: 1 Hz, i.e. 2 pi rad/s)")
    theta_l0_rad: float = param(0.0, lo=-10.0, hi=10.0, unit="rad", doc="initial load angle (at rest)")
    substeps: int = param(2, lo=1, hi=1000, doc="RK4 substeps per control period")



SEA_PARAM_SETS: dict[str, SeaParams] = {
    # seed 002, Table 1 (Case 1)
    "case1": SeaParams(j_m_kgm2=1.6, b_m_nms=0.0, j_l_kgm2=0.54, b_l_nms=0.0, k_s_nm_rad=1126.0, g_l_nm=8.2),
    # seed 002, Table 2 (Case 2)
    "case2": SeaParams(j_m_kgm2=2.1, b_m_nms=0.2, j_l_kgm2=0.40, b_l_nms=0.2, k_s_nm_rad=1000.0, g_l_nm=7.2),
}


def sea_params(name: str, **overrides: Any) -> SeaParams:
    """A shipped parameter set ("case1" or "case2") with optional field overrides."""
    if name not in SEA_PARAM_SETS:
        raise ParameterError(f"sea: unknown parameter set {name!r}; accepted: {', '.join(SEA_PARAM_SETS)}")
    base = SEA_PARAM_SETS[name]
    return replace(base, **overrides) if overrides else base


class SeaNominalModel(NominalModel):
    """The paper's coefficients (eq. 2) for model-based SEA laws.

    x2' = -a_l1 x1 - a_l2 x2 + a_l1 x3 - a_l3 sin x1 + d_l
    x4' =  a_m1 x1 - a_m1 x3 - a_m2 x4 + a_m3 u + d_m

    a_l1 = K_s/J_l (1/s^2), a_l2 = B_l/J_l (1/s), a_l3 = G_l/J_l (1/s^2), a_m1 = K_s/J_m (1/s^2),
    a_m2 = B_m/J_m (1/s), a_m3 = 1/J_m (1/(kg m^2)). The load position has relative degree 4 in u,
    so the generic relative-degree-2 interface (``drift``, ``input_for_accel``) is not available.
    """

    input_mode: InputMode = "torque"
    n_joints = 1

    def __init__(self, params: SeaParams) -> None:
        self.params = params
        self.a_l1 = params.k_s_nm_rad / params.j_l_kgm2
        self.a_l2 = params.b_l_nms / params.j_l_kgm2
        self.a_l3 = params.g_l_nm / params.j_l_kgm2
        self.a_m1 = params.k_s_nm_rad / params.j_m_kgm2
        self.a_m2 = params.b_m_nms / params.j_m_kgm2
        self.a_m3 = 1.0 / params.j_m_kgm2

    def drift(self, q: Vector, dq: Vector) -> Vector:
        raise NotImplementedError("sea: the load angle has relative degree 4; use the a_l*/a_m* coefficients")

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        raise NotImplementedError("sea: the load angle has relative degree 4; use the a_l*/a_m* coefficients")


class SeaPlant(Plant, SubstepConstants):
    """Two-mass series elastic actuator, torque input; state (theta_l, dtheta_l, theta_m, dtheta_m)."""

    name = "sea"
    params_type = SeaParams
    joint_names: ClassVar[tuple[str, ...]] = ("load", "motor")
    controlled_joints: ClassVar[tuple[int, ...]] = (0,)
    params: SeaParams

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        p = params if params is not None else SeaParams()
        if not isinstance(p, SeaParams):
            raise ParameterError(f"sea: takes SeaParams, not {type(p).__name__}")
        self._load_torque = 0.0
        self.sensor = Sensor(p, 2, batch=batch, seed=seed)
        self._batch = batch
        self._x = np.zeros(5 if batch is None else (batch, 5))
        self._c = np.zeros(0)
        self._dt_cached = -1.0
        super().__init__(p, batch=batch, seed=seed)

    def constants(self, dt_s: float) -> np.ndarray:
        """The kernel's constants for a period ``dt_s``: (SEA_NC,), or (B, SEA_NC) for a batch (layout: the
        ``C_*`` indices of :mod:`smc_plant_sim.kernels.sea`)."""
        p = self.params
        inv_jl, inv_jm = 1.0 / np.asarray(p.j_l_kgm2), 1.0 / np.asarray(p.j_m_kgm2)
        cols = {
            sk.C_N: p.substeps, sk.C_H: dt_s / np.asarray(p.substeps), sk.C_INV_JL: inv_jl, sk.C_INV_JM: inv_jm,
            sk.C_KS: p.k_s_nm_rad, sk.C_BL: p.b_l_nms, sk.C_BM: p.b_m_nms, sk.C_GL: p.g_l_nm,
            sk.C_UMAX: p.torque_limit_nm, sk.C_DIST: p.enable_disturbance, sk.C_AL: p.dist_load_nm * inv_jl,
            sk.C_AM: p.dist_motor_nm * inv_jm, sk.C_WL: TWO_PI * np.asarray(p.dist_load_hz),
            sk.C_WM: TWO_PI * np.asarray(p.dist_motor_hz), sk.C_DE: p.enable_de, sk.C_DE_A: p.de_amplitude_rad_s2,
            sk.C_DE_W: TWO_PI * np.asarray(p.de_hz), sk.C_LOAD: self._load_torque,
        }
        shape = () if self._batch is None else (self._batch,)
        c = np.empty((*shape, sk.SEA_NC))
        for i, value in cols.items():
            c[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        return c

    def _kernel_constants(self) -> np.ndarray:
        """The constants of the last period (any period before the first step: only the time-free terms matter)."""
        if self._dt_cached < 0.0:
            return self.constants(1.0e-3)
        return self._c

    # -- interface ----------------------------------------------------------------
    @property
    def input_mode(self) -> InputMode:
        return "torque"

    @property
    def input_names(self) -> tuple[str, ...]:
        return ("motor_torque",)

    @property
    def input_limits(self) -> tuple[float, float]:
        umax = float(np.min(self.params.torque_limit_nm))
        return (-umax, umax)

    def reset(self, state: Vector | None = None, t_s: float = 0.0) -> None:
        if state is None:
            p = self.params
            x1 = np.asarray(p.theta_l0_rad, dtype=float)
            x3 = x1 + p.g_l_nm * np.sin(x1) / p.k_s_nm_rad
            state = (x1, 0.0, x3, 0.0)
        if len(state) != 4:
            raise ValueError(f"sea: state needs 4 components (theta_l, dtheta_l, theta_m, dtheta_m), got {len(state)}")
        shape = () if self.batch is None else (self.batch,)
        for i in range(4):
            self._x[..., i] = np.broadcast_to(np.asarray(state[i], dtype=float), shape)
        self._x[..., 4] = 0.0
        self.t_s = float(t_s)
        self.sensor.reset()

    @property
    def state(self) -> Vector:
        x = self._x
        if self.batch is None:
            return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))
        return (x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy(), x[:, 3].copy())  # the kernel moves x on in place

    def set_condition(self, name: str, value: float) -> None:
        """``load_torque_nm``: a constant external torque on the load (N m), added to zeta_l."""
        if name == "load_torque_nm":
            self._load_torque = float(value)
            self._dt_cached = -1.0  # the constants are built again at the next step
            return
        super().set_condition(name, value)

    def load_accel_disturbance(self, t_s: float) -> float:
        """d_l(t) + dE(t): what is added to the load acceleration x2' (rad/s^2; one plant)."""
        return sk.sea_load_disturbance(t_s, self._kernel_constants())

    def derivatives(self, t_s: float, x: Vector, u: Any) -> Vector:
        """dx/dt at (t, x) with motor torque u (N m, not clamped here; one plant)."""
        return sk.sea_derivatives(t_s, float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(u),
                                  self._kernel_constants())

    def step(self, u: Vector, dt_s: float) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s = {dt_s!r}: must be positive")
        self._retime(dt_s, sk.C_H)
        if self.batch is None:
            sk.sea_step(self._x, float(u[0]), self.t_s, self._c)
        else:
            arr = np.ascontiguousarray(np.broadcast_to(np.asarray(u[0], dtype=float), (self.batch,)))
            sk.sea_step_rows(self._x, arr, self.t_s, self._c)
        self.t_s = self.t_s + dt_s

    def measure(self) -> Measurement:
        """Both angles as the sensor reads them (:class:`smc_plant_sim.sensor.Sensor`: counts, noise, delay; one call
        is one sample), the true velocities, the spring torque on the load and the applied motor torque."""
        x1, x2, x3, x4 = self.state
        p1, p3 = self.sensor.read((x1, x3))
        spring_on_load = self.params.k_s_nm_rad * (x3 - x1)
        applied = float(self._x[4]) if self.batch is None else self._x[:, 4].copy()
        return Measurement(self.t_s, (p1, p3), (x2, x4), (spring_on_load, applied))

    def nominal_model(self, input_mode: InputMode | None = None, params: ParamSet | None = None) -> SeaNominalModel:
        if input_mode is not None and input_mode != "torque":
            raise ParameterError(f"sea: the input is a motor torque; input_mode {input_mode!r} is not available")
        p = params if params is not None else self.params
        if not isinstance(p, SeaParams):
            raise ParameterError(f"sea: nominal model takes SeaParams, not {type(p).__name__}")
        return SeaNominalModel(p)

    # -- diagnostics ----------------------------------------------------------------
    def energy(self) -> Any:
        """Kinetic + spring + gravity energy (J): 1/2 J_l x2^2 + 1/2 J_m x4^2 + 1/2 K_s (x1 - x3)^2
        + G_l (1 - cos x1)."""
        x1, x2, x3, x4 = self.state
        p = self.params
        return (0.5 * p.j_l_kgm2 * x2 * x2 + 0.5 * p.j_m_kgm2 * x4 * x4
                + 0.5 * p.k_s_nm_rad * (x1 - x3) ** 2 + p.g_l_nm * (1.0 - np.cos(x1)))
