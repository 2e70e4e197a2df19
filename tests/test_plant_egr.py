"""The EGR valve plant (seed 001, models.md section 1): static balances, breakaway, temperature,
energy, limits, batch, sensors, the nominal model and accuracy against an independent ODE solution.

Every expectation is computed here from the parameter values and the equations of
``shared/notes/models.md`` section 1, never from the plant's internals.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from smc_control.simulator import Scenario, run
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plants.egr import EGR_PARAM_SETS, EgrParams, EgrPlant
from smc_plant_sim.registry import plant_class

DT = 1.0e-3
ALPHA_CU = 0.00393  # copper resistance coefficient (1/K), models.md section 1


def k_a(p: EgrParams) -> float:
    """K_a = K_em r at the output shaft (N m/A)."""
    return p.k_em_nm_per_a * p.gear_ratio


def r_ohm(p: EgrParams, temperature_c: float) -> float:
    """R(T) = R20 (1 + 0.00393 (T - 20)) (ohm)."""
    return p.resistance_20c_ohm * (1.0 + ALPHA_CU * (temperature_c - 20.0))


def drive_nm(p: EgrParams, volts: float, temperature_c: float = 20.0) -> float:
    """Stall torque K_a V / R(T) of a voltage (N m)."""
    return k_a(p) * volts / r_ohm(p, temperature_c)


def volts_for(p: EgrParams, torque_nm: float, temperature_c: float = 20.0) -> float:
    """The voltage whose stall torque is ``torque_nm``."""
    return torque_nm * r_ohm(p, temperature_c) / k_a(p)


def band_rad(p: EgrParams, volts: float, temperature_c: float = 20.0) -> tuple[float, float, float, float]:
    """Static balance K_a V/R = K theta + T_pc +- f: (lo, lo_coulomb, hi_coulomb, hi) angles (rad).

    lo/hi use the breakaway level T_s (the widest band a resting valve may hold); the inner
    pair uses T_c, where a valve that slid into place stops (the Coulomb side).
    """
    net = drive_nm(p, volts, temperature_c) - p.precompression_nm
    k = p.spring_nm_per_rad
    return ((net - p.static_friction_nm) / k, (net - p.coulomb_friction_nm) / k,
            (net + p.coulomb_friction_nm) / k, (net + p.static_friction_nm) / k)


def run_const(plant: EgrPlant, u: float, n: int) -> list[tuple[float, ...]]:
    """Hold ``u`` for ``n`` control periods; the state (theta, w, z) after each."""
    out = []
    for _ in range(n):
        plant.step((u,), DT)
        out.append(tuple(float(x) for x in plant.state))
    return out


# -- the tables --------------------------------------------------------------------------
def test_registry_and_parameter_sets() -> None:
    assert plant_class("egr") is EgrPlant
    rec, lit = EGR_PARAM_SETS["recommended"], EGR_PARAM_SETS["table1_literal"]
    # seed 001, Table 1 (SI)
    for p in (rec, lit):
        assert (p.gear_ratio, p.k_em_nm_per_a, p.spring_nm_per_rad, p.resistance_20c_ohm) == (27.5, 13.82e-3,
                                                                                                60.88e-3, 3.35)
        assert (p.precompression_nm, p.static_friction_nm, p.coulomb_friction_nm) == (119.4e-3, 51.2e-3, 47.13e-3)
        assert (p.stribeck_velocity_rad_s, p.sigma0_nm_per_rad, p.sigma2_nm_s_per_rad) == (0.002, 2800.0, 0.012)
    assert lit.inertia_kg_m2 == 9.65e-7 and lit.sigma1_nm_s_per_rad == 53.0
    assert rec.inertia_kg_m2 == pytest.approx(9.65e-7 * 27.5**2, rel=1e-12)  # J r^2 = 7.30e-4
    assert rec.sigma1_nm_s_per_rad == pytest.approx(53.0e-3)
    # the checks of models.md: K = K_a/(K_spr R) = 1.86 rad/V for both; w_n 9.13 vs 251 rad/s
    assert k_a(rec) / (rec.spring_nm_per_rad * rec.resistance_20c_ohm) == pytest.approx(1.86, abs=0.01)
    assert math.sqrt(rec.spring_nm_per_rad / rec.inertia_kg_m2) == pytest.approx(9.13, abs=0.01)
    assert math.sqrt(lit.spring_nm_per_rad / lit.inertia_kg_m2) == pytest.approx(251.0, abs=0.5)
    plant = EgrPlant()
    assert plant.joint_names == ("valve",) and plant.controlled_joints == (0,)
    assert plant.input_mode == "voltage" and plant.input_limits == (-12.0, 12.0)


# -- statics -------------------------------------------------------------------------------
def test_constant_voltage_settles_in_the_friction_band_on_the_coulomb_side() -> None:
    """Constant law, open loop: the valve opens from closed and stops where K_a V/R = K theta + T_pc + f."""
    p = EgrParams()
    # a voltage whose breakaway-limited band starts 0.3 rad open
    volts = volts_for(p, 0.3 * p.spring_nm_per_rad + p.precompression_nm + p.static_friction_nm)
    res = run(Scenario(plant="egr", law="constant", law_params={"u": volts}, trajectory="step", duration_s=6.0))
    theta = res.position[:, 0]
    assert np.allclose(res.command[:, 0], volts)
    lo, lo_c, _, hi = band_rad(p, volts)
    assert lo == pytest.approx(0.3)
    assert lo <= theta[-1] <= hi  # the static balance with |f| <= T_s
    # approached from below, friction opposed the opening: it ends between the T_s and T_c edges
    assert theta[-1] <= lo_c + 1.0e-3
    assert theta[-1] - lo < 0.1 * (hi - lo)
    # and it has stopped (it sticks at about 4.2 s: stiction holds it, no creep over the last second)
    assert abs(theta[-1] - theta[-1001]) < 1.0e-9


def test_constant_voltage_from_above_ends_on_the_upper_side() -> None:
    """Released from the open stop, the spring closes it until the friction (now opposite) holds it."""
    p = EgrParams(initial_position_rad=math.pi / 2.0)
    volts = volts_for(p, 1.2 * p.spring_nm_per_rad + p.precompression_nm - p.static_friction_nm)
    plant = EgrPlant(p)
    theta = run_const(plant, volts, 6000)[-1][0]
    lo, _, hi_c, hi = band_rad(p, volts)
    assert hi == pytest.approx(1.2)
    assert hi_c - 1.0e-3 <= theta <= hi
    assert theta > lo + 0.9 * (hi - lo)


@pytest.mark.parametrize("fraction", [0.95, 1.05])
def test_breakaway_at_the_closed_stop(fraction: float) -> None:
    """No motion while K_a V/R < T_pc + T_s; motion once it clearly exceeds it."""
    p = EgrParams()
    volts = fraction * volts_for(p, p.precompression_nm + p.static_friction_nm)
    plant = EgrPlant(p)
    states = run_const(plant, volts, 3000)
    theta = np.array([s[0] for s in states])
    bristle_rad = p.static_friction_nm / p.sigma0_nm_per_rad  # largest elastic bristle deflection, 18 urad
    if fraction < 1.0:
        # Stuck. Under a voltage STEP the lightly damped bristle mode (zeta about 0.04) overshoots and
        # LuGre's plastic part lets the shaft creep a little: the exact ODE (Radau) ends at 9.5 x the
        # elastic deflection (0.17 mrad, see test_presliding_creep_matches_radau). 20 x = 0.37 mrad is
        # still 500 times less than the motion at 5 % above.
        assert theta.min() >= 0.0
        assert theta.max() < 20.0 * bristle_rad
        assert abs(theta[-1] - theta[999]) < 1.0e-9  # held: no creep after the transient
        assert abs(states[-1][1]) < 1.0e-9
    else:
        assert theta[-1] > 0.05  # > 2500 bristle deflections: it slid
        # and where it stops obeys the static balance
        lo, _, _, hi = band_rad(p, volts)
        assert max(lo, 0.0) <= theta[-1] <= hi


@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_temperature_shifts_the_balance_as_resistance_says(temperature_c: float) -> None:
    """R(100) = 1.31 R20: the same 2.2 V drives 31 % less torque, the settled angle follows the closed form."""
    volts = 2.2
    p = EgrParams(temperature_c=temperature_c)
    plant = EgrPlant(p)
    assert plant.nominal_model().r_ohm == pytest.approx(r_ohm(p, temperature_c), rel=1e-12)
    theta = run_const(plant, volts, 6000)[-1][0]
    lo, lo_c, _, hi = band_rad(p, volts, temperature_c)
    assert lo <= theta <= min(lo_c + 1.0e-3, hi)
    # the band at the other temperature does not contain it: the shift is real (1.34 rad of 1.57)
    other = 100.0 if temperature_c == 20.0 else 20.0
    lo_o, lo_c_o, _, _ = band_rad(p, volts, other)
    assert not lo_o <= theta <= lo_c_o + 1.0e-3


def test_static_gain_matches_the_nominal_model() -> None:
    """Two settled angles (both approached from below) differ by K_a dV / (K_spr R): the model's dc gain."""
    p = EgrParams()
    finals = [run_const(EgrPlant(p), v, 6000)[-1][0] for v in (1.8, 2.2)]
    gain = (finals[1] - finals[0]) / 0.4
    expected = k_a(p) / (p.spring_nm_per_rad * p.resistance_20c_ohm)
    # the stopping friction level differs a little between the two runs (T_c..T_s): 3 %
    assert gain == pytest.approx(expected, rel=0.03)
    assert EgrPlant(p).nominal_model().dc_gain_rad_per_unit == pytest.approx(expected, rel=1e-12)


# -- energy --------------------------------------------------------------------------------
def test_unforced_undamped_energy_is_conserved() -> None:
    """Torque mode, u = 0, every friction and damping term 0: J w^2/2 + K theta^2/2 + T_pc theta is constant."""
    p = EgrParams(input_mode="torque", static_friction_nm=0.0, coulomb_friction_nm=0.0, sigma0_nm_per_rad=0.0,
                   sigma1_nm_s_per_rad=0.0, sigma2_nm_s_per_rad=0.0,
                   travel_min_rad=-2.0 * math.pi, travel_max_rad=2.0 * math.pi)
    J, K, T_pc = p.inertia_kg_m2, p.spring_nm_per_rad, p.precompression_nm
    theta0, w0 = 0.0, 5.0

    def energy(theta: float, w: float) -> float:
        return 0.5 * J * w * w + 0.5 * K * theta * theta + T_pc * theta

    plant = EgrPlant(p)
    plant.reset((theta0, w0, 0.0))
    e0 = energy(theta0, w0)
    swing = e0 + T_pc**2 / (2.0 * K)  # energy above the equilibrium theta_eq = -T_pc/K
    period = 2.0 * math.pi * math.sqrt(J / K)
    states = run_const(plant, 0.0, round(4.0 * period / DT))
    drift = max(abs(energy(s[0], s[1]) - e0) for s in states)
    assert swing > 0.1  # a well-loaded oscillation
    assert drift < 1.0e-12 * swing
    # and it really oscillated about -T_pc/K with the closed-form amplitude
    theta_eq = -T_pc / K
    amplitude = math.hypot(theta0 - theta_eq, w0 * math.sqrt(J / K))
    thetas = [s[0] for s in states]
    assert min(thetas) == pytest.approx(theta_eq - amplitude, abs=1.0e-3)
    assert max(thetas) == pytest.approx(theta_eq + amplitude, abs=1.0e-3)


# -- limits --------------------------------------------------------------------------------
def test_end_stops_hold_and_the_spring_returns_it_closed() -> None:
    p = EgrParams()
    plant = EgrPlant(p)
    opening = run_const(plant, 12.0, 1500)
    assert max(s[0] for s in opening) <= p.travel_max_rad
    assert opening[-1][0] == p.travel_max_rad and opening[-1][1] == 0.0  # resting on the open stop
    closing = run_const(plant, -12.0, 1500)
    assert min(s[0] for s in closing) >= p.travel_min_rad
    assert closing[-1][0] == p.travel_min_rad and closing[-1][1] == 0.0
    # fail-safe: from open with no voltage, K theta + T_pc > T_s everywhere, so it reaches the closed stop
    run_const(plant, 12.0, 1500)
    assert run_const(plant, 0.0, 3000)[-1][0] == p.travel_min_rad


def test_input_is_clamped_to_the_supply() -> None:
    a, b = EgrPlant(), EgrPlant()
    for _ in range(200):
        a.step((50.0,), DT)
        b.step((12.0,), DT)
    assert a.applied_input == 12.0
    assert a.state == b.state
    a.step((-1.0e3,), DT)
    assert a.applied_input == -12.0
    # torque mode: clamped to the stall torque K_a * supply / R
    p = EgrParams(input_mode="torque")
    plant = EgrPlant(p)
    plant.step((10.0,), DT)
    stall = drive_nm(p, p.supply_v)
    assert plant.applied_input == pytest.approx(stall, rel=1e-12)
    assert plant.input_limits == pytest.approx((-stall, stall), rel=1e-12)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step((0.0,), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        plant.step((math.nan,), DT)


def test_literal_table1_set_is_stable_at_1khz() -> None:
    """J = 9.65e-7 and sigma1 = 53 (fastest pole about -5e7 1/s): bounded, no ringing, and it settles."""
    p = EGR_PARAM_SETS["table1_literal"]
    volts = 2.2
    states = run_const(EgrPlant(p), volts, 6000)
    theta = np.array([s[0] for s in states])
    w = np.array([s[1] for s in states])
    assert np.all(np.isfinite(theta)) and np.all(np.isfinite(w))
    assert np.all((theta >= p.travel_min_rad) & (theta <= p.travel_max_rad))
    assert np.max(np.abs(w)) <= p.supply_v / k_a(p)  # never faster than the no-load speed
    # overdamped (zeta about 89): the angle only rises, no sample-to-sample ringing
    assert np.all(np.diff(theta) >= -1.0e-12)
    lo, lo_c, _, _ = band_rad(p, volts)
    assert lo <= theta[-1] <= lo_c + 1.0e-3


# -- batch and sensors ----------------------------------------------------------------------
def test_batch_of_temperatures_equals_scalar_runs() -> None:
    temps = np.array([20.0, 45.0, 70.0, 100.0])
    batch = EgrPlant(EgrParams(temperature_c=temps), batch=4)
    scalars = [EgrPlant(EgrParams(temperature_c=float(t))) for t in temps]
    for k in range(1500):
        volts = 2.2 + 1.5 * math.sin(2.0 * math.pi * 2.0 * k * DT)
        batch.step((volts,), DT)
        for s in scalars:
            s.step((volts,), DT)
    for i, s in enumerate(scalars):
        for got, want in zip(batch.state, s.state, strict=True):
            assert abs(float(got[i]) - want) <= 1.0e-12 * max(1.0, abs(want))
    thetas = batch.state[0]
    assert np.ptp(thetas) > 0.1  # the four scenarios really differ


def test_batch_shapes_are_checked() -> None:
    with pytest.raises(ParameterError, match="batch"):
        EgrPlant(EgrParams(temperature_c=np.array([20.0, 100.0])))
    with pytest.raises(ParameterError, match="temperature_c"):
        EgrPlant(EgrParams(temperature_c=np.array([20.0, 100.0])), batch=3)


def test_encoder_quantization_puts_positions_on_the_grid() -> None:
    res = 2.0 * math.pi / 4096.0
    plant = EgrPlant(EgrParams(encoder_counts_per_rev=4096))
    counts = set()
    for k in range(400):
        plant.step((3.0 if k < 200 else 1.5,), DT)
        m = plant.measure()
        theta = plant.state[0]
        n = m.position[0] / res
        assert abs(n - round(n)) < 1.0e-9
        assert abs(m.position[0] - theta) <= 0.5 * res + 1.0e-15
        counts.add(round(n))
    assert len(counts) > 50  # it moved across many counts


def test_noise_is_seeded_and_reproducible() -> None:
    std = 1.0e-3
    p = EgrParams(noise_std_rad=std)

    def samples(seed: int, n: int = 2000) -> np.ndarray:
        plant = EgrPlant(p, seed=seed)  # at rest on the closed stop: theta = 0 exactly
        return np.array([plant.measure().position[0] for _ in range(n)])

    a, b, c = samples(7), samples(7), samples(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # Gaussian with the given std: sample std within 10 % (about 6 standard errors), mean within 4 sigma/sqrt(n)
    assert float(np.std(a)) == pytest.approx(std, rel=0.1)
    assert abs(float(np.mean(a))) < 4.0 * std / math.sqrt(a.size)
    # reset restarts the sequence
    plant = EgrPlant(p, seed=7)
    first = [plant.measure().position[0] for _ in range(5)]
    plant.reset()
    assert [plant.measure().position[0] for _ in range(5)] == first == list(a[:5])
    # a batch is seeded too
    pb = EgrParams(noise_std_rad=np.full(3, std))
    x = EgrPlant(pb, batch=3, seed=1).measure().position[0]
    y = EgrPlant(pb, batch=3, seed=1).measure().position[0]
    assert np.array_equal(x, y) and np.ptp(x) > 0.0


def test_parameter_out_of_range_names_parameter_value_and_range() -> None:
    with pytest.raises(ParameterError, match=r"sigma0_nm_per_rad = -1\.0 is outside its range \[0, 1e\+08\]"):
        EgrParams(sigma0_nm_per_rad=-1.0)
    with pytest.raises(ParameterError, match=r"temperature_c = 200\.0 .*\[-40, 150\] degC"):
        EgrParams(temperature_c=200.0)
    # a batch names the first offending element (the schema shows it as np.float64(200.0))
    with pytest.raises(ParameterError, match=r"temperature_c = (np\.float64\()?200\.0.*\[-40, 150\]"):
        EgrParams(temperature_c=np.array([20.0, 200.0]))
    with pytest.raises(ParameterError, match=r"coulomb_friction_nm.*static_friction_nm"):
        EgrParams(coulomb_friction_nm=0.06)
    with pytest.raises(ParameterError, match="initial_position_rad"):
        EgrParams(initial_position_rad=2.0)
    with pytest.raises(ParameterError, match="travel_min_rad"):
        EgrParams(travel_min_rad=1.0, travel_max_rad=0.5)
    with pytest.raises(ParameterError, match="input_mode"):
        EgrParams(input_mode="current")


# -- nominal model ------------------------------------------------------------------------
@pytest.mark.parametrize("temperature_c", [20.0, 100.0])
def test_nominal_model_inverts_the_motor_law(temperature_c: float) -> None:
    p = EgrParams(temperature_c=temperature_c)
    plant = EgrPlant(p)
    model = plant.nominal_model("voltage")
    Ka, R, J = k_a(p), r_ohm(p, temperature_c), p.inertia_kg_m2
    for torque, w in [(0.1, 0.0), (-0.05, 3.0), (0.2, -7.5)]:
        (volts,) = model.torque_to_input((torque,), (w,))
        assert volts == pytest.approx(R / Ka * torque + Ka * w, rel=1e-12)
        assert Ka * (volts - Ka * w) / R == pytest.approx(torque, rel=1e-12, abs=1e-15)  # the motor law
    # g = K_a/(R J) and the drift of seed 001 eq. 4/5
    a = 123.0
    assert model.input_for_accel((0.4,), (2.0,), (a,))[0] == pytest.approx(a * R * J / Ka, rel=1e-12)
    (f,) = model.drift((0.4,), (2.0,))
    assert f == pytest.approx((-p.spring_nm_per_rad * 0.4 - Ka * Ka / R * 2.0 - p.precompression_nm) / J, rel=1e-12)
    km, kmax = model.gain_bounds()  # over 20..100 degC: the hot end is the weakest
    assert km == pytest.approx(Ka / (r_ohm(p, 100.0) * J), rel=1e-12)
    assert kmax == pytest.approx(Ka / (r_ohm(p, 20.0) * J), rel=1e-12)
    tmodel = plant.nominal_model("torque")
    assert tmodel.input_for_accel((0.0,), (0.0,), (a,))[0] == pytest.approx(a * J, rel=1e-12)
    assert tmodel.torque_to_input((0.3,), (1.0,)) == (0.3,)


def test_plant_accelerates_as_the_nominal_gain_says() -> None:
    """Sliding at 1 rad/s with the bristles settled: an extra dV gives dw/dt = g dV (friction cannot react)."""
    p = EgrParams()
    w0 = 1.0
    g0 = p.coulomb_friction_nm + (p.static_friction_nm - p.coulomb_friction_nm) * math.exp(
        -((w0 / p.stribeck_velocity_rad_s) ** 2))
    start = (0.5, w0, g0 / p.sigma0_nm_per_rad)
    dt, dv = 1.0e-6, 1.0
    ends = []
    for volts in (2.0, 2.0 + dv):
        plant = EgrPlant(p)
        plant.reset(start)
        plant.step((volts,), dt)
        ends.append(plant.state[1])
    accel_gain = (ends[1] - ends[0]) / (dv * dt)
    assert accel_gain == pytest.approx(k_a(p) / (p.resistance_20c_ohm * p.inertia_kg_m2), rel=1.0e-3)


def test_motor_torque_measured_is_the_motor_law() -> None:
    p = EgrParams()
    plant = EgrPlant(p)
    for _ in range(100):
        plant.step((4.0,), DT)
    w = plant.state[1]
    effort = plant.measure().effort[0]
    assert w > 0.1
    assert effort == pytest.approx(k_a(p) * (4.0 - k_a(p) * w) / p.resistance_20c_ohm, rel=1e-12)


# -- accuracy against an independent solution ---------------------------------------------------------
def lugre_rhs(p: EgrParams, volts: float) -> Callable[[float, np.ndarray], list[float]]:
    """models.md section 1, voltage mode, written from the equations (state theta, w, z)."""
    Ka, R, J, K = k_a(p), p.resistance_20c_ohm, p.inertia_kg_m2, p.spring_nm_per_rad
    s0, s1, s2 = p.sigma0_nm_per_rad, p.sigma1_nm_s_per_rad, p.sigma2_nm_s_per_rad
    Ts, Tc, ws, Tpc = p.static_friction_nm, p.coulomb_friction_nm, p.stribeck_velocity_rad_s, p.precompression_nm

    def f(t: float, x: np.ndarray) -> list[float]:
        theta, w, z = x
        g = Tc + (Ts - Tc) * math.exp(-((w / ws) ** 2))
        dz = w - s0 * abs(w) * z / g
        friction = s0 * z + s1 * dz + s2 * w
        return [w, (Ka * (volts - Ka * w) / R - K * theta - Tpc - friction) / J, dz]

    return f


def test_accuracy_against_radau_on_a_sliding_voltage_ramp() -> None:
    """0.2 s, V = 2.2 + 2 t V held per 1 ms (zero-order hold like the plant), sliding throughout."""
    p = EgrParams()
    w0 = 1.0
    g0 = p.coulomb_friction_nm + (p.static_friction_nm - p.coulomb_friction_nm) * math.exp(
        -((w0 / p.stribeck_velocity_rad_s) ** 2))
    x0 = np.array([0.2, w0, g0 / p.sigma0_nm_per_rad])  # sliding, bristles at their steady deflection
    n = 200
    volts = [2.2 + 2.0 * k * DT for k in range(n)]
    ref = [x0]
    x = x0
    for k in range(n):
        sol = solve_ivp(lugre_rhs(p, volts[k]), (k * DT, (k + 1) * DT), x, method="Radau", rtol=1e-9, atol=1e-12)
        assert sol.success
        x = sol.y[:, -1]
        ref.append(x)
    ref_arr = np.array(ref)
    assert ref_arr[:, 1].min() > 100.0 * p.stribeck_velocity_rad_s  # away from zero velocity
    assert ref_arr[-1, 0] - ref_arr[0, 0] > 0.2  # a real motion

    def error(substeps: int) -> float:
        plant = EgrPlant(EgrParams(substeps=substeps))
        plant.reset(tuple(x0))
        got = [plant.state[0]]
        for v in volts:
            plant.step((v,), DT)
            got.append(plant.state[0])
        return float(np.max(np.abs(np.array(got) - ref_arr[:, 0])))

    e4, e16 = error(4), error(16)
    assert e4 < 1.0e-6  # measured 1.6e-8 rad (docs/egr_plant.md)
    assert e16 < e4 / 3.0  # convergence in the substep (measured ratio 11; 4 would be first order)


def test_presliding_creep_matches_radau() -> None:
    """The breakaway transient of a 95 % voltage step from rest: the creep the exact ODE gives."""
    p = EgrParams()
    volts = 0.95 * volts_for(p, p.precompression_nm + p.static_friction_nm)
    t_end = 0.1
    sol = solve_ivp(lugre_rhs(p, volts), (0.0, t_end), [0.0, 0.0, 0.0], method="Radau", rtol=1e-9, atol=1e-12)
    assert sol.success
    assert sol.y[0].min() >= 0.0  # the shaft never pushes into the closed stop: the ODE needs none
    plant = EgrPlant(p)
    theta = run_const(plant, volts, round(t_end / DT))[-1][0]
    creep = float(sol.y[0, -1])
    assert creep > 5.0 * p.static_friction_nm / p.sigma0_nm_per_rad  # beyond the elastic bristle deflection
    assert theta == pytest.approx(creep, rel=0.05)  # measured 0.9 % (1.717e-4 vs 1.733e-4 rad)
