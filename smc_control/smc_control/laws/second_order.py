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

from smc_control.kernels import ANTIWINDUP_IDS, LP, LS, REACHING, SURFACE_IDS, kernel_rows, law_step
from smc_control.laws.base import Law, LawContext, LawOutput, StepData
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.plants.base import Vector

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
_TINY = 1.0e-300
"""Floor of the quasi-continuous denominator: |numerator| <= denominator, so any positive
floor turns 0/0 into 0 and leaves every other value unchanged."""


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


# -- shared machinery --------------------------------------------------------------------
class SlidingModeLaw(Law):
    """Shared by the sliding-mode laws: the model mapping, the integrators, anti-windup.

    Subclasses implement :meth:`_configure` (constants from ``self.params``: called at
    construction and on every ``set_params``, so gain changes keep the states) and
    ``_control``. Integrator states ``self._x`` are per joint, in command units.
    """

    uses_integrator: ClassVar[bool] = False
    reaching: ClassVar[str | None] = None
    """The reaching law's kernel (a key of :data:`smc_control.kernels.REACHING`), None: no kernel."""
    _gains: dict[str, Vector]

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        super().__init__(params, context=context, batch=batch)
        cfg = context.config
        self._lambda = cfg.lambda_per_s
        self._s2 = cfg.surface == "s2"
        self._lo = context.u_min
        self._hi = context.u_max
        self._joint_range = range(context.n_joints)
        self._apply_params()
        # one scenario on a law with a kernel: every period is one call of the compiled law_step (the nodes'
        # path and the offline loop's); the differentiator's estimates are copied back after each call
        self._kp = self.kernel_params() if batch is None else None
        if self._kp is not None:
            self._kst = self._state_from_fields()
            self.step = self._kernel_step  # type: ignore[method-assign]

    def _apply_params(self) -> None:
        self._aw_mode = getattr(self.params, "antiwindup", "clamp")
        self._configure()

    def _configure(self) -> None:
        """Precompute constants from ``self.params``."""

    def set_params(self, params: ParamSet) -> None:
        super().set_params(params)
        self._apply_params()
        if self._kp is not None:
            self._kp = self.kernel_params()

    def _kernel_step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...],
                     dt_s: float) -> LawOutput:
        """:meth:`Law.step` as one call of :func:`smc_control.kernels.law_step`."""
        if not dt_s > 0.0 or dt_s == math.inf:
            raise ValueError(f"dt_s = {dt_s!r}: the control period must be positive and finite")
        r = reference[0]
        nr = len(r)
        st = self._kst
        cmd, s, ds, sat = law_step(st, self._kp, float(position[self._joint0]), r[0], r[1] if nr > 1 else 0.0,
                                   r[2] if nr > 2 else 0.0, dt_s)
        d = self.diffs[0]
        d.z = st[:3].tolist()
        d.initialized = True
        self._u_prev = (cmd,)
        return LawOutput((cmd,), (s,), (ds,), (sat,), self._gains)

    def _sync(self) -> None:
        """The kernel's states into the object's fields (before they are read or changed)."""
        if self._kp is not None:
            self.load_kernel_state(self._kst)

    def reset(self) -> None:
        super().reset()
        if getattr(self, "_kp", None) is not None:
            self._kst = self._state_from_fields()

    def _reset_law(self) -> None:
        zero = self.ops.full(0.0)
        n = self.context.n_joints
        self._x: list[Any] = [zero] * n
        self._inc: list[Any] = [zero] * n
        self._load_pending = False

    def warm_start(self, command: Vector, estimates: list[tuple[Any, ...]] | None = None) -> None:
        self._sync()
        super().warm_start(command, estimates)
        self._load_pending = self.uses_integrator
        if self._kp is not None:
            self._kst = self._state_from_fields()

    @property
    def integrator(self) -> Vector:
        """The integrator state per joint (command units): w of super-twisting, x on s2."""
        self._sync()
        return tuple(self._x)

    # -- the compiled kernel (smc_control.kernels.law_step) ---------------------------------
    def reaching_gains(self) -> tuple[Any, Any, Any]:
        """(g1, g2, g3) of :func:`smc_control.kernels.reach` for this law's gains."""
        raise NotImplementedError

    def kernel_params(self) -> Any:
        model = self.context.model
        coeffs = getattr(model, "linear_coefficients", None)
        if self.reaching is None or self.context.n_joints != 1 or self.diffs[0].order != 2 or (
                model is not None and coeffs is None):
            return None
        cfg = self.context.config
        wn2, damp, off, gain = coeffs() if coeffs is not None else (0.0, 0.0, 0.0, 1.0)
        g1, g2, g3 = self.reaching_gains()
        dg = self.diffs[0]._gains
        cols = {LP.SURFACE: SURFACE_IDS[cfg.surface], LP.LAM: self._lambda, LP.REACH: REACHING[self.reaching],
                LP.G1: g1, LP.G2: g2, LP.G3: g3, LP.DG0: dg[0], LP.DG1: dg[1], LP.DG2: dg[2],
                LP.HAS_MODEL: float(model is not None), LP.WN2: wn2, LP.DAMP: damp, LP.OFF: off, LP.GAIN: gain,
                LP.LO: self._lo, LP.HI: self._hi, LP.AW: ANTIWINDUP_IDS[self._aw_mode],
                LP.TAU: cfg.transfer_tau_s, LP.RD2: float(isinstance(self, _RelativeDegreeTwoLaw))}
        return kernel_rows(cols, LP.N, self.batch)

    def kernel_state(self) -> np.ndarray:
        """The law's states in the layout of :class:`smc_control.kernels.LS` ((LS.N,) or (B, LS.N)): a copy."""
        if getattr(self, "_kp", None) is not None:
            return self._kst.copy()
        return self._state_from_fields()

    def _state_from_fields(self) -> np.ndarray:
        d = self.diffs[0]
        z = d.z if d.initialized else [0.0, 0.0, 0.0]
        cols = {LS.Z0: z[0], LS.Z1: z[1], LS.Z2: z[2], LS.INIT: float(d.initialized), LS.X: self._x[0],
                LS.INC: self._inc[0], LS.OFFSET: self._offset[0], LS.U_PREV: self._u_prev[0],
                LS.TRANSFER: float(self._pending_transfer), LS.LOAD: float(self._load_pending)}
        return kernel_rows(cols, LS.N, self.batch)

    def load_kernel_state(self, st: np.ndarray) -> None:
        """Take back the states a kernel run left in ``st`` (see :meth:`kernel_state`)."""
        def col(i: int) -> Any:
            return float(st[i]) if self.batch is None else st[:, i].copy()
        d = self.diffs[0]
        d.z = [col(LS.Z0), col(LS.Z1), col(LS.Z2)]
        d.initialized = bool(np.all(st[..., LS.INIT] > 0.0))
        self._x[0], self._inc[0], self._offset[0] = col(LS.X), col(LS.INC), col(LS.OFFSET)
        self._u_prev = (col(LS.U_PREV),)
        self._pending_transfer = bool(np.any(st[..., LS.TRANSFER] > 0.0))
        self._load_pending = bool(np.any(st[..., LS.LOAD] > 0.0))
        if self._kp is not None and st is not self._kst:
            self._kst = st.copy()

    # -- model mapping ------------------------------------------------------------------
    def _equivalent_accel(self, data: StepData) -> list[Any]:
        """The known part to cancel, per joint: -f + r'' (s1) or -f + r'' - lambda de (s2)."""
        model = self.context.model
        assert model is not None
        f = model.drift(data.q, data.dq, self.ops)
        out = []
        for j in self._joint_range:
            r = data.ref[j]
            a = -f[j] + (r[2] if len(r) > 2 else 0.0)
            if self._s2:
                a = a - self._lambda * data.de[j]
            out.append(a)
        return out

    def _to_input(self, data: StepData, accel: list[Any]) -> Vector:
        """G^-1 accel through the model (the identity without a model)."""
        model = self.context.model
        if model is None:
            return tuple(accel)
        return model.input_for_accel(data.q, data.dq, tuple(accel), self.ops)

    def _compose(self, data: StepData, extra: list[Any], rate: list[Any]) -> tuple[Any, ...]:
        """The command base + x per joint, in one pass (the per-period path of the laws):
        ``base = G^-1 (a_eq + extra)`` and the integrator rate ``G^-1 rate`` with a model
        (:meth:`_equivalent_accel`, :meth:`_to_input`), ``base = extra`` and ``rate`` as they
        are without one; then :meth:`_integrate`."""
        model = self.context.model
        if model is None:
            return tuple(self._integrate(data, extra, rate))
        ops = self.ops
        q, dq = data.q, data.dq
        f = model.drift(q, dq, ops)
        lam = self._lambda
        acc = []
        for j in self._joint_range:
            r = data.ref[j]
            a = -f[j] + (r[2] if len(r) > 2 else 0.0)
            if self._s2:
                a = a - lam * data.de[j]
            acc.append(a + extra[j])
        base = model.input_for_accel(q, dq, tuple(acc), ops)
        return tuple(self._integrate(data, base, model.input_for_accel(q, dq, tuple(rate), ops)))

    # -- integrators ----------------------------------------------------------------------
    def _integrate(self, data: StepData, base: Sequence[Any], rate: Sequence[Any]) -> list[Any]:
        """x += dt * rate (or load x so that base + x equals the handed-over command); return base + x."""
        dt = data.dt_s
        out = []
        load = self._load_pending
        for j in self._joint_range:
            if load:
                x = data.u_prev[j] - base[j]
                inc = 0.0 * x
            else:
                inc = dt * rate[j]
                x = self._x[j] + inc
            self._x[j] = x
            self._inc[j] = inc
            out.append(base[j] + x)
        self._load_pending = False
        return out

    def _antiwindup(self, data: StepData, raw: Vector) -> None:
        mode = self._aw_mode
        if mode == "none":
            return
        ops: Any = self.ops  # floats or (B,) arrays: numpy's overloads do not type-check on the union
        lo, hi = self._lo, self._hi
        for j in self._joint_range:
            u = raw[j]
            x = self._x[j]
            inc = self._inc[j]
            if mode == "clamp":
                deeper = ((u > hi) & (inc > 0.0)) | ((u < lo) & (inc < 0.0))
                x = ops.clip(ops.where(deeper, x - inc, x), lo, hi)
            else:  # seed: x' = -u while the command is beyond its limits
                x = ops.where((u > hi) | (u < lo), x - inc - data.dt_s * u, x)
            self._x[j] = x

    def _after_saturation(self, data: StepData, raw: Vector, command: Vector) -> None:
        if self.uses_integrator:
            self._antiwindup(data, raw)


def _repeat(value: Any, n: int) -> tuple[Any, ...]:
    return (value,) * n


class _RelativeDegreeTwoLaw(SlidingModeLaw):
    """A law whose output v drives s'' (twisting, quasi-continuous): on u for s1, on du/dt for s2."""

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        super().__init__(params, context=context, batch=batch)
        self.uses_integrator = self._s2  # type: ignore[misc]

    def _virtual(self, s: Any, ds: Any) -> Any:
        raise NotImplementedError

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        v = [self._virtual(data.s[j], data.ds[j]) for j in self._joint_range]
        has_model = self.context.model is not None
        if not self._s2:
            if has_model:
                a_eq = self._equivalent_accel(data)
                v = [v[j] + a_eq[j] for j in self._joint_range]
            return self._to_input(data, v), self._gains
        if has_model:
            base = self._to_input(data, self._equivalent_accel(data))
            rate = self._to_input(data, v)
        else:
            base = _repeat(0.0, self.context.n_joints)
            rate = tuple(v)
        return tuple(self._integrate(data, base, rate)), self._gains


# -- the laws ----------------------------------------------------------------------------
class Twisting(_RelativeDegreeTwoLaw):
    """Twisting algorithm v = -r1 sign(s) - r2 sign(s') (seed 001 section IV.B.1).

    Converges in finite time if (r1 - r2) Km > C and (r1 + r2) Km - C > (r1 - r2) KM + C
    (check with :func:`smc_control.gains.check_twisting`). Needs s' from the
    differentiator. With sampling period tau the accuracy is |s| = O(tau^2), |s'| = O(tau).
    """

    name = "twisting"
    reaching: ClassVar[str | None] = "twisting"
    # on s1 the gains act on u (rad/s^2 through the model): tuned on the EGR benchmark (docs/results.md)
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {"s1": {"r1": 300.0, "r2": 150.0}}
    params_type = TwistingParams
    params: TwistingParams

    def _configure(self) -> None:
        p = self.params
        self._r1 = p.r1
        self._r2 = p.r2
        n = self.context.n_joints
        self._gains = {"r1": _repeat(p.r1, n), "r2": _repeat(p.r2, n)}

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self._r1, self._r2, 0.0

    def _virtual(self, s: Any, ds: Any) -> Any:
        ops = self.ops
        return -self._r1 * ops.sign(s) - self._r2 * ops.sign(ds)


class QuasiContinuous(_RelativeDegreeTwoLaw):
    """Quasi-continuous 2-SMC v = -alpha (s' + beta |s|^(1/2) sign s) / (|s'| + beta |s|^(1/2)).

    Continuous everywhere except at s = s' = 0 (where v = 0 is taken); |v| <= alpha. No
    convergence condition is published; alpha Km > C is the natural heuristic (the law
    must at least dominate the disturbance).
    """

    name = "quasi_continuous"
    reaching: ClassVar[str | None] = "quasi_continuous"
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {"s1": {"alpha": 400.0, "beta": 10.0}}
    params_type = QuasiContinuousParams
    params: QuasiContinuousParams

    def _configure(self) -> None:
        p = self.params
        self._alpha = p.alpha
        self._beta = p.beta
        n = self.context.n_joints
        self._gains = {"alpha": _repeat(p.alpha, n), "beta": _repeat(p.beta, n)}

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self._alpha, self._beta, 0.0

    def _virtual(self, s: Any, ds: Any) -> Any:
        ops = self.ops
        root = self._beta * ops.sqrt(abs(s))
        num = ds + root * ops.sign(s)
        den = ops.maximum(abs(ds) + root, _TINY)
        return -self._alpha * num / den


class SuperTwisting(SlidingModeLaw):
    """Super-twisting on s2 (relative degree 1): u = u_eq + G^-1(-k1 |s|^(1/2) sign s) + w,
    w' = G^-1(-k2 sign s) (seed 001 section IV.B.2, seed 000 eq. 29).

    Standard gains k1 = 1.5 C^(1/2), k2 = 1.1 C for |phi'| <= C and a unit input gain;
    Levant's sufficient condition for gain bounds: k2 > C/Km and
    k1^2 >= 4 C KM (k2 + C) / (Km^2 (Km k2 - C)) (see :mod:`smc_control.gains`). Only s is
    used (no differentiated s'), which is why it has the least chattering on S2.
    """

    name = "super_twisting"
    reaching: ClassVar[str | None] = "super_twisting"
    params_type = SuperTwistingParams
    surfaces = ("s2",)
    uses_integrator = True
    params: SuperTwistingParams

    def _configure(self) -> None:
        p = self.params
        n = self.context.n_joints
        self._k1: list[Any] = [p.k1] * n
        self._k2: list[Any] = [p.k2] * n
        self._gains = {"k1": _repeat(p.k1, n), "k2": _repeat(p.k2, n)}

    def reaching_gains(self) -> tuple[Any, Any, Any]:
        return self.params.k1, self.params.k2, 0.0

    def _report(self) -> dict[str, Vector]:
        return self._gains

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        ops = self.ops
        prop, step = [], []
        k1, k2 = self._k1, self._k2
        for j in self._joint_range:
            s = data.s[j]
            sgn = ops.sign(s)
            prop.append(-k1[j] * ops.sqrt(abs(s)) * sgn)
            step.append(-k2[j] * sgn)
        return self._compose(data, prop, step), self._report()
