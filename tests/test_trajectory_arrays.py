"""Trajectories on a time array: ``sample_array`` equals, to the bit, the one-time formulas written with Python's
``math`` and ``cmath`` (the scalar arithmetic every consumer saw so far), for every trajectory, over its whole
duration and past its end, on the simulator's grid and at random times; ``sample`` is its view.

The reference formulas below are written here, independently of the module, as plain scalar Python.
"""

from __future__ import annotations

import bisect
import cmath
import math
from typing import Any

import numpy as np
import pytest

from smc_plant_sim.registry import TRAJECTORIES, trajectory_class
from smc_plant_sim.trajectories import (
    EgrBenchmark,
    EgrBenchmarkParams,
    RampParams,
    RampTrajectory,
    SeaCase1,
    SeaCase2,
    SeaCaseParams,
    SineParams,
    SineTrajectory,
    Staircase,
    StaircaseParams,
    StepParams,
    StepTrajectory,
)
from smc_plant_sim.trajectory_base import Trajectory


def _blend(tau: float, T: float) -> tuple[float, float, float, float]:
    x = min(max(tau / T, 0.0), 1.0)
    p = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
    dp = 30.0 * x * x * (1.0 - x) ** 2 / T
    ddp = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / T**2
    dddp = 60.0 * (1.0 - 6.0 * x + 6.0 * x * x) / T**3 if 0.0 < x < 1.0 else 0.0
    return p, dp, ddp, dddp


def _piecewise(traj: Any, t: float) -> tuple[float, ...]:
    pieces = traj._pieces()
    T = float(getattr(traj.params, "smoothing_s", 0.0))
    p = pieces[max(bisect.bisect_right([q.t0 for q in pieces], t) - 1, 0)]
    if p.kind == "ramp":
        if t >= p.t1:
            return (p.v1, 0.0, 0.0, 0.0)
        rate = (p.v1 - p.v0) / (p.t1 - p.t0)
        return (p.v0 + rate * (max(t, p.t0) - p.t0), rate, 0.0, 0.0)
    if T > 0.0 and p.kind == "step" and t < p.t0 + T:
        b, db, ddb, dddb = _blend(t - p.t0, T)
        d = p.v1 - p.v0
        return (p.v0 + d * b, d * db, d * ddb, d * dddb)
    return (p.v1, 0.0, 0.0, 0.0)


def _sine(traj: Any, t: float) -> tuple[float, ...]:
    p = traj.params
    w = 2.0 * math.pi * p.frequency_hz
    s, c = math.sin(w * t), math.cos(w * t)
    a = p.amplitude_rad
    return (p.offset_rad + a * s, a * w * c, -a * w * w * s, -a * w**3 * c)


def _sea(traj: Any, t: float) -> tuple[float, ...]:
    p = traj.params
    w = p.omega_rad_s
    X = p.amplitude / complex(5.0 - w * w, 2.0 * w)
    c1 = p.x0_rad - X.imag
    c2 = (c1 - X.real * w) / 2.0
    c, mu = complex(c1, -c2), complex(-1.0, 2.0)
    ep = X * cmath.exp(1j * w * t)
    eh = c * cmath.exp(mu * t)
    return tuple((ep * (1j * w) ** k).imag + (eh * mu**k).real for k in range(4))


def reference(traj: Trajectory, t: float) -> list[list[float]]:
    if isinstance(traj, SineTrajectory):
        r = _sine(traj, t)
    elif isinstance(traj, SeaCase1 | SeaCase2):
        r = _sea(traj, t)
    else:
        r = _piecewise(traj, t)
    return [[(1.0 - 0.25 * j) * x for x in r] for j in range(traj.n_joints)]


def cases() -> list[Trajectory]:
    out: list[Trajectory] = [trajectory_class(name)(n_joints=n) for name in sorted(TRAJECTORIES) for n in (1, 3)]
    out += [
        EgrBenchmark(EgrBenchmarkParams(smoothing_s=0.02)),
        EgrBenchmark(EgrBenchmarkParams(smoothing_s=0.2, time_scale=0.3, travel_rad=1.0), n_joints=3),
        StepTrajectory(StepParams(smoothing_s=0.1)),
        StepTrajectory(StepParams(t_step_s=0.0, initial_rad=-0.3, final_rad=0.9, smoothing_s=0.7, duration_s=2.0)),
        Staircase(StaircaseParams(smoothing_s=0.05, step_rad=-0.15, n_steps=7, hold_s=0.3)),
        RampTrajectory(RampParams(t_start_s=0.0, from_rad=1.0, to_rad=-1.0, ramp_duration_s=0.4, duration_s=1.0)),
        SineTrajectory(SineParams(amplitude_rad=0.0)),
        SineTrajectory(SineParams(frequency_hz=37.0, amplitude_rad=1.3, offset_rad=-0.2), n_joints=3),
        SeaCase1(SeaCaseParams(amplitude=3.0, omega_rad_s=0.0, x0_rad=-0.4)),
        SeaCase2(n_joints=3),
    ]
    return out


def _times(traj: Trajectory) -> np.ndarray:
    """The simulator's grid (k x 1 ms) over the duration and half as long again past the end, random times over
    the same span, times just before and after every segment boundary, and a few before 0."""
    dur = traj.duration_s
    n = round(1.5 * dur / 1.0e-3) + 1
    grid = np.arange(n) * 1.0e-3
    rng = np.random.default_rng(7)
    bounds = np.array([x for s in traj.segments() for x in (s.t_start_s, s.t_end_s)])
    near = np.concatenate([bounds, np.nextafter(bounds, -np.inf), np.nextafter(bounds, np.inf)])
    return np.concatenate([grid, rng.uniform(0.0, 1.5 * dur, 3000), near, [-1.0, -1e-12, -0.0, 4.0 * dur]])


@pytest.mark.parametrize("traj", cases(), ids=lambda tr: f"{tr.name}-{tr.n_joints}j-{hash(tr.params) % 1000}")
def test_array_equals_the_scalar_formulas_to_the_bit(traj: Trajectory) -> None:
    t = _times(traj)
    got = traj.sample_array(t)
    assert got.shape == (t.shape[0], traj.n_joints, 4) and got.dtype == np.float64
    expected = np.array([reference(traj, float(x)) for x in t])
    np.testing.assert_array_equal(got, expected)
    # and bit for bit (assert_array_equal takes -0.0 == 0.0)
    assert got.tobytes() == expected.tobytes()


@pytest.mark.parametrize("traj", cases()[:14:3], ids=lambda tr: f"{tr.name}-{tr.n_joints}j")
def test_sample_is_the_array_at_one_time(traj: Trajectory) -> None:
    t = _times(traj)[::97]
    rows = traj.sample_array(t)
    for k, x in enumerate(t.tolist()):
        one = traj.sample(x)
        assert isinstance(one, tuple) and all(isinstance(r, tuple) and len(r) == 4 for r in one)
        assert all(type(v) is float for r in one for v in r)
        assert np.asarray(one).tobytes() == rows[k].tobytes()


def test_array_refuses_a_non_vector_of_times() -> None:
    with pytest.raises(ValueError, match="t_s"):
        SineTrajectory().sample_array(np.zeros((2, 2)))
