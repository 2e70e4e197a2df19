"""Second-order sliding-mode laws of seed 001: twisting, super-twisting, quasi-continuous.

All three make a sliding variable s and its derivative s' vanish in finite time for

    s'' = phi(t, x) + gamma(t, x) v,   |phi| <= C,   0 < Km <= gamma <= KM,

where v is the law's output (``shared/notes/models.md`` section 4). What v acts on
depends on the surface and on whether the law has a nominal model (seed 001, section V;
the choices below are the project's and are repeated in ``docs/laws.md``):

* ``s1`` (s = e, relative degree 2 in u). The command is u = G^-1 (v - f(q, dq) + r'')
  with a model (``NominalModel.drift`` gives f, ``input_for_accel`` applies G^-1), so
  s'' = v + delta; without a model u = v (gains in command units, V or N m).
* ``s2`` (s = de + lambda e, relative degree 1). With a model the equivalent control
  u_eq = G^-1 (-f + r'' - lambda de) cancels the known part of s' = f + G u - r'' + lambda de.
  - super-twisting acts on u: u = u_eq + G^-1 (-k1 |s|^(1/2) sign s) + w with the
    integrator w' = G^-1 (-k2 sign s) kept in command units;
  - twisting and quasi-continuous act on du/dt: u = u_eq + x, x' = G^-1 v, so that
    s'' = v + (derivative of the residual disturbance). Without a model u_eq = 0 and
    G^-1 is the identity: the gains are in command units (V/s for twisting on s2).
  G^-1 is linear (the spine's ``input_for_accel`` inverts the input gain), so mapping
  an integrator's increment through it is exact for a constant gain; with a
  configuration-dependent gain (spherical motor) the integrator then holds input
  units, which is what an anti-windup needs anyway.

Discretization: the integrators are explicit Euler, integrated *before* the command
of the period is formed (u_k = u_eq,k + x_(k-1) + dt G^-1 v_k, as in the brief), so a
law's output reacts to the period's own measurement.

Anti-windup of the integrators (``antiwindup`` parameter):

* ``clamp`` (default): conditional integration (an increment that drives a saturated
  command further into saturation is undone) and the integrator is clamped to the
  actuator range [u_min, u_max]. Then |x| <= max(|u_min|, |u_max|) at every step,
  whatever the reference does. Clamping x rather than the whole command keeps the
  large transient proportional terms (k1 |s|^(1/2)) from winding x the other way.
* ``seed``: the literal rule of seed 001 (section IV.B): while the command is beyond its
  limits the integrator follows x' = -u (command units per second) instead of the law.
* ``none``: plain integration (for comparison; the integrator winds up).

Bumpless transfer: ``warm_start`` loads the integrator so that the first command of the
new law equals the command handed over (the base class's decaying offset is then zero).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from smc_control.kernels import (
    ANTIWINDUP_IDS,
    INTEGRATING,
    LP,
    LS,
    MODEL_LINEAR,
    MODEL_NONE,
    MODEL_SPHERICAL,
    REACHING,
    SURFACE_IDS,
    batch_inputs,
    kernel_rows,
    law_step,
    law_steps,
    law_steps_rows,
)
from smc_control.laws.base import Law, LawContext, LawOutput, check_period
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.plants.base import Vector
from smc_plant_sim.plants.spherical import SphericalNominalModel

__all__ = [
    "ANTIWINDUP_MODES",
    "QuasiContinuous",
    "QuasiContinuousParams",
    "SlidingModeLaw",
    "SuperTwisting",
    "SuperTwistingParams",
    "Twisting",
    "TwistingParams",
]

ANTIWINDUP_MODES = ("clamp", "seed", "none")


def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=6, threshold=8)
    return f"{value:g}"


# -- parameter sets ----------------------------------------------------------------------
@dataclass(frozen=True)
class TwistingParams(ParamSet):
    """Twisting v = -r1 sign(s) - r2 sign(s'), r1 > r2 > 0.

    Units of r1, r2 (those of s''): with a model rad/s^2 on s1 and rad/s^3 on s2;
    without a model V (or N m) on s1 and V/s (or N m/s) on s2. The defaults are for the
    EGR valve on s2 with its nominal model. Seed 001 writes the same law as
    -alpha_m sign(s) if s s' <= 0, -alpha_M sign(s) if s s' > 0, i.e. alpha_M = r1 + r2,
    alpha_m = r1 - r2 (see :meth:`from_alpha`); its Table 2 lists alpha_m = 1e6 above
    alpha_M = 5e5, which contradicts its own condition alpha_m < alpha_M: read swapped,
    it gives r1 = 7.5e5, r2 = 2.5e5.
    """

    r1: float = param(2.0e4, lo=0.0, hi=1.0e12, unit="rad/s^3 (s2, model)",
                      doc="gain of sign(s); units of s'': rad/s^2 on s1, rad/s^3 on s2 (command units without model)")
    r2: float = param(1.0e4, lo=0.0, hi=1.0e12, unit="rad/s^3 (s2, model)",
                      doc="gain of sign(s'), 0 < r2 < r1; same units as r1")
    antiwindup: str = param("clamp", choices=ANTIWINDUP_MODES, doc="integrator anti-windup on s2 (du/dt control)")

    def check(self) -> None:
        if np.any(np.asarray(self.r2) <= 0.0):
            raise ParameterError(f"TwistingParams: r2 = {_show(self.r2)} must be positive (0 < r2 < r1)")
        if np.any(np.asarray(self.r1) <= np.asarray(self.r2)):
            raise ParameterError(
                f"TwistingParams: r1 = {_show(self.r1)} must exceed r2 = {_show(self.r2)} (twisting needs r1 > r2 > 0)"
            )

    @classmethod
    def from_alpha(cls, alpha_m: Any, alpha_big_m: Any, **others: Any) -> TwistingParams:
        """The seed's form: alpha_m (gain when s s' <= 0) < alpha_M (when s s' > 0)."""
        if np.any(np.asarray(alpha_m) >= np.asarray(alpha_big_m)):
            raise ParameterError(
                f"TwistingParams.from_alpha: alpha_m = {_show(alpha_m)} must be below alpha_M = {_show(alpha_big_m)}"
            )
        return cls(r1=(alpha_big_m + alpha_m) / 2.0, r2=(alpha_big_m - alpha_m) / 2.0, **others)


@dataclass(frozen=True)
class SuperTwistingParams(ParamSet):
    """Super-twisting u = -k1 |s|^(1/2) sign(s) + w, w' = -k2 sign(s), on s2 only.

    With a model the law's output is an acceleration of s2 (k1 in (rad/s^2)/(rad/s)^(1/2),
    k2 in rad/s^3) mapped by G^-1; without a model k1 is in V/(rad/s)^(1/2), k2 in V/s.
    The defaults k1 = 300, k2 = 2e4 (k1 about 1.5 C^(1/2) and k2 about 1.1 C for C about
    1.8e4 rad/s^3) were tuned by the lead on the EGR benchmark on s2 with the nominal model
    and the EGR's differentiator constant ``diff_lipschitz`` = 1e5: about 60 ms on the large
    steps, well under 1 mrad of chattering, the same at 25 mN m of load and at 100 degC
    (docs/results.md). With ``diff_lipschitz`` = 2e4 they are too high (use k1 = 120,
    k2 = 7040 there). The worst-case
    bound of :func:`smc_control.gains.egr_disturbance_bounds` is about 1.4e5 rad/s^3; its
    gains (k1 about 730) destabilize the sampled loop (1 ms plus the differentiator's
    delay), so the defaults are a compromise, not a certificate. Seed 001's Table 2
    (alpha = 5, phi = 15) is in unstated units, most likely volts without a model.
    """

    k1: float = param(300.0, lo=0.0, hi=1.0e9, unit="(rad/s^2)/(rad/s)^0.5 (model)",
                      doc="gain of |s|^(1/2) sign(s) (the seed's phi); command units without model")
    k2: float = param(2.0e4, lo=0.0, hi=1.0e12, unit="rad/s^3 (model)",
                      doc="integral gain of sign(s) (the seed's alpha); command units per s without model")
    antiwindup: str = param("clamp", choices=ANTIWINDUP_MODES, doc="anti-windup of the integrator w")


@dataclass(frozen=True)
class QuasiContinuousParams(ParamSet):
    """Quasi-continuous v = -alpha (s' + beta |s|^(1/2) sign s) / (|s'| + beta |s|^(1/2)).

    alpha has the units of s'' (as the twisting gains); beta weighs s against s' (units
    of s' / |s|^(1/2)): the law drives the state onto s' = -beta |s|^(1/2) sign s, along
    which s vanishes in 2 |s0|^(1/2) / beta. Seed 001 uses beta = 1 (its eq. for the law
    has no beta) and alpha = 250 in unstated units; on s2 with lambda = 100 beta = 1 would
    take seconds to settle, so the default here is faster. 0/0 gives v = 0.
    """

    alpha: float = param(3.0e4, lo=0.0, hi=1.0e12, unit="rad/s^3 (s2, model)",
                         doc="gain; units of s'': rad/s^2 on s1, rad/s^3 on s2 (command units without model)")
    beta: float = param(150.0, lo=1.0e-9, hi=1.0e9, unit="(units of s')/(units of s)^0.5",
                        doc="weight of |s|^(1/2) against s' (the seed: 1)")
    antiwindup: str = param("clamp", choices=ANTIWINDUP_MODES, doc="integrator anti-windup on s2 (du/dt control)")


_INF = math.inf


# -- shared machinery --------------------------------------------------------------------
class SlidingModeLaw(Law):
    """A law as sliding variable + reaching law + model compensation, one compiled kernel call per period
    (:func:`smc_control.kernels.law_step` for one joint, :func:`smc_control.kernels.law_steps` for joints coupled
    through the model; a batch: one call per scenario).

    Subclasses set ``reaching`` (a key of :data:`smc_control.kernels.REACHING`), :meth:`reaching_gains` and, for the
    adaptive laws, :meth:`adaptive_constants`, :meth:`_reset_states` and the names of the gains they report.
    """

    reaching: ClassVar[str]
    """The reaching law's kernel (a key of :data:`smc_control.kernels.REACHING`)."""
    acts_on_rate: ClassVar[bool] = False
    """The law's output v drives s'' (twisting, quasi-continuous): on u for s1, on du/dt (an integrator) for s2."""
    uses_model: ClassVar[bool] = True
    """Whether the law compensates the nominal model (when it has one)."""
    reported: ClassVar[tuple[str, ...]] = ()
    """Names of the adapted gains the kernel reports (its last two outputs), per joint."""
    transfer_column = LS.OFFSET
    _gains: dict[str, Vector]

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        model = context.model if self.uses_model else None
        if model is not None and getattr(model, "linear_coefficients", None) is None and not isinstance(
                model, SphericalNominalModel):
            raise ParameterError(f"law {self.name} cannot control a plant with the nominal model {type(model).__name__}"
                                 " (the law kernels compensate a linear model or the spherical motor's)")
        self._model = model
        super().__init__(params, context=context, batch=batch)
        cfg = context.config
        self._s2 = cfg.surface == "s2"
        self.uses_integrator = REACHING[self.reaching] in INTEGRATING or (self.acts_on_rate and self._s2)
        self._apply_params()

    def _apply_params(self) -> None:
        n = self.context.n_joints
        self._gains = {name: (value,) * n for name, value in self.reported_gains().items()}
        self._p = self.kernel_params()
        self._single = n == 1 and self._model_id() != MODEL_SPHERICAL
        self._fast = self._single and self.batch is None
        self._out = np.zeros((n, 6))
        self._q = np.zeros(n)
        self._ref = np.zeros((n, 3))

    def reset(self) -> None:
        n = self.context.n_joints
        self._st = np.zeros((n, LS.N) if self.batch is None else (self.batch, n, LS.N))
        self._row0 = self._st[0]  # the single joint's row, as the 1 kHz path passes it
        self._reset_states()

    def _reset_states(self) -> None:
        """Initial values of the law's own states (adapted gains) in ``_st``."""

    @property
    def integrator(self) -> Vector:
        """The integrator state per joint (command units): w of super-twisting, x on s2."""
        return tuple(self._state(j, LS.X) for j in range(self.context.n_joints))

    def warm_start(self, command: Vector, estimates: list[tuple[Any, ...]] | None = None) -> None:
        super().warm_start(command, estimates)
        if self.uses_integrator:  # the integrator takes the command over: base + x equals the command handed over
            self._st[..., LS.LOAD] = 1.0

    # -- the kernel's parameters ----------------------------------------------------------
    def reaching_gains(self) -> tuple[Any, Any, Any]:
        """(g1, g2, g3) of :func:`smc_control.kernels.reach` for this law's gains."""
        return 0.0, 0.0, 0.0

    def reported_gains(self) -> dict[str, Any]:
        """The fixed gains the law reports (``LawOutput.gains``)."""
        return {}

    def adaptive_constants(self) -> tuple[Any, ...]:
        """The adaptive laws' constants (``LP.A`` onwards, see :func:`smc_control.kernels.adapt`)."""
        return ()

    def _model_id(self) -> int:
        if self._model is None:
            return MODEL_NONE
        return MODEL_SPHERICAL if isinstance(self._model, SphericalNominalModel) else MODEL_LINEAR

    def kernel_params(self) -> np.ndarray:
        """The parameter vector of the law's kernel ((LP.N,), or (B, LP.N) for a batch)."""
        cfg = self.context.config
        model = self._model
        g1, g2, g3 = self.reaching_gains()
        cols: dict[int, Any] = {LP.SURFACE: SURFACE_IDS[cfg.surface], LP.LAM: cfg.lambda_per_s,
                                LP.REACH: REACHING[self.reaching], LP.G1: g1, LP.G2: g2, LP.G3: g3,
                                LP.ORDER: self.diff_order, LP.MODEL: self._model_id(), LP.GAIN: 1.0,
                                LP.LO: self.context.u_min, LP.HI: self.context.u_max,
                                LP.AW: ANTIWINDUP_IDS[getattr(self.params, "antiwindup", "clamp")],
                                LP.TAU: cfg.transfer_tau_s, LP.RD2: float(self.acts_on_rate)}
        cols.update({LP.DG + i: g for i, g in enumerate(self.diff_gains)})
        if isinstance(model, SphericalNominalModel):
            cols.update({LP.I_A: model.i_a, LP.I_Z: model.i_z, LP.C_V: model.damping, LP.COS2: model.cos2_floor})
        elif model is not None:
            cols[LP.WN2], cols[LP.DAMP], cols[LP.OFF], cols[LP.GAIN] = model.linear_coefficients()  # type: ignore
        cols.update({LP.A + i: v for i, v in enumerate(self.adaptive_constants())})
        return kernel_rows(cols, LP.N, self.batch)

    def loop_params(self) -> np.ndarray | None:
        """The parameter vector when the law can run inside a compiled closed loop (one joint, a linear or no
        model: :func:`smc_control.closed_loop.egr_loops`), else None."""
        return self._p if self._single else None

    def kernel_state(self) -> np.ndarray:
        """The single joint's state row ((LS.N,), or (B, LS.N) for a batch): a contiguous copy."""
        return np.ascontiguousarray(self._st[..., 0, :])

    def load_kernel_state(self, st: np.ndarray) -> None:
        """Take back the state a compiled loop left in ``st`` (see :meth:`kernel_state`)."""
        self._st[..., 0, :] = st

    # -- one period -------------------------------------------------------------------------
    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        if not 0.0 < dt_s < _INF:
            check_period(dt_s)
        if self._fast:  # the 1 kHz path of the single-joint plants: floats in and out
            r = reference[0]
            nr = len(r)
            cmd, s, ds, sat, ga, gb = law_step(self._row0, self._p, float(position[self._joint0]), r[0],
                                               r[1] if nr > 1 else 0.0, r[2] if nr > 2 else 0.0, dt_s)
            return LawOutput((cmd,), (s,), (ds,), (sat,), self._report(((ga, gb),)) if self.reported else self._gains)
        joints = self.context.joints or ()
        if self.batch is not None:
            q, ref = batch_inputs(self.batch, position, joints, reference, 3)
            out = np.empty((self.batch, len(joints), 6))
            law_steps_rows(self._st, self._p, q, ref, dt_s, out)
            per = out.transpose(2, 1, 0)  # (6, n, B)
            return LawOutput(tuple(per[0]), tuple(per[1]), tuple(per[2]), tuple(per[3] > 0.0),
                             self._report(list(zip(per[4], per[5], strict=True))))
        qb, rb, ob = self._q, self._ref, self._out
        for i, j in enumerate(joints):
            qb[i] = position[j]
            r = reference[i]
            rb[i] = r[:3] if len(r) >= 3 else (*r, 0.0, 0.0)[:3]
        law_steps(self._st, self._p, qb, rb, dt_s, ob)
        sat = ob[:, 3].tolist()
        return LawOutput(tuple(ob[:, 0].tolist()), tuple(ob[:, 1].tolist()), tuple(ob[:, 2].tolist()),
                         tuple(x > 0.0 for x in sat),
                         self._report(list(zip(ob[:, 4].tolist(), ob[:, 5].tolist(), strict=True)))
                         if self.reported else self._gains)

    def _report(self, adapted: Sequence[tuple[Any, Any]]) -> dict[str, Vector]:
        """The gains to report: the fixed ones, or the adapted ones per joint (the kernel's last two outputs)."""
        if not self.reported:
            return self._gains
        return {name: tuple(pair[i] for pair in adapted) for i, name in enumerate(self.reported)}


# -- the laws ----------------------------------------------------------------------------
class Twisting(SlidingModeLaw):
    """Twisting algorithm v = -r1 sign(s) - r2 sign(s') (seed 001 section IV.B.1).

    Converges in finite time if (r1 - r2) Km > C and (r1 + r2) Km - C > (r1 - r2) KM + C
    (check with :func:`smc_control.gains.check_twisting`). Needs s' from the
    differentiator. With sampling period tau the accuracy is |s| = O(tau^2), |s'| = O(tau).
    """

    name = "twisting"
    reaching = "twisting"
    acts_on_rate = True
    # on s1 the gains act on u (rad/s^2 through the model): tuned on the EGR benchmark (docs/results.md)
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {"s1": {"r1": 300.0, "r2": 150.0}}
    params_type = TwistingParams
    params: TwistingParams

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self.params.r1, self.params.r2, 0.0

    def reported_gains(self) -> dict[str, Any]:
        return {"r1": self.params.r1, "r2": self.params.r2}


class QuasiContinuous(SlidingModeLaw):
    """Quasi-continuous 2-SMC v = -alpha (s' + beta |s|^(1/2) sign s) / (|s'| + beta |s|^(1/2)).

    Continuous everywhere except at s = s' = 0 (where v = 0 is taken); |v| <= alpha. No
    convergence condition is published; alpha Km > C is the natural heuristic (the law
    must at least dominate the disturbance).
    """

    name = "quasi_continuous"
    reaching = "quasi_continuous"
    acts_on_rate = True
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {"s1": {"alpha": 400.0, "beta": 10.0}}
    params_type = QuasiContinuousParams
    params: QuasiContinuousParams

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self.params.alpha, self.params.beta, 0.0

    def reported_gains(self) -> dict[str, Any]:
        return {"alpha": self.params.alpha, "beta": self.params.beta}


class SuperTwisting(SlidingModeLaw):
    """Super-twisting on s2 (relative degree 1): u = u_eq + G^-1(-k1 |s|^(1/2) sign s) + w,
    w' = G^-1(-k2 sign s) (seed 001 section IV.B.2, seed 000 eq. 29).

    Standard gains k1 = 1.5 C^(1/2), k2 = 1.1 C for |phi'| <= C and a unit input gain;
    Levant's sufficient condition for gain bounds: k2 > C/Km and
    k1^2 >= 4 C KM (k2 + C) / (Km^2 (Km k2 - C)) (see :mod:`smc_control.gains`). Only s is
    used (no differentiated s'), which is why it has the least chattering on S2.
    """

    name = "super_twisting"
    reaching = "super_twisting"
    params_type = SuperTwistingParams
    surfaces = ("s2",)
    params: SuperTwistingParams

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self.params.k1, self.params.k2, 0.0

    def reported_gains(self) -> dict[str, Any]:
        return {"k1": self.params.k1, "k2": self.params.k2}
