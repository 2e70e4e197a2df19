"""Benchmark: batches of the plants without a compiled closed loop (SEA, spherical motor), and one run of each.

    .venv/bin/python bench/plant_batch.py [--batch 16] [--duration 2]

A batch of a non-EGR plant runs as the simulator's period loop in Python over time, each period calling the
compiled plant kernel once for the whole batch (``*_step_rows``) and the law's compiled kernel once per scenario.
Prints simulated seconds per wall second: one run, and the batch in aggregate (every scenario's simulated time over
the batch's wall time, metrics included), beside the machine's load average. A benchmark: asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from smc_control.batch import run_batch
from smc_control.simulator import Scenario, run

CASES = [
    ("sea pbsmc", Scenario(plant="sea", law="pbsmc", trajectory="sea_case1"), "plant.g_l_nm", (0.0, 10.0)),
    ("sea backstepping", Scenario(plant="sea", law="backstepping", trajectory="sea_case1"), "plant.g_l_nm",
     (0.0, 10.0)),
    ("spherical super-twisting", Scenario(plant="spherical", law="super_twisting", trajectory="sine"),
     "plant.damping_nms", (0.0, 0.01)),
    ("spherical adaptive smc", Scenario(plant="spherical", law="adaptive_smc", trajectory="sine"),
     "plant.damping_nms", (0.0, 0.01)),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    for name, base, axis, (lo, hi) in CASES:
        sc = Scenario(**{**base.__dict__, "duration_s": args.duration})
        run(Scenario(**{**sc.__dict__, "duration_s": 0.01}))  # load the kernels
        t0 = time.perf_counter()
        run(sc)
        single = args.duration / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_batch(sc, {axis: np.linspace(lo, hi, args.batch)})
        batch = args.batch * args.duration / (time.perf_counter() - t0)
        print(f"{name}: one run {single:.0f} sim-s/wall-s; batch of {args.batch} {batch:.0f} sim-s/wall-s "
              f"(load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
