"""Gain design and the condition checker (``smc_control.gains``).

The conditions are those of ``shared/notes/models.md`` section 4 and seed 001; the
tests check designed gains against them, that each violated condition is named, and the
EGR bound estimate against closed forms for a linear model.
"""

from __future__ import annotations

import math

import pytest

from smc_control.gains import (
    DisturbanceBounds,
    check_gains,
    check_quasi_continuous,
    check_super_twisting,
    check_twisting,
    egr_disturbance_bounds,
    quasi_continuous_gains,
    super_twisting_gains,
    twisting_gains,
)
from smc_control.laws.second_order import QuasiContinuousParams, SuperTwistingParams, TwistingParams
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plants.base import NominalModel, Vector

BOUNDS = [DisturbanceBounds(1.0, 1.0, 1.0), DisturbanceBounds(3.0, 0.5, 2.0), DisturbanceBounds(250.0, 0.76, 1.0)]


def _names(messages: list[str]) -> set[str]:
    return {m.split(":")[0] for m in messages}


@pytest.mark.parametrize("b", BOUNDS, ids=lambda b: b.text())
def test_twisting_design_meets_both_conditions(b: DisturbanceBounds) -> None:
    p = twisting_gains(b, margin=1.2)
    r1, r2 = p.r1, p.r2
    assert r1 > r2 > 0.0
    assert (r1 - r2) * b.k_min > b.c
    assert (r1 + r2) * b.k_min - b.c > (r1 - r2) * b.k_max + b.c
    assert check_twisting(r1, r2, b) == []


def test_twisting_checker_names_each_violated_condition() -> None:
    b = DisturbanceBounds(1.0, 1.0, 2.0)
    assert _names(check_twisting(3.0, 2.5, b)) == {"twisting_r1_minus_r2"}  # 0.5 < 1; sum 4.5 > 2 holds
    assert _names(check_twisting(5.0, 1.0, DisturbanceBounds(1.0, 1.0, 3.0))) == {"twisting_sum"}  # 5 < 13
    assert _names(check_twisting(1.0, 2.0, b)) >= {"twisting_order", "twisting_r1_minus_r2"}
    message = check_twisting(5.0, 1.0, DisturbanceBounds(1.0, 1.0, 3.0))[0]
    assert "r1 = 5" in message and "r2 = 1" in message and "KM = 3" in message


def test_seed_table2_literal_reading_fails_the_order_condition() -> None:
    alpha_m, alpha_big_m = 1.0e6, 5.0e5  # as printed
    r1, r2 = (alpha_big_m + alpha_m) / 2.0, (alpha_big_m - alpha_m) / 2.0
    assert "twisting_order" in _names(check_twisting(r1, r2, DisturbanceBounds(1.0, 1.0, 1.0)))


def test_standard_super_twisting_gains_for_a_unit_gain() -> None:
    b = DisturbanceBounds(4.0, 1.0, 1.0)
    p = super_twisting_gains(b, rule="standard")
    assert (p.k1, p.k2) == pytest.approx((1.5 * 2.0, 1.1 * 4.0))
    assert check_super_twisting(p.k1, p.k2, b) == []  # certified by the standard family
    # with an uncertain gain the standard family does not apply and Levant's condition fails
    uncertain = DisturbanceBounds(4.0, 0.8, 1.2)
    assert "st_k1_levant" in _names(check_super_twisting(p.k1, p.k2, uncertain))


@pytest.mark.parametrize("b", BOUNDS, ids=lambda b: b.text())
def test_levant_super_twisting_design_meets_its_condition(b: DisturbanceBounds) -> None:
    p = super_twisting_gains(b, rule="levant", margin=1.3)
    assert p.k2 * b.k_min > b.c
    assert p.k1**2 >= 4.0 * b.c * b.k_max * (p.k2 + b.c) / (b.k_min**2 * (b.k_min * p.k2 - b.c))
    assert check_super_twisting(p.k1, p.k2, b) == []


def test_seed_and_levant_super_twisting_forms_agree_at_unit_km_only() -> None:
    unit = DisturbanceBounds(2.0, 1.0, 1.5)
    lev = super_twisting_gains(unit, rule="levant")
    seed = super_twisting_gains(unit, rule="seed")
    assert (lev.k1, lev.k2) == pytest.approx((seed.k1, seed.k2))
    assert check_super_twisting(seed.k1, seed.k2, unit, variant="seed") == []
    small = DisturbanceBounds(2.0, 0.5, 1.5)
    lev = super_twisting_gains(small, rule="levant")
    seed = super_twisting_gains(small, rule="seed")
    assert lev.k1 != pytest.approx(seed.k1)
    assert check_super_twisting(seed.k1, seed.k2, small, variant="seed") == []


def test_super_twisting_checker_names_the_integral_gain_condition() -> None:
    b = DisturbanceBounds(10.0, 1.0, 2.0)
    names = _names(check_super_twisting(50.0, 5.0, b))
    assert "st_k2_min" in names
    assert check_super_twisting(0.0, 5.0, b)[0].startswith("st_positive")


def test_quasi_continuous_heuristic() -> None:
    b = DisturbanceBounds(6.0, 0.5, 1.0)
    p = quasi_continuous_gains(b, margin=2.0)
    assert p.alpha == pytest.approx(24.0)
    assert check_quasi_continuous(p.alpha, b) == []
    assert _names(check_quasi_continuous(11.0, b)) == {"qc_alpha"}


def test_check_gains_dispatches_by_law_name() -> None:
    b = DisturbanceBounds(1.0, 1.0, 1.0)
    assert check_gains("twisting", TwistingParams(r1=1.2, r2=1.0), b) != []
    assert check_gains("super_twisting", SuperTwistingParams(k1=1.5, k2=1.1), b) == []
    assert check_gains("quasi_continuous", QuasiContinuousParams(alpha=2.0), b) == []
    with pytest.raises(ParameterError, match="no condition"):
        check_gains("smc", TwistingParams(), b)


def test_bounds_and_margins_are_validated() -> None:
    with pytest.raises(ParameterError, match="k_min"):
        DisturbanceBounds(1.0, 2.0, 1.0)
    with pytest.raises(ParameterError, match="negative"):
        DisturbanceBounds(-1.0, 1.0, 1.0)
    with pytest.raises(ParameterError, match="margin"):
        twisting_gains(DisturbanceBounds(1.0, 1.0, 1.0), margin=1.0)
    with pytest.raises(ParameterError, match="rule"):
        super_twisting_gains(DisturbanceBounds(1.0, 1.0, 1.0), rule="other")


# -- the EGR estimate ------------------------------------------------------------------
class SpringModel(NominalModel):
    """q'' = -a q - b dq - c0 + g u (the EGR nominal model's form)."""

    input_mode = "voltage"
    n_joints = 1

    def __init__(self, *, a: float, b: float, c0: float, g: float, g_lo: float, g_hi: float) -> None:
        self.a, self.b, self.c0, self.g, self.g_lo, self.g_hi = a, b, c0, g, g_lo, g_hi

    def drift(self, q: Vector, dq: Vector) -> Vector:
        return (-self.a * q[0] - self.b * dq[0] - self.c0,)

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        return (accel[0] / self.g,)

    def gain_bounds(self) -> tuple[float, float]:
        return self.g_lo, self.g_hi


def test_egr_bounds_for_an_exact_gain_are_the_unmodelled_torques() -> None:
    m = SpringModel(a=83.4, b=57.6, c0=163.6, g=155.0, g_lo=155.0, g_hi=155.0)
    b = egr_disturbance_bounds(m, surface="s1", load_torque_max_nm=0.025, friction_mismatch_nm=0.0512,
                               inertia_kgm2=7.30e-4)
    assert (b.k_min, b.k_max) == pytest.approx((1.0, 1.0))
    assert b.c == pytest.approx((0.025 + 0.0512) / 7.30e-4)


def test_egr_bounds_with_gain_error_add_the_drift() -> None:
    m = SpringModel(a=83.4, b=57.6, c0=163.6, g=155.0, g_lo=155.0 / 1.3144, g_hi=155.0)
    travel, speed = (0.0, math.pi / 2.0), 20.0
    b = egr_disturbance_bounds(m, surface="s1", travel_rad=travel, speed_max_rad_s=speed, ref_accel_max_rad_s2=100.0)
    f_max = 83.4 * travel[1] + 57.6 * speed + 163.6  # |f| of a linear drift peaks at a corner of the box
    dev = 1.0 - 1.0 / 1.3144
    d = (0.025 + 0.0512) / 7.30e-4
    assert b.k_min == pytest.approx(1.0 / 1.3144)
    assert b.c == pytest.approx(d + dev * (f_max + 100.0))
    # without a model the law sees the whole drift and the raw gain
    raw = egr_disturbance_bounds(m, surface="s1", with_model=False, travel_rad=travel, speed_max_rad_s=speed,
                                 ref_accel_max_rad_s2=100.0)
    assert raw.c == pytest.approx(d + f_max + 100.0)
    assert (raw.k_min, raw.k_max) == pytest.approx((155.0 / 1.3144, 155.0))


def test_egr_temperature_widening_and_s2_rate_bound() -> None:
    m = SpringModel(a=83.4, b=57.6, c0=163.6, g=155.0, g_lo=155.0, g_hi=155.0)
    warm = egr_disturbance_bounds(m, temperature_range_c=(20.0, 100.0))
    assert warm.k_min == pytest.approx(1.0 / (1.0 + 0.00393 * 80.0))
    assert warm.k_max == pytest.approx(1.0)
    s1 = egr_disturbance_bounds(m, surface="s1", temperature_range_c=(20.0, 100.0))
    s2 = egr_disturbance_bounds(m, surface="s2", temperature_range_c=(20.0, 100.0), disturbance_rise_time_s=0.01)
    d = (0.025 + 0.0512) / 7.30e-4
    a_max = 155.0 * 12.0 + (83.4 * math.pi / 2.0 + 57.6 * 20.0 + 163.6)
    fdot = 83.4 * 20.0 + 57.6 * a_max
    dev = 1.0 - warm.k_min
    assert s2.c == pytest.approx(d / 0.01 + dev * (fdot + 100.0 * a_max))
    assert s2.c > s1.c


def test_egr_bounds_from_the_egr_nominal_model() -> None:
    egr = pytest.importorskip("smc_plant_sim.plants.egr")
    model = egr.EgrPlant().nominal_model()
    b = egr_disturbance_bounds(model, surface="s2")
    k_lo, k_hi = model.gain_bounds()
    assert b.k_min == pytest.approx(k_lo / model.gain) and b.k_max == pytest.approx(k_hi / model.gain)
    assert b.k_min < 1.0 <= b.k_max  # hot winding: less gain than the nominal 20 degC model
    st = super_twisting_gains(b, rule="levant")
    assert check_super_twisting(st.k1, st.k2, b) == []
