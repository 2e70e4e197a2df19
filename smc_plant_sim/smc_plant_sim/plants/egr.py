"""EGR / swirl valve actuator: DC motor, gear, return spring with pre-compression, LuGre friction.

Seed 001 (Table 1), as read in the project's checked notes on the seeds (shared/notes/models.md, section 1). State
``(theta, omega, z)``: output-shaft angle (rad), its rate (rad/s) and the LuGre bristle
deflection (rad). Everything is written at the output shaft::

    J_tot * domega/dt = T_m - K_spr*theta - T_pc - T_f - T_load
    T_m = K_a * (V - K_a*omega) / R(T)          voltage mode, inductance neglected
    T_m = u                                     torque mode (ideal current-controlled drive)
    T_f = sigma0*z + sigma1*dz/dt + sigma2*omega
    dz/dt = omega - sigma0*|omega|*z / g(omega),  g(omega) = T_b + T_c + (T_s - T_c)*exp(-(omega/omega_s)^2)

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
* The hysteresis brake of the paper's load test (``brake_torque_nm`` = T_b, 25e-3 N m there) is a friction: it
  opposes the velocity with T_b when the valve moves and, at rest, holds it against up to T_b of other torque.
  It adds T_b to the LuGre levels (both T_c and T_s), so it acts through the same bristles: in steady sliding
  the friction is ``(g(omega) + T_b) sign(omega)``, at rest the valve breaks away at ``T_s + T_b``, and the
  brake's pre-sliding stiffness is sigma0 (a hysteresis brake is Dahl-like: elastic up to its torque, then it
  slips). It needs ``sigma0 > 0``. ``load_torque_nm`` stays a constant external torque (towards closed).
* Pre-compression ``T_pc`` is a constant torque towards closed (it does not change sign with
  the angle: the spring is mounted pre-loaded and the valve never crosses its rest stop).
* End stops at ``travel_min_rad``/``travel_max_rad`` (0 and pi/2 by default) are inelastic:
  the angle is clamped and the velocity towards the stop is set to zero (no bounce, no
  contact compliance). The bristle state is kept, so friction resumes from it.
* Sensor: ``measure()`` reads the angle through :class:`smc_plant_sim.sensor.Sensor` (encoder counts per
  revolution, seeded Gaussian noise, a delay in samples; the ideal sensor by default). The parameter set
  ``bench`` is the default set with seed 001's test-bench encoder (12 bits,
  :data:`smc_plant_sim.sensor.BENCH_COUNTS_PER_REV`). Velocity is the simulator's true velocity (laws use the
  differentiator on position, not this value); effort is the applied motor torque at the output shaft (N m).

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
components are ``(B,)`` arrays; the compiled kernel :func:`smc_plant_sim.kernels.egr.egr_step` serves
both (one row of state and of constants per scenario).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, fields_of, param, replace
from smc_plant_sim.kernels import egr as k
from smc_plant_sim.plants.base import InputMode, LinearModel, Measurement, Plant, Vector
from smc_plant_sim.sensor import BENCH_COUNTS_PER_REV, Sensor, SensorParams

__all__ = [
    "EGR_PARAM_SETS",
    "EgrNominalModel",
    "EgrParams",
    "EgrPlant",
]

_T_REF_C = 20.0
"""Reference temperature of R20 and of the flux coefficient (degC)."""
_CONTROL_PERIOD_S = 1.0e-3
"""``substeps`` counts substeps per this much simulated time."""


@dataclass(frozen=True)
class EgrParams(SensorParams):
    """EGR valve actuator parameters, SI units at the output shaft (seed 001, Table 1), and its angle sensor's
    (:class:`smc_plant_sim.sensor.SensorParams`)."""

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
                                  doc="external load torque T_load (constant, towards closed when positive)")
    brake_torque_nm: float = param(0.0, lo=0.0, hi=10.0, unit="N m",
                                   doc="hysteresis brake T_b: opposes the motion, holds up to T_b at rest "
                                       "(seed 001's test applied 25e-3)")
    supply_v: float = param(12.0, lo=0.1, hi=1.0e3, unit="V", doc="supply voltage: the input clamp")
    input_mode: str = param("voltage", choices=("voltage", "torque"),
                            doc="u is the armature voltage (V) or the motor torque at the output (N m)")
    travel_min_rad: float = param(0.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                  doc="closed end stop (inelastic)")
    travel_max_rad: float = param(math.pi / 2.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                  doc="open end stop (inelastic)")
    initial_position_rad: float = param(0.0, lo=-2.0 * math.pi, hi=2.0 * math.pi, unit="rad",
                                        doc="angle at reset (at rest, bristles relaxed)")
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
        if np.any((np.asarray(self.brake_torque_nm) > 0.0) & (np.asarray(self.sigma0_nm_per_rad) <= 0.0)):
            raise ParameterError(
                f"EgrParams: brake_torque_nm = {self.brake_torque_nm!r} needs sigma0_nm_per_rad > 0 (the brake holds "
                f"through the LuGre bristles), got {self.sigma0_nm_per_rad!r}"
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
    "bench": EgrParams(encoder_counts_per_rev=BENCH_COUNTS_PER_REV),
}
"""Named parameter sets: ``recommended`` (J_tot = J r^2, sigma1 = 53e-3, the ideal sensor), ``table1_literal``
(the printed J_tot = 9.65e-7 kg m^2 and sigma1 = 53 N m s/rad; very stiff, same integrator) and ``bench``
(``recommended`` read through seed 001's test-bench encoder: 4096 counts a revolution, docs/sensor.md)."""


def _reduce(x: Any, how: str) -> float:
    """A float from a float or a batch array (min or max over the batch)."""
    arr = np.asarray(x, dtype=float)
    return float(arr.min() if how == "min" else arr.max())


class EgrNominalModel(LinearModel):
    """The EGR model a law may use: q'' = f(q, dq) + g u, friction and load left out.

    voltage mode (seed 001 eq. 4/5): ``f = -w_n^2 q - 2 zeta w_n dq - T_pc/J``,
    ``g = K w_n^2 = K_a/(R J)``, with ``2 zeta w_n = K_a^2/(R J)`` (back-EMF damping only).
    torque mode: ``f = -(K_spr q + T_pc + sigma2 dq)/J``, ``g = 1/J``.
    The pre-compression is a known constant and is included unless
    ``include_precompression`` is false. LuGre friction (T_c to T_s plus the bristle terms),
    the brake and the external load are not in f: they are the disturbance the sliding-mode law must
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

    def torque_to_input(self, torque: Vector, dq: Vector) -> Vector:
        """Voltage mode: V = R/K_a T + K_a w (the voltage that makes T at speed w); torque: identity."""
        if self.input_mode == "torque":
            return tuple(torque)
        return (self.r_ohm / self.k_a * torque[0] + self.k_a * dq[0],)


class EgrPlant(Plant):
    """The EGR valve actuator (one joint, ``valve``). See the module docstring for the model.

    The step is the compiled kernel :func:`smc_plant_sim.kernels.egr.egr_step` on the state vector
    ``(theta, omega, z, u_applied)`` (one row per scenario in a batch) and the constants of
    :meth:`constants`; the offline simulator's compiled loop calls the same kernel."""

    name = "egr"
    # the third derivative of theta reaches about 1e5 rad/s^3 on the benchmark's large steps
    # at 12 V: the differentiator constant the EGR laws were tuned with (docs/results.md)
    controller_defaults: ClassVar[dict[str, Any]] = {"diff_lipschitz": 1.0e5}
    params_type = EgrParams
    joint_names = ("valve",)
    controlled_joints = (0,)

    CONDITIONS = ("temperature_c", "load_torque_nm", "brake_torque_nm")

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        p = params if params is not None else EgrParams()
        if not isinstance(p, EgrParams):
            raise ParameterError(f"EgrPlant takes EgrParams, not {type(p).__name__}")
        _check_batch_shapes(p, batch)
        self._dt_cached = -1.0
        self.sensor = Sensor(p, batch=batch, seed=seed)
        super().__init__(p, batch=batch, seed=seed)
        self._derive()

    # -- parameters ---------------------------------------------------------------
    @property
    def p(self) -> EgrParams:
        return self.params  # type: ignore[return-value]

    def _derive(self) -> None:
        """Constants that do not depend on the step length (temperature, supply, stops)."""
        p = self.p
        self._voltage = p.input_mode == "voltage"
        # noise or delay: the reading needs the sensor object (the compiled closed loop only quantizes)
        self._noisy = not self.sensor.compiled
        self._k_a = p.motor_constant_nm_per_a()
        self._r = p.resistance_ohm()
        self._stall_nm = self._k_a / self._r * p.supply_v
        self._dt_cached = -1.0  # the step constants depend on these: recompute

    def constants(self, dt_s: float) -> np.ndarray:
        """The kernel's constants for a period ``dt_s``: (EGR_NC,) for one plant, (B, EGR_NC) for a batch
        (layout: the ``E_*`` indices of :mod:`smc_plant_sim.kernels.egr`)."""
        p = self.p
        emf = self._k_a * self._k_a / self._r if self._voltage else 0.0
        cols = {
            k.E_DAMP: emf + p.sigma2_nm_s_per_rad, k.E_K: p.spring_nm_per_rad,
            k.E_TC: p.coulomb_friction_nm + p.brake_torque_nm,
            k.E_DTS: p.static_friction_nm - p.coulomb_friction_nm, k.E_INV_WS: 1.0 / p.stribeck_velocity_rad_s,
            k.E_TH_MIN: p.travel_min_rad, k.E_TH_MAX: p.travel_max_rad, k.E_VOLTAGE: float(self._voltage),
            k.E_LIMIT: p.supply_v if self._voltage else self._stall_nm, k.E_DRIVE: self._k_a / self._r,
            k.E_OFFSET: p.precompression_nm + p.load_torque_nm, k.E_RES: self.sensor.res,
            k.E_K_A: self._k_a, k.E_R: self._r,
        }
        shape = () if self.batch is None else (self.batch,)
        c = np.empty((*shape, k.EGR_NC))
        for i, value in cols.items():
            c[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        for i, value in self._step_columns(dt_s, c[..., k.E_DAMP]).items():
            c[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        return c

    def _step_columns(self, dt_s: float, damp: Any) -> dict[int, Any]:
        """The constants that depend on the period: the substeps and their length h. The nodes step by the time
        between events (a tick, a command's arrival), a different ``dt_s`` nearly every call: these are all that
        is recomputed then (floats for one plant)."""
        p = self.p
        wanted = p.substeps * dt_s / _CONTROL_PERIOD_S - 1.0e-9
        n = np.maximum(1.0, np.ceil(wanted)) if self.batch is not None else max(1.0, float(math.ceil(wanted)))
        h = dt_s / n
        J = p.inertia_kg_m2
        sig0_half = 0.5 * p.sigma0_nm_per_rad
        sig1_h = p.sigma1_nm_s_per_rad / h
        return {k.E_N: n, k.E_H: h, k.E_J_H: J / h, k.E_H_J: h / J, k.E_KD: 0.5 * p.spring_nm_per_rad * h + damp,
                k.E_SIG0_H: p.sigma0_nm_per_rad * h, k.E_BRISTLE: sig0_half + sig1_h, k.E_C2: sig0_half - sig1_h}

    def set_condition(self, name: str, value: float) -> None:
        """Change ``temperature_c`` (degC), ``load_torque_nm`` or ``brake_torque_nm`` (N m) at run time (validated)."""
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
        if state is None:
            state = (self.p.initial_position_rad, 0.0, 0.0)
        if len(state) != 3:
            raise ValueError(f"EgrPlant.reset: state has {len(state)} components; expected (theta, omega, z)")
        shape = () if self.batch is None else (self.batch,)
        x = np.zeros((*shape, 4))
        for i in range(3):
            x[..., i] = np.broadcast_to(np.asarray(state[i], dtype=float), shape)
        self._x = x
        self.t_s = float(t_s)
        self.sensor.reset()

    @property
    def state(self) -> Vector:
        """(theta (rad), omega (rad/s), z (rad, LuGre bristle deflection))."""
        x = self._x
        if self.batch is None:
            return (float(x[0]), float(x[1]), float(x[2]))
        return (x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy())  # the kernel moves x on in place

    @property
    def state_vector(self) -> np.ndarray:
        """The kernel's state ``(theta, omega, z, u_applied)`` ((4,), or (B, 4) for a batch): the array itself."""
        return self._x

    def step(self, u: Vector, dt_s: float) -> None:
        """Advance ``dt_s`` (s) holding ``u = (V,)`` or ``(T_m,)``, clamped to the supply."""
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s = {dt_s!r}: the step must be positive and finite")
        if dt_s != self._dt_cached:
            if self._dt_cached < 0.0 or self.batch is not None:
                self._c = self.constants(dt_s)
            else:   # one plant, a new period: only the period's constants
                c = self._c
                for i, value in self._step_columns(dt_s, float(c[k.E_DAMP])).items():
                    c[i] = value
            self._dt_cached = dt_s
        if self.batch is None:
            raw = float(u[0])
            if not math.isfinite(raw):
                raise ValueError(f"EgrPlant.step: non-finite input {raw!r}")
            k.egr_step(self._x, raw, self._c)
        else:
            arr = np.broadcast_to(np.asarray(u[0], dtype=float), (self.batch,))
            if not np.isfinite(arr).all():
                raise ValueError(f"EgrPlant.step: non-finite input {arr!r}")
            k.egr_step_rows(self._x, np.ascontiguousarray(arr), self._c)
        self.t_s += dt_s

    # -- sensors ----------------------------------------------------------------------
    def motor_torque(self) -> Any:
        """The applied motor torque at the output shaft (N m) at the current state."""
        u, w = self.applied_input, self.state[1]
        if self._voltage:
            return self._k_a * (u - self._k_a * w) / self._r
        return u

    @property
    def applied_input(self) -> Any:
        """The last input after clamping (V or N m)."""
        return float(self._x[3]) if self.batch is None else self._x[:, 3].copy()

    def measure(self) -> Measurement:
        """The angle as the sensor reads it (:class:`smc_plant_sim.sensor.Sensor`), the true velocity, the motor
        torque. One call is one sample of the sensor (its noise and delay line advance)."""
        theta, w, _ = self.state
        return Measurement(self.t_s, self.sensor.read((theta,)), (w,), (self.motor_torque(),))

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
