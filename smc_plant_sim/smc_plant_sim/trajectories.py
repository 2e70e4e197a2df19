"""Reference trajectories: the EGR benchmark (a reconstruction), SEA Cases 1 and 2, and
parameterized step, staircase, ramp and sine.

Every trajectory gives, per controlled joint, (r, r', r'', r''') in rad, rad/s, rad/s^2,
rad/s^3, exactly (closed forms, no numerical differentiation), on a whole array of times at
once (``sample_array``; ``sample`` is its view at one time). The array code does the same
floating-point operations in the same order as one-time formulas with ``math`` and ``cmath``
would, and takes exp and pow from the C library as they do (numpy's own differ in the last bit
for some arguments), so the values are those of Python's scalar arithmetic to the bit
(tests/test_trajectory_arrays.py). Multi-joint plants (the spherical motor has three joints):
a generic trajectory gives joint j the same profile scaled by (1 - 0.25 j), so the joints get
distinct targets (a project choice).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Literal

import numpy as np

from smc_msgs_py.schema import ParamSet, param
from smc_plant_sim.trajectory_base import Segment, Trajectory

__all__ = [
    "EgrBenchmark",
    "EgrBenchmarkParams",
    "RampTrajectory",
    "SeaCase1",
    "SeaCase2",
    "SineTrajectory",
    "Staircase",
    "StepTrajectory",
]

ZERO3 = (0.0, 0.0, 0.0)


def joint_scale(j: int) -> float:
    """Scale of joint j's copy of a generic profile."""
    return 1.0 - 0.25 * j


def _times(t_s: np.ndarray) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t_s: expected a (N,) array of times, got shape {t.shape}")
    return t


def _joints(r: np.ndarray, n_joints: int) -> np.ndarray:
    """(N, 4) profile -> (N, n_joints, 4), joint j scaled by :func:`joint_scale` (joint 0 by 1.0: unchanged)."""
    if n_joints == 1:
        return r[:, None, :]
    scale = np.array([joint_scale(j) for j in range(n_joints)])
    return scale[None, :, None] * r[:, None, :]


def _libm_exp(x: np.ndarray) -> np.ndarray:
    """exp of every element by the C library (``math.exp``): numpy's vectorized exp differs from it in the
    last bit for some arguments. exp(0) = 1 is not computed (the particular parts' unit circle)."""
    out = np.ones_like(x)
    nz = x != 0.0
    if nz.any():
        out[nz] = np.fromiter(map(math.exp, x[nz].tolist()), dtype=float, count=int(nz.sum()))
    return out


_LOG_LARGE_DOUBLE = math.log(sys.float_info.max / 4.0)


def _cexp_times(z: complex, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(real, imag) of ``cmath.exp(z * t)`` for every t, by the operations CPython does: z * t as the complex
    product with (t, 0), then exp(re) cos(im), exp(re) sin(im) (exp(re - 1) cos(im) e above log(DBL_MAX / 4))."""
    zr = z.real * t - z.imag * 0.0
    zi = z.real * 0.0 + z.imag * t
    big = zr > _LOG_LARGE_DOUBLE
    lv = _libm_exp(np.where(big, zr - 1.0, zr))
    re, im = lv * np.cos(zi), lv * np.sin(zi)
    if big.any():
        re, im = np.where(big, re * math.e, re), np.where(big, im * math.e, im)
    return re, im


@dataclass(frozen=True)
class _Piece:
    t0: float
    t1: float
    kind: Literal["step", "hold", "ramp"]
    v0: float
    v1: float


def _blend(tau: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk (quintic) transition 0 -> 1 over T: value and three derivatives at each tau.
    (1 - x)^2 is the C library's pow, as Python's ``**`` computes it (numpy squares: another last bit)."""
    y = tau / T
    y = np.where(y < 0.0, 0.0, y)  # Python's max(y, 0.0) and min(., 1.0): y itself when equal (keeps -0.0)
    x = np.where(y > 1.0, 1.0, y)
    p = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
    sq = np.fromiter((v**2 for v in (1.0 - x).tolist()), dtype=float, count=x.shape[0])
    dp = 30.0 * x * x * sq / T
    ddp = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / T**2
    dddp = np.where((x > 0.0) & (x < 1.0), 60.0 * (1.0 - 6.0 * x + 6.0 * x * x) / T**3, 0.0)
    return p, dp, ddp, dddp


class _Piecewise(Trajectory):
    """A profile of steps (each followed by its hold), holds and linear ramps.

    ``smoothing_s`` > 0 replaces each jump by a minimum-jerk transition of that length
    (with exact derivatives); 0 keeps true steps, whose derivatives are zero.
    """

    def _pieces(self) -> list[_Piece]:
        raise NotImplementedError

    def _smoothing_s(self) -> float:
        return float(getattr(self.params, "smoothing_s", 0.0))

    _cache: list[_Piece] | None = None

    def _ensure(self) -> list[_Piece]:
        if self._cache is None:
            pieces = self._pieces()
            self._cache = pieces
            self._smooth = self._smoothing_s()
            # per piece, as arrays (a ramp's rate and a step's jump computed once, as Python floats)
            self._t0 = np.array([p.t0 for p in pieces], dtype=float)
            self._t1 = np.array([p.t1 for p in pieces], dtype=float)
            self._v0 = np.array([p.v0 for p in pieces], dtype=float)
            self._v1 = np.array([p.v1 for p in pieces], dtype=float)
            self._rate = np.array([(p.v1 - p.v0) / (p.t1 - p.t0) if p.kind == "ramp" else 0.0 for p in pieces])
            self._jump = np.array([p.v1 - p.v0 for p in pieces], dtype=float)
            self._is_ramp = np.array([p.kind == "ramp" for p in pieces])
            self._is_step = np.array([p.kind == "step" for p in pieces])
        return self._cache

    @property
    def duration_s(self) -> float:
        return self._ensure()[-1].t1

    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        """Each time's piece is the last one starting at or before it (the first before 0): a hold, or a step
        after its transition, gives (v1, 0, 0, 0); a ramp before its end v0 + rate (max(t, t0) - t0) and its
        rate; a smoothed step during its transition v0 + jump x the minimum-jerk blend."""
        self._ensure()
        t = _times(t_s)
        i = np.maximum(np.searchsorted(self._t0, t, side="right") - 1, 0)
        r = np.zeros((t.shape[0], 4))
        r[:, 0] = self._v1[i]
        ramp = self._is_ramp[i] & (t < self._t1[i])
        if ramp.any():
            k, tk = i[ramp], t[ramp]
            t0, rate = self._t0[k], self._rate[k]
            r[ramp, 0] = self._v0[k] + rate * (np.where(t0 > tk, t0, tk) - t0)  # Python's max(t, t0)
            r[ramp, 1] = rate
        T = self._smooth
        if T > 0.0:
            moving = self._is_step[i] & (t < self._t0[i] + T)
            if moving.any():
                k = i[moving]
                b, db, ddb, dddb = _blend(t[moving] - self._t0[k], T)
                d = self._jump[k]
                r[moving] = np.stack([self._v0[k] + d * b, d * db, d * ddb, d * dddb], axis=1)
        return _joints(r, self.n_joints)
    def segments(self) -> list[Segment]:
        cache = self._ensure()
        out = []
        for j in range(self.n_joints):
            k = joint_scale(j)
            for p in cache:
                step = (p.v1 - p.v0) * k if p.kind == "step" else 0.0
                out.append(Segment(p.t0, p.t1, p.kind, step_rad=step, target_rad=p.v1 * k, joint=j))
        return out


# -- the EGR benchmark ----------------------------------------------------------------
@dataclass(frozen=True)
class EgrBenchmarkParams(ParamSet):
    """The EGR benchmark's scale and step shaping."""

    travel_rad: float = param(math.pi / 2.0, lo=0.1, hi=math.pi, unit="rad", doc="100 % of travel")
    smoothing_s: float = param(0.0, lo=0.0, hi=0.2, unit="s", doc="minimum-jerk step transitions (0: true steps)")
    time_scale: float = param(1.0, lo=0.05, hi=10.0, doc="stretch (>1) or shorten (<1) every piece")


# (duration_s, kind, level in % of travel). A documented reconstruction, see EgrBenchmark.
EGR_BENCHMARK_PROFILE: tuple[tuple[float, str, float], ...] = (
    (0.5, "hold", 2.0),     # closed (2 %: kept off the end stop)
    (1.0, "step", 20.0),    # staircase of large steps across the range
    (1.0, "step", 50.0),
    (1.0, "step", 80.0),
    (1.0, "step", 95.0),
    (1.0, "step", 50.0),
    (1.0, "step", 5.0),
    (0.5, "step", 8.0),     # small steps near closed, where friction dominates
    (0.5, "step", 12.0),
    (0.5, "step", 8.0),
    (0.5, "step", 10.0),
    (1.0, "ramp", 90.0),    # ramps between 10 and 90 %
    (0.5, "hold", 90.0),
    (1.0, "ramp", 10.0),
    (1.0, "hold", 10.0),
)


class EgrBenchmark(_Piecewise):
    """The EGR valve benchmark of seed 001 (its Figure 4): a RECONSTRUCTION.

    The paper shows the industrial benchmark only as a figure that the text does not
    carry, so this profile is built from the description of such tests (models.md
    section 1): hold closed; a staircase of large steps across the range (2, 20, 50, 80,
    95, 50, 5 % of travel, each held 1 s); small steps of 2 to 4 % near closed (5, 8,
    12, 8, 10 %, 0.5 s each), where stiction dominates; a ramp 10 -> 90 % in 1 s, a
    hold, a ramp back to 10 % and a final hold. 12 s in all. Levels stay off the end
    stops (2 % and 95 %) so that the error measures the controller, not the stop.
    Steps are true steps by default (zero derivatives); ``smoothing_s`` shapes them.
    Large steps for the metrics: the staircase (15 to 45 % of travel).
    """

    name = "egr_benchmark"
    params_type = EgrBenchmarkParams
    params: EgrBenchmarkParams

    def _pieces(self) -> list[_Piece]:
        p = self.params
        pieces = []
        t, level = 0.0, EGR_BENCHMARK_PROFILE[0][2]
        for dur, kind, pct in EGR_BENCHMARK_PROFILE:
            d = dur * p.time_scale
            v0, v1 = level * p.travel_rad / 100.0, pct * p.travel_rad / 100.0
            pieces.append(_Piece(t, t + d, kind, v0, v1))  # type: ignore[arg-type]
            t, level = t + d, pct
        return pieces


# -- generic profiles ------------------------------------------------------------------
@dataclass(frozen=True)
class StepParams(ParamSet):
    initial_rad: float = param(0.0, lo=-10.0, hi=10.0, unit="rad", doc="value before the step")
    final_rad: float = param(0.5, lo=-10.0, hi=10.0, unit="rad", doc="value after the step")
    t_step_s: float = param(0.5, lo=0.0, hi=1.0e4, unit="s", doc="time of the step")
    duration_s: float = param(3.0, lo=0.01, hi=1.0e5, unit="s", doc="length of the trajectory")
    smoothing_s: float = param(0.0, lo=0.0, hi=10.0, unit="s", doc="minimum-jerk transition (0: true step)")


class StepTrajectory(_Piecewise):
    """One step from ``initial_rad`` to ``final_rad`` at ``t_step_s``."""

    name = "step"
    params_type = StepParams
    params: StepParams

    def _pieces(self) -> list[_Piece]:
        p = self.params
        t_step = min(p.t_step_s, p.duration_s)
        out = [_Piece(0.0, t_step, "hold", p.initial_rad, p.initial_rad)] if t_step > 0 else []
        out.append(_Piece(t_step, max(p.duration_s, t_step + 1e-9), "step", p.initial_rad, p.final_rad))
        return out


@dataclass(frozen=True)
class StaircaseParams(ParamSet):
    start_rad: float = param(0.1, lo=-10.0, hi=10.0, unit="rad", doc="first level")
    step_rad: float = param(0.2, lo=-10.0, hi=10.0, unit="rad", doc="increment between levels")
    n_steps: int = param(5, lo=1, hi=1000, doc="number of steps up, then as many down")
    hold_s: float = param(1.0, lo=0.01, hi=1.0e4, unit="s", doc="hold time of each level")
    smoothing_s: float = param(0.0, lo=0.0, hi=10.0, unit="s", doc="minimum-jerk transition (0: true steps)")


class Staircase(_Piecewise):
    """Hold ``start_rad``, then ``n_steps`` steps of ``step_rad`` up and as many down."""

    name = "staircase"
    params_type = StaircaseParams
    params: StaircaseParams

    def _pieces(self) -> list[_Piece]:
        p = self.params
        levels = [p.start_rad + k * p.step_rad for k in range(p.n_steps + 1)]
        levels += levels[-2::-1]
        out = [_Piece(0.0, p.hold_s, "hold", levels[0], levels[0])]
        for k in range(1, len(levels)):
            out.append(_Piece(k * p.hold_s, (k + 1) * p.hold_s, "step", levels[k - 1], levels[k]))
        return out


@dataclass(frozen=True)
class RampParams(ParamSet):
    from_rad: float = param(0.1, lo=-10.0, hi=10.0, unit="rad", doc="start value")
    to_rad: float = param(1.2, lo=-10.0, hi=10.0, unit="rad", doc="end value")
    t_start_s: float = param(0.5, lo=0.0, hi=1.0e4, unit="s", doc="start of the ramp")
    ramp_duration_s: float = param(2.0, lo=1.0e-3, hi=1.0e4, unit="s", doc="length of the ramp")
    duration_s: float = param(4.0, lo=0.01, hi=1.0e5, unit="s", doc="length of the trajectory")


class RampTrajectory(_Piecewise):
    """Hold, a linear ramp from ``from_rad`` to ``to_rad``, hold."""

    name = "ramp"
    params_type = RampParams
    params: RampParams

    def _pieces(self) -> list[_Piece]:
        p = self.params
        t1 = p.t_start_s + p.ramp_duration_s
        out = []
        if p.t_start_s > 0:
            out.append(_Piece(0.0, p.t_start_s, "hold", p.from_rad, p.from_rad))
        out.append(_Piece(p.t_start_s, t1, "ramp", p.from_rad, p.to_rad))
        out.append(_Piece(t1, max(p.duration_s, t1 + 1e-9), "hold", p.to_rad, p.to_rad))
        return out


@dataclass(frozen=True)
class SineParams(ParamSet):
    amplitude_rad: float = param(0.3, lo=0.0, hi=10.0, unit="rad", doc="amplitude")
    frequency_hz: float = param(0.5, lo=0.0, hi=500.0, unit="Hz", doc="frequency")
    offset_rad: float = param(0.6, lo=-10.0, hi=10.0, unit="rad", doc="mean value")
    duration_s: float = param(4.0, lo=0.01, hi=1.0e5, unit="s", doc="length of the trajectory")


class SineTrajectory(Trajectory):
    """r = offset + amplitude sin(2 pi f t)."""

    name = "sine"
    params_type = SineParams
    params: SineParams

    @property
    def duration_s(self) -> float:
        return self.params.duration_s

    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        p = self.params
        t = _times(t_s)
        w = 2.0 * math.pi * p.frequency_hz
        s, c = np.sin(w * t), np.cos(w * t)
        a = p.amplitude_rad
        # the coefficients as Python floats: a * w * c, -a * w * w * s and -a * w**3 * c associate that way
        r = np.stack([p.offset_rad + a * s, (a * w) * c, (-a * w * w) * s, (-a * w**3) * c], axis=1)
        return _joints(r, self.n_joints)
# -- the SEA references (seed 002) -----------------------------------------------------
@dataclass(frozen=True)
class SeaCaseParams(ParamSet):
    """x'' = A sin(w t) - 5 x - 2 x', x(0) = x0, x'(0) = 0 (seed 002 eqs. 23 and 25)."""

    amplitude: float = param(10.0, lo=0.0, hi=1.0e3, unit="rad/s^2", doc="forcing amplitude A")
    omega_rad_s: float = param(math.pi, lo=0.0, hi=1.0e3, unit="rad/s", doc="forcing frequency w")
    x0_rad: float = param(0.2, lo=-10.0, hi=10.0, unit="rad", doc="initial position")
    duration_s: float = param(10.0, lo=0.01, hi=1.0e5, unit="s", doc="length of the trajectory")


class _SeaCase(Trajectory):
    """The reference filter of seed 002 in closed form (w_n = sqrt 5, zeta = 1/sqrt 5).

    Particular solution Im(X e^(i w t)) with X = A / (5 - w^2 + 2 i w); homogeneous part
    Re(c e^(mu t)) with mu = -1 + 2i, c fixed by x(0) = x0, x'(0) = 0. The k-th derivative
    multiplies each term by (i w)^k or mu^k: exact to all orders.
    """

    params: SeaCaseParams

    def __init__(self, params: ParamSet | None = None, *, n_joints: int = 1) -> None:
        super().__init__(params, n_joints=n_joints)
        p = self.params
        w = p.omega_rad_s
        self._X = p.amplitude / complex(5.0 - w * w, 2.0 * w)
        a, b = self._X.real, self._X.imag  # x_p = a sin wt + b cos wt
        c1 = p.x0_rad - b
        c2 = (c1 - a * w) / 2.0
        self._c = complex(c1, -c2)
        self._mu = complex(-1.0, 2.0)

    @property
    def duration_s(self) -> float:
        return self.params.duration_s

    @property
    def steady_amplitude_rad(self) -> float:
        return abs(self._X)

    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        """r^(k) = Im(X e^(i w t) (i w)^k) + Re(c e^(mu t) mu^k), the complex products written out."""
        t = _times(t_s)
        iw, mu, X, c = 1j * self.params.omega_rad_s, self._mu, self._X, self._c
        er, ei = _cexp_times(iw, t)
        hr, hi = _cexp_times(mu, t)
        ep_r, ep_i = X.real * er - X.imag * ei, X.real * ei + X.imag * er
        eh_r, eh_i = c.real * hr - c.imag * hi, c.real * hi + c.imag * hr
        cols = []
        for k in range(4):
            P, Q = iw**k, mu**k
            cols.append((ep_r * P.imag + ep_i * P.real) + (eh_r * Q.real - eh_i * Q.imag))
        return _joints(np.stack(cols, axis=1), self.n_joints)


@dataclass(frozen=True)
class SeaCase2Params(SeaCaseParams):
    amplitude: float = param(8.0, lo=0.0, hi=1.0e3, unit="rad/s^2", doc="forcing amplitude A")
    omega_rad_s: float = param(2.0 * math.pi, lo=0.0, hi=1.0e3, unit="rad/s", doc="forcing frequency w")


class SeaCase1(_SeaCase):
    """Seed 002 Case 1: x'' = 10 sin(pi t) - 5 x - 2 x' (steady amplitude about 1.26 rad)."""

    name = "sea_case1"
    params_type = SeaCaseParams


class SeaCase2(_SeaCase):
    """Seed 002 Case 2: x'' = 8 sin(2 pi t) - 5 x - 2 x' (steady amplitude about 0.22 rad)."""

    name = "sea_case2"
    params_type = SeaCase2Params
