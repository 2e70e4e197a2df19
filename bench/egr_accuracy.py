"""Benchmark: open-loop accuracy of the EGR valve plant's integrator against a tight-tolerance Radau solution.

    .venv/bin/python bench/egr_accuracy.py [--duration 2] [--substeps 1,2,4,8,16]

A benchmark (prints, asserts nothing). The plant is ``smc_plant_sim.plants.egr.EgrPlant`` with the recommended
parameters (``EgrParams()``), stepped open loop at 1 ms periods with ``substeps`` integration substeps per period
(its own scheme: see the module docstring of ``egr.py``). The reference is the same ODE written here from the
fields of ``EgrParams`` (not from the plant's code), state (theta, omega, z), voltage V held over each period
(zero-order hold, the plant's input model), integrated period by period with
``scipy.integrate.solve_ivp(method="Radau", rtol=1e-10, atol=1e-13)``::

    g(w)    = T_c + (T_s - T_c) exp(-(w/w_s)^2)
    dz/dt   = w - sigma0 |w| z / g(w)
    T_f     = sigma0 z + sigma1 dz/dt + sigma2 w
    J dw/dt = K_a (V - K_a w)/R - K_spr theta - (T_pc + T_load) - T_f

The reference has no end stops and no supply clamp: every input below stays inside +-supply_v and the script
checks (and prints) that the Radau solution stays inside the travel [travel_min_rad, travel_max_rad], else the two
are not the same model and the case is flagged. Every case starts at rest with relaxed bristles.

Cases (``--duration`` s each, from theta0 = 0.6 rad unless said; V_b(theta) = (K_spr theta + T_pc) R/K_a is the
static balance voltage, V_b(0.75 rad) = 1.455 V, and the breakaway band around it is +-T_s R/K_a = +-0.45 V, so
V_b(0.75) holds the valve anywhere in the travel):

1. ``steps``: a staircase every 0.25 s cycling V_b(0.75) + (2.0, 0, -2.5, 0, 1.5, 0, -1.0, 0) V: the valve moves
   on the non-zero levels and sticks on the holds (the end of each hold is checked), within about [0.27, 1.34] rad;
2. ``chirp``: V = V_b(0.75) + 2 sin(phi(t)), instantaneous frequency dphi/dt / 2 pi sweeping linearly from 0.5 Hz
   to 20 Hz over the run;
3. ``bang-bang``: each period V = V_b(0.75) +- 8 V, the sign drawn from ``numpy.random.default_rng(1)``
   (within about [0.29, 1.33] rad over 2 s); the velocity sign changes are counted on the reference;
4. ``dither`` (an extra): each period V = V_b(0.6) +- 0.4 V (seed 1), inside the breakaway band: pre-sliding
   bristle motion with the most velocity reversals a random input gives here;
5. ``creep``: 0.1 s from rest at theta = 0 (the closed stop) under a voltage step to 95 % of breakaway,
   V = 0.95 (T_pc + T_s) R/K_a; the final theta of the plant against Radau as a relative error (the Radau
   solution must stay >= 0, i.e. not need the stop; checked).

Reported per (case, substeps): max and rms of |theta - theta_radau| over the period ends (mrad); the one-period
error (the plant restarted from the Radau state at every period, max over the run, urad), which separates the
local error from its open-loop accumulation; the creep's final relative error (%); and the plant's wall time for
the whole run (best of 3, ms, and us per period). Per case the Radau wall time and rhs evaluations, the theta range
of the reference and the velocity reversal count are printed. The machine's load average is printed before and
after.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from smc_msgs_py.schema import replace
from smc_plant_sim.plants.egr import EgrParams, EgrPlant

FloatArray = NDArray[np.float64]

DT_S = 1.0e-3
"""Control period (s): the input is held over it."""
RTOL = 1.0e-10
ATOL = 1.0e-13
THETA0_RAD = 0.6
"""Start of the steps, chirp, bang-bang and dither cases (rad, at rest)."""
STEP_SEGMENT_S = 0.25
STEP_LEVELS_V = (2.0, 0.0, -2.5, 0.0, 1.5, 0.0, -1.0, 0.0)
"""Staircase levels relative to V_b(0.75 rad), one per segment, cycled."""
CHIRP_AMPLITUDE_V = 2.0
CHIRP_F0_HZ, CHIRP_F1_HZ = 0.5, 20.0
BANG_AMPLITUDE_V = 8.0
DITHER_AMPLITUDE_V = 0.4
SEED = 1
CREEP_FRACTION = 0.95
CREEP_DURATION_S = 0.1
REPEAT = 3
"""Plant runs per (case, substeps); the best wall time is reported."""
STUCK_RAD_S = 1.0e-6
"""|omega| below this at the end of a hold segment counts as stuck."""


class LugreRhs:
    """The EGR valve ODE in voltage mode (state theta, omega, z) for a held voltage ``volts``."""

    def __init__(self, p: EgrParams) -> None:
        self.k_a = float(p.motor_constant_nm_per_a())
        self.r = float(p.resistance_ohm())
        self.j = p.inertia_kg_m2
        self.k = p.spring_nm_per_rad
        self.offset = p.precompression_nm + p.load_torque_nm
        self.tc, self.ts, self.ws = p.coulomb_friction_nm, p.static_friction_nm, p.stribeck_velocity_rad_s
        self.s0, self.s1, self.s2 = p.sigma0_nm_per_rad, p.sigma1_nm_s_per_rad, p.sigma2_nm_s_per_rad
        self.volts = 0.0

    def f(self, t: float, x: FloatArray) -> list[float]:
        theta, w, z = float(x[0]), float(x[1]), float(x[2])
        g = self.tc + (self.ts - self.tc) * math.exp(-((w / self.ws) ** 2))
        dz = w - self.s0 * abs(w) * z / g
        friction = self.s0 * z + self.s1 * dz + self.s2 * w
        drive = self.k_a * (self.volts - self.k_a * w) / self.r
        return [w, (drive - self.k * theta - self.offset - friction) / self.j, dz]

    def balance_v(self, theta: float) -> float:
        """The voltage whose stall torque balances spring and pre-compression at ``theta`` (V)."""
        return (self.k * theta + self.offset) * self.r / self.k_a


@dataclass
class Reference:
    states: FloatArray
    """(n + 1, 3): the state at every period end, row 0 the initial state."""
    wall_s: float
    nfev: int
    theta_min: float
    """Over every Radau step, not only the period ends."""
    theta_max: float


def radau_reference(p: EgrParams, volts: FloatArray, x0: tuple[float, float, float]) -> Reference:
    """The ODE integrated period by period, ``volts[k]`` held over period k."""
    rhs = LugreRhs(p)
    x = np.array(x0, dtype=float)
    states = np.empty((volts.size + 1, 3))
    states[0] = x
    nfev = 0
    lo = hi = float(x[0])
    wall0 = time.perf_counter()
    for k, v in enumerate(volts):
        rhs.volts = float(v)
        sol = solve_ivp(rhs.f, (k * DT_S, (k + 1) * DT_S), x, method="Radau", rtol=RTOL, atol=ATOL)
        if not sol.success:
            raise RuntimeError(f"Radau failed in period {k}: {sol.message}")
        nfev += int(sol.nfev)
        lo = min(lo, float(sol.y[0].min()))
        hi = max(hi, float(sol.y[0].max()))
        x = sol.y[:, -1].copy()
        states[k + 1] = x
    return Reference(states, time.perf_counter() - wall0, nfev, lo, hi)


def plant_run(p: EgrParams, volts: FloatArray, x0: tuple[float, float, float]) -> tuple[FloatArray, float]:
    """theta at every period end (row 0 the initial angle) and the best wall time of ``REPEAT`` runs (s)."""
    plant = EgrPlant(p)
    theta = np.empty(volts.size + 1)
    best = math.inf
    inputs = [(float(v),) for v in volts]
    for _ in range(REPEAT):
        plant.reset(x0)
        out = [float(plant.state[0])]
        wall0 = time.perf_counter()
        for u in inputs:
            plant.step(u, DT_S)
            out.append(float(plant.state[0]))
        best = min(best, time.perf_counter() - wall0)
        theta[:] = out
    return theta, best


def one_period_error(p: EgrParams, volts: FloatArray, ref: Reference) -> float:
    """max |theta error| after one period with the plant restarted from the reference state each period (rad)."""
    plant = EgrPlant(p)
    worst = 0.0
    for k, v in enumerate(volts):
        s = ref.states[k]
        plant.reset((float(s[0]), float(s[1]), float(s[2])))
        plant.step((float(v),), DT_S)
        worst = max(worst, abs(float(plant.state[0]) - float(ref.states[k + 1, 0])))
    return worst


# -- inputs ------------------------------------------------------------------------------------
def steps_input(n: int, v_mid: float) -> FloatArray:
    seg = round(STEP_SEGMENT_S / DT_S)
    return np.array([v_mid + STEP_LEVELS_V[(k // seg) % len(STEP_LEVELS_V)] for k in range(n)])


def chirp_input(n: int, v_mid: float) -> FloatArray:
    t = np.arange(n) * DT_S
    span = n * DT_S
    phase = 2.0 * math.pi * (CHIRP_F0_HZ * t + (CHIRP_F1_HZ - CHIRP_F0_HZ) * t * t / (2.0 * span))
    return np.asarray(v_mid + CHIRP_AMPLITUDE_V * np.sin(phase), dtype=float)


def random_sign_input(n: int, v_mid: float, amplitude: float) -> FloatArray:
    rng = np.random.default_rng(SEED)
    return np.asarray(v_mid + amplitude * rng.choice([-1.0, 1.0], size=n), dtype=float)


@dataclass
class Case:
    name: str
    volts: FloatArray
    x0: tuple[float, float, float]
    describe: Callable[[Reference], str]


@dataclass
class Row:
    case: str
    duration_s: float
    substeps: int
    max_mrad: float
    rms_mrad: float
    local_urad: float
    final_rel_pct: float | None
    wall_s: float
    periods: int
    note: str


def reversals(ref: Reference) -> int:
    w = ref.states[:, 1]
    return int(np.sum(w[1:] * w[:-1] < 0.0))


def stuck_holds(ref: Reference) -> tuple[int, int]:
    """(hold segments ending with |omega| < STUCK_RAD_S, hold segments) of the staircase."""
    seg = round(STEP_SEGMENT_S / DT_S)
    n = ref.states.shape[0] - 1
    ends = [(i + 1) * seg for i in range(n // seg) if STEP_LEVELS_V[i % len(STEP_LEVELS_V)] == 0.0]
    return sum(abs(float(ref.states[e, 1])) < STUCK_RAD_S for e in ends), len(ends)


def fmt(x: float) -> str:
    return f"{x:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of each case but the creep")
    ap.add_argument("--substeps", default="1,2,4,8,16", help="EgrPlant substeps per 1 ms (comma separated)")
    args = ap.parse_args()
    substeps = [int(s) for s in args.substeps.split(",")]
    n = round(args.duration / DT_S)
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}")
    base = EgrParams()
    rhs = LugreRhs(base)
    lo, hi, supply = base.travel_min_rad, base.travel_max_rad, base.supply_v
    v_mid = rhs.balance_v(0.75)
    v_creep = CREEP_FRACTION * (base.precompression_nm + base.static_friction_nm) * rhs.r / rhs.k_a
    print(f"Radau rtol {RTOL:g}, atol {ATOL:g}; V_b(0.75 rad) = {v_mid:.4f} V, V_b({THETA0_RAD} rad) = "
          f"{rhs.balance_v(THETA0_RAD):.4f} V, breakaway band +-{base.static_friction_nm * rhs.r / rhs.k_a:.4f} V, "
          f"creep step {v_creep:.4f} V; every case at the full duration (none shortened)")
    start = (THETA0_RAD, 0.0, 0.0)
    n_creep = round(CREEP_DURATION_S / DT_S)

    def steps_note(ref: Reference) -> str:
        stuck, holds = stuck_holds(ref)
        return f"stuck at the end of {stuck} of {holds} holds"

    def reversal_note(ref: Reference) -> str:
        return f"{reversals(ref)} velocity sign changes between period ends of {ref.states.shape[0] - 1}"

    def creep_note(ref: Reference) -> str:
        ok = "never below 0: the ODE needs no stop" if ref.theta_min >= 0.0 else "BELOW 0: the stop would act"
        return f"final theta {ref.states[-1, 0] * 1e3:.5f} mrad; Radau min theta {ref.theta_min:.3g} rad, {ok}"

    cases = [
        Case("steps", steps_input(n, v_mid), start, steps_note),
        Case("chirp", chirp_input(n, v_mid), start, reversal_note),
        Case(f"bang-bang +-{BANG_AMPLITUDE_V:g} V", random_sign_input(n, v_mid, BANG_AMPLITUDE_V), start,
             reversal_note),
        Case(f"dither +-{DITHER_AMPLITUDE_V:g} V", random_sign_input(n, rhs.balance_v(THETA0_RAD),
                                                                     DITHER_AMPLITUDE_V), start, reversal_note),
        Case("creep", np.full(n_creep, v_creep), (0.0, 0.0, 0.0), creep_note),
    ]
    EgrPlant(base).step((1.0,), DT_S)  # warm the kernels
    rows: list[Row] = []
    for case in cases:
        if np.any(np.abs(case.volts) > supply):
            print(f"{case.name}: WARNING, the input exceeds the supply {supply} V (the plant clamps, Radau does not)")
        ref = radau_reference(base, case.volts, case.x0)
        inside = lo <= ref.theta_min and ref.theta_max <= hi
        flag = "" if inside else " OUTSIDE THE TRAVEL: the reference is not the plant's model"
        print(f"{case.name}: Radau {ref.wall_s:.1f} s wall, {ref.nfev} rhs evaluations; theta range "
              f"[{ref.theta_min:.4f}, {ref.theta_max:.4f}] rad{flag}; {case.describe(ref)}")
        for s in substeps:
            p = replace(base, substeps=s)
            theta, wall = plant_run(p, case.volts, case.x0)
            err = np.abs(theta[1:] - ref.states[1:, 0])
            local = one_period_error(p, case.volts, ref)
            final_ref = float(ref.states[-1, 0])
            rel = 100.0 * (float(theta[-1]) - final_ref) / final_ref if case.name == "creep" else None
            touched = bool(np.any(theta <= lo) or np.any(theta >= hi)) and case.name != "creep"
            rows.append(Row(case.name, case.volts.size * DT_S, s, float(err.max()) * 1e3,
                            float(np.sqrt(np.mean(err * err))) * 1e3, local * 1e6, rel, wall, case.volts.size,
                            "plant touched a stop" if touched else ""))
    print()
    print("| case | s | substeps | max abs dtheta (mrad) | rms (mrad) | one-period max (urad) "
          "| final dtheta/theta (%) | plant wall (ms) | us/period | note |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rel_txt = f"{r.final_rel_pct:+.3f}" if r.final_rel_pct is not None else "-"
        print(f"| {r.case} | {r.duration_s:g} | {r.substeps} | {fmt(r.max_mrad)} | {fmt(r.rms_mrad)} | "
              f"{fmt(r.local_urad)} | {rel_txt} | {r.wall_s * 1e3:.2f} | {r.wall_s / r.periods * 1e6:.2f} | {r.note} |")
    print()
    print(f"plant wall: best of {REPEAT} runs of the whole case; load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
