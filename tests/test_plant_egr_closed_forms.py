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

With the hysteresis brake (``brake_torque_nm`` = T_b, 25 mN m in the paper's load test), a friction: at rest it
holds against up to T_b, moving it opposes the velocity with T_b.

* Breakaway from closed: V_break(T) = R(T) (T_pc + T_s + T_b) / K_a: 1.7242 V at 20 degC, 2.2662 V at 100 degC.
* Hold without friction but with the brake: every V with |K_a V / R - K_spr theta - T_pc| <= T_b holds, the band
  V in [R (K_spr theta + T_pc - T_b) / K_a, R (K_spr theta + T_pc + T_b) / K_a] = [1.1004, 1.5412] V at 0.5 rad.
* Sliding with no spring, no pre-compression, no other friction, torque input T: J w' = T - T_b sign(w); from
  w0 with T = 0 the valve stops after w0^2 J / (2 T_b) and stays.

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
T_B = 25.0e-3  # N m, the paper's hysteresis brake
J_TOT = 9.65e-7 * 27.5**2  # kg m^2 at the output shaft
BRISTLE_LIMIT_RAD = T_S / 2800.0  # the largest elastic bristle deflection T_s / sigma0 (18 urad)
FRICTIONLESS: dict[str, Any] = {"static_friction_nm": 0.0, "coulomb_friction_nm": 0.0, "sigma0_nm_per_rad": 0.0,
                "sigma1_nm_s_per_rad": 0.0, "sigma2_nm_s_per_rad": 0.0}


def r_ohm(temperature_c: float) -> float:
    return R20 * (1.0 + ALPHA * (temperature_c - 20.0))


def breakaway_v(temperature_c: float, brake_nm: float = 0.0) -> float:
    return r_ohm(temperature_c) * (T_PC + T_S + brake_nm) / K_A


def hold_v(theta: float, temperature_c: float = 20.0, other_nm: float = 0.0) -> float:
    """The voltage whose motor torque at rest balances the spring, the pre-compression and ``other_nm``."""
    return r_ohm(temperature_c) * (K_SPR * theta + T_PC + other_nm) / K_A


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
    assert breakaway_v(20.0, T_B) == pytest.approx(1.7242, abs=1e-4)
    assert breakaway_v(100.0, T_B) == pytest.approx(2.2662, abs=1e-4)
    assert (hold_v(0.5, other_nm=-T_B), hold_v(0.5, other_nm=T_B)) == pytest.approx((1.1004, 1.5412), abs=1e-4)


def opening_voltage(temperature_c: float, *, level_rad: float = 1.0e-3, brake_nm: float = 0.0) -> float:
    """The voltage at which the valve, under a slow ramp (2.5 % of V_break a second, quasi-static) from the voltage
    that balances the pre-compression (no net torque: a step there would shake the bristles loose) to 1.1 x
    V_break, first passes ``level_rad`` open: 1e-3 rad is 13 to 20 elastic bristle deflections, it is sliding."""
    plant = EgrPlant(replace(EGR_PARAM_SETS["recommended"], temperature_c=temperature_c, brake_torque_nm=brake_nm))
    v_break = breakaway_v(temperature_c, brake_nm)
    v_start = hold_v(0.0, temperature_c)
    n = round((1.1 * v_break - v_start) / (0.025 * v_break) / DT)
    for k in range(n):
        volts = v_start + (1.1 * v_break - v_start) * k / n
        plant.step((volts,), DT)
        if plant.state[0] > level_rad:
            return volts
    raise AssertionError(f"the valve did not open up to {1.1 * v_break:.4g} V at {temperature_c} degC")


@pytest.mark.parametrize("brake_nm", [0.0, T_B])
@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_breakaway_voltage_from_closed(temperature_c: float, brake_nm: float) -> None:
    volts = opening_voltage(temperature_c, brake_nm=brake_nm)
    assert volts == pytest.approx(breakaway_v(temperature_c, brake_nm), rel=0.01)
    # before it, the valve only gives by the bristles' pre-sliding (well below a count of a 12-bit encoder)
    assert opening_voltage(temperature_c, level_rad=1.0e-4, brake_nm=brake_nm) > 0.95 * breakaway_v(temperature_c,
                                                                                                      brake_nm)
    if brake_nm:  # the brake's figure is not the unbraked one's: 15 % apart, beyond the 1 % tolerance
        assert volts > 1.1 * breakaway_v(temperature_c)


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


BRAKE_ONLY: dict[str, Any] = {**FRICTIONLESS, "sigma0_nm_per_rad": 2800.0, "sigma1_nm_s_per_rad": 53.0e-3,
                              "brake_torque_nm": T_B}
"""No friction of the valve itself: the brake alone (it holds through bristles of Table 1's stiffness)."""


def ramp_then_hold(plant: EgrPlant, v_from: float, v_to: float, ramp_s: float,
                   hold_s: float) -> list[tuple[float, ...]]:
    """The voltage ramped from ``v_from`` to ``v_to`` (quasi-static for the bristles, whose mode is 3 ms: a step
    would overshoot the bristle spring by up to twice the torque and shake it loose), then held."""
    states = []
    n = round(ramp_s / DT)
    for k in range(n):
        plant.step((v_from + (v_to - v_from) * (k + 1) / n,), DT)
        states.append(tuple(float(x) for x in plant.state))
    return states + run_const(plant, v_to, hold_s)


@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_frictionless_hold_band_with_the_brake(temperature_c: float) -> None:
    """From the frictionless hold voltage (no net torque), the voltage moved slowly to anywhere inside the band
    leaves the valve where it was, up to the bristles' pre-sliding: a LuGre bristle loaded quasi-statically to a
    fraction f of its limit z_max = T_b / sigma0 (9 urad) has moved -z_max ln(1 - f), 24 urad at the f = 0.93 of
    1 % inside the band; 0.1 mrad bounds it (a 15th of a 12-bit encoder's count). 2 % outside the band the valve
    slides towards the side the net torque pushes it, and the spring stops it tens of mrad further."""
    theta0 = 0.5
    plant = EgrPlant(replace(EGR_PARAM_SETS["recommended"], initial_position_rad=theta0, temperature_c=temperature_c,
                             **BRAKE_ONLY))
    v0 = hold_v(theta0, temperature_c)
    lo, hi = hold_v(theta0, temperature_c, -T_B), hold_v(theta0, temperature_c, T_B)
    for volts in (1.01 * lo, v0, 0.99 * hi):
        plant.reset()
        states = ramp_then_hold(plant, v0, volts, 0.5, 1.5)
        assert max(abs(s[0] - theta0) for s in states) < 1.0e-4, volts
    for volts, direction in ((0.98 * lo, -1.0), (1.02 * hi, 1.0)):
        plant.reset()
        final = ramp_then_hold(plant, v0, volts, 0.5, 1.5)[-1]
        assert direction * (final[0] - theta0) > 5.0e-3, volts


def test_the_brake_opposes_the_motion() -> None:
    """Torque input, no spring, no pre-compression, no friction of its own: sliding at w0 = 5 rad/s with no other
    torque, the brake decelerates the valve at T_b / J and stops it w0^2 J / (2 T_b) = 0.365 rad further, both
    ways; then it holds (nothing pushes). Under T = 2 T_b it accelerates at (T - T_b) / J."""
    p = replace(EGR_PARAM_SETS["recommended"], input_mode="torque", spring_nm_per_rad=0.0, precompression_nm=0.0,
                travel_min_rad=-6.0, travel_max_rad=6.0, **BRAKE_ONLY)
    w0 = 5.0
    stop_rad = w0 * w0 * J_TOT / (2.0 * T_B)
    assert stop_rad == pytest.approx(0.365, abs=1e-3)
    for sign in (1.0, -1.0):
        plant = EgrPlant(p)
        plant.reset((0.0, sign * w0, sign * T_B / 2800.0))  # steady sliding: the bristles at T_b / sigma0
        states = run_const(plant, 0.0, 0.5)
        t_stop = w0 * J_TOT / T_B  # 0.146 s
        half = states[round(0.5 * t_stop / DT) - 1]
        assert half[1] == pytest.approx(sign * w0 / 2.0, rel=0.01)  # a constant deceleration T_b / J
        assert states[-1][0] == pytest.approx(sign * stop_rad, rel=0.01)
        assert abs(states[-1][0] - states[round(1.5 * t_stop / DT)][0]) < 1e-5  # stopped, and held
        plant = EgrPlant(p)
        states = run_const(plant, sign * 2.0 * T_B, 0.2)
        assert states[-1][1] == pytest.approx(sign * T_B / J_TOT * 0.2, rel=0.01)
