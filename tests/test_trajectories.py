"""Reference trajectories: the SEA closed forms against their ODE, derivative consistency of every
profile, segment coverage, and the shape of the EGR benchmark reconstruction.

Expectations are independent of the implementation: the SEA filter's ODE and its frequency
response, central differences, and the description of the benchmark in models.md section 1.
"""

from __future__ import annotations

import cmath
import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from smc_control.metrics import LARGE_STEP_FRACTION, compute_metrics
from smc_plant_sim.registry import TRAJECTORIES, trajectory_class
from smc_plant_sim.trajectories import (
    EgrBenchmark,
    EgrBenchmarkParams,
    RampParams,
    RampTrajectory,
    SeaCase1,
    SeaCase2,
    SineParams,
    SineTrajectory,
    Staircase,
    StaircaseParams,
    StepParams,
    StepTrajectory,
)
from smc_plant_sim.trajectory_base import Segment, Trajectory

SEA_CASES = [(SeaCase1, 10.0, math.pi, 1.26), (SeaCase2, 8.0, 2.0 * math.pi, 0.22)]


def r_of(traj: Trajectory, t: float, joint: int = 0) -> tuple[float, ...]:
    return traj.sample(t)[joint]


def r_array(traj: Trajectory, ts: np.ndarray, joint: int = 0) -> np.ndarray:
    """(N, 4): :func:`r_of` at every time of ``ts``, in one array call (tests/test_trajectory_arrays.py)."""
    return traj.sample_array(np.asarray(ts, dtype=float))[:, joint, :]


def smoothed_trajectories() -> list[Trajectory]:
    """Every registered profile, the stepped ones with minimum-jerk transitions."""
    return [
        EgrBenchmark(EgrBenchmarkParams(smoothing_s=0.02)),
        SeaCase1(),
        SeaCase2(),
        StepTrajectory(StepParams(smoothing_s=0.1)),
        Staircase(StaircaseParams(smoothing_s=0.05)),
        RampTrajectory(RampParams()),
        SineTrajectory(SineParams()),
    ]


def breakpoints(traj: Trajectory) -> list[float]:
    """Times where a derivative may jump: segment ends and the ends of smoothed transitions."""
    smoothing = float(getattr(traj.params, "smoothing_s", 0.0))
    out = []
    for s in traj.segments():
        out += [s.t_start_s, s.t_end_s]
        if s.kind == "step":
            out.append(s.t_start_s + smoothing)
    return out


# -- SEA references (seed 002) ------------------------------------------------------------
@pytest.mark.parametrize(("cls", "amp", "omega", "_steady"), SEA_CASES)
def test_sea_closed_form_satisfies_its_ode(cls: type[Trajectory], amp: float, omega: float, _steady: float) -> None:
    traj = cls()
    r0 = r_of(traj, 0.0)
    assert r0[0] == pytest.approx(0.2, abs=1e-14) and r0[1] == pytest.approx(0.0, abs=1e-14)
    h = 1.0e-4
    for t in np.linspace(0.05, 9.95, 41):
        x, dx, ddx, dddx = r_of(traj, float(t))
        # x'' = A sin(w t) - 5 x - 2 x', and its time derivative for x'''
        assert ddx == pytest.approx(amp * math.sin(omega * t) - 5.0 * x - 2.0 * dx, abs=1e-11)
        assert dddx == pytest.approx(amp * omega * math.cos(omega * t) - 5.0 * dx - 2.0 * ddx, abs=1e-10)
        # the returned derivatives are the derivatives of x (central differences, O(h^2))
        xm, xp = r_of(traj, float(t) - h), r_of(traj, float(t) + h)
        assert (xp[0] - xm[0]) / (2 * h) == pytest.approx(dx, abs=1e-6)
        assert (xp[0] - 2 * x + xm[0]) / (h * h) == pytest.approx(ddx, abs=1e-4)
        assert (xp[2] - xm[2]) / (2 * h) == pytest.approx(dddx, abs=1e-5)


@pytest.mark.parametrize(("cls", "amp", "omega", "_steady"), SEA_CASES)
def test_sea_closed_form_matches_solve_ivp(cls: type[Trajectory], amp: float, omega: float, _steady: float) -> None:
    def rhs(t: float, y: np.ndarray) -> list[float]:
        return [y[1], amp * math.sin(omega * t) - 5.0 * y[0] - 2.0 * y[1]]

    ts = np.linspace(0.0, 10.0, 201)
    sol = solve_ivp(rhs, (0.0, 10.0), [0.2, 0.0], method="DOP853", rtol=1e-11, atol=1e-12, t_eval=ts)
    traj = cls()
    got = np.array([r_of(traj, float(t))[:2] for t in ts])
    assert np.max(np.abs(got[:, 0] - sol.y[0])) < 1e-8
    assert np.max(np.abs(got[:, 1] - sol.y[1])) < 1e-8


@pytest.mark.parametrize(("cls", "amp", "omega", "steady"), SEA_CASES)
def test_sea_steady_amplitude(cls: type[Trajectory], amp: float, omega: float, steady: float) -> None:
    expected = abs(amp / complex(5.0 - omega**2, 2.0 * omega))  # |H(i w)| A of the filter
    assert expected == pytest.approx(steady, abs=0.005)  # models.md: about 1.26 and 0.22 rad
    traj = cls()
    period = 2.0 * math.pi / omega
    # the homogeneous part decays as e^-t: after 30 s it is below 1e-13
    ts = np.linspace(30.0, 30.0 + 2.0 * period, 4001)
    peak = max(abs(r_of(traj, float(t))[0]) for t in ts)
    assert peak == pytest.approx(expected, rel=1e-6)
    assert traj.steady_amplitude_rad == pytest.approx(expected, rel=1e-12)  # type: ignore[attr-defined]
    # the phase: x_ss = |X| sin(w t + arg X), X = A / (5 - w^2 + 2 i w); at t = 30 s, w t is a
    # multiple of 2 pi for both cases, so x = |X| sin(arg X)
    X = amp / complex(5.0 - omega**2, 2.0 * omega)
    assert math.sin(omega * 30.0) == pytest.approx(0.0, abs=1e-12)
    assert r_of(traj, 30.0)[0] == pytest.approx(abs(X) * math.sin(cmath.phase(X)), abs=1e-9)


# -- derivative consistency ------------------------------------------------------------------
@pytest.mark.parametrize("traj", smoothed_trajectories(), ids=lambda tr: tr.name)
def test_derivatives_are_consistent(traj: Trajectory) -> None:
    """r' ~ dr/dt, r'' ~ dr'/dt, r''' ~ dr''/dt by central differences, away from derivative jumps."""
    h = 1.0e-6
    bps = np.array(breakpoints(traj))
    ts = np.linspace(0.0, traj.duration_s, 6007)[1:-1]
    checked = 0
    scale = [max(abs(r_of(traj, float(t))[k]) for t in ts) or 1.0 for k in range(4)]
    for t in ts:
        if bps.size and np.min(np.abs(bps - t)) < 4 * h:
            continue
        lo, mid, hi = r_of(traj, float(t) - h), r_of(traj, float(t)), r_of(traj, float(t) + h)
        for k in range(3):
            fd = (hi[k] - lo[k]) / (2 * h)
            assert abs(fd - mid[k + 1]) <= 1e-5 * scale[k + 1] + 1e-6, (traj.name, t, k)
        checked += 1
    assert checked > 5000


def test_smoothed_benchmark_is_continuous_with_bounded_rate() -> None:
    traj = EgrBenchmark(EgrBenchmarkParams(smoothing_s=0.02))
    ts = np.arange(0.0, traj.duration_s, 1.0e-5)
    r = r_array(traj, ts)
    vmax = float(np.max(np.abs(r[:, 1])))
    # minimum-jerk peak rate: 1.875 * largest step / T (the 45 % steps: 0.707 rad in 20 ms)
    assert vmax == pytest.approx(1.875 * 0.45 * math.pi / 2.0 / 0.02, rel=1e-3)
    assert np.max(np.abs(np.diff(r[:, 0]))) <= vmax * 1.0e-5 * (1.0 + 1e-6)  # no jump anywhere
    # r' is continuous too, except at the ends of the (unsmoothed) linear ramps, where it jumps by the ramp rate
    ramp_ends = np.array([t for s in traj.segments() if s.kind == "ramp" for t in (s.t_start_s, s.t_end_s)])
    jumps = np.abs(np.diff(r[:, 1]))
    near_ramp_end = np.min(np.abs(ts[:-1, None] - ramp_ends[None, :]), axis=1) < 2.0e-5
    amax = float(np.max(np.abs(r[:, 2])))
    assert np.max(jumps[~near_ramp_end]) <= amax * 1.0e-5 * (1.0 + 1e-6)
    assert np.max(jumps[near_ramp_end]) == pytest.approx(0.8 * math.pi / 2.0, rel=1e-9)  # 10 -> 90 % in 1 s


def test_true_steps_jump_by_the_segment_size_and_have_zero_derivatives() -> None:
    traj = EgrBenchmark()
    for seg in traj.segments():
        before, after = r_of(traj, seg.t_start_s - 1e-9), r_of(traj, seg.t_start_s + 1e-9)
        if seg.kind == "step":
            assert after[0] - before[0] == pytest.approx(seg.step_rad, abs=1e-12)
            assert after[1:] == (0.0, 0.0, 0.0)
        mid = r_of(traj, 0.5 * (seg.t_start_s + seg.t_end_s))
        if seg.kind in ("step", "hold"):
            assert mid == (seg.target_rad, 0.0, 0.0, 0.0)


# -- segments ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
@pytest.mark.parametrize("n_joints", [1, 3])
def test_segments_cover_the_duration_without_gaps(name: str, n_joints: int) -> None:
    traj = trajectory_class(name)(n_joints=n_joints)
    segs = traj.segments()
    assert {s.joint for s in segs} == set(range(n_joints))
    for j in range(n_joints):
        mine = sorted((s for s in segs if s.joint == j), key=lambda s: s.t_start_s)
        assert mine[0].t_start_s == 0.0
        assert mine[-1].t_end_s == pytest.approx(traj.duration_s, abs=1e-9)
        for a, b in itertools.pairwise(mine):
            assert a.t_end_s == pytest.approx(b.t_start_s, abs=1e-12)
            assert a.t_end_s > a.t_start_s


def test_multi_joint_copies_are_scaled() -> None:
    for name in sorted(TRAJECTORIES):
        one = trajectory_class(name)(n_joints=1)
        three = trajectory_class(name)(n_joints=3)
        for t in np.linspace(0.0, one.duration_s, 37):
            base = one.sample(float(t))[0]
            got = three.sample(float(t))
            assert len(got) == 3
            for j in range(3):
                assert got[j] == pytest.approx(tuple((1.0 - 0.25 * j) * x for x in base), abs=1e-15)
        segs1 = one.segments()
        for s3 in three.segments():
            s1 = next(s for s in segs1 if s.t_start_s == s3.t_start_s)
            k = 1.0 - 0.25 * s3.joint
            assert (s3.step_rad, s3.target_rad) == pytest.approx((k * s1.step_rad, k * s1.target_rad))


# -- the EGR benchmark reconstruction -------------------------------------------------------------
def benchmark_run(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    ts = np.arange(0.0, traj.duration_s + 1e-9, 1.0e-3)
    return ts, r_array(traj, ts)[:, 0]


def test_egr_benchmark_shape() -> None:
    traj = EgrBenchmark()
    travel = math.pi / 2.0
    assert traj.duration_s == pytest.approx(12.0)
    assert 8.0 <= traj.duration_s <= 15.0  # models.md: 8 to 15 s
    ts, ref = benchmark_run(traj)
    assert ref.min() >= 0.0 and ref.max() <= travel
    assert ref[0] <= 0.05 * travel  # starts (held) closed
    segs = traj.segments()
    steps = [s for s in segs if s.kind == "step"]
    large = [s for s in steps if abs(s.step_rad) >= 0.10 * travel]
    small = [s for s in steps if abs(s.step_rad) < 0.10 * travel]
    # a staircase of large steps across the range, both directions
    assert len(large) >= 4
    assert any(s.step_rad > 0 for s in large) and any(s.step_rad < 0 for s in large)
    assert max(s.target_rad for s in large) >= 0.8 * travel
    # small steps (2 to 5 % of travel) near closed (target within 15 % of travel)
    assert len(small) >= 3
    for s in small:
        assert 0.02 * travel - 1e-12 <= abs(s.step_rad) <= 0.05 * travel + 1e-12
        assert s.target_rad <= 0.15 * travel
    # ramps between 10 and 90 %, both ways
    ramps = [s for s in segs if s.kind == "ramp"]
    assert len(ramps) >= 2
    for s in ramps:
        inside = ref[(ts >= s.t_start_s) & (ts < s.t_end_s)]
        assert inside.min() >= 0.10 * travel - 1e-12 and inside.max() <= 0.90 * travel + 1e-12
        assert np.ptp(inside) >= 0.7 * travel
    rates = {np.sign(r_of(traj, 0.5 * (s.t_start_s + s.t_end_s))[1]) for s in ramps}
    assert rates == {-1.0, 1.0}
    # every hold is at least 0.5 s (the 0.5 to 1 s of models.md)
    assert min(s.t_end_s - s.t_start_s for s in segs) >= 0.5 - 1e-12


def test_metrics_flag_exactly_the_large_benchmark_steps() -> None:
    traj = EgrBenchmark()
    travel = traj.params.travel_rad  # type: ignore[attr-defined]
    ts, ref = benchmark_run(traj)
    # a follower lagging 20 ms behind the reference: every step has a response to score
    pos = np.interp(ts - 0.02, ts, ref)
    out = compute_metrics(ts, ref, pos, np.zeros_like(ts), traj.segments())
    flagged = {s["t_start_s"] for s in out["segments"] if s.get("large")}
    expected = {s.t_start_s for s in traj.segments() if s.kind == "step" and abs(s.step_rad) >= 0.10 * travel}
    assert flagged == expected
    assert LARGE_STEP_FRACTION == 0.10
    assert out["time_response_s"] is not None and out["time_response_s"] >= 0.02


@pytest.mark.parametrize(("travel", "scale"), [(1.0, 1.0), (math.pi / 2.0, 0.5)])
def test_egr_benchmark_scales_with_travel_and_time(travel: float, scale: float) -> None:
    base = EgrBenchmark()
    traj = EgrBenchmark(EgrBenchmarkParams(travel_rad=travel, time_scale=scale))
    assert traj.duration_s == pytest.approx(12.0 * scale)
    k = travel / (math.pi / 2.0)
    for t in np.linspace(0.01, 11.99, 97):
        assert r_of(traj, float(t) * scale)[0] == pytest.approx(k * r_of(base, float(t))[0], abs=1e-12)


# -- generic profiles ---------------------------------------------------------------------------
def test_step_staircase_ramp_levels() -> None:
    step = StepTrajectory(StepParams(initial_rad=0.1, final_rad=0.7, t_step_s=0.5, duration_s=2.0))
    assert r_of(step, 0.49)[0] == 0.1 and r_of(step, 0.51)[0] == 0.7 and step.duration_s == 2.0
    stair = Staircase(StaircaseParams(start_rad=0.1, step_rad=0.2, n_steps=3, hold_s=1.0))
    levels = [r_of(stair, k + 0.5)[0] for k in range(7)]
    assert levels == pytest.approx([0.1, 0.3, 0.5, 0.7, 0.5, 0.3, 0.1])
    assert stair.duration_s == pytest.approx(7.0)
    ramp = RampTrajectory(RampParams(from_rad=0.1, to_rad=1.1, t_start_s=0.5, ramp_duration_s=2.0, duration_s=4.0))
    assert r_of(ramp, 0.2) == (0.1, 0.0, 0.0, 0.0)
    assert r_of(ramp, 1.5)[:2] == pytest.approx((0.6, 0.5))
    assert r_of(ramp, 3.0) == (1.1, 0.0, 0.0, 0.0)
    sine = SineTrajectory()
    ts = np.linspace(0.0, sine.duration_s, 4001)
    values = [r_of(sine, float(t))[0] for t in ts]
    p = sine.params
    assert max(values) == pytest.approx(p.offset_rad + p.amplitude_rad, abs=1e-6)  # type: ignore[attr-defined]
    assert min(values) == pytest.approx(p.offset_rad - p.amplitude_rad, abs=1e-6)  # type: ignore[attr-defined]


def test_smoothed_step_reaches_the_target_after_the_transition() -> None:
    T = 0.1
    traj = StepTrajectory(StepParams(initial_rad=0.0, final_rad=1.0, t_step_s=0.5, smoothing_s=T))
    assert r_of(traj, 0.5)[0] == 0.0
    assert r_of(traj, 0.5 + T / 2.0)[0] == pytest.approx(0.5)  # the quintic is symmetric
    assert r_of(traj, 0.5 + T)[:3] == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    # a minimum-jerk transition: monotone, peak rate 15/8 d/T at mid-transition
    ts = np.linspace(0.5, 0.5 + T, 1001)
    r = np.array([r_of(traj, float(t)) for t in ts])
    assert np.all(np.diff(r[:, 0]) >= 0.0)
    assert r[:, 1].max() == pytest.approx(1.875 / T, rel=1e-6)


def test_segment_type_is_the_spine_segment() -> None:
    assert all(isinstance(s, Segment) for s in EgrBenchmark().segments())
