"""The series elastic actuator plant (seed 002): energy balance, closed-form modes and equilibria."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plants.sea import SEA_PARAM_SETS, SeaNominalModel, SeaParams, SeaPlant, sea_params
from smc_plant_sim.registry import plant_class

DT = 1.0e-3


def energy(p: SeaParams, x: tuple[float, ...]) -> float:
    """Kinetic + spring + gravity energy (J), written here from the physics."""
    x1, x2, x3, x4 = x
    return (0.5 * p.j_l_kgm2 * x2**2 + 0.5 * p.j_m_kgm2 * x4**2 + 0.5 * p.k_s_nm_rad * (x1 - x3) ** 2
            + p.g_l_nm * (1.0 - math.cos(x1)))


def test_registry_and_tables() -> None:
    assert plant_class("sea") is SeaPlant
    c1, c2 = SEA_PARAM_SETS["case1"], SEA_PARAM_SETS["case2"]
    # seed 002, Table 1 and Table 2
    assert (c1.j_m_kgm2, c1.b_m_nms, c1.j_l_kgm2, c1.b_l_nms, c1.k_s_nm_rad, c1.g_l_nm) == (1.6, 0.0, 0.54, 0.0, 1126.0,
                                                                                           8.2)
    assert (c2.j_m_kgm2, c2.b_m_nms, c2.j_l_kgm2, c2.b_l_nms, c2.k_s_nm_rad, c2.g_l_nm) == (2.1, 0.2, 0.40, 0.2, 1000.0,
                                                                                           7.2)
    plant = SeaPlant(c1)
    assert plant.joint_names == ("load", "motor")
    assert plant.controlled_joints == (0,)
    assert plant.input_mode == "torque"
    assert plant.input_limits == (-50.0, 50.0)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ParameterError, match="j_l_kgm2"):
        SeaParams(j_l_kgm2=-1.0)
    with pytest.raises(ParameterError, match="case3"):
        sea_params("case3")
    with pytest.raises(ParameterError, match="input_mode"):
        SeaPlant().nominal_model(input_mode="voltage")


@pytest.mark.parametrize("gravity", [0.0, 8.2])
def test_unforced_energy_is_conserved(gravity: float) -> None:
    p = sea_params("case1", enable_disturbance=False, g_l_nm=gravity)
    plant = SeaPlant(p)
    plant.reset((0.6, -1.0, 0.2, 2.0))
    e0 = energy(p, plant.state)
    worst = 0.0
    for _ in range(5000):
        plant.step((0.0,), DT)
        worst = max(worst, abs(energy(p, plant.state) - e0))
    assert e0 > 50.0  # the spring is well loaded: a meaningful balance
    assert worst < 1.0e-6 * e0


def test_power_balance_with_damping_and_input() -> None:
    """E(T) - E(0) = int (u x4 - B_l x2^2 - B_m x4^2) dt, with u held constant."""
    p = sea_params("case2", enable_disturbance=False)
    plant = SeaPlant(p)
    plant.reset((0.3, 0.0, 0.1, 0.0))
    u = 12.0
    e0 = energy(p, plant.state)
    work = 0.0
    prev = plant.state
    for _ in range(3000):
        plant.step((u,), DT)
        x = plant.state
        power = [u * s[3] - p.b_l_nms * s[1] ** 2 - p.b_m_nms * s[3] ** 2 for s in (prev, x)]
        work += 0.5 * DT * (power[0] + power[1])
        prev = x
    assert abs(energy(p, plant.state) - e0 - work) < 1.0e-4 * max(1.0, abs(work))
    assert abs(work) > 1.0


def test_spring_mode_frequency() -> None:
    """Without gravity and damping the deflection oscillates at sqrt(K_s (1/J_l + 1/J_m))."""
    p = sea_params("case1", enable_disturbance=False, g_l_nm=0.0)
    plant = SeaPlant(p)
    plant.reset((0.01, 0.0, -0.01, 0.0))  # momentum zero: only the spring mode
    crossings = []
    prev = plant.state[0] - plant.state[2]
    for k in range(2000):
        plant.step((0.0,), DT)
        d = plant.state[0] - plant.state[2]
        if prev > 0.0 >= d or prev < 0.0 <= d:
            crossings.append((k + prev / (prev - d)) * DT)
        prev = d
    period = 2.0 * float(np.mean(np.diff(crossings)))
    expected = 2.0 * math.pi / math.sqrt(p.k_s_nm_rad * (1.0 / p.j_l_kgm2 + 1.0 / p.j_m_kgm2))
    assert abs(period - expected) < 1.0e-3 * expected


def test_static_equilibrium_under_constant_torque() -> None:
    """Settled with torque u0: G_l sin(theta_l) = u0 and theta_m - theta_l = u0 / K_s."""
    p = sea_params("case1", enable_disturbance=False, b_l_nms=2.0, b_m_nms=6.0)  # about critical damping
    plant = SeaPlant(p)
    u0 = 4.0
    for _ in range(20000):
        plant.step((u0,), DT)
    x1, x2, x3, x4 = plant.state
    assert abs(x2) < 1.0e-6 and abs(x4) < 1.0e-6
    assert abs(x1 - math.asin(u0 / p.g_l_nm)) < 1.0e-6
    assert abs((x3 - x1) - u0 / p.k_s_nm_rad) < 1.0e-8


def test_initial_state_balances_gravity() -> None:
    plant = SeaPlant(sea_params("case1", enable_disturbance=False, theta_l0_rad=0.4))
    for _ in range(200):
        plant.step((plant.params.g_l_nm * math.sin(0.4),), DT)  # the static holding torque
    assert abs(plant.state[0] - 0.4) < 1.0e-9
    assert abs(plant.state[1]) < 1.0e-9


def test_disturbances_and_de() -> None:
    base = SeaPlant(sea_params("case1", enable_disturbance=False))
    with_de = SeaPlant(sea_params("case1", enable_disturbance=False, enable_de=True))
    with_d = SeaPlant(sea_params("case1"))
    x = (0.3, 0.1, 0.2, -0.4)
    for t in (0.05, 0.3, 0.77, 1.6):
        a0 = base.derivatives(t, x, 5.0)
        a1 = with_de.derivatives(t, x, 5.0)
        assert abs((a1[1] - a0[1]) - 10.0 * math.sin(2.0 * math.pi * t)) < 1.0e-12
        assert a1[3] == a0[3]
        a2 = with_d.derivatives(t, x, 5.0)
        # reconstructed disturbances: bounded by A_l / J_l and A_m / J_m
        assert abs(a2[1] - a0[1]) <= 1.0 / 0.54 + 1.0e-12
        assert abs(a2[3] - a0[3]) <= 1.0 / 1.6 + 1.0e-12
    assert max(abs(with_d.load_accel_disturbance(t) - 0.0) for t in np.linspace(0, 4, 41)) > 1.0


def test_torque_is_clamped_and_measured() -> None:
    plant = SeaPlant(sea_params("case1", enable_disturbance=False))
    plant.step((500.0,), DT)
    m = plant.measure()
    assert m.effort[1] == 50.0
    assert m.position == (plant.state[0], plant.state[2])
    # the motor accelerates at (50 - spring) / J_m, not at 500 / J_m
    assert abs(plant.state[3] - 50.0 / 1.6 * DT) < 1.0e-3 * 50.0 / 1.6 * DT


def test_batch_matches_scalar_runs() -> None:
    ks = np.array([900.0, 1126.0, 1400.0])
    batch = SeaPlant(sea_params("case1", k_s_nm_rad=ks), batch=3)
    batch.reset((0.5, 0.0, 0.4, 0.0))
    singles = [SeaPlant(sea_params("case1", k_s_nm_rad=float(k))) for k in ks]
    for s in singles:
        s.reset((0.5, 0.0, 0.4, 0.0))
    for k in range(500):
        u = 20.0 * math.sin(0.01 * k)
        batch.step((u,), DT)
        for s in singles:
            s.step((u,), DT)
    for i, s in enumerate(singles):
        assert np.allclose([c[i] for c in batch.state], s.state, rtol=0.0, atol=1.0e-12)


def test_nominal_model_coefficients() -> None:
    """The paper's normalised form (eq. 2) reproduces the plant's accelerations."""
    p = sea_params("case2", enable_disturbance=False)
    plant = SeaPlant(p)
    m = plant.nominal_model()
    assert isinstance(m, SeaNominalModel)
    x1, x2, x3, x4, u = 0.4, -0.3, 0.45, 0.2, 7.0
    d = plant.derivatives(0.0, (x1, x2, x3, x4), u)
    assert abs(d[1] - (-m.a_l1 * x1 - m.a_l2 * x2 + m.a_l1 * x3 - m.a_l3 * math.sin(x1))) < 1.0e-9
    assert abs(d[3] - (m.a_m1 * x1 - m.a_m1 * x3 - m.a_m2 * x4 + m.a_m3 * u)) < 1.0e-9
    with pytest.raises(NotImplementedError):
        m.drift((x1,), (x2,))
