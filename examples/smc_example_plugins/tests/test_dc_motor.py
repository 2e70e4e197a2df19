"""The plant ``dc_motor`` against closed forms derived by hand (smc_example_plugins.dc_motor's docstring)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from smc_example_plugins.dc_motor import DcMotor, DcMotorParams

DT = 1.0e-3


def _speeds(params: DcMotorParams, volts: float, steps: int, omega0: float = 0.0) -> tuple[np.ndarray, DcMotor]:
    plant = DcMotor(params)
    plant.reset((0.0, omega0, 0.0, 0.0, 0.0))
    w = [plant.state[1]]
    for _ in range(steps):
        plant.step((volts,), DT)
        w.append(plant.state[1])
    return np.array(w), plant


def test_the_first_order_reduction_rises_to_the_steady_speed_with_the_time_constant() -> None:
    p = DcMotorParams(inductance_h=0.0)
    k, r, volts = p.torque_constant(), p.resistance_ohm, 12.0
    damping = p.viscous_nm_s_per_rad + k * k / r
    tau = p.inertia() / damping  # J / (b + K^2/R)
    w_ss = (k * volts / r - p.coulomb_nm) / damping
    w, plant = _speeds(p, volts, 200)
    t = np.arange(len(w)) * DT
    np.testing.assert_allclose(w, w_ss * (1.0 - np.exp(-t / tau)), rtol=0.0, atol=1e-12 * w_ss)
    assert w_ss == pytest.approx(11.876, abs=1e-3) and tau == pytest.approx(0.01796, abs=1e-5)  # the defaults
    i_ss = (volts - k * w[-1]) / r  # the current balances viscous and Coulomb friction
    assert plant.measure().effort[0] == pytest.approx(k * i_ss, rel=1e-12)


def test_below_breakaway_the_shaft_stays_at_rest() -> None:
    p = DcMotorParams(inductance_h=0.0, coulomb_nm=0.2)
    volts = 0.99 * 0.2 * p.resistance_ohm / p.torque_constant()  # K V / R just below T_c
    w, plant = _speeds(p, volts, 50)
    assert np.all(w == 0.0) and plant.state[0] == 0.0


def test_coasting_stops_where_and_when_the_closed_form_says_and_stays() -> None:
    p = DcMotorParams(inductance_h=0.0)
    damping = p.viscous_nm_s_per_rad + p.torque_constant() ** 2 / p.resistance_ohm
    tau, w_c, w0 = p.inertia() / damping, p.coulomb_nm / damping, 10.0
    t_stop = tau * math.log(1.0 + w0 / w_c)  # omega(t) = (w0 + w_c) exp(-t/tau) - w_c at 0 V
    theta_stop = (w0 + w_c) * tau * (1.0 - math.exp(-t_stop / tau)) - w_c * t_stop
    w, plant = _speeds(p, 0.0, 300, omega0=w0)
    first_zero = int(np.argmax(w == 0.0))
    assert first_zero == math.ceil(t_stop / DT)
    assert np.all(w[first_zero:] == 0.0)
    assert plant.state[0] == pytest.approx(theta_stop, rel=1e-12)


def test_with_the_inductance_the_response_is_the_linear_systems_and_its_steady_state_exact() -> None:
    p = DcMotorParams(inductance_h=2.0e-3, substeps=8)
    k, r, ind, j, b, tc, volts = (p.torque_constant(), p.resistance_ohm, p.inductance_h, p.inertia(),
                                  p.viscous_nm_s_per_rad, p.coulomb_nm, 12.0)
    plant = DcMotor(p)
    traj = []
    for _ in range(400):
        plant.step((volts,), DT)
        traj.append(plant.state[1:3])
    # exact: (omega, i)' = A (omega, i) + u while omega > 0, from rest
    a = np.array([[-b / j, k / j, -tc / j], [-k / ind, -r / ind, volts / ind], [0.0, 0.0, 0.0]])
    for n in (5, 20, 100):
        exact = expm(a * n * DT) @ np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(traj[n - 1], exact[:2], rtol=2e-3, atol=1e-6)
    w_ss = (k * volts / r - tc) / (b + k * k / r)
    i_ss = (b * w_ss + tc) / k
    np.testing.assert_allclose(traj[-1], (w_ss, i_ss), rtol=1e-7)
