"""3-DOF spherical motor of seed 000, written for an axisymmetric rotor.

q = (alpha, beta, gamma), XYZ Cardan angles (rad); input tau = (tau_alpha, tau_beta, tau_gamma),
generalized torques (N m) clamped to +-``torque_limit_nm``:

    H(q) q'' + B(q) [a'b', a'g', b'g'] + C(q) [a'^2, b'^2, g'^2] = tau - c_v q' + tau_d(t)

The seed gives the structure but no numbers. For a rotor with I_xx = I_yy = I_a, I_zz = I_z the
kinetic energy T = 1/2 I_a (a'^2 cos^2 b + b'^2) + 1/2 I_z (a' sin b + g')^2 gives
(``shared/notes/models.md`` section 3; the tests check these against T by finite differences):

    H = [[I_a c^2 + I_z s^2, 0, I_z s], [0, I_a, 0], [I_z s, 0, I_z]]           (s = sin b, c = cos b)
    B = [[2 (I_z - I_a) s c, 0, I_z c], [0, -I_z c, 0], [I_z c, 0, 0]]
    C = [[0, 0, 0], [(I_a - I_z) s c, 0, 0], [0, 0, 0]]

Modelling choices (documented here and in ``docs/sea_and_spherical.md``):

* Inertias I_a = 5e-3, I_z = 2e-3 kg m^2 by default (a choice: the seed gives no numbers;
  1e-3 to 1e-2 kg m^2 is plausible for a small spherical motor). I_z <= 2 I_a (a rigid body's
  triangle inequality) is checked.
* Torque limit 1 N m per axis by default (a choice: it allows about 200 rad/s^2 on each axis).
* Optional viscous damping c_v (default 0) on every coordinate, an optional smooth
  disturbance torque tau_d,j = A sin(2 pi f t + 2 pi j / 3) (default off), and constant load
  torques set at run time (``set_condition("load_torque_beta_nm", 0.05)``).
* Singularity: det H = I_a I_z cos^2 b vanishes at b = +-pi/2. The workspace is limited to
  |beta| <= pi/2 - ``beta_margin_rad`` (0.1 rad by default) by an inelastic end stop: after
  every substep beta is clamped and an outward beta' is set to zero. Solving H also floors
  cos^2 b at half its value at the stop, so it never divides by ~0.
* H is solved in closed form (block structure: beta decouples, the (alpha, gamma) block is 2x2):
  alpha'' = (r_a - s r_g) / (I_a c^2), beta'' = r_b / I_a, gamma'' = r_g / I_z - s alpha''.
* Integration: RK4 with ``substeps`` per control period, tau held (zero-order hold).
* Measurement: positions through :class:`smc_plant_sim.sensor.Sensor` (encoder counts per revolution, seeded
  Gaussian noise, a delay in samples; ideal by default: the paper is a simulation and states no sensor,
  docs/sensor.md), true velocities, applied torques as effort.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.kernels import spherical as sk
from smc_plant_sim.plants.base import InputMode, Measurement, NominalModel, Plant, SubstepConstants, Vector
from smc_plant_sim.sensor import Sensor, SensorParams

__all__ = [
    "SPHERICAL_PARAM_SETS",
    "SphericalNominalModel",
    "SphericalParams",
    "SphericalPlant",
]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class SphericalParams(SensorParams):
    """Rotor inertias, limits and options of the spherical motor."""

    i_a_kgm2: float = param(5.0e-3, lo=1.0e-6, hi=10.0, unit="kg m^2", doc="transverse inertia I_xx = I_yy = I_a")
    i_z_kgm2: float = param(2.0e-3, lo=1.0e-6, hi=10.0, unit="kg m^2", doc="axial inertia I_zz = I_z")
    damping_nms: float = param(0.0, lo=0.0, hi=100.0, unit="N m s/rad", doc="viscous damping on every coordinate")
    torque_limit_nm: float = param(1.0, lo=1.0e-6, hi=1.0e4, unit="N m", doc="torque limit per axis (symmetric)")
    beta_margin_rad: float = param(0.1, lo=0.01, hi=1.5, unit="rad", doc="end stop at |beta| = pi/2 - margin")
    enable_disturbance: bool = param(False, doc="apply tau_d,j = A sin(2 pi f t + 2 pi j/3)")
    dist_amplitude_nm: float = param(0.01, lo=0.0, hi=100.0, unit="N m", doc="disturbance torque amplitude A")
    dist_hz: float = param(1.0, lo=0.0, hi=1.0e3, unit="Hz", doc="disturbance frequency f")
    alpha0_rad: float = param(0.0, lo=-10.0, hi=10.0, unit="rad", doc="initial alpha (at rest)")
    beta0_rad: float = param(0.0, lo=-1.5, hi=1.5, unit="rad", doc="initial beta (at rest, inside the stops)")
    gamma0_rad: float = param(0.0, lo=-10.0, hi=10.0, unit="rad", doc="initial gamma (at rest)")
    substeps: int = param(2, lo=1, hi=1000, doc="RK4 substeps per control period")

    def check(self) -> None:
        if np.any(np.asarray(self.i_z_kgm2) > 2.0 * np.asarray(self.i_a_kgm2)):
            raise ParameterError(
                f"SphericalParams: i_z_kgm2 = {self.i_z_kgm2!r} exceeds 2 * i_a_kgm2 = 2 * {self.i_a_kgm2!r} "
                "(no rigid body has I_zz > I_xx + I_yy)"
            )
        if np.any(np.abs(np.asarray(self.beta0_rad)) > 0.5 * math.pi - np.asarray(self.beta_margin_rad)):
            raise ParameterError(
                f"SphericalParams: |beta0_rad| = {self.beta0_rad!r} is beyond the end stop "
                f"pi/2 - beta_margin_rad = pi/2 - {self.beta_margin_rad!r}"
            )


SPHERICAL_PARAM_SETS: dict[str, SphericalParams] = {"default": SphericalParams()}


def _cos2_floor(margin: Any) -> Any:
    """Half of cos^2 at the end stop pi/2 - margin, i.e. 0.5 sin^2(margin)."""
    sm = np.sin(margin)
    return 0.5 * sm * sm if isinstance(margin, np.ndarray) else 0.5 * math.sin(margin) ** 2


class SphericalNominalModel(NominalModel):
    """q'' = f(q, dq) + H(q)^-1 tau with f = -H^-1 (B.. + C.. + c_v dq), from a parameter set.

    ``input_for_accel(q, dq, a)`` = H(q) a, so a law computes tau = H (v - f) = H v + B.. + C.. + c_v dq.
    """

    input_mode: InputMode = "torque"
    n_joints = 3

    def __init__(self, params: SphericalParams) -> None:
        self.params = params
        self.i_a = params.i_a_kgm2
        self.i_z = params.i_z_kgm2
        self.damping = params.damping_nms
        self.cos2_floor = _cos2_floor(params.beta_margin_rad)

    def drift(self, q: Vector, dq: Vector) -> Vector:
        """(One scenario: floats.) The kernels' :func:`~smc_plant_sim.kernels.spherical.spherical_bias` and
        :func:`~smc_plant_sim.kernels.spherical.spherical_solve`, as the law kernels compute it."""
        beta, (da, db, dg), c_v = float(q[1]), (float(v) for v in dq), float(self.damping)
        i_a, i_z = float(self.i_a), float(self.i_z)
        ba, bb, bg = sk.spherical_bias(beta, da, db, dg, i_a, i_z)
        return sk.spherical_solve(beta, -ba - c_v * da, -bb - c_v * db, -bg - c_v * dg, i_a, i_z,
                                  float(self.cos2_floor))

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        h11, h13, h22, h33 = sk.spherical_inertia(float(q[1]), float(self.i_a), float(self.i_z))
        aa, ab, ag = accel
        return (h11 * aa + h13 * ag, h22 * ab, h13 * aa + h33 * ag)

    def gain_bounds(self) -> tuple[float, float]:
        """(Km, KM): extreme eigenvalues of H^-1 over the workspace |beta| <= pi/2 - margin (1/(kg m^2))."""
        bmax = 0.5 * math.pi - float(np.max(self.params.beta_margin_rad))
        lo, hi = math.inf, 0.0
        for beta in np.linspace(-bmax, bmax, 201):
            s, c = math.sin(beta), math.cos(beta)
            i_a, i_z = float(np.min(self.i_a)), float(np.min(self.i_z))
            h = np.array([[i_a * c * c + i_z * s * s, 0.0, i_z * s], [0.0, i_a, 0.0], [i_z * s, 0.0, i_z]])
            ev = 1.0 / np.linalg.eigvalsh(h)
            lo, hi = min(lo, float(ev.min())), max(hi, float(ev.max()))
        return lo, hi


class SphericalPlant(Plant, SubstepConstants):
    """Axisymmetric 3-DOF spherical motor, torque input; state (alpha, beta, gamma, alpha', beta', gamma')."""

    name = "spherical"
    params_type = SphericalParams
    joint_names: ClassVar[tuple[str, ...]] = ("alpha", "beta", "gamma")
    controlled_joints: ClassVar[tuple[int, ...]] = (0, 1, 2)
    params: SphericalParams

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        p = params if params is not None else SphericalParams()
        if not isinstance(p, SphericalParams):
            raise ParameterError(f"spherical: takes SphericalParams, not {type(p).__name__}")
        self._beta_max = 0.5 * math.pi - p.beta_margin_rad
        self.sensor = Sensor(p, 3, batch=batch, seed=seed)
        self._load: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._x = np.zeros(9 if batch is None else (batch, 9))
        self._c = np.zeros(0)
        self._dt_cached = -1.0
        super().__init__(p, batch=batch, seed=seed)

    def constants(self, dt_s: float) -> np.ndarray:
        """The kernel's constants for a period ``dt_s``: (SPHERICAL_NC,), or (B, SPHERICAL_NC) for a batch (layout:
        the ``C_*`` indices of :mod:`smc_plant_sim.kernels.spherical`)."""
        p = self.params
        cols = {
            sk.C_N: p.substeps, sk.C_H: dt_s / np.asarray(p.substeps), sk.C_I_A: p.i_a_kgm2, sk.C_I_Z: p.i_z_kgm2,
            sk.C_C_V: p.damping_nms, sk.C_UMAX: p.torque_limit_nm, sk.C_BMAX: self._beta_max,
            sk.C_COS2_FLOOR: _cos2_floor(p.beta_margin_rad), sk.C_DIST: p.enable_disturbance,
            sk.C_DIST_A: p.dist_amplitude_nm, sk.C_DIST_W: TWO_PI * np.asarray(p.dist_hz),
            sk.C_LOAD_A: self._load[0], sk.C_LOAD_B: self._load[1], sk.C_LOAD_G: self._load[2],
        }
        shape = () if self.batch is None else (self.batch,)
        c = np.empty((*shape, sk.SPHERICAL_NC))
        for i, value in cols.items():
            c[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        return c

    @property
    def input_mode(self) -> InputMode:
        return "torque"

    @property
    def input_names(self) -> tuple[str, ...]:
        return ("tau_alpha", "tau_beta", "tau_gamma")

    @property
    def input_limits(self) -> tuple[float, float]:
        umax = float(np.min(self.params.torque_limit_nm))
        return (-umax, umax)

    @property
    def beta_limit_rad(self) -> Any:
        """|beta| is kept at or below this (rad): pi/2 - beta_margin_rad."""
        return self._beta_max

    def reset(self, state: Vector | None = None, t_s: float = 0.0) -> None:
        if state is None:
            p = self.params
            state = (p.alpha0_rad, p.beta0_rad, p.gamma0_rad, 0.0, 0.0, 0.0)
        if len(state) != 6:
            raise ValueError(f"spherical: state needs 6 components (q, dq), got {len(state)}")
        shape = () if self.batch is None else (self.batch,)
        for i in range(6):
            self._x[..., i] = np.broadcast_to(np.asarray(state[i], dtype=float), shape)
        self._x[..., 1] = np.clip(self._x[..., 1], -self._beta_max, self._beta_max)
        self._x[..., 6:] = 0.0
        self.t_s = float(t_s)
        self.sensor.reset()

    @property
    def state(self) -> Vector:
        x = self._x
        if self.batch is None:
            return tuple(float(v) for v in x[:6])
        return tuple(x[:, i].copy() for i in range(6))  # copies: the kernel moves the state array on in place

    def set_condition(self, name: str, value: float) -> None:
        """``load_torque_<joint>_nm`` (joint alpha, beta or gamma): a constant external torque (N m)."""
        for j, joint in enumerate(self.joint_names):
            if name == f"load_torque_{joint}_nm":
                loads = list(self._load)
                loads[j] = float(value)
                self._load = (loads[0], loads[1], loads[2])
                self._dt_cached = -1.0  # the constants are built again at the next step
                return
        super().set_condition(name, value)

    def derivatives(self, t_s: float, x: Vector, tau: Vector) -> Vector:
        """dx/dt at (t, x) with torques tau (N m, not clamped here; one plant)."""
        c = self._c if self._dt_cached > 0.0 else self.constants(1.0e-3)
        acc = sk.spherical_derivatives(t_s, float(x[1]), float(x[3]), float(x[4]), float(x[5]), float(tau[0]),
                                       float(tau[1]), float(tau[2]), c)
        return (*x[3:], *acc)

    def step(self, u: Vector, dt_s: float) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s = {dt_s!r}: must be positive")
        self._retime(dt_s, sk.C_H)
        if self.batch is None:
            sk.spherical_step(self._x, float(u[0]), float(u[1]), float(u[2]), self.t_s, self._c)
        else:
            arr = np.empty((self.batch, 3))
            for j in range(3):
                arr[:, j] = u[j]
            sk.spherical_step_rows(self._x, arr, self.t_s, self._c)
        self.t_s = self.t_s + dt_s

    def measure(self) -> Measurement:
        """The three angles as the sensor reads them (:class:`smc_plant_sim.sensor.Sensor`: counts, noise, delay;
        one call is one sample), the true velocities, the applied torques."""
        x = self.state
        q = self.sensor.read(tuple(x[:3]))
        applied = self._x[..., 6:]
        tau = tuple(float(v) for v in applied) if self.batch is None else tuple(applied[:, j].copy() for j in range(3))
        return Measurement(self.t_s, q, x[3:], tau)

    def nominal_model(self, input_mode: InputMode | None = None,
                      params: ParamSet | None = None) -> SphericalNominalModel:
        if input_mode is not None and input_mode != "torque":
            raise ParameterError(f"spherical: the inputs are torques; input_mode {input_mode!r} is not available")
        p = params if params is not None else self.params
        if not isinstance(p, SphericalParams):
            raise ParameterError(f"spherical: nominal model takes SphericalParams, not {type(p).__name__}")
        return SphericalNominalModel(p)

    def energy(self) -> Any:
        """Kinetic energy T = 1/2 I_a (a'^2 cos^2 b + b'^2) + 1/2 I_z (a' sin b + g')^2 (J)."""
        _, beta, _, da, db, dg = self.state
        c = np.cos(beta)
        w3 = da * np.sin(beta) + dg
        p = self.params
        return 0.5 * p.i_a_kgm2 * (da * da * c * c + db * db) + 0.5 * p.i_z_kgm2 * w3 * w3
