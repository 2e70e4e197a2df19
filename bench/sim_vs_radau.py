"""Benchmark: the offline simulator against the same closed loop integrated with scipy's Radau.

    .venv/bin/python bench/sim_vs_radau.py [--duration 2] [--rtols 1e-4,1e-6,1e-8] [--ref-rtol 1e-10]

Both loops run the EGR benchmark (super-twisting on S2, default parameters, voltage mode) for
``--duration`` s at 1 kHz with the SAME kind of law object (built by ``smc_control.simulator.build``)
stepping once per period on the measured angle, its command held over the period (zero-order hold):

* the offline simulator: ``smc_control.simulator.run`` (the plant's own substep scheme at its default
  ``EgrParams.substeps``: 2 per ms since December 2026, 4 before);
* the Radau loop: per period, ``scipy.integrate.solve_ivp(method="Radau")`` over [t_k, t_k + 1 ms] of the
  right-hand side below, written from shared/notes/models.md section 1 with the fields of ``EgrParams``
  (not with the plant's code), with an analytic Jacobian (what a fair user of Radau would give it).

Right-hand side, state (theta, omega, z), voltage V clamped to +-supply_v::

    g(w)   = T_c + (T_s - T_c) exp(-(w/w_s)^2)
    dz/dt  = w - sigma0 |w| z / g(w)
    T_f    = sigma0 z + sigma1 dz/dt + sigma2 w
    J dw/dt = K_a (V - K_a w)/R - K_spr theta - T_pc - T_load - T_f
    K_a = K_em r (1 + beta dT),  R = R20 (1 + alpha dT),  dT = T - 20 degC

End stops (``travel_min_rad``/``travel_max_rad``): the plant's are inelastic (angle clamped, no velocity into the
stop, bristles kept). The Radau loop reproduces that with a terminal event on the stop; at the stop with w = 0 the
state is frozen (dz/dt = 0 at w = 0) as long as the net torque pushes into the stop, else it integrates again. The
number of stop contacts is printed (none on the benchmark's first seconds at default parameters).

Reported: wall time of each loop (best of ``--repeat`` for the simulator; one run per Radau tolerance: they take
seconds), their ratio, and the accuracy: max |theta difference| over the run of the simulator and of Radau at each
``--rtols`` against Radau at ``--ref-rtol`` (atol = rtol * 1e-3 rad on every component), so that the ratio can be
read at matched accuracy (the loosest Radau whose error is no larger than the simulator's). Prints the machine's
load average before and after. Asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from smc_control.simulator import Scenario, build, command_converter, run
from smc_plant_sim.plants.egr import EgrParams

_T_REF_C = 20.0


class EgrRhs:
    """models.md section 1 in voltage mode: f(t, x) and its Jacobian for a held voltage ``volts``."""

    def __init__(self, p: EgrParams) -> None:
        dt_c = p.temperature_c - _T_REF_C
        self.k_a = p.k_em_nm_per_a * p.gear_ratio * (1.0 + p.flux_tempco_per_k * dt_c)
        self.r = p.resistance_20c_ohm * (1.0 + p.resistance_tempco_per_k * dt_c)
        self.j = p.inertia_kg_m2
        self.k = p.spring_nm_per_rad
        self.s0, self.s1, self.s2 = p.sigma0_nm_per_rad, p.sigma1_nm_s_per_rad, p.sigma2_nm_s_per_rad
        self.tc, self.dts = p.coulomb_friction_nm, p.static_friction_nm - p.coulomb_friction_nm
        self.ws = p.stribeck_velocity_rad_s
        self.offset = p.precompression_nm + p.load_torque_nm
        self.supply = p.supply_v
        self.volts = 0.0

    def f(self, t: float, x: np.ndarray) -> list[float]:
        theta, w, z = x
        g = self.tc + self.dts * math.exp(-((w / self.ws) ** 2))
        dz = w - self.s0 * abs(w) * z / g
        friction = self.s0 * z + self.s1 * dz + self.s2 * w
        drive = self.k_a * (self.volts - self.k_a * w) / self.r
        return [w, (drive - self.k * theta - self.offset - friction) / self.j, dz]

    def jac(self, t: float, x: np.ndarray) -> np.ndarray:
        _theta, w, z = x
        e = math.exp(-((w / self.ws) ** 2))
        g = self.tc + self.dts * e
        dg_dw = self.dts * e * (-2.0 * w / (self.ws * self.ws))
        aw = abs(w)
        sw = math.copysign(1.0, w) if w != 0.0 else 0.0
        # dz = w - s0 |w| z / g
        ddz_dw = 1.0 - self.s0 * z * (sw * g - aw * dg_dw) / (g * g)
        ddz_dz = -self.s0 * aw / g
        dacc_dth = -self.k / self.j
        dacc_dw = (-self.k_a * self.k_a / self.r - self.s1 * ddz_dw - self.s2) / self.j
        dacc_dz = (-self.s0 - self.s1 * ddz_dz) / self.j
        return np.array([[0.0, 1.0, 0.0], [dacc_dth, dacc_dw, dacc_dz], [0.0, ddz_dw, ddz_dz]])

    def accel_at_rest(self, theta: float, z: float) -> float:
        """dw/dt at w = 0 (then dz/dt = 0 and T_f = sigma0 z)."""
        return (self.k_a * self.volts / self.r - self.k * theta - self.offset - self.s0 * z) / self.j


def radau_loop(duration_s: float, rtol: float, sc: Scenario) -> tuple[np.ndarray, float, int, int]:
    """The closed loop with the plant integrated by Radau per period: (theta per sample, wall s, rhs evals, stop
    contacts)."""
    plant, law, traj = build(sc)
    if command_converter(plant, law) is not None:
        raise SystemExit("sim_vs_radau: the law must command the plant's input (volts) directly")
    p = plant.params
    assert isinstance(p, EgrParams)
    rhs = EgrRhs(p)
    lo, hi = p.travel_min_rad, p.travel_max_rad
    atol = rtol * 1.0e-3

    def at_min(t: float, x: np.ndarray) -> float:
        return float(x[0] - lo)

    def at_max(t: float, x: np.ndarray) -> float:
        return float(x[0] - hi)

    events: list[Any] = [at_min, at_max]
    for ev, direction in zip(events, (-1.0, 1.0), strict=True):
        ev.terminal = True
        ev.direction = direction
    dt = sc.dt_s
    n = round(duration_s / dt) + 1
    x = np.array([p.initial_position_rad, 0.0, 0.0])
    thetas = np.empty(n)
    nfev = 0
    contacts = 0
    wall0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        thetas[k] = x[0]
        ref = traj.sample(t)
        out = law.step(t, (float(x[0]),), ref, dt)
        if k == n - 1:
            break
        rhs.volts = min(max(float(out.command[0]), -rhs.supply), rhs.supply)
        t0, t1 = t, (k + 1) * dt
        while t0 < t1:
            resting = x[1] == 0.0 and ((x[0] <= lo and rhs.accel_at_rest(lo, x[2]) <= 0.0)
                                       or (x[0] >= hi and rhs.accel_at_rest(hi, x[2]) >= 0.0))
            if resting:  # held by the stop for the rest of the period (input and state constant)
                break
            sol = solve_ivp(rhs.f, (t0, t1), x, method="Radau", rtol=rtol, atol=atol, jac=rhs.jac, events=events)
            nfev += sol.nfev
            if not sol.success:
                raise RuntimeError(f"Radau failed at t = {t0}: {sol.message}")
            x = sol.y[:, -1].copy()
            if sol.status == 1:  # a stop was reached: inelastic contact, as the plant
                contacts += 1
                te = sol.t_events[0] if sol.t_events[0].size else sol.t_events[1]
                t0 = float(te[0])
                x[0] = min(max(x[0], lo), hi)
                x[1] = 0.0
            else:
                t0 = t1
    wall = time.perf_counter() - wall0
    return thetas, wall, nfev, contacts


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the EGR benchmark")
    ap.add_argument("--rtols", default="1e-4,1e-6,1e-8", help="Radau tolerances to time (comma separated)")
    ap.add_argument("--ref-rtol", type=float, default=1.0e-10, help="the reference Radau tolerance")
    ap.add_argument("--repeat", type=int, default=3, help="simulator runs (best is reported)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}")
    sc = Scenario(duration_s=args.duration)
    run(Scenario(duration_s=0.05))  # warm imports and caches
    sim_wall = float("inf")
    for _ in range(args.repeat):
        r = run(sc)
        sim_wall = min(sim_wall, r.wall_s)
    sim_theta = r.position[:, 0]
    print(f"offline simulator: {r.sim_s:.1f} s simulated in {sim_wall:.4f} s wall (best of {args.repeat})")

    ref_theta, ref_wall, ref_nfev, ref_contacts = radau_loop(args.duration, args.ref_rtol, sc)
    print(f"Radau rtol {args.ref_rtol:.0e} (reference): {ref_wall:.2f} s wall, {ref_nfev} rhs evaluations, "
          f"{ref_contacts} stop contacts, ratio to the simulator {ref_wall / sim_wall:.0f}")
    sim_err = float(np.max(np.abs(sim_theta - ref_theta)))
    print(f"simulator vs Radau {args.ref_rtol:.0e}: max |theta diff| = {sim_err:.3g} rad")
    rows = []
    for rtol in (float(s) for s in args.rtols.split(",")):
        theta, wall, nfev, contacts = radau_loop(args.duration, rtol, sc)
        err = float(np.max(np.abs(theta - ref_theta)))
        d_sim = float(np.max(np.abs(theta - sim_theta)))
        rows.append((rtol, wall, err))
        print(f"Radau rtol {rtol:.0e}: {wall:.2f} s wall ({wall / sim_wall:.0f} x the simulator), {nfev} rhs "
              f"evaluations, {contacts} stop contacts; max |theta diff| vs Radau {args.ref_rtol:.0e} = {err:.3g} "
              f"rad, vs the simulator = {d_sim:.3g} rad")
    matched = [row for row in rows if row[2] <= sim_err]
    if matched:
        rtol, wall, err = max(matched, key=lambda row: row[0])
        print(f"matched accuracy: the loosest Radau at least as accurate as the simulator is rtol {rtol:.0e} "
              f"({err:.3g} <= {sim_err:.3g} rad): wall-time ratio Radau / simulator = {wall / sim_wall:.0f}")
    else:
        print("matched accuracy: no timed Radau tolerance was as accurate as the simulator (tighten --rtols)")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
