"""The sliding-mode laws on plants whose theory is known.

The test plant is the perturbed double integrator of 2-SMC theory,

    x'' = phi(t) + gamma(t) u,   |phi| <= C,  Km <= gamma(t) <= KM,

integrated finely (RK4, 8 substeps per 1 ms control period, u held), and measured as a
position only: every law sees it through Levant's differentiator, as on the real
actuator. Expectations are independent of the law code:

* twisting, finite time: the majorant-curve argument gives, from (s0, 0),
  T <= (2 s0)^(1/2) (a_m^(-1/2) + A_m^(1/2) / a_M) / (1 - (A_m / a_M)^(1/2)) with
  a_m = (r1 - r2) Km - C, A_m = (r1 - r2) KM + C, a_M = (r1 + r2) Km - C (each half twist
  shrinks |s| by at least A_m / a_M, and takes at most the time of the slowest arc);
* 2-SMC accuracy with sampling period tau: |s| = O(tau^2), |s'| = O(tau) (Levant 1993).
  The constants are written as multiples of the largest |s''| the law can cause,
  s''max = C + KM (largest |v|); a halved or doubled period checks the order itself;
* super-twisting and quasi-continuous have no closed-form reaching time: the bound is a
  documented multiple (3) of a two-phase estimate (reach the curve, then slide), and the
  conservative one-sided bound for super-twisting (the sqrt term brings s near 0 in
  2 |s0|^(1/2) / (Km k1), then w has to meet -phi/gamma at the rate Km k2 - C);
* first-order SMC: the reaching condition s s' <= -(Km K - d) |s| gives t <= |s0| / (Km K - d).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from smc_control.gains import DisturbanceBounds, check_super_twisting, check_twisting, twisting_gains
from smc_control.kernels import LS
from smc_control.laws import law_class
from smc_control.laws.adaptive_st import AdaptiveSuperTwisting, AdaptiveSuperTwistingParams
from smc_control.laws.base import ControllerConfig, Law, LawContext
from smc_control.laws.first_order import FirstOrderSmc, FirstOrderSmcParams
from smc_control.laws.second_order import (
    QuasiContinuous,
    QuasiContinuousParams,
    SuperTwisting,
    SuperTwistingParams,
    Twisting,
    TwistingParams,
)
from smc_msgs_py.schema import ParameterError, ParamSet
from smc_plant_sim.plants.base import NominalModel, Vector

ZERO_REF = ((0.0, 0.0, 0.0),)


# -- test plants -------------------------------------------------------------------------
@dataclass
class PerturbedDoubleIntegrator:
    """x'' = phi(t) + gamma(t) u (+ the optional linear drift -a x - b x').

    phi(t) = A (0.6 sin 2.3t + 0.4 cos 5.1t): |phi| <= A and |phi'| <= 3.42 A.
    ``rate_bound`` True picks A = C / 3.42, so that C bounds |phi'| (relative degree 1
    use: s = x', s' = phi + gamma u); otherwise A = C bounds |phi|.
    gamma(t) = (Km + KM)/2 + (KM - Km)/2 sin 1.7t.
    """

    c: float
    k_min: float = 1.0
    k_max: float = 1.0
    x: float = 0.0
    v: float = 0.0
    rate_bound: bool = False
    a: float = 0.0
    b: float = 0.0
    substeps: int = 8
    t: float = 0.0

    def phi(self, t: float) -> float:
        amp = self.c / 3.42 if self.rate_bound else self.c
        return amp * (0.6 * math.sin(2.3 * t) + 0.4 * math.cos(5.1 * t))

    def gamma(self, t: float) -> float:
        return 0.5 * (self.k_min + self.k_max) + 0.5 * (self.k_max - self.k_min) * math.sin(1.7 * t)

    def accel(self, t: float, x: float, v: float, u: float) -> float:
        return self.phi(t) + self.gamma(t) * u - self.a * x - self.b * v

    def step(self, u: float, dt: float) -> None:
        h = dt / self.substeps
        for _ in range(self.substeps):
            t, x, v = self.t, self.x, self.v
            k1x, k1v = v, self.accel(t, x, v, u)
            k2x, k2v = v + 0.5 * h * k1v, self.accel(t + 0.5 * h, x + 0.5 * h * k1x, v + 0.5 * h * k1v, u)
            k3x, k3v = v + 0.5 * h * k2v, self.accel(t + 0.5 * h, x + 0.5 * h * k2x, v + 0.5 * h * k2v, u)
            k4x, k4v = v + h * k3v, self.accel(t + h, x + h * k3x, v + h * k3v, u)
            self.x = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            self.v = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            self.t = t + h


class LinearModel(NominalModel):
    """Nominal model q_j'' = -a q_j - b dq_j + g u_j per joint (decoupled)."""

    input_mode = "voltage"

    def __init__(self, a: float, b: float, g: float, n_joints: int = 1) -> None:
        self.a, self.b, self.g = a, b, g
        self.n_joints = n_joints

    def drift(self, q: Vector, dq: Vector) -> Vector:
        return tuple(-self.a * q[j] - self.b * dq[j] for j in range(self.n_joints))

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        return tuple(accel[j] / self.g for j in range(self.n_joints))

    def gain_bounds(self) -> tuple[float, float]:
        return self.g, self.g

    def linear_coefficients(self) -> tuple[float, float, float, float]:
        """(w_n^2, d, c, g): what the law kernels compensate."""
        return self.a, self.b, 0.0, self.g


def make(cls: type[Law], params: ParamSet | None, *, surface: str, lam: float = 0.0, lip: float = 1.0e3,
         dt: float = 1.0e-3, u_lim: float = 1.0e9, model: NominalModel | None = None, n_joints: int = 1,
         batch: int | None = None) -> Law:
    cfg = ControllerConfig(surface=surface, lambda_per_s=lam, diff_lipschitz=lip)
    ctx = LawContext(n_joints=n_joints, dt_s=dt, model=model, u_min=-u_lim, u_max=u_lim, config=cfg)
    return cls(params, context=ctx, batch=batch)


@dataclass
class Run:
    s: np.ndarray
    ds: np.ndarray
    u: np.ndarray
    dt: float
    v: np.ndarray | None = None

    def reach_time(self, bound: float, until: int | None = None) -> float:
        """The time after which |s| stays within ``bound`` (up to index ``until``)."""
        bad = np.nonzero(np.abs(self.s[:until]) > bound)[0]
        return 0.0 if bad.size == 0 else float(bad[-1] + 1) * self.dt

    def tail_max(self, t_from: float) -> tuple[float, float]:
        k = round(t_from / self.dt)
        return float(np.abs(self.s[k:]).max()), float(np.abs(self.ds[k:]).max())


def simulate(law: Law, plant: PerturbedDoubleIntegrator, duration: float, surface_var: str, *, lam: float = 0.0,
             ref: Callable[[float], tuple[float, float, float]] | None = None) -> Run:
    """Closed loop; records the TRUE sliding variable of the plant.

    surface_var ``x``: s = x - r (s1); ``v``: s = (x' - r') + lam (x - r) (s2).
    """
    dt = law.context.dt_s
    n = round(duration / dt)
    s, ds, u, vel = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        t = k * dt
        r = ref(t) if ref is not None else (0.0, 0.0, 0.0)
        out = law.step(t, (plant.x,), (r,), dt)
        cmd = float(out.command[0])
        e, de = plant.x - r[0], plant.v - r[1]
        dde = plant.accel(t, plant.x, plant.v, cmd) - r[2]
        if surface_var == "x":
            s[k], ds[k] = e, de
        else:
            s[k], ds[k] = de + lam * e, dde + lam * de
        u[k] = cmd
        vel[k] = plant.v
        plant.step(cmd, dt)
    return Run(s, ds, u, dt, vel)


def twisting_time_bound(s0: float, ds0: float, *, r1: float, r2: float, c: float, km: float, kbig: float) -> float:
    """Majorant-curve bound of the twisting convergence time from (s0, ds0) with s0 ds0 >= 0."""
    a_m = (r1 - r2) * km - c
    a_big_m = (r1 + r2) * km - c
    big_a_m = (r1 - r2) * kbig + c
    assert a_m > 0.0 and a_big_m > big_a_m, "gains outside the twisting conditions"
    t0 = abs(ds0) / a_big_m  # stop moving away first
    s1 = abs(s0) + ds0 * ds0 / (2.0 * a_big_m)
    q = big_a_m / a_big_m
    return t0 + math.sqrt(2.0 * s1) * (1.0 / math.sqrt(a_m) + math.sqrt(big_a_m) / a_big_m) / (1.0 - math.sqrt(q))


# -- twisting ----------------------------------------------------------------------------
C_T, KM_T, KBIG_T, R1, R2, S0 = 1.0, 1.0, 1.5, 12.0, 6.0, 0.5


def _twisting_run(dt: float) -> tuple[Run, float, float]:
    law = make(Twisting, TwistingParams(r1=R1, r2=R2), surface="s1", lip=1.0e4, dt=dt)
    t_bound = twisting_time_bound(S0, 0.0, r1=R1, r2=R2, c=C_T, km=KM_T, kbig=KBIG_T)
    plant = PerturbedDoubleIntegrator(C_T, KM_T, KBIG_T, x=S0)
    run = simulate(law, plant, t_bound + 1.0, "x")
    return run, t_bound, C_T + KBIG_T * (R1 + R2)


def test_twisting_gains_of_the_test_meet_the_conditions() -> None:
    assert check_twisting(R1, R2, DisturbanceBounds(C_T, KM_T, KBIG_T)) == []


def test_twisting_converges_in_finite_time_to_tau_squared() -> None:
    dt = 1.0e-3
    run, t_bound, sdd = _twisting_run(dt)
    k_bound = round(t_bound / dt)
    assert run.reach_time(20.0 * sdd * dt**2, until=k_bound) <= t_bound
    s_max, ds_max = run.tail_max(t_bound)
    assert s_max <= 20.0 * sdd * dt**2
    assert ds_max <= 6.0 * sdd * dt
    assert s_max > 0.0  # real sliding, not ideal: the bound is what is being tested


def test_twisting_accuracy_is_second_order_in_the_period() -> None:
    fine, t_bound, _ = _twisting_run(1.0e-3)
    coarse, _, _ = _twisting_run(2.0e-3)
    s_fine, ds_fine = fine.tail_max(t_bound)
    s_coarse, ds_coarse = coarse.tail_max(t_bound)
    assert s_coarse / s_fine >= 3.0  # tau^2: 4 (tau would give 2)
    assert ds_coarse / ds_fine >= 1.4  # tau: 2


def test_twisting_violating_the_condition_is_flagged_and_does_not_converge() -> None:
    c, r1, r2 = 0.8, 0.6, 0.3  # (r1 - r2) Km = 0.3 < C
    messages = check_twisting(r1, r2, DisturbanceBounds(c, 1.0, 1.0))
    assert any(m.startswith("twisting_r1_minus_r2") for m in messages)
    law = make(Twisting, TwistingParams(r1=r1, r2=r2), surface="s1", lip=1.0e4)
    plant = PerturbedDoubleIntegrator(c, 1.0, 1.0, x=0.5)
    run = simulate(law, plant, 6.0, "x")
    assert run.tail_max(4.0)[0] > 1.0e3 * (c + r1 + r2) * 1.0e-6  # nowhere near the tau^2 accuracy


def test_twisting_on_s2_acts_on_du_dt_and_converges() -> None:
    # s2 = x' (lambda = 0), s2' = phi + u, s2'' = phi' + du/dt: twisting drives du/dt
    c = 100.0
    params = twisting_gains(DisturbanceBounds(c, 1.0, 1.0))
    law = make(Twisting, params, surface="s2", lip=1.0e3)
    plant = PerturbedDoubleIntegrator(c, v=1.0, rate_bound=True)
    ds0 = plant.phi(0.0)  # the integrator starts at u = 0
    t_bound = twisting_time_bound(1.0, ds0, r1=params.r1, r2=params.r2, c=c, km=1.0, kbig=1.0)
    run = simulate(law, plant, t_bound + 0.5, "v")
    sdd = c + params.r1 + params.r2
    dt = 1.0e-3
    assert run.reach_time(40.0 * sdd * dt**2, until=int(t_bound / dt)) <= t_bound
    s_max, ds_max = run.tail_max(t_bound)
    assert s_max <= 40.0 * sdd * dt**2
    assert ds_max <= 8.0 * sdd * dt


# -- quasi-continuous --------------------------------------------------------------------
def test_quasi_continuous_converges_in_finite_time_to_tau_squared() -> None:
    c, km, kbig, alpha, beta, s0, dt = 1.0, 1.0, 1.5, 10.0, 2.0, 0.5, 1.0e-3
    law = make(QuasiContinuous, QuasiContinuousParams(alpha=alpha, beta=beta), surface="s1", lip=1.0e4)
    # reach the curve s' = -beta |s|^(1/2) (|s'| grows at >= alpha Km - C), then slide on it
    t_est = beta * math.sqrt(s0) / (alpha * km - c) + 2.0 * math.sqrt(s0) / beta
    t_bound = 3.0 * t_est
    run = simulate(law, PerturbedDoubleIntegrator(c, km, kbig, x=s0), t_bound + 1.0, "x")
    sdd = c + kbig * alpha
    assert run.reach_time(20.0 * sdd * dt**2, until=int(t_bound / dt)) <= t_bound
    s_max, ds_max = run.tail_max(t_bound)
    assert s_max <= 20.0 * sdd * dt**2
    assert ds_max <= 6.0 * sdd * dt
    assert np.abs(run.u).max() <= alpha * (1.0 + 1e-12)  # |v| <= alpha by construction of the law


def test_quasi_continuous_at_the_origin_gives_zero_not_nan() -> None:
    law = make(QuasiContinuous, None, surface="s1")
    for k in range(5):
        out = law.step(k * 1.0e-3, (0.0,), ZERO_REF, 1.0e-3)
        assert out.command == (0.0,)


# -- super-twisting ----------------------------------------------------------------------
def _st_bound(s0: float, phi_max: float, *, c: float, k1: float, k2: float, km: float, kbig: float) -> float:
    t1 = 2.0 * math.sqrt(abs(s0)) / (km * k1)
    t2 = (phi_max + kbig * k2 * t1) / (km * k2 - c)
    return 3.0 * (t1 + t2)


def test_super_twisting_standard_gains_converge_to_tau_squared() -> None:
    # s = x' (lambda = 0), s' = phi + u with |phi'| <= C and a unit gain: k1 = 1.5 C^(1/2), k2 = 1.1 C
    c, s0, dt = 100.0, 1.0, 1.0e-3
    k1, k2 = 1.5 * math.sqrt(c), 1.1 * c
    assert check_super_twisting(k1, k2, DisturbanceBounds(c, 1.0, 1.0)) == []
    sdd = c + k2
    law = make(SuperTwisting, SuperTwistingParams(k1=k1, k2=k2), surface="s2", lip=5.0 * sdd)
    plant = PerturbedDoubleIntegrator(c, v=s0, rate_bound=True)
    t_bound = _st_bound(s0, c / 3.42, c=c, k1=k1, k2=k2, km=1.0, kbig=1.0)
    duration = 2.0
    assert t_bound > duration  # the estimate is conservative: convergence is checked well before it
    run = simulate(law, plant, duration, "v")
    assert run.reach_time(30.0 * sdd * dt**2, until=int(1.5 / dt)) <= 1.0
    s_max, ds_max = run.tail_max(1.0)
    assert s_max <= 30.0 * sdd * dt**2
    assert ds_max <= 8.0 * sdd * dt


def test_super_twisting_refuses_surface_s1() -> None:
    with pytest.raises(ParameterError, match="s1"):
        make(SuperTwisting, None, surface="s1")
    with pytest.raises(ParameterError, match="s1"):
        make(FirstOrderSmc, None, surface="s1")
    with pytest.raises(ParameterError, match="s1"):
        make(AdaptiveSuperTwisting, None, surface="s1")


def _saturating_reference(t: float) -> tuple[float, float, float]:
    """r'' = 2 for 1 s (the plant can do 1), then a constant-speed ramp the plant can follow."""
    if t < 1.0:
        return (t * t, 2.0 * t, 2.0)
    return (1.0 + 2.0 * (t - 1.0), 2.0, 0.0)


def _windup_run(mode: str) -> tuple[np.ndarray, Run]:
    u_max, dt = 1.0, 1.0e-3
    law = make(SuperTwisting, SuperTwistingParams(k1=1.0, k2=5.0, antiwindup=mode), surface="s2", lip=100.0,
               u_lim=u_max)
    plant = PerturbedDoubleIntegrator(0.0)
    n = 4000
    w = np.zeros(n)
    s = np.zeros(n)
    for k in range(n):
        t = k * dt
        r = _saturating_reference(t)
        out = law.step(t, (plant.x,), (r,), dt)
        w[k] = law.integrator[0]  # type: ignore[attr-defined]
        s[k] = plant.v - r[1]
        plant.step(float(out.command[0]), dt)
    return w, Run(s, s, s, dt)


def test_super_twisting_antiwindup_bounds_the_integrator_under_saturation() -> None:
    u_max = 1.0
    w_clamp, run_clamp = _windup_run("clamp")
    w_none, run_none = _windup_run("none")
    w_seed, run_seed = _windup_run("seed")
    # the scenario does wind a plain integrator up (k2 = 5 per second for 1 s)
    assert np.abs(w_none).max() > 3.0 * u_max
    # clamp: |w| <= u_max at every step, whatever the reference does
    assert np.abs(w_clamp).max() <= u_max + 1e-12
    # seed rule (w' = -u while saturated): bounded by u_max + k1 |s|max^(1/2) + one step of k2
    s_max = float(np.abs(run_seed.s).max())
    assert np.abs(w_seed).max() <= u_max + 1.0 * math.sqrt(s_max) + 5.0 * 1.0e-3
    # after the saturating part, the loop recovers with anti-windup and not without it
    assert run_clamp.tail_max(3.5)[0] < 1.0e-2
    assert run_seed.tail_max(3.5)[0] < 1.0e-2
    assert run_none.tail_max(3.5)[0] > 0.1


# -- first-order SMC ---------------------------------------------------------------------
def _smc_run(switching: str, phi: float = 0.5) -> tuple[Run, float]:
    # s2 = x' + lam x;  s' = phi + lam x' + gamma u;  d = C + lam |x'|max bounds the rest
    c, lam, gain, s0 = 1.0, 2.0, 20.0, 1.0
    law = make(FirstOrderSmc, FirstOrderSmcParams(gain=gain, switching=switching, boundary_layer=phi),
               surface="s2", lam=lam, lip=1.0e4)
    plant = PerturbedDoubleIntegrator(c, 1.0, 1.5, x=0.0, v=s0)
    d = c + lam * 2.0 * s0  # |x'| stays below 2 s0 on the way (checked below)
    t_bound = s0 / (1.0 * gain - d)
    run = simulate(law, plant, 3.0, "v", lam=lam)
    return run, t_bound


def test_first_order_smc_reaches_and_keeps_the_surface() -> None:
    dt, gain, kbig = 1.0e-3, 20.0, 1.5
    run, t_bound = _smc_run("sign")
    assert run.v is not None and np.abs(run.v).max() <= 2.0  # the premise of the disturbance bound d
    assert run.reach_time(3.0 * kbig * gain * dt, until=round(t_bound / dt) + 1) <= t_bound + 2.0 * dt
    assert run.tail_max(t_bound + 0.1)[0] <= 3.0 * kbig * gain * dt  # first-order sliding: O(tau)


def test_first_order_boundary_layer_trades_accuracy_for_chattering() -> None:
    phi = 0.5
    sign_run, _ = _smc_run("sign")
    sat_run, _ = _smc_run("sat", phi)
    tanh_run, _ = _smc_run("tanh", phi)
    d = 1.0 + 2.0 * 2.0  # disturbance bound on s'
    # inside the layer the law is -K s / phi: |s| <= phi d / (Km K) once reached
    assert sat_run.tail_max(1.0)[0] <= phi * d / 20.0
    # and the command is far smoother than the relay's

    def tv(run: Run) -> float:
        return float(np.abs(np.diff(run.u[1000:])).sum())

    assert tv(sat_run) < 0.05 * tv(sign_run)
    assert tv(tanh_run) < 0.05 * tv(sign_run)


# -- model-based use ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["smc", "super_twisting", "adaptive_super_twisting", "twisting", "quasi_continuous"])
def test_model_based_tracking_of_a_sine(name: str) -> None:
    """With the plant's model the laws cancel f and r'' and track x_ref = 0.2 sin 2t on s2."""
    a, b, g, lam = 25.0, 2.0, 50.0, 20.0
    model = LinearModel(a, b, g)
    params: dict[str, ParamSet] = {
        "smc": FirstOrderSmcParams(gain=30.0, switching="sat", boundary_layer=0.5),
        "super_twisting": SuperTwistingParams(k1=15.0, k2=110.0),
        "adaptive_super_twisting": AdaptiveSuperTwistingParams(alpha0=15.0, alpha_min=5.0, alpha_max=40.0, mu=0.02,
                                                                omega1=50.0, eps=3.0, beta_lambda=50.0),
        "twisting": TwistingParams(r1=600.0, r2=300.0),
        "quasi_continuous": QuasiContinuousParams(alpha=600.0, beta=30.0),
    }
    law = make(law_class(name), params[name], surface="s2", lam=lam, lip=2.0e3, model=model)
    plant = PerturbedDoubleIntegrator(0.0, a=a, b=b, k_min=g, k_max=g)
    plant.x = 0.05  # start off the reference

    def ref(t: float) -> tuple[float, float, float]:
        return (0.2 * math.sin(2.0 * t), 0.4 * math.cos(2.0 * t), -0.8 * math.sin(2.0 * t))

    run = simulate(law, plant, 3.0, "v", lam=lam, ref=ref)
    # the error obeys e' = -lam e + s: |e| <= |s|max / lam once s is small
    assert run.tail_max(2.0)[0] < 0.02
    assert np.abs(run.s[:5]).max() > 0.5  # it did start away from the surface


# -- shared behaviour --------------------------------------------------------------------
def _signals(k: int, dt: float, b: int = 0) -> float:
    t = k * dt
    return 0.3 * math.sin(2.0 * t + 0.4 * b) + 0.05 * math.sin(11.0 * t)


LAW_CASES: list[tuple[type[Law], dict[str, Any], str]] = [
    (FirstOrderSmc, {"gain": [20.0, 30.0, 40.0]}, "s2"),
    (Twisting, {"r1": [50.0, 60.0, 70.0], "r2": [20.0, 30.0, 40.0]}, "s1"),
    (Twisting, {"r1": [50.0, 60.0, 70.0], "r2": [20.0, 30.0, 40.0]}, "s2"),
    (QuasiContinuous, {"alpha": [40.0, 50.0, 60.0]}, "s1"),
    (QuasiContinuous, {"alpha": [40.0, 50.0, 60.0]}, "s2"),
    (SuperTwisting, {"k1": [5.0, 6.0, 7.0], "k2": [20.0, 30.0, 40.0]}, "s2"),
    (AdaptiveSuperTwisting, {"alpha0": [10.0, 12.0, 14.0], "alpha_min": [5.0, 5.0, 6.0],
                             "alpha_max": [50.0, 60.0, 70.0], "mu": [0.01, 0.02, 0.03]}, "s2"),
]


@pytest.mark.parametrize(("cls", "gains", "surface"), LAW_CASES, ids=lambda v: getattr(v, "__name__", str(v)))
def test_batch_equals_scalar(cls: type[Law], gains: dict[str, Any], surface: str) -> None:
    dt, n_batch = 1.0e-3, 3
    model = LinearModel(25.0, 2.0, 50.0)
    batch_params = cls.params_type(**{k: np.asarray(v) for k, v in gains.items()})
    batch = make(cls, batch_params, surface=surface, lam=20.0, model=model, batch=n_batch, u_lim=2.0)
    singles = [make(cls, cls.params_type(**{k: v[b] for k, v in gains.items()}), surface=surface, lam=20.0,
                    model=model, u_lim=2.0) for b in range(n_batch)]
    ref = ((0.1, 0.0, 0.0),)
    for k in range(400):
        pos = np.array([_signals(k, dt, b) for b in range(n_batch)])
        out_b = batch.step(k * dt, (pos,), ref, dt)
        for b, law in enumerate(singles):
            out_s = law.step(k * dt, (float(pos[b]),), ref, dt)
            assert out_b.command[0][b] == pytest.approx(out_s.command[0], rel=1e-9, abs=1e-9)
            for key, value in out_s.gains.items():
                reported = np.broadcast_to(np.asarray(out_b.gains[key][0]), (n_batch,))
                assert reported[b] == pytest.approx(value[0], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(("cls", "gains", "surface"), LAW_CASES, ids=lambda v: getattr(v, "__name__", str(v)))
def test_warm_start_is_bumpless(cls: type[Law], gains: dict[str, Any], surface: str) -> None:
    dt = 1.0e-3
    model = LinearModel(25.0, 2.0, 50.0)
    ref = ((0.1, 0.0, 0.0),)
    before = make(QuasiContinuous, QuasiContinuousParams(alpha=30.0), surface="s2", lam=20.0, model=model, u_lim=5.0)
    for k in range(300):
        out = before.step(k * dt, (_signals(k, dt),), ref, dt)
    handed = out.command
    law = make(cls, cls.params_type(**{k: v[0] for k, v in gains.items()}), surface=surface, lam=20.0,
               model=model, u_lim=5.0)
    law.warm_start(handed, before.export_estimates())
    first = law.step(300 * dt, (_signals(300, dt),), ref, dt)
    assert first.command[0] == pytest.approx(handed[0], abs=1e-12)
    if getattr(law, "uses_integrator", False):
        # the integrator took the command over: no decaying offset is left to carry it
        assert np.all(np.abs(law._st[..., LS.OFFSET]) < 1e-12)  # type: ignore[attr-defined]


def test_reset_clears_the_integrator() -> None:
    law = make(SuperTwisting, SuperTwistingParams(k1=5.0, k2=30.0), surface="s2", lam=5.0)
    for k in range(200):
        law.step(k * 1.0e-3, (0.1 * math.sin(k * 1.0e-3),), ZERO_REF, 1.0e-3)
    assert law.integrator[0] != 0.0  # type: ignore[attr-defined]
    law.reset()
    assert law.integrator == (0.0,)  # type: ignore[attr-defined]


def test_joints_are_independent() -> None:
    """Two joints with a decoupled model give each joint the single-joint command."""
    dt = 1.0e-3
    model2 = LinearModel(25.0, 2.0, 50.0, n_joints=2)
    model1 = LinearModel(25.0, 2.0, 50.0)
    two = make(SuperTwisting, None, surface="s2", lam=20.0, model=model2, n_joints=2, u_lim=12.0)
    ones = [make(SuperTwisting, None, surface="s2", lam=20.0, model=model1, u_lim=12.0) for _ in range(2)]
    refs = ((0.1, 0.0, 0.0), (-0.05, 0.0, 0.0))
    for k in range(300):
        pos = (_signals(k, dt, 0), _signals(k, dt, 1))
        out2 = two.step(k * dt, pos, refs, dt)
        for j in range(2):
            out1 = ones[j].step(k * dt, (pos[j],), (refs[j],), dt)
            assert out2.command[j] == pytest.approx(out1.command[0], rel=1e-12, abs=1e-12)


# -- parameter rules ---------------------------------------------------------------------
def test_twisting_refuses_r1_not_above_r2() -> None:
    with pytest.raises(ParameterError) as err:
        TwistingParams(r1=3.0, r2=5.0)
    assert "r1 = 3" in str(err.value) and "r2 = 5" in str(err.value)
    with pytest.raises(ParameterError, match="r1"):
        TwistingParams(r1=4.0, r2=4.0)
    with pytest.raises(ParameterError, match="r2"):
        TwistingParams(r1=4.0, r2=0.0)
    with pytest.raises(ParameterError, match="r1"):
        TwistingParams(r1=np.array([5.0, 2.0]), r2=np.array([1.0, 3.0]))  # type: ignore[arg-type]


def test_seed_table2_reads_as_swapped_columns() -> None:
    # printed: alpha_m = 1e6, alpha_M = 5e5, which violates alpha_m < alpha_M
    with pytest.raises(ParameterError, match="alpha_m"):
        TwistingParams.from_alpha(1.0e6, 5.0e5)
    p = TwistingParams.from_alpha(5.0e5, 1.0e6)
    assert (p.r1, p.r2) == (7.5e5, 2.5e5)
    assert p.r1 + p.r2 == 1.0e6 and p.r1 - p.r2 == 5.0e5


def test_adaptive_parameters_are_checked() -> None:
    with pytest.raises(ParameterError, match="alpha0"):
        AdaptiveSuperTwistingParams(alpha0=5.0, alpha_min=10.0)
    with pytest.raises(ParameterError, match="alpha_max"):
        AdaptiveSuperTwistingParams(alpha_min=10.0, alpha_max=5.0, alpha0=7.0)


# -- adaptive super-twisting -------------------------------------------------------------
def _adaptive_run(params: AdaptiveSuperTwistingParams, u_lim: float = 1.0e9,
                  duration: float = 3.0) -> tuple[np.ndarray, np.ndarray, Run]:
    c, dt = 50.0, 1.0e-3
    law = make(AdaptiveSuperTwisting, params, surface="s2", lip=500.0, u_lim=u_lim)
    plant = PerturbedDoubleIntegrator(c, v=1.0, rate_bound=True)
    n = round(duration / dt)
    alpha, beta, s = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        out = law.step(k * dt, (plant.x,), ZERO_REF, dt)
        alpha[k], beta[k] = out.gains["alpha"][0], out.gains["beta"][0]
        s[k] = plant.v
        plant.step(float(out.command[0]), dt)
    return alpha, beta, Run(s, s, s, dt)


def test_adaptive_gain_grows_off_the_band_and_shrinks_inside() -> None:
    p = AdaptiveSuperTwistingParams(alpha0=2.0, alpha_min=1.0, alpha_max=60.0, omega1=40.0, gamma1=2.0, mu=0.01,
                                    eps=2.0, beta_lambda=10.0, eta=1.0)
    alpha, beta, run = _adaptive_run(p, duration=4.0)
    k_peak = int(np.argmax(alpha))
    assert alpha[k_peak] > 5.0 * p.alpha0  # |s| > mu: alpha grew (at omega1 sqrt(gamma1/2) = 40 per s)
    # real sliding in a vicinity of the band: alpha shrinks inside it until |s| leaves it again
    assert run.tail_max(1.0)[0] < 5.0 * p.mu
    assert alpha[-1] < alpha[k_peak] - 5.0  # alpha decreases after the transient
    # no lasting overestimation: beta ends below twice the |phi'| bound C = 50 it has to dominate
    assert beta[-1] < 2.0 * 50.0
    assert alpha.min() >= p.alpha_min and alpha.max() <= p.alpha_max
    rate = np.abs(np.diff(alpha)) / 1.0e-3
    assert rate.max() <= 40.0 * (1.0 + 1e-9)  # the adaptation rate of the paper, never more
    # the "paper" rule: beta = 2 eps alpha + lambda + 4 eps^2 is affine in alpha with slope 2 eps
    slope = np.polyfit(alpha, beta, 1)[0]
    assert slope == pytest.approx(2.0 * p.eps, rel=1e-9)


def test_adaptive_gain_freezes_while_saturated() -> None:
    p = AdaptiveSuperTwistingParams(alpha0=2.0, alpha_min=1.0, alpha_max=60.0, omega1=40.0, mu=0.01, eps=2.0)
    alpha_free, _, _ = _adaptive_run(p, u_lim=1.0, duration=0.5)
    alpha_frozen_off, _, _ = _adaptive_run(
        AdaptiveSuperTwistingParams(**{**p.as_dict(), "freeze_when_saturated": False}), u_lim=1.0, duration=0.5)
    # |phi| reaches 14.6 > u_lim: the command saturates and |s| stays large
    assert alpha_free.max() < alpha_frozen_off.max()
