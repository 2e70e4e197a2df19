"""The 3-DOF spherical motor (seed 000): H, B, C against the rotor's Lagrangian, invariants, end stop."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from smc_msgs_py.schema import ParameterError
from smc_plant_sim.kernels.spherical import spherical_bias, spherical_inertia
from smc_plant_sim.plants.spherical import (
    SPHERICAL_PARAM_SETS,
    SphericalParams,
    SphericalPlant,
)
from smc_plant_sim.registry import plant_class

DT = 1.0e-3
I_A, I_Z = 5.0e-3, 2.0e-3


def kinetic(q: np.ndarray, dq: np.ndarray, i_a: float = I_A, i_z: float = I_Z) -> float:
    """T = 1/2 I_a (a'^2 cos^2 b + b'^2) + 1/2 I_z (a' sin b + g')^2 (J)."""
    _, b, _ = q
    da, db, dg = dq
    return 0.5 * i_a * (da**2 * math.cos(b) ** 2 + db**2) + 0.5 * i_z * (da * math.sin(b) + dg) ** 2


def mass_matrix_fd(q: np.ndarray) -> np.ndarray:
    """d^2 T / d dq^2 by central differences (exact for a quadratic form, up to rounding)."""
    h = 1.0e-2
    m = np.zeros((3, 3))
    zero = np.zeros(3)
    for i in range(3):
        for j in range(3):
            ei, ej = np.eye(3)[i] * h, np.eye(3)[j] * h
            m[i, j] = (kinetic(q, zero + ei + ej) - kinetic(q, zero + ei - ej) - kinetic(q, zero - ei + ej)
                       + kinetic(q, zero - ei - ej)) / (4.0 * h * h)
    return m


def euler_lagrange_bias_fd(q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """d/dt(dT/d dq) - dT/dq - M q'' = (sum_k dM/dq_k dq_k) dq - dT/dq, by finite differences of T."""
    h = 1.0e-5
    mdot = np.zeros((3, 3))
    dtdq = np.zeros(3)
    for k in range(3):
        e = np.eye(3)[k] * h
        mdot += (mass_matrix_fd(q + e) - mass_matrix_fd(q - e)) / (2.0 * h) * dq[k]
        dtdq[k] = (kinetic(q + e, dq) - kinetic(q - e, dq)) / (2.0 * h)
    return mdot @ dq - dtdq


def random_states(n: int, beta_max: float, seed: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.array([rng.uniform(-3, 3), rng.uniform(-beta_max, beta_max), rng.uniform(-3, 3)])
        out.append((q, rng.normal(0.0, 2.0, size=3)))
    return out


def test_registry_and_interface() -> None:
    assert plant_class("spherical") is SphericalPlant
    plant = SphericalPlant(SPHERICAL_PARAM_SETS["default"])
    assert plant.joint_names == ("alpha", "beta", "gamma")
    assert plant.controlled_joints == (0, 1, 2)
    assert plant.input_mode == "torque"
    assert plant.input_limits == (-1.0, 1.0)


def test_inertia_is_symmetric_positive_definite_over_the_workspace() -> None:
    beta_max = 0.5 * math.pi - 0.1
    for beta in np.linspace(-beta_max, beta_max, 61):
        h11, h13, h22, h33 = spherical_inertia(float(beta), I_A, I_Z)
        h31 = h13
        h = np.array([[h11, 0.0, h13], [0.0, h22, 0.0], [h31, 0.0, h33]])
        assert np.array_equal(h, h.T)
        assert np.linalg.eigvalsh(h).min() > 0.0
        # closed form of the determinant: I_a^2 I_z cos^2 beta
        assert abs(np.linalg.det(h) - I_A**2 * I_Z * math.cos(beta) ** 2) < 1.0e-12 * I_A**2 * I_Z


def test_equations_match_the_lagrangian() -> None:
    plant = SphericalPlant()
    for q, dq in random_states(8, 1.3):
        m_fd = mass_matrix_fd(q)
        h11, h13, h22, h33 = spherical_inertia(float(q[1]), I_A, I_Z)
        h31 = h13
        h = np.array([[h11, 0.0, h13], [0.0, h22, 0.0], [h31, 0.0, h33]])
        assert np.allclose(h, m_fd, rtol=0.0, atol=1.0e-9)
        bias_fd = euler_lagrange_bias_fd(q, dq)
        bias = np.array(spherical_bias(float(q[1]), *(float(v) for v in dq), I_A, I_Z))
        assert np.allclose(bias, bias_fd, rtol=1.0e-6, atol=1.0e-8)
        tau = np.array([0.2, -0.1, 0.05])
        acc = np.array(plant.derivatives(0.0, (*q, *dq), tuple(tau))[3:])
        assert np.allclose(acc, np.linalg.solve(m_fd, tau - bias_fd), rtol=1.0e-6, atol=1.0e-6)


def test_unforced_motion_conserves_energy_and_cyclic_momenta() -> None:
    """alpha and gamma are cyclic: p_alpha = dT/d alpha' and p_gamma = I_z (a' sin b + g') are constant."""
    plant = SphericalPlant()
    plant.reset((0.1, 0.3, -0.2, 0.8, -0.5, 6.0))

    def invariants() -> tuple[float, float, float]:
        a, b, g, da, db, dg = plant.state
        q, dq = np.array([a, b, g]), np.array([da, db, dg])
        p_a = I_A * da * math.cos(b) ** 2 + I_Z * math.sin(b) * (da * math.sin(b) + dg)
        return kinetic(q, dq), p_a, I_Z * (da * math.sin(b) + dg)

    start = invariants()
    beta_seen = 0.0
    for _ in range(5000):
        plant.step((0.0, 0.0, 0.0), DT)
        beta_seen = max(beta_seen, abs(plant.state[1]))
        now = invariants()
        for a, b in zip(now, start, strict=True):
            assert abs(a - b) < 1.0e-9 * max(1.0e-3, abs(b))
    assert beta_seen < plant.beta_limit_rad  # the stop was never touched: the balance is the free motion's
    assert beta_seen > 0.5  # and beta moved a lot (the coupling terms were exercised)


def test_damping_power_balance() -> None:
    """T(t) - T(0) = int (tau . q' - c |q'|^2) dt."""
    plant = SphericalPlant(SphericalParams(damping_nms=0.01))
    plant.reset((0.0, 0.2, 0.0, 1.0, 0.5, -2.0))
    tau = (0.01, -0.02, 0.005)

    def power(x: tuple[float, ...]) -> float:
        return sum(t * v - 0.01 * v * v for t, v in zip(tau, x[3:], strict=True))

    t0 = kinetic(np.array(plant.state[:3]), np.array(plant.state[3:]))
    work, prev = 0.0, plant.state
    h = 1.0e-4  # fine steps: the trapezoid quadrature of the work is then accurate to ~1e-7
    for _ in range(10000):
        plant.step(tau, h)
        work += 0.5 * h * (power(prev) + power(plant.state))
        prev = plant.state
    t1 = kinetic(np.array(plant.state[:3]), np.array(plant.state[3:]))
    assert abs(t1 - t0 - work) < 1.0e-5 * abs(work)
    assert abs(work) > 1.0e-3
    assert abs(plant.state[1]) < plant.beta_limit_rad


def test_end_stop_keeps_beta_away_from_the_singularity() -> None:
    plant = SphericalPlant(SphericalParams(beta_margin_rad=0.1))
    for _ in range(3000):
        plant.step((0.0, 0.2, 0.0), DT)  # pushes beta hard against the stop
        assert abs(plant.state[1]) <= 0.5 * math.pi - 0.1 + 1.0e-12
        assert all(math.isfinite(v) for v in plant.state)
    assert abs(plant.state[1] - (0.5 * math.pi - 0.1)) < 1.0e-12
    assert plant.state[4] == 0.0  # inelastic stop: no outward beta velocity


def test_parameters_are_checked() -> None:
    with pytest.raises(ParameterError, match="i_z_kgm2"):
        SphericalParams(i_a_kgm2=1.0e-3, i_z_kgm2=3.0e-3)
    with pytest.raises(ParameterError, match="beta0_rad"):
        SphericalParams(beta0_rad=1.5, beta_margin_rad=0.2)


def test_nominal_model_inverts_the_plant() -> None:
    """tau = input_for_accel(q, dq, a - drift) makes the plant accelerate at exactly a."""
    plant = SphericalPlant(SphericalParams(damping_nms=0.003))
    model = plant.nominal_model()
    for q, dq in random_states(6, 1.4, seed=9):
        a = np.array([3.0, -2.0, 5.0])
        f = model.drift(tuple(q), tuple(dq))
        tau = model.input_for_accel(tuple(q), tuple(dq), tuple(a - np.array(f)))
        acc = plant.derivatives(0.0, (*q, *dq), tau)[3:]
        assert np.allclose(acc, a, rtol=1.0e-9, atol=1.0e-9)
    km, kmax = model.gain_bounds()
    assert 0.0 < km <= 1.0 / I_A <= kmax


def test_constant_load_torque_condition() -> None:
    plant = SphericalPlant()
    plant.set_condition("load_torque_beta_nm", 0.01)
    plant.step((0.0, 0.0, 0.0), DT)
    # beta row is decoupled at rest: beta'' = tau / I_a
    assert abs(plant.state[4] - 0.01 / I_A * DT) < 1.0e-9
    with pytest.raises(KeyError):
        plant.set_condition("temperature_c", 20.0)


def test_batch_matches_scalar_runs() -> None:
    i_a: Any = np.array([4.0e-3, 5.0e-3, 7.0e-3])
    batch = SphericalPlant(SphericalParams(i_a_kgm2=i_a), batch=3)
    singles = [SphericalPlant(SphericalParams(i_a_kgm2=float(v))) for v in i_a]
    start = (0.0, 0.4, 0.0, 1.0, -0.5, 2.0)
    batch.reset(start)
    for s in singles:
        s.reset(start)
    for k in range(300):
        tau = (0.01 * math.sin(0.02 * k), 0.005, -0.01)
        batch.step(tau, DT)
        for s in singles:
            s.step(tau, DT)
    for i, s in enumerate(singles):
        assert np.allclose([c[i] for c in batch.state], s.state, rtol=0.0, atol=1.0e-12)
