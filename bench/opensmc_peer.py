"""The peer line of bench/sim_speed.py: OpenSMC's closed loop, timed by the interpreter that has it installed.

    /tmp/opensmc_venv/bin/python bench/opensmc_peer.py [--duration 12]

OpenSMC (PyPI ``opensmc``, the Python SMC toolbox a user would pick instead; install it into a scratch venv
outside the repository: ``python3 -m venv /tmp/opensmc_venv && /tmp/opensmc_venv/bin/pip install opensmc``):
its classical SMC with the super-twisting reaching law on its double integrator, RK4 at 1 ms, a unit step.
Prints one line: simulated seconds per wall second (best of 3).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from opensmc.controllers import ClassicalSMC
from opensmc.plants import DoubleIntegrator
from opensmc.reaching import SuperTwisting
from opensmc.simulator import Simulator
from opensmc.surfaces import LinearSurface


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=12.0)
    args = ap.parse_args()
    best = float("inf")
    for _ in range(3):
        ctrl = ClassicalSMC(surface=LinearSurface(c=10.0), reaching=SuperTwisting(dt=1e-3))
        sim = Simulator(dt=1e-3, T=args.duration, method="rk4")
        t0 = time.perf_counter()
        sim.run(ctrl, DoubleIntegrator(), ref_fn=lambda t: np.array([1.0, 0.0]))
        best = min(best, time.perf_counter() - t0)
    print(f"OpenSMC super-twisting on its double integrator (RK4, 1 ms): {args.duration:.0f} s simulated in "
          f"{best:.3f} s wall -> {args.duration / best:.0f} sim-s per wall-s")


if __name__ == "__main__":
    main()
