"""EGR / swirl valve actuator: DC motor, gear, return spring with pre-compression, LuGre friction.

Seed 001 (Table 1), as read in the project's checked notes on the seeds (shared/notes/models.md, section 1). State
``(theta, omega, z)``: output-shaft angle (rad), its rate (rad/s) and the LuGre bristle
deflection (rad). Everything is written at the output shaft::

    J_tot * domega/dt = T_m - K_spr*theta - T_pc - T_f - T_load
    T_m = K_a * (V - K_a*omega) / R(T)          voltage mode, inductance neglected
    T_m = u                                     torque mode (ideal current-controlled drive)
    T_f = sigma0*z + sigma1*dz/dt + sigma2*omega
    dz/dt = omega - sigma0*|omega|*z / g(omega),  g(omega) = T_c + (T_s - T_c)*exp(-(omega/omega_s)^2)

with ``K_a = K_em * r`` and ``R(T) = R20 * (1 + alpha_R*(T - 20))``.

Modelling choices (all of them selectable through :class:`EgrParams`):

* Inertia: ``J_tot = J * r^2 = 7.30e-4 kg m^2`` by default (the printed 9.65e-7 kg m^2 is a
  motor-rotor inertia; at the output shaft it is reflected by r^2). The printed value is
  the parameter set ``"table1_literal"``.
* sigma1: ``53e-3 N m s/rad`` by default (the printed 53 is about 20 times the critical
  bristle damping 2*sqrt(sigma0*J_tot)); the literal 53 is in ``"table1_literal"``.
* Magnet flux: ``K_a(T) = K_a * (1 + beta*(T - 20))`` with ``beta = flux_tempco_per_k``,
  0 by default (ferrite magnets lose about 0.2 %/K, NdFeB about 0.1 %/K).
* Supply: the voltage command is clamped to +-``supply_v`` (12 V automotive). In torque mode
  the torque command is clamped to the stall torque +-K_a*supply_v/R(T) (what the supply can
  drive through the winding at standstill; back-EMF is the drive's problem).
* Pre-compression ``T_pc`` is a constant torque towards closed (it does not change sign with
  the angle: the spring is mounted pre-loaded and the valve never crosses its rest stop).
* End stops at ``travel_min_rad``/``travel_max_rad`` (0 and pi/2 by default) are inelastic:
  the angle is clamped and the velocity towards the stop is set to zero (no bounce, no
  contact compliance). The bristle state is kept, so friction resumes from it.
* Sensors: ``measure()`` adds seeded Gaussian noise (``noise_std_rad``) and then quantizes to
  ``encoder_resolution_rad`` with a mid-tread quantizer (round to the nearest count: a real
  incremental encoder truncates, which differs by a constant half count). Velocity is the
  simulator's true velocity (laws use the differentiator on position, not this value);
  effort is the applied motor torque at the output shaft (N m).

Integration (one scheme for both parameter sets, stiff-safe at any step): the control
period ``dt_s`` is split into ``n = ceil(substeps * dt_s / 1 ms)`` substeps of length h, the
input held (zero-order hold). Per substep, one scalar linear equation in the new velocity:

1. Bristles: ``Z(w) = E z0 + w P`` is the EXACT update of z over the substep for a constant
   velocity w (``E = exp(-a h)``, ``P = (1 - E)/a``, ``a = sigma0 |w| / g(w)``; 1 - E through
   ``expm1``, exact to rounding down to a h = 1e-300, where P = h). It is linearized about the
   starting velocity w0 INCLUDING da/dw, so that in steady sliding friction stays at g(w)
   instead of acting as a false damping g/|w| (the frozen-rate update costs 15 x the error on
   chirp inputs). Negative sensitivities (the Stribeck slope) are cut at zero so the equation
   stays well posed.
2. Velocity weight: the velocity that drives z, the damping (back-EMF K_a^2/R and sigma2) and the
   position is ``wb = w0 + tb (w1 - w0)`` with the exponentially fitted weight
   ``tb = 1/(1 - exp(-q)) - 1/q``, q = (total velocity damping) h/J: tb = 1/2 (implicit
   midpoint, second order) for light damping, tb -> 1 (backward Euler, L-stable) for stiff
   damping such as the literal set's sigma1 = 53 (pole about -5e7 1/s). The spring and the
   bristle stiffness act at the substep midpoints ``(theta0 + theta1)/2``, ``(z0 + z1)/2``;
   ``theta1 = theta0 + h wb``.
3. Reversals: when the solved w1 has the sign opposite to w0, the linearization about w0 is
   invalid (the friction flips inside the substep); the substep is re-solved with the
   relaxation rate frozen at w0 (``z1 = E z0 + P wb``), which is bounded and, at low speed,
   the bristle spring of pre-sliding.
4. End stops as above.

The unforced, frictionless, undamped plant is integrated by the implicit midpoint rule
(tb = 1/2): ``J w^2/2 + K theta^2/2 + T_pc theta`` is conserved to rounding.

Substeps (a modelling choice, for speed): the default ``substeps = 2`` (h = 0.5 ms at
1 kHz, about 2.5 us a scalar step) is the smallest count that keeps the pre-sliding creep
within 5 % of the exact ODE (3.7 % low; 1 substep is 62 % low). Open loop, against a
tight-tolerance Radau solution over 2 s (``bench/egr_accuracy.py``), 2 substeps drift
0.6 mrad on voltage steps, 1.3 mrad on a chirp and 14 mrad on a 1 kHz +-8 V bang-bang
input; 4 substeps 0.09, 0.25 and 1.3 mrad; each doubling cuts the error about 4 to 7 x.
Closed loop the count hardly matters: the EGR benchmark metrics of super-twisting,
quasi-continuous and twisting move by under 1 % from 2 to 16 substeps (chattering, a
sub-mrad figure, excepted). Identification work that needs open-loop fidelity should
set ``substeps`` to 8 or more. Measured figures: ``docs/egr_plant.md``.

Batch: with ``batch=B`` every float parameter may be a ``(B,)`` array and the state
components are ``(B,)`` arrays; the same kernel serves both through ``self.ops``.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, fields_of, param, replace
from smc_plant_sim.backend import Ops, bind_kernels, kernel
from smc_plant_sim.plants.base import InputMode, Measurement, NominalModel, Plant, Vector

__all__ = [
    "EGR_PARAM_SETS",
    "EgrNominalModel",
    "EgrParams",
    "EgrPlant",
    "egr_params",
]

_T_REF_C = 20.0
"""Reference temperature of R20 and of the flux coefficient (degC)."""
_SERIES_BELOW = 1.0e-2
"""Below this argument the fitted weight is taken from its Taylor series (no cancellation)."""
_X_FLOOR = 1.0e-300
"""Floor of the relaxation argument x = a h (x = 0 at rest): (1 - exp(-x))/x is then exactly 1."""
_G_FLOOR_NM = 1.0e-12
"""Floor of g(omega) so that a friction-free set (T_s = T_c = 0) stays finite."""
_CONTROL_PERIOD_S = 1.0e-3
"""``substeps`` counts substeps per this much simulated time."""


@dataclass(frozen=True)
class EgrParams(ParamSet):
    """EGR valve actuator parameters, SI units at the output shaft (seed 001, Table 1)."""

    gear_ratio: float = param(27.5, lo=1.0, hi=1.0e3, doc="gear ratio r (motor turns per output turn)")
    k_em_nm_per_a: float = param(13.82e-3, lo=1.0e-6, hi=1.0, unit="N m/A",
                                 doc="motor electromagnetic constant K_em (motor side); K_a = K_em * r")
    flux_tempco_per_k: float = param(0.0, lo=-0.01, hi=0.0, unit="1/K",
                                     doc="magnet flux temperature coefficient beta: K_a(T) = K_a (1 + beta (T - 20))")
    resistance_20c_ohm: float = param(3.35, lo=1.0e-3, hi=1.0e3, unit="ohm", doc="winding resistance R20 at 20 degC")
    resistance_tempco_per_k: float = param(0.00393, lo=0.0, hi=0.01, unit="1/K",
                                           doc="copper coefficient alpha: R(T) = R20 (1 + alpha (T - 20))")
    temperature_c: float = param(20.0, lo=-40.0, hi=150.0, unit="degC", doc="winding and magnet temperature")
    inertia_kg_m2: float = param(9.65e-7 * 27.5**2, lo=1.0e-9, hi=10.0, unit="kg m^2",
                                 doc="J_tot at the output shaft (default J r^2; Table 1 prints J = 9.65e-7)")
    spring_nm_per_rad: float = param(60.88e-3, lo=0.0, hi=100.0, unit="N m/rad", doc="return spring K_spr")
    precompression_nm: float = param(119.4e-3, lo=0.0, hi=100.0, unit="N m",
                                     doc="spring pre-compression T_pc (constant, towards closed)")
    static_friction_nm: float = param(51.2e-3, lo=0.0, hi=100.0, unit="N m", doc="static (breakaway) friction T_s")
    coulomb_friction_nm: float = param(47.13e-3, lo=0.0, hi=100.0, unit="N m", doc="Coulomb friction T_c")
    stribeck_velocity_rad_s: float = param(0.002, lo=1.0e-6, hi=100.0, unit="rad/s", doc="Stribeck velocity w_s")
    sigma0_nm_per_rad: float = param(2800.0, lo=0.0, hi=1.0e8, unit="N m/rad", doc="LuGre bristle stiffness sigma0")
    sigma1_nm_s_per_rad: float = param(53.0e-3, lo=0.0, hi=1.0e4, unit="N m s/rad",
                                       doc="LuGre bristle damping sigma1 (Table 1 prints 53)")
    sigma2_nm_s_per_rad: float = param(0.012, lo=0.0, hi=100.0, unit="N m s/rad", doc="LuGre viscous sigma2")
    load_torque_nm: float = param(0.0, lo=-10.0, hi=10.0, unit="N m",
                                  doc="external load torque T_load (towards closed when positive)")
    supply_v: float = param(12.0, lo=0.1, hi=1.0e3, unit="V", doc="supply voltage: the input clamp")
    input_mode: str = param("voltage", choices=("voltage", "torque"),
                            doc="u is the armature voltage (V) or the motor torque at the output (N m)")
    travel_min_rad: float = param(0.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                  doc="closed end stop (inelastic)")
    travel_max_rad: float = param(math.pi / 2.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                  doc="open end stop (inelastic)")
    initial_position_rad: float = param(0.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                        doc="angle at reset (at rest, bristles relaxed)")
    encoder_resolution_rad: float = param(0.0, lo=0.0, hi=1.0, unit="rad", doc="encoder count size (0 = ideal)")
    noise_std_rad: float = param(0.0, lo=0.0, hi=1.0, unit="rad", doc="Gaussian position noise (0 = off)")
    substeps: int = param(2, lo=1, hi=1000, doc="integration substeps per millisecond of simulated time")

    def check(self) -> None:
        lo, hi = np.asarray(self.travel_min_rad), np.asarray(self.travel_max_rad)
        if np.any(lo >= hi):
            raise ParameterError(
                f"EgrParams: travel_min_rad = {self.travel_min_rad!r} must be below travel_max_rad = "
                f"{self.travel_max_rad!r}"
            )
        q0 = np.asarray(self.initial_position_rad)
        if np.any((q0 < lo) | (q0 > hi)):
            raise ParameterError(
                f"EgrParams: initial_position_rad = {self.initial_position_rad!r} is outside the travel "
                f"[travel_min_rad, travel_max_rad] = [{self.travel_min_rad!r}, {self.travel_max_rad!r}]"
            )
        if np.any(np.asarray(self.coulomb_friction_nm) > np.asarray(self.static_friction_nm)):
            raise ParameterError(
                f"EgrParams: coulomb_friction_nm = {self.coulomb_friction_nm!r} exceeds static_friction_nm = "
                f"{self.static_friction_nm!r} (the Stribeck curve falls from T_s to T_c)"
            )

    # -- derived quantities (floats or (B,) arrays) ------------------------------
    def motor_constant_nm_per_a(self, temperature_c: Any = None) -> Any:
        """K_a(T) = K_em r (1 + beta (T - 20)) at the output shaft (N m/A)."""
        t = self.temperature_c if temperature_c is None else temperature_c
        return self.k_em_nm_per_a * self.gear_ratio * (1.0 + self.flux_tempco_per_k * (t - _T_REF_C))

    def resistance_ohm(self, temperature_c: Any = None) -> Any:
        """R(T) = R20 (1 + alpha (T - 20)) (ohm)."""
        t = self.temperature_c if temperature_c is None else temperature_c
        return self.resistance_20c_ohm * (1.0 + self.resistance_tempco_per_k * (t - _T_REF_C))


EGR_PARAM_SETS: dict[str, EgrParams] = {
    "recommended": EgrParams(),
    "table1_literal": EgrParams(inertia_kg_m2=9.65e-7, sigma1_nm_s_per_rad=53.0),
}
"""Named parameter sets: ``recommended`` (J_tot = J r^2, sigma1 = 53e-3) and ``table1_literal``
(the printed J_tot = 9.65e-7 kg m^2 and sigma1 = 53 N m s/rad; very stiff, same integrator)."""


def egr_params(name: str = "recommended", **overrides: Any) -> EgrParams:
    """A named parameter set (see :data:`EGR_PARAM_SETS`), optionally with fields changed."""
    if name not in EGR_PARAM_SETS:
        raise ParameterError(f"unknown EGR parameter set {name!r}; accepted: {', '.join(EGR_PARAM_SETS)}")
    base = EGR_PARAM_SETS[name]
    return replace(base, **overrides) if overrides else base


def _reduce(x: Any, how: str) -> float:
    """A float from a float or a batch array (min or max over the batch)."""
    arr = np.asarray(x, dtype=float)
    return float(arr.min() if how == "min" else arr.max())


class EgrNominalModel(NominalModel):
    """The EGR model a law may use: q'' = f(q, dq) + g u, friction and load left out.

    voltage mode (seed 001 eq. 4/5): ``f = -w_n^2 q - 2 zeta w_n dq - T_pc/J``,
    ``g = K w_n^2 = K_a/(R J)``, with ``2 zeta w_n = K_a^2/(R J)`` (back-EMF damping only).
    torque mode: ``f = -(K_spr q + T_pc + sigma2 dq)/J``, ``g = 1/J``.
    The pre-compression is a known constant and is included unless
    ``include_precompression`` is false. LuGre friction (T_c to T_s plus the bristle terms)
    and the external load are not in f: they are the disturbance the sliding-mode law must
    dominate. R and K_a are taken at the parameter set's ``temperature_c``.
    """

    n_joints = 1

    def __init__(self, params: EgrParams, input_mode: InputMode = "voltage", *,
                 include_precompression: bool = True,
                 temperature_range_c: tuple[float, float] = (20.0, 100.0)) -> None:
        if input_mode not in ("voltage", "torque"):
            raise ParameterError(f"EgrNominalModel: input_mode = {input_mode!r}; accepted: voltage, torque")
        self.params = params
        self.input_mode = input_mode
        self.include_precompression = include_precompression
        self.temperature_range_c = temperature_range_c
        p = params
        J = p.inertia_kg_m2
        self.k_a = p.motor_constant_nm_per_a()
        self.r_ohm = p.resistance_ohm()
        self.w_n2 = p.spring_nm_per_rad / J
        self.w_n_rad_s = self.w_n2**0.5
        pc = p.precompression_nm if include_precompression else 0.0
        if input_mode == "voltage":
            self.damping_per_s = self.k_a * self.k_a / (self.r_ohm * J)  # 2 zeta w_n
            self.gain = self.k_a / (self.r_ohm * J)  # K w_n^2
        else:
            self.damping_per_s = p.sigma2_nm_s_per_rad / J
            self.gain = 1.0 / J
        self.offset = pc / J

    @property
    def damping_ratio(self) -> Any:
        """zeta of the linear part (voltage mode: back-EMF; torque mode: sigma2)."""
        return self.damping_per_s / (2.0 * self.w_n_rad_s)

    @property
    def dc_gain_rad_per_unit(self) -> Any:
        """Static gain g / w_n^2 (rad/V in voltage mode: K = K_a/(K_spr R); rad/(N m) in torque mode)."""
        return self.gain / self.w_n2

    def drift(self, q: Vector, dq: Vector, ops: Ops) -> Vector:
        return (-self.w_n2 * q[0] - self.damping_per_s * dq[0] - self.offset,)

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector, ops: Ops) -> Vector:
        return (accel[0] / self.gain,)

    def gain_bounds(self) -> tuple[float, float]:
        """(Km, KM) of g over ``temperature_range_c`` (20 to 100 degC) and over a batch."""
        if self.input_mode == "torque":
            g = 1.0 / np.asarray(self.params.inertia_kg_m2, dtype=float)
            return float(g.min()), float(g.max())
        p = self.params
        values = [
            np.asarray(p.motor_constant_nm_per_a(t) / (p.resistance_ohm(t) * p.inertia_kg_m2), dtype=float)
            for t in self.temperature_range_c
        ]
        # g(T) = K_a (1 + beta dT) / (R20 (1 + alpha dT) J) is monotonic in T: the ends bound it.
        return float(min(v.min() for v in values)), float(max(v.max() for v in values))

    def torque_to_input(self, torque: Vector, dq: Vector, ops: Ops) -> Vector:
        """Voltage mode: V = R/K_a T + K_a w (the voltage that makes T at speed w); torque: identity."""
        if self.input_mode == "torque":
            return tuple(torque)
        return (self.r_ohm / self.k_a * torque[0] + self.k_a * dq[0],)


class EgrPlant(Plant):
    """The EGR valve actuator (one joint, ``valve``). See the module docstring for the model."""

    name = "egr"
    # the third derivative of theta reaches about 1e5 rad/s^3 on the benchmark's large steps
    # at 12 V: the differentiator constant the EGR laws were tuned with (docs/results.md)
    controller_defaults: ClassVar[dict[str, Any]] = {"diff_lipschitz": 1.0e5}
    params_type = EgrParams
    joint_names = ("valve",)
    controlled_joints = (0,)

    CONDITIONS = ("temperature_c", "load_torque_nm")

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        p = params if params is not None else EgrParams()
        if not isinstance(p, EgrParams):
            raise ParameterError(f"EgrPlant takes EgrParams, not {type(p).__name__}")
        _check_batch_shapes(p, batch)
        self._dt_cached = -1.0
        self._u_applied: Any = 0.0
        super().__init__(p, batch=batch, seed=seed)
        bind_kernels(self)
        self._derive()

    # -- parameters ---------------------------------------------------------------
    @property
    def p(self) -> EgrParams:
        return self.params  # type: ignore[return-value]

    def _derive(self) -> None:
        """Constants that do not depend on the step length (temperature, supply, stops)."""
        p = self.p
        self._voltage = p.input_mode == "voltage"
        self._supply_v = p.supply_v
        self._noisy = bool(np.any(np.asarray(p.noise_std_rad) > 0.0))
        self._quantized = bool(np.any(np.asarray(p.encoder_resolution_rad) > 0.0))
        self._k_a = p.motor_constant_nm_per_a()
        self._r = p.resistance_ohm()
        self._drive_gain = self._k_a / self._r  # N m per V at standstill
        self._stall_nm = self._drive_gain * p.supply_v
        self._emf_damping = self._k_a * self._k_a / self._r if p.input_mode == "voltage" else 0.0
        self._offset_nm = p.precompression_nm + p.load_torque_nm
        self._dt_cached = -1.0  # step constants depend on the damping: recompute

    def _step_constants(self, dt_s: float) -> None:
        p = self.p
        n = max(1, math.ceil(p.substeps * dt_s / _CONTROL_PERIOD_S - 1.0e-9))
        h = dt_s / n
        J = p.inertia_kg_m2
        self._n = n
        self._h = h
        self._j_h = J / h
        self._h_j = h / J
        self._k_h_half = 0.5 * p.spring_nm_per_rad * h
        self._damp = self._emf_damping + p.sigma2_nm_s_per_rad
        sig0_half = 0.5 * p.sigma0_nm_per_rad
        sig1_h = p.sigma1_nm_s_per_rad / h
        self._sig0_h = p.sigma0_nm_per_rad * h
        self._bristle = sig0_half + sig1_h
        self._c2 = sig0_half - sig1_h
        self._kd = self._k_h_half + self._damp
        self._dt_cached = dt_s

    def set_condition(self, name: str, value: float) -> None:
        """Change ``temperature_c`` (degC) or ``load_torque_nm`` (N m) at run time (validated)."""
        if name not in self.CONDITIONS:
            raise KeyError(f"{self.name}: no run-time condition {name!r}; accepted: {', '.join(self.CONDITIONS)}")
        new = replace(self.p, **{name: value})
        _check_batch_shapes(new, self.batch)
        self.params = new
        self._derive()

    # -- what the plant expects ---------------------------------------------------
    @property
    def input_mode(self) -> InputMode:
        return self.p.input_mode  # type: ignore[return-value]

    @property
    def input_names(self) -> tuple[str, ...]:
        return ("valve_voltage",) if self.input_mode == "voltage" else ("valve_torque",)

    @property
    def torque_limits(self) -> tuple[float, float]:
        """(lo, hi) motor torque at the output shaft (N m): stall torque +-K_a supply/R at the current
        temperature (the smallest over a batch)."""
        t = _reduce(self._stall_nm, "min")
        return -t, t

    @property
    def input_limits(self) -> tuple[float, float]:
        """Voltage mode: +-supply_v (V); torque mode: :attr:`torque_limits` (N m). Smallest over a batch."""
        if self.input_mode == "voltage":
            v = _reduce(self.p.supply_v, "min")
            return -v, v
        return self.torque_limits

    # -- state ----------------------------------------------------------------------
    def reset(self, state: Vector | None = None, t_s: float = 0.0) -> None:
        """Back to rest at ``initial_position_rad`` (or to ``state = (theta, omega, z)``) at ``t_s``."""
        ops = self.ops
        if state is None:
            state = (self.p.initial_position_rad, 0.0, 0.0)
        if len(state) != 3:
            raise ValueError(f"EgrPlant.reset: state has {len(state)} components; expected (theta, omega, z)")
        self._theta = ops.full(state[0]) if ops.is_batch else float(state[0])
        self._w = ops.full(state[1]) if ops.is_batch else float(state[1])
        self._z = ops.full(state[2]) if ops.is_batch else float(state[2])
        self._u_applied = ops.full(0.0)
        self.t_s = float(t_s)
        if self.batch is None:
            self._rng_scalar = random.Random(self.seed)
        else:
            self._rng_array = np.random.default_rng(self.seed)

    @property
    def state(self) -> Vector:
        """(theta (rad), omega (rad/s), z (rad, LuGre bristle deflection))."""
        return (self._theta, self._w, self._z)

    @kernel
    def step(self, u: Vector, dt_s: float) -> None:
        """Advance ``dt_s`` (s) holding ``u = (V,)`` or ``(T_m,)``, clamped to the supply."""
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s = {dt_s!r}: the step must be positive and finite")
        ops: Any = self.ops  # ScalarOps or ArrayOps: the same calls on floats or (B,) arrays
        raw: Any
        if ops.is_batch:
            raw = np.asarray(u[0], dtype=float)
            if not np.isfinite(raw).all():
                raise ValueError(f"EgrPlant.step: non-finite input {raw!r}")
        else:
            raw = float(u[0])
            if not math.isfinite(raw):
                raise ValueError(f"EgrPlant.step: non-finite input {raw!r}")
        if dt_s != self._dt_cached:
            self._step_constants(dt_s)
        if self._voltage:
            supply = self._supply_v
            applied = ops.clip(raw, -supply, supply)
            drive = self._drive_gain * applied
        else:
            applied = ops.clip(raw, -self._stall_nm, self._stall_nm)
            drive = applied
        self._u_applied = applied
        forcing = drive - self._offset_nm
        self._theta, self._w, self._z = self._integrate(self._theta, self._w, self._z, forcing)
        self.t_s += dt_s

    @kernel
    def _integrate(self, theta: Any, w: Any, z: Any, forcing: Any) -> tuple[Any, Any, Any]:
        """``self._n`` substeps of the scheme in the module docstring (one kernel, both backends:
        :func:`smc_plant_sim.backend.kernel` compiles its float variant).

        Per substep, with d = w1 - w0 and wb = w0 + tb d (the fitted velocity):
        ``J d/h = forcing - K (theta0 + theta1)/2 - damp wb - sigma0 (z0 + z1)/2 - sigma1 (z1 - z0)/h``,
        ``theta1 = theta0 + h wb``, ``z1 = Z0 + zd tb d``, where Z0 is the exact bristle update at
        constant w0 and zd its sensitivity to the velocity (see the module docstring).
        """
        ops: Any = self.ops
        p: EgrParams = self.params  # type: ignore[assignment]
        h, j_h, h_j, kd, damp = self._h, self._j_h, self._h_j, self._kd, self._damp
        sig0_h, bristle, c2 = self._sig0_h, self._bristle, self._c2
        K = p.spring_nm_per_rad
        t_c = p.coulomb_friction_nm
        d_ts = p.static_friction_nm - p.coulomb_friction_nm
        inv_ws = 1.0 / p.stribeck_velocity_rad_s
        th_min, th_max = p.travel_min_rad, p.travel_max_rad
        for _ in range(self._n):
            # bristle relaxation over the substep at the starting velocity: x = a h, a = sigma0 |w| / g(w)
            wr = w * inv_ws
            r2 = wr * wr
            stribeck = d_ts * ops.exp(-r2)
            g_inv = 1.0 / ops.maximum(t_c + stribeck, _G_FLOOR_NM)
            sg = sig0_h * g_inv
            neg_x = -ops.maximum(sg * abs(w), _X_FLOOR)
            em1 = ops.expm1(neg_x)  # E - 1, accurate down to x = 1e-300 (no series, no 0/0)
            e = 1.0 + em1
            phi = em1 / neg_x  # (1 - E)/x
            # d phi/dx = (E - phi)/x: its rounding error (about eps/x) enters below only times
            # dx/dw w, which is of order x, so the product stays at rounding level as x -> 0
            dphi = (phi - e) / neg_x
            pz = h * phi  # P = (1 - E)/a
            ez = e * z
            z_w0 = ez + w * pz  # Z0 = Z(w0): exact update for a constant velocity w0
            # dZ/dw at w0 (includes da/dw: in steady sliding it vanishes, friction does not act as damping)
            dxdw = sg * ops.sign(w) * (1.0 + 2.0 * r2 * stribeck * g_inv)
            dz = ops.maximum(pz + dxdw * (w * h * dphi - ez), 0.0)
            # exponentially fitted weight: 1/2 (midpoint) for light damping, -> 1 (backward Euler) when stiff
            q = (damp + bristle * ops.maximum(dz, pz)) * h_j
            qs = ops.maximum(q, _SERIES_BELOW)
            tb = ops.where(q < _SERIES_BELOW, 0.5 + q / 12.0, -1.0 / ops.expm1(-qs) - 1.0 / qs)
            # sigma0 (z + Z0)/2 + sigma1 (Z0 - z)/h = bristle Z0 + c2 z
            rhs = forcing - K * theta - kd * w - bristle * z_w0 - c2 * z
            base = j_h + tb * kd
            bt = bristle * tb
            d_lin = rhs / (base + bt * dz)
            # a reversal inside the substep invalidates the linearization: freeze the relaxation rate instead
            rev = w * (w + d_lin) < 0.0
            d = ops.where(rev, rhs / (base + bt * pz), d_lin)
            zd = ops.where(rev, pz, dz)
            th1 = theta + h * (w + tb * d)
            w1 = w + d
            # inelastic end stops: the angle is clamped, and a velocity that pushes further into the
            # stop (the same sign as the overshoot th1 - theta) is set to zero
            theta = ops.minimum(ops.maximum(th1, th_min), th_max)
            w1 = ops.where(w1 * (th1 - theta) > 0.0, 0.0, w1)
            z = z_w0 + zd * tb * (w1 - w)
            w = w1
        return theta, w, z

    # -- sensors ----------------------------------------------------------------------
    def motor_torque(self) -> Any:
        """The applied motor torque at the output shaft (N m) at the current state."""
        if self._voltage:
            return self._k_a * (self._u_applied - self._k_a * self._w) / self._r
        return self._u_applied

    @property
    def applied_input(self) -> Any:
        """The last input after clamping (V or N m)."""
        return self._u_applied

    def measure(self) -> Measurement:
        p: EgrParams = self.params  # type: ignore[assignment]
        theta: Any = self._theta
        if self.batch is None:
            if p.noise_std_rad > 0.0:
                theta = theta + self._rng_scalar.gauss(0.0, p.noise_std_rad)
            if p.encoder_resolution_rad > 0.0:
                count = p.encoder_resolution_rad
                theta = math.floor(theta / count + 0.5) * count
        else:
            if self._noisy:
                theta = theta + p.noise_std_rad * self._rng_array.standard_normal(self.batch)
            if self._quantized:
                res = np.asarray(p.encoder_resolution_rad, dtype=float)
                safe = np.where(res > 0.0, res, 1.0)
                theta = np.where(res > 0.0, np.floor(theta / safe + 0.5) * safe, theta)
        return Measurement(self.t_s, (theta,), (self._w,), (self.motor_torque(),))

    def nominal_model(self, input_mode: InputMode | None = None, params: ParamSet | None = None,
                      *, include_precompression: bool = True) -> EgrNominalModel:
        """The model of :class:`EgrNominalModel` in ``input_mode`` (default: the plant's), built
        from ``params`` (default: this plant's parameters, at its current temperature)."""
        mode = input_mode if input_mode is not None else self.input_mode
        model_params = params if params is not None else self.p
        if not isinstance(model_params, EgrParams):
            raise ParameterError(f"EgrPlant.nominal_model takes EgrParams, not {type(model_params).__name__}")
        return EgrNominalModel(model_params, mode, include_precompression=include_precompression)


def _check_batch_shapes(p: EgrParams, batch: int | None) -> None:
    """Arrays only in batch mode, and then of shape (B,)."""
    for spec in fields_of(EgrParams):
        value = getattr(p, spec.name)
        if isinstance(value, np.ndarray):
            if batch is None:
                raise ParameterError(f"EgrParams.{spec.name}: an array value needs a batch plant (batch=B)")
            if value.shape not in ((batch,), ()):
                raise ParameterError(
                    f"EgrParams.{spec.name}: array of shape {value.shape}; the batch needs ({batch},)"
                )
