"""EGR valve physics against closed forms derived from seed 001's equations (shared/notes/models.md section 1).

    J_tot w' = T_m - K_spr theta - T_pc - T_f - T_load,  T_m = K_a (V - K_a w) / R(T),  K_a = K_em r,
    R(T) = R20 (1 + 0.00393 (T - 20)),  T_f the LuGre friction, static (breakaway) level T_s.

At rest (w = 0) there is no back-EMF, so the motor gives K_a V / R(T):

* Breakaway from closed (theta = 0, the spring gives 0): the valve opens once K_a V / R(T) exceeds
  T_pc + T_s, i.e. V_break(T) = R(T) (T_pc + T_s) / K_a. Table 1: 1.5038 V at 20 degC, 1.9766 V at 100 degC
  (the magnet's flux coefficient is 0 by default).
* Hold without friction: at rest at theta, K_a V / R = K_spr theta + T_pc, so
  V_hold(theta) = R (K_spr theta + T_pc) / K_a (1.3208 V at 0.5 rad, 20 degC), and under V the valve settles
  at theta_ss(V) = (K_a V / R - T_pc) / K_spr.

The numbers are Table 1's, written here (not read from the plant); only the plant's public API is used
(build it, step it, read its state).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from smc_plant_sim.plants.egr import EGR_PARAM_SETS, EgrPlant

DT = 1.0e-3
K_A = 13.82e-3 * 27.5  # N m/A at the output shaft
R20 = 3.35  # ohm
ALPHA = 0.00393  # 1/K
K_SPR = 60.88e-3  # N m/rad
T_PC = 119.4e-3  # N m
T_S = 51.2e-3  # N m
BRISTLE_LIMIT_RAD = T_S / 2800.0  # the largest elastic bristle deflection T_s / sigma0 (18 urad)
FRICTIONLESS: dict[str, Any] = {"static_friction_nm": 0.0, "coulomb_friction_nm": 0.0, "sigma0_nm_per_rad": 0.0,
                "sigma1_nm_s_per_rad": 0.0, "sigma2_nm_s_per_rad": 0.0}


def r_ohm(temperature_c: float) -> float:
    return R20 * (1.0 + ALPHA * (temperature_c - 20.0))


def breakaway_v(temperature_c: float) -> float:
    return r_ohm(temperature_c) * (T_PC + T_S) / K_A


def hold_v(theta: float, temperature_c: float = 20.0) -> float:
    return r_ohm(temperature_c) * (K_SPR * theta + T_PC) / K_A


def settled_rad(volts: float, temperature_c: float = 20.0) -> float:
    return (K_A * volts / r_ohm(temperature_c) - T_PC) / K_SPR


def run_const(plant: EgrPlant, volts: float, seconds: float) -> list[tuple[float, ...]]:
    states = []
    for _ in range(round(seconds / DT)):
        plant.step((volts,), DT)
        states.append(tuple(float(x) for x in plant.state))
    return states


def test_closed_forms_have_table_1s_values() -> None:
    assert breakaway_v(20.0) == pytest.approx(1.5038, abs=1e-4)
    assert breakaway_v(100.0) == pytest.approx(1.9766, abs=1e-4)
    assert hold_v(0.5) == pytest.approx(1.3208, abs=1e-4)


def opening_voltage(temperature_c: float, *, level_rad: float = 1.0e-3, seconds: float = 8.0) -> float:
    """The voltage at which the valve, under a slow ramp from 0.9 to 1.1 x V_break (2.5 % a second, quasi-static),
    first passes ``level_rad`` open: 55 elastic bristle deflections, it is sliding."""
    plant = EgrPlant(replace(EGR_PARAM_SETS["recommended"], temperature_c=temperature_c))
    v_break = breakaway_v(temperature_c)
    n = round(seconds / DT)
    for k in range(n):
        volts = v_break * (0.9 + 0.2 * k / n)
        plant.step((volts,), DT)
        if plant.state[0] > level_rad:
            return volts
    raise AssertionError(f"the valve did not open up to {1.1 * v_break:.4g} V at {temperature_c} degC")


@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_breakaway_voltage_from_closed(temperature_c: float) -> None:
    volts = opening_voltage(temperature_c)
    assert volts == pytest.approx(breakaway_v(temperature_c), rel=0.01)
    # before it, the valve only gives by the bristles' pre-sliding (well below a count of a 12-bit encoder)
    assert opening_voltage(temperature_c, level_rad=1.0e-4) > 0.95 * breakaway_v(temperature_c)


def test_breakaway_scales_with_the_winding_resistance() -> None:
    """The hot valve needs R(100) / R(20) = 1.314 times the voltage to open."""
    assert opening_voltage(100.0) / opening_voltage(20.0) == pytest.approx(r_ohm(100.0) / r_ohm(20.0), rel=0.005)


@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_frictionless_hold_voltage(temperature_c: float) -> None:
    theta0 = 0.5
    plant = EgrPlant(replace(EGR_PARAM_SETS["recommended"], initial_position_rad=theta0, temperature_c=temperature_c,
                             **FRICTIONLESS))
    states = run_const(plant, hold_v(theta0, temperature_c), 3.0)
    assert max(abs(s[0] - theta0) for s in states) < 1e-9  # an equilibrium: it does not move at all
    # 5 % more voltage: it moves to the closed form's new balance (slow pole 1.45 1/s: 6 s leaves 2e-5 rad)
    plant.reset()
    volts = 1.05 * hold_v(theta0, temperature_c)
    final = run_const(plant, volts, 6.0)[-1]
    assert final[0] == pytest.approx(settled_rad(volts, temperature_c), abs=1e-4)
    assert abs(final[0] - theta0) > 0.1  # a real move (0.12 rad), not within the tolerance
