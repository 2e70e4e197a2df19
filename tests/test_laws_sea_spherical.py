"""SEA laws (PBSMC, backstepping, PID) and the adaptive SMC on the spherical motor, in closed loop.

The references are computed here in closed form, independently of the trajectory module:
seed 002's x'' = A sin(w t) - 5 x - 2 x', x(0) = 0.2, x'(0) = 0, and a critically damped step.
"""

from __future__ import annotations

import cmath
import math
from typing import Any

import numpy as np
import pytest

from smc_control.laws import law_class
from smc_control.laws.adaptive_smc import AdaptiveSmc, AdaptiveSmcParams
from smc_control.laws.base import ControllerConfig, Law, LawContext
from smc_control.laws.baselines import Constant, ConstantParams, Pid, PidParams, backstepping_gains
from smc_control.laws.pbsmc import PassivityBasedTwisting, PbsmcParams, boundary_layer_dynamics
from smc_control.simulator import make_law, make_plant
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.plants.sea import SeaPlant, sea_params
from smc_plant_sim.plants.spherical import SphericalPlant
from smc_plant_sim.trajectory_base import Trajectory

DT = 1.0e-3
Ref = tuple[tuple[float, ...], ...]


def sea_reference(amplitude: float, omega: float) -> Any:
    """x'' + 2x' + 5x = A sin(w t), x(0) = 0.2, x'(0) = 0: (x, x', x'', x''', x'''') in closed form."""
    den = (5.0 - omega**2) ** 2 + (2.0 * omega) ** 2
    p_sin, q_cos = amplitude * (5.0 - omega**2) / den, -amplitude * 2.0 * omega / den
    c1 = 0.2 - q_cos
    c2 = (c1 - omega * p_sin) / 2.0
    lam = complex(-1.0, 2.0)

    def sample(t: float) -> Ref:
        hom = complex(c1, -c2) * cmath.exp(lam * t)
        part = complex(q_cos, -p_sin) * cmath.exp(1j * omega * t)
        return (tuple((hom * lam**k + part * (1j * omega) ** k).real for k in range(5)),)

    return sample


def closed_loop(plant: Plant, law: Law, reference: Any, duration_s: float) -> dict[str, np.ndarray]:
    """for k: m = plant.measure(); out = law.step(t, m.position, ref(t), dt); plant.step(out.command, dt)."""
    n = round(duration_s / DT)
    t = np.arange(n) * DT
    joints = plant.controlled_joints
    err = np.zeros((n, len(joints)))
    cmd = np.zeros((n, len(plant.input_names)))
    gains: list[dict[str, Any]] = []
    for k in range(n):
        m = plant.measure()
        ref = reference(t[k])
        out = law.step(float(t[k]), m.position, ref, DT)
        plant.step(out.command, DT)
        err[k] = [m.position[j] - ref[i][0] for i, j in enumerate(joints)]
        cmd[k] = out.command
        gains.append(out.gains)
    return {"t": t, "e": err, "u": cmd, "gains": np.array([g.get("K", (0.0,)) for g in gains])}


def sea_run(law_name: str, *, de: bool = False, case: str = "case1", duration_s: float = 5.0,
            law_params: dict[str, Any] | None = None) -> dict[str, float]:
    plant = make_plant("sea", {"param_set": case, "enable_de": de})
    law = make_law(law_name, plant=plant, overrides=law_params)
    ref = sea_reference(10.0, math.pi) if case == "case1" else sea_reference(8.0, 2.0 * math.pi)
    r = closed_loop(plant, law, ref, duration_s)
    late = r["t"] >= 1.0
    return {"emax": float(np.abs(r["e"][late]).max()), "umax": float(np.abs(r["u"]).max())}


def test_closed_form_reference_satisfies_its_ode() -> None:
    ref = sea_reference(10.0, math.pi)
    r0 = ref(0.0)[0]
    assert abs(r0[0] - 0.2) < 1.0e-12 and abs(r0[1]) < 1.0e-12
    for t in (0.3, 1.7, 4.2):
        x = ref(t)[0]
        assert abs(x[2] - (10.0 * math.sin(math.pi * t) - 5.0 * x[0] - 2.0 * x[1])) < 1.0e-9
        h = 1.0e-6
        assert abs((ref(t + h)[0][3] - ref(t - h)[0][3]) / (2 * h) - x[4]) < 1.0e-4


def test_laws_are_registered() -> None:
    assert law_class("pbsmc") is PassivityBasedTwisting
    assert law_class("pid") is Pid
    assert law_class("constant") is Constant
    assert law_class("adaptive_smc") is AdaptiveSmc
    assert law_class("backstepping").__name__ == "Backstepping"


def test_pbsmc_meets_the_paper_bounds_on_case1() -> None:
    """Seed 002: PBSMC error within +-0.05 rad after the first second (+-0.07 with dE), torque <= 50 N m."""
    plain = sea_run("pbsmc")
    with_de = sea_run("pbsmc", de=True)
    assert plain["emax"] < 0.05
    assert with_de["emax"] < 0.07
    assert plain["umax"] <= 50.0 and with_de["umax"] <= 50.0


@pytest.mark.parametrize("de", [False, True])
def test_seed002_ordering_pbsmc_backstepping_pid(de: bool) -> None:
    errors = {name: sea_run(name, de=de)["emax"] for name in ("pbsmc", "backstepping", "pid")}
    assert errors["pbsmc"] < errors["backstepping"] < errors["pid"]


def test_pbsmc_on_case2() -> None:
    assert sea_run("pbsmc", case="case2", de=True)["emax"] < 0.07


def test_literal_sign_outer_loop_loses_the_twisting_damping() -> None:
    """With +-50 N m the literal sign in law (8) is a relay on s3 alone: no convergence."""
    literal = sea_run("pbsmc", duration_s=3.0, law_params={"outer_switch": "sign"})
    assert literal["emax"] > 0.2


def test_default_widths_give_the_documented_boundary_layer_loops() -> None:
    p = PbsmcParams()
    w_l, z_l = boundary_layer_dynamics(p.alpha_l, p.phi_l_rad, p.phi_l_dot_rad_s, p.twist_ratio)
    w_m, z_m = boundary_layer_dynamics(p.alpha_m, p.phi_m_rad, p.phi_m_dot_rad_s, p.twist_ratio)
    assert abs(w_l - 25.0) < 0.1 and abs(z_l - 0.9) < 0.01
    assert abs(w_m - 100.0) < 0.1 and abs(z_m - 0.9) < 0.01
    spring_mode = math.sqrt(1126.0 * (1.0 / 0.54 + 1.0 / 1.6))
    assert w_l < spring_mode < w_m


def test_backstepping_without_disturbance_converges() -> None:
    """Exact model, no disturbance: V = 1/2 |z|^2 decays, so the error goes to (numerically) zero."""
    plant = SeaPlant(sea_params("case1", enable_disturbance=False))
    law = make_law("backstepping", plant=plant)
    r = closed_loop(plant, law, sea_reference(10.0, math.pi), 4.0)
    late = r["t"] >= 2.0
    assert float(np.abs(r["e"][late]).max()) < 2.0e-3


def test_backstepping_gains_are_the_characteristic_polynomial() -> None:
    c = (3.0, 5.0, 7.0, 11.0)
    a = np.array([[-c[0], 1, 0, 0], [-1, -c[1], 1, 0], [0, -1, -c[2], 1], [0, 0, -1, -c[3]]], dtype=float)
    k0, k1, k2, k3 = backstepping_gains(c)
    assert np.allclose(np.poly(a), [1.0, k3, k2, k1, k0])
    companion = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-k0, -k1, -k2, -k3]])
    assert np.allclose(np.sort_complex(np.linalg.eigvals(companion)), np.sort_complex(np.linalg.eigvals(a)))


def sea_pid_poles(kp: float, ki: float, kd: float, kv: float) -> np.ndarray:
    """Closed-loop poles of Case 1 linearized at theta = 0 under u = -kp e - ki int e - kd x2 - kv (x4 - x2)."""
    jm, jl, ks, gl = 1.6, 0.54, 1126.0, 8.2
    a = np.zeros((5, 5))  # states: int e, x1, x2, x3, x4
    a[0, 1] = a[1, 2] = a[3, 4] = 1.0
    a[2, 1], a[2, 3] = -(ks + gl) / jl, ks / jl
    a[4, 1], a[4, 3] = ks / jm, -ks / jm
    a[4] += np.array([-ki, -kp, -(kd - kv), 0.0, -kv]) / jm
    return np.linalg.eigvals(a)


def test_pid_on_the_load_alone_cannot_stabilize_case1_but_the_default_does() -> None:
    for wc in (2.0, 5.0, 10.0):  # rigid-body designs on J_l + J_m, triple pole at -wc
        j = 2.14
        assert sea_pid_poles(3 * j * wc**2, j * wc**3, 3 * j * wc, 0.0).real.max() > 0.0
    p = PidParams()
    assert sea_pid_poles(p.kp, p.ki, p.kd, p.kv).real.max() < -10.0


def pid_alone(antiwindup: str, steps: int = 5000) -> Pid:
    """A PID whose plant cannot follow: position stuck at 0, reference 1 rad, output limits +-1."""
    law = Pid(PidParams(antiwindup=antiwindup),
              context=LawContext(n_joints=1, dt_s=DT, model=None, u_min=-1.0, u_max=1.0,
                                 config=ControllerConfig(output_mode="torque")))
    for k in range(steps):
        out = law.step(k * DT, (0.0,), ((1.0, 0.0, 0.0, 0.0),), DT)
        assert out.command[0] == 1.0
    return law


def test_pid_antiwindup_keeps_the_integrator_bounded() -> None:
    p = PidParams()
    e = -1.0
    # back-calculation: I' = -ki e + (u_sat - u_raw)/T_t = 0 at I* = u_sat - ki e T_t + kp e
    i_star = 1.0 - p.ki * e * p.tracking_time_s + p.kp * e
    back = pid_alone("back_calculation")
    assert abs(back.integral[0] - i_star) < 1.0e-3 * abs(i_star)
    # conditional integration: frozen while saturated and pushing further
    assert pid_alone("conditional").integral[0] == 0.0
    # none: winds up as ki |e| t (what the two schemes prevent)
    wound = pid_alone("none").integral[0]
    assert abs(wound - p.ki * 5.0) < 1.0e-6 * p.ki
    assert wound > 10.0 * abs(i_star)


def test_constant_law_is_saturated_open_loop() -> None:
    plant = SeaPlant(sea_params("case1"))
    law = Constant(ConstantParams(u=80.0),
                   context=LawContext(n_joints=1, dt_s=DT, model=None, u_min=-50.0, u_max=50.0,
                                      config=ControllerConfig(output_mode="torque")))
    out = law.step(0.0, plant.measure().position, ((0.0, 0.0, 0.0, 0.0),), DT)
    assert out.command == (50.0,)
    assert out.saturated == (True,)


def test_sea_laws_refuse_a_wrong_setup() -> None:
    plant = SeaPlant()
    law = make_law("pbsmc", plant=plant)
    with pytest.raises(ValueError, match="theta_m"):
        law.step(0.0, (0.0,), ((0.0, 0.0, 0.0, 0.0),), DT)
    sph = SphericalPlant()
    with pytest.raises(ParameterError):
        make_law("pbsmc", plant=sph)


# -- adaptive SMC on the spherical motor ---------------------------------------------------

def smooth_step(targets: tuple[float, ...], tau_s: float = 0.05) -> Any:
    """r = A (1 - e^(-t/tau) (1 + t/tau)) per joint, with three derivatives."""
    def sample(t: float) -> Ref:
        x = t / tau_s
        ex = math.exp(-x)
        return tuple((a * (1 - ex * (1 + x)), a * x * ex / tau_s, a * ex * (1 - x) / tau_s**2,
                      a * ex * (x - 2) / tau_s**3) for a in targets)
    return sample


def spherical_run(law_params: dict[str, Any], loads: dict[str, float] | None = None,
                  duration_s: float = 2.0) -> dict[str, Any]:
    plant = make_plant("spherical")
    for name, value in (loads or {}).items():
        plant.set_condition(name, value)
    law = make_law("adaptive_smc", plant=plant, config={"lambda_per_s": 20.0, "diff_lipschitz": 5000.0},
                   overrides=law_params)
    r = closed_loop(plant, law, smooth_step((0.5, 0.3, -0.4)), duration_s)
    assert isinstance(law, AdaptiveSmc)
    r["theta"] = np.array(law.theta)
    return r


LOADS = {"load_torque_beta_nm": 0.1, "load_torque_alpha_nm": -0.05}


def test_adaptive_gain_learns_a_constant_disturbance() -> None:
    """Beta's row is decoupled: a load torque tau on beta needs K_beta = tau / I_a = 20 rad/s^2."""
    r = spherical_run({"gamma": 100.0}, LOADS)
    k_beta = r["gains"][-200:, 1]
    assert abs(float(np.mean(k_beta)) - 0.1 / 5.0e-3) < 0.1 * 20.0
    fixed = spherical_run({"gamma": 0.0}, LOADS)
    late = r["t"] >= 1.0
    rms = float(np.sqrt(np.mean(r["e"][late] ** 2)))
    assert rms < 0.2 * float(np.sqrt(np.mean(fixed["e"][late] ** 2)))


def test_adaptive_gains_stay_within_the_projection_bound() -> None:
    bound = 5.0  # smaller than the 20 rad/s^2 the load needs: the projection must act
    r = spherical_run({"gamma": 100.0, "theta_max": bound}, LOADS, duration_s=1.5)
    assert float(np.abs(r["theta"]).max()) <= bound
    assert float(np.abs(r["theta"]).max()) == bound
    assert float(np.abs(r["gains"]).max()) <= bound + 1.0e-12


def test_magnitude_reading_keeps_nonnegative_bounded_gains() -> None:
    r = spherical_run({"adaptation": "magnitude", "gamma": 100.0, "theta_max": 50.0}, LOADS)
    assert float(r["theta"].min()) >= 0.0 and float(r["theta"].max()) <= 50.0
    assert float(np.abs(r["e"][r["t"] >= 1.0]).max()) < 0.02


def test_memberships_are_normalised_everywhere() -> None:
    law = make_law("adaptive_smc", plant=make_plant("spherical"))
    assert isinstance(law, AdaptiveSmc)
    for s in (-1.0e6, -2.0, -0.3, 0.0, 0.7, 2.0, 1.0e6):
        z = law.memberships(s)
        assert len(z) == AdaptiveSmcParams().n_sets
        assert abs(sum(z) - 1.0) < 1.0e-12 and min(z) >= 0.0


def test_adaptive_smc_chatters_less_than_a_switching_smc() -> None:
    """Seed 000: less chattering than SMC with equivalent control (a reference implementation here:
    tau = H (r'' - lambda e' - K sign S) + B.. + C.., K = 20 rad/s^2)."""
    plant = make_plant("spherical")
    model = plant.nominal_model()
    ref = smooth_step((0.5, 0.3, -0.4))
    x_prev: Any = None
    tv_smc = 0.0
    for k in range(2000):
        t = k * DT
        q = plant.state[:3]
        dq = plant.state[3:]  # true velocities: the reference SMC gets the best possible estimate
        r = ref(t)
        acc = []
        for j in range(3):
            e, de = q[j] - r[j][0], dq[j] - r[j][1]
            s = de + 20.0 * e
            acc.append(r[j][2] - 20.0 * de - 20.0 * math.copysign(1.0, s))
        f = model.drift(q, dq)
        tau = tuple(max(-1.0, min(1.0, u)) for u in model.input_for_accel(q, dq, tuple(a - b for a, b in
                                                                                      zip(acc, f, strict=True))))
        if x_prev is not None:
            tv_smc += sum(abs(a - b) for a, b in zip(tau, x_prev, strict=True))
        x_prev = tau
        plant.step(tau, DT)
    r_adapt = spherical_run({}, None)
    tv_adapt = float(np.abs(np.diff(r_adapt["u"], axis=0)).sum())
    assert tv_adapt < 0.5 * tv_smc


def test_adaptive_smc_needs_a_model_and_surface_s2() -> None:
    ctx = LawContext(n_joints=1, dt_s=DT, model=None, u_min=-1.0, u_max=1.0,
                     config=ControllerConfig(output_mode="torque"))
    with pytest.raises(ParameterError, match="model"):
        AdaptiveSmc(context=ctx)
    with pytest.raises(ParameterError, match="surface"):
        make_law("adaptive_smc", plant=make_plant("spherical"), config={"surface": "s1"})


def test_trajectory_module_agrees_with_the_closed_form_when_present() -> None:
    """Once smc_plant_sim.trajectories.SeaCase1 exists, it must be the same reference."""
    try:
        from smc_plant_sim.trajectories import SeaCase1
    except ImportError:
        pytest.skip("smc_plant_sim.trajectories is not there yet")
    traj: Trajectory = SeaCase1()
    ref = sea_reference(10.0, math.pi)
    for t in (0.0, 0.5, 2.3, 7.9):
        assert np.allclose(traj.sample(t)[0][:4], ref(t)[0][:4], atol=1.0e-6)


def test_pbsmc_warm_start_is_bumpless() -> None:
    """Switching from backstepping to PBSMC mid-run: the first PBSMC command equals the one in force."""
    plant = SeaPlant(sea_params("case1"))
    ref = sea_reference(10.0, math.pi)
    first = make_law("backstepping", plant=plant)
    out = None
    for k in range(1500):
        m = plant.measure()
        out = first.step(k * DT, m.position, ref(k * DT), DT)
        plant.step(out.command, DT)
    assert out is not None
    second = make_law("pbsmc", plant=plant)
    second.warm_start(out.command, first.export_estimates())
    m = plant.measure()
    switched = second.step(1500 * DT, m.position, ref(1500 * DT), DT)
    assert abs(switched.command[0] - out.command[0]) < 1.0e-9
    worst = 0.0
    for k in range(1501, 2500):
        m = plant.measure()
        o = second.step(k * DT, m.position, ref(k * DT), DT)
        plant.step(o.command, DT)
        worst = max(worst, abs(m.position[0] - ref(k * DT)[0][0]))
    assert worst < 0.05
