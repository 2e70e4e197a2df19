"""Gain design for the second-order sliding-mode laws from disturbance bounds.

Every 2-SMC law sees its sliding variable through

    s'' = phi(t, x) + gamma(t, x) v,   |phi| <= C,   0 < Km <= gamma <= KM,

where v is what the discontinuous part drives: u itself for twisting and
quasi-continuous on s1, du/dt on s2, and for super-twisting (s' = phi_1 + gamma u) the
same equation differentiated, so C bounds |phi_1'| (``shared/notes/models.md`` section 4,
seed 001 section IV). This module turns (C, Km, KM) into gains, checks a gain set
against the published conditions (each condition has a name; the checker returns one
message per violated condition, an empty list when all hold), and estimates the bounds
for the EGR valve from its nominal model.

Conditions (names in brackets):

* twisting: r1 > r2 > 0 [twisting_order], (r1 - r2) Km > C [twisting_r1_minus_r2],
  (r1 + r2) Km - C > (r1 - r2) KM + C [twisting_sum];
* super-twisting: two sufficient certificates, either is enough:
  - Levant (1993): k2 Km > C [st_k2_min] and
    k1^2 >= 4 C KM (k2 + C) / (Km^2 (Km k2 - C)) [st_k1_levant];
  - the standard family k1 = 1.5 L^(1/2), k2 = 1.1 L, L >= C (the gains of Levant's
    differentiator, proven for a unit, constant input gain), allowed only when the gain is
    known (Km == KM = g): g k2 >= 1.1 C [st_standard_k2] and
    g k1 >= 1.5 (g k2 / 1.1)^(1/2) [st_standard_k1].
  Seed 001 prints the Levant condition as phi^2 >= 4 C KM (alpha + C) / (Km^3 (alpha - C));
  that is the same expression when Km = 1 and otherwise reads as a garbled
  Km^2 (Km alpha - C). The literal form is kept as ``variant="seed"`` [st_k1_seed].
* quasi-continuous: no published condition; the heuristic alpha Km > C [qc_alpha].

The checks and designs work on floats (one scenario).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from smc_control.laws.second_order import QuasiContinuousParams, SuperTwistingParams, TwistingParams
from smc_msgs_py.schema import ParameterError, ParamSet
from smc_plant_sim.plants.base import NominalModel

__all__ = [
    "ST_RULES",
    "DisturbanceBounds",
    "check_gains",
    "check_quasi_continuous",
    "check_super_twisting",
    "check_twisting",
    "egr_disturbance_bounds",
    "quasi_continuous_gains",
    "super_twisting_gains",
    "twisting_gains",
]

ST_RULES = ("standard", "levant", "seed")


@dataclass(frozen=True)
class DisturbanceBounds:
    """Bounds of s'' = phi + gamma v: |phi| <= c, k_min <= gamma <= k_max.

    Units: c in those of s'' (rad/s^2 for s1, rad/s^3 for s2 and super-twisting);
    k_min, k_max in (units of s'') per (unit of v); with a model-based linearization the
    gain is dimensionless (the ratio of the true to the nominal input gain).
    """

    c: float
    k_min: float
    k_max: float

    def __post_init__(self) -> None:
        for name in ("c", "k_min", "k_max"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ParameterError(f"DisturbanceBounds.{name} = {value!r}: not finite")
        if self.c < 0.0:
            raise ParameterError(f"DisturbanceBounds.c = {self.c:g}: a bound must not be negative")
        if not 0.0 < self.k_min <= self.k_max:
            raise ParameterError(
                f"DisturbanceBounds: need 0 < k_min <= k_max, got k_min = {self.k_min:g}, k_max = {self.k_max:g}"
            )

    def text(self) -> str:
        return f"C = {self.c:g}, Km = {self.k_min:g}, KM = {self.k_max:g}"


# -- design ----------------------------------------------------------------------------
def twisting_gains(bounds: DisturbanceBounds, margin: float = 1.5, **others: Any) -> TwistingParams:
    """r1, r2 meeting both twisting conditions with a factor ``margin`` > 1 on each.

    alpha_m = r1 - r2 = margin C / Km, alpha_M = r1 + r2 = margin (alpha_m KM + 2 C) / Km
    (the second condition solved for alpha_M). ``others`` go to :class:`TwistingParams`.
    """
    _check_margin(margin)
    c, km, kbig = _bounds(bounds)
    if c == 0.0:
        raise ParameterError("twisting_gains: C = 0 gives no gain scale; give a positive disturbance bound")
    alpha_m = margin * c / km
    alpha_big_m = margin * (alpha_m * kbig + 2.0 * c) / km
    return TwistingParams.from_alpha(alpha_m, alpha_big_m, **others)


def super_twisting_gains(bounds: DisturbanceBounds, rule: str = "standard", margin: float = 1.2,
                         **others: Any) -> SuperTwistingParams:
    """k1, k2 for super-twisting.

    ``standard``: k1 = 1.5 C^(1/2) / Km, k2 = 1.1 C / Km (with Km = 1 the textbook
    k1 = 1.5 C^(1/2), k2 = 1.1 C; certified by the standard family only for a known
    gain). ``levant``: k2 = margin C / Km and k1 = (margin 4 C KM (k2 + C) / (Km^2 (Km k2 - C)))^(1/2).
    ``seed``: the literal seed formula, k2 = margin max(C / Km, C) and
    k1 = (margin 4 C KM (k2 + C) / (Km^3 (k2 - C)))^(1/2).
    """
    _check_margin(margin)
    c, km, kbig = _bounds(bounds)
    if c == 0.0:
        raise ParameterError("super_twisting_gains: C = 0 gives no gain scale; give a positive disturbance bound")
    if rule == "standard":
        k2 = 1.1 * c / km
        k1 = 1.5 * math.sqrt(c) / km
    elif rule == "levant":
        k2 = margin * c / km
        k1 = math.sqrt(margin * 4.0 * c * kbig * (k2 + c) / (km**2 * (km * k2 - c)))
    elif rule == "seed":
        k2 = margin * max(c / km, c)
        k1 = math.sqrt(margin * 4.0 * c * kbig * (k2 + c) / (km**3 * (k2 - c)))
    else:
        raise ParameterError(f"super_twisting_gains: rule = {rule!r}; accepted: {', '.join(ST_RULES)}")
    return SuperTwistingParams(k1=k1, k2=k2, **others)


def quasi_continuous_gains(bounds: DisturbanceBounds, margin: float = 2.0, **others: Any) -> QuasiContinuousParams:
    """alpha = margin C / Km (heuristic: the law must dominate the disturbance)."""
    _check_margin(margin)
    c, km, _ = _bounds(bounds)
    if c == 0.0:
        raise ParameterError("quasi_continuous_gains: C = 0 gives no gain scale; give a positive disturbance bound")
    return QuasiContinuousParams(alpha=margin * c / km, **others)


# -- checks ----------------------------------------------------------------------------
def check_twisting(r1: float, r2: float, bounds: DisturbanceBounds) -> list[str]:
    """Messages for each violated twisting condition (empty: all met)."""
    c, km, kbig = _bounds(bounds)
    where = f"(r1 = {r1:g}, r2 = {r2:g}; {bounds.text()})"
    out = []
    if not r1 > r2 > 0.0:
        out.append(f"twisting_order: need r1 > r2 > 0 {where}")
    if not (r1 - r2) * km > c:
        out.append(f"twisting_r1_minus_r2: (r1 - r2) Km = {(r1 - r2) * km:g} must exceed C = {c:g} {where}")
    left = (r1 + r2) * km - c
    right = (r1 - r2) * kbig + c
    if not left > right:
        out.append(f"twisting_sum: (r1 + r2) Km - C = {left:g} must exceed (r1 - r2) KM + C = {right:g} {where}")
    return out


def check_super_twisting(k1: float, k2: float, bounds: DisturbanceBounds, variant: str = "levant") -> list[str]:
    """Messages for the violated super-twisting conditions; empty if one certificate holds.

    ``variant`` picks the gain-bound certificate: ``levant`` (default) or ``seed`` (the
    seed's literal formula). The standard-family certificate is tried as well when the
    input gain is known (k_min == k_max).
    """
    if variant not in ("levant", "seed"):
        raise ParameterError(f"check_super_twisting: variant = {variant!r}; accepted: levant, seed")
    c, km, kbig = _bounds(bounds)
    where = f"(k1 = {k1:g}, k2 = {k2:g}; {bounds.text()})"
    first: list[str] = []
    if not (k1 > 0.0 and k2 > 0.0):
        return [f"st_positive: k1 and k2 must be positive {where}"]
    if not k2 * km > c:
        first.append(f"st_k2_min: k2 Km = {k2 * km:g} must exceed C = {c:g} {where}")
    if variant == "levant":
        den = km**2 * (km * k2 - c)
        name = "st_k1_levant"
    else:
        den = km**3 * (k2 - c)
        name = "st_k1_seed"
    if den <= 0.0:
        first.append(f"{name}: the condition needs a positive denominator, got {den:g} {where}")
    else:
        need = 4.0 * c * kbig * (k2 + c) / den
        if not k1**2 >= need:
            first.append(f"{name}: k1^2 = {k1**2:g} must be at least {need:g} {where}")
    if not first:
        return []
    if km != kbig:
        return first
    second: list[str] = []
    g = km
    if not g * k2 >= 1.1 * c:
        second.append(f"st_standard_k2: g k2 = {g * k2:g} must be at least 1.1 C = {1.1 * c:g} {where}")
    need1 = 1.5 * math.sqrt(g * k2 / 1.1)
    if not g * k1 >= need1:
        second.append(f"st_standard_k1: g k1 = {g * k1:g} must be at least 1.5 (g k2 / 1.1)^(1/2) = {need1:g} {where}")
    return [] if not second else first + second


def check_quasi_continuous(alpha: float, bounds: DisturbanceBounds) -> list[str]:
    """The heuristic alpha Km > C (no published condition)."""
    c, km, _ = _bounds(bounds)
    if alpha * km > c:
        return []
    return [f"qc_alpha: alpha Km = {alpha * km:g} should exceed C = {c:g} (alpha = {alpha:g}; {bounds.text()})"]


def check_gains(law: str, params: ParamSet, bounds: DisturbanceBounds, variant: str = "levant") -> list[str]:
    """Check a law's parameter set by law name (``twisting``, ``super_twisting``, ``quasi_continuous``)."""
    if law == "twisting" and isinstance(params, TwistingParams):
        return check_twisting(float(params.r1), float(params.r2), bounds)
    if law == "super_twisting" and isinstance(params, SuperTwistingParams):
        return check_super_twisting(float(params.k1), float(params.k2), bounds, variant)
    if law == "quasi_continuous" and isinstance(params, QuasiContinuousParams):
        return check_quasi_continuous(float(params.alpha), bounds)
    raise ParameterError(
        f"check_gains: no condition for law {law!r} with {type(params).__name__}; "
        "accepted: twisting, super_twisting, quasi_continuous with their parameter sets"
    )


# -- EGR estimate ------------------------------------------------------------------------
def egr_disturbance_bounds(
    model: NominalModel,
    *,
    surface: str = "s1",
    with_model: bool = True,
    lambda_per_s: float = 100.0,
    temperature_range_c: tuple[float, float] | None = None,
    reference_temperature_c: float = 20.0,
    resistance_tempco_per_k: float = 0.00393,
    load_torque_max_nm: float = 0.025,
    friction_mismatch_nm: float = 0.0512,
    inertia_kgm2: float = 7.30e-4,
    travel_rad: tuple[float, float] = (0.0, math.pi / 2.0),
    speed_max_rad_s: float = 20.0,
    u_max: float = 12.0,
    ref_accel_max_rad_s2: float = 0.0,
    ref_jerk_max_rad_s3: float = 0.0,
    disturbance_rise_time_s: float = 0.01,
    grid: int = 41,
) -> DisturbanceBounds:
    """(C, Km, KM) for the EGR valve's 2-SMC laws, from its nominal model and operating ranges.

    How the estimate is made (every step is a modelling choice):

    1. Input gain. ``model.gain_bounds()`` gives (Km, KM) of g = q''/u over the model's
       own parameter ranges; ``temperature_range_c`` widens them by the winding
       resistance R(T) = R_ref (1 + 0.00393 (T - T_ref)) (g is proportional to 1/R):
       pass ``None`` when the model's bounds already cover temperature. The nominal gain
       g0 is read from ``input_for_accel`` at rest.
    2. The model's drift f(q, dq) is evaluated on a ``grid`` x ``grid`` box
       q in ``travel_rad``, |dq| <= ``speed_max_rad_s``: |f| max and the largest slopes
       |df/dq|, |df/ddq| (finite differences on the grid: a discontinuous friction term
       in the model shows up as a large slope, which is conservative).
    3. Unmodelled accelerations d = (load + friction mismatch) / J_tot (the default
       friction mismatch is the static friction T_s: a nominal model without friction).
    4. With a model (u = g0^-1 (v - f + ...)) the loop gain is gamma = g / g0 and the
       residual is d + (1 - gamma)(f - r'' ...); without a model gamma = g and the
       residual is the whole drift f + d - r''.
       * ``s1`` (twisting and quasi-continuous on u):
         C = d + |1 - gamma|max (|f|max + r''max)  (model),  C = d + |f|max + r''max (no model).
       * ``s2`` (super-twisting on u; twisting / quasi-continuous on du/dt): C bounds the
         rate of the residual, with d assumed to change over at least
         ``disturbance_rise_time_s`` and |dde| <= a_max + r''max, a_max = KM u_max + |f|max:
         C = d / t_rise + |1 - gamma|max (fdot + r'''max + lambda (a_max + r''max)) (model),
         C = d / t_rise + fdot + r'''max + lambda (a_max + r''max) (no model),
         fdot = |df/dq| speed_max + |df/ddq| a_max.
    """
    if surface not in ("s1", "s2"):
        raise ParameterError(f"egr_disturbance_bounds: surface = {surface!r}; accepted: s1, s2")
    if grid < 3:
        raise ParameterError(f"egr_disturbance_bounds: grid = {grid}: needs at least 3 points")
    if not (travel_rad[1] > travel_rad[0] and speed_max_rad_s > 0.0):
        raise ParameterError(
            f"egr_disturbance_bounds: travel_rad = {travel_rad} must be increasing and speed_max_rad_s = "
            f"{speed_max_rad_s:g} positive"
        )
    if inertia_kgm2 <= 0.0 or disturbance_rise_time_s <= 0.0:
        raise ParameterError(
            f"egr_disturbance_bounds: inertia_kgm2 = {inertia_kgm2:g} and disturbance_rise_time_s = "
            f"{disturbance_rise_time_s:g} must be positive"
        )
    km, kbig = (float(v) for v in model.gain_bounds())
    if temperature_range_c is not None:
        factors = [1.0 / (1.0 + resistance_tempco_per_k * (t - reference_temperature_c)) for t in temperature_range_c]
        km *= min([*factors, 1.0])
        kbig *= max([*factors, 1.0])
    g0 = _nominal_gain(model)

    f_max, slope_q, slope_dq = _drift_extremes(model, travel_rad, speed_max_rad_s, grid)
    d = (abs(load_torque_max_nm) + abs(friction_mismatch_nm)) / inertia_kgm2
    a_max = kbig * abs(u_max) + f_max

    if with_model:
        g_lo, g_hi = km / g0, kbig / g0
        dev = max(abs(1.0 - g_lo), abs(g_hi - 1.0))
    else:
        g_lo, g_hi = km, kbig
        dev = 1.0
    if surface == "s1":
        c = d + dev * (f_max + ref_accel_max_rad_s2)
    else:
        fdot = slope_q * speed_max_rad_s + slope_dq * a_max
        c = d / disturbance_rise_time_s + dev * (
            fdot + ref_jerk_max_rad_s3 + lambda_per_s * (a_max + ref_accel_max_rad_s2)
        )
    return DisturbanceBounds(c=c, k_min=g_lo, k_max=g_hi)


# -- helpers ---------------------------------------------------------------------------
def _bounds(b: DisturbanceBounds) -> tuple[float, float, float]:
    return float(b.c), float(b.k_min), float(b.k_max)


def _check_margin(margin: float) -> None:
    if not margin > 1.0:
        raise ParameterError(f"margin = {margin!r}: must exceed 1 (a factor over the condition)")


def _nominal_gain(model: NominalModel) -> float:
    zero = (0.0,) * model.n_joints
    one = (1.0,) + (0.0,) * (model.n_joints - 1)
    per_accel = float(model.input_for_accel(zero, zero, one)[0]) - float(
        model.input_for_accel(zero, zero, zero)[0]
    )
    if not per_accel > 0.0:
        raise ParameterError(f"egr_disturbance_bounds: the model's input per unit acceleration is {per_accel:g}")
    return 1.0 / per_accel


def _linspace(lo: float, hi: float, n: int) -> list[float]:
    return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


def _drift_extremes(model: NominalModel, travel: Sequence[float], speed: float, n: int) -> tuple[float, float, float]:
    qs = _linspace(float(travel[0]), float(travel[1]), n)
    ws = _linspace(-abs(speed), abs(speed), n)
    rest = (0.0,) * (model.n_joints - 1)
    table = [[float(model.drift((q, *rest), (w, *rest))[0]) for w in ws] for q in qs]
    f_max = max(abs(v) for row in table for v in row)
    hq = qs[1] - qs[0]
    hw = ws[1] - ws[0]
    slope_q = max(abs(table[i + 1][k] - table[i][k]) / hq for i in range(n - 1) for k in range(n))
    slope_w = max(abs(table[i][k + 1] - table[i][k]) / hw for i in range(n) for k in range(n - 1))
    return f_max, slope_q, slope_w
