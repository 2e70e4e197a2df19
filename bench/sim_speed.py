"""Benchmark: offline simulator speed as simulated seconds per wall second.

    .venv/bin/python bench/sim_speed.py [--batch 256]

One EGR benchmark run (super-twisting on S2, 12 s) and a batch of scenarios
(temperature x load grid). Targets (issue 2): >= 100 for one run, >= 5000 in aggregate
for a batch of at least 256. Prints the machine's load average beside the figures.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from smc_control.batch import grid, run_batch
from smc_control.simulator import Scenario, run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--duration", type=float, default=12.0)
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}")
    sc = Scenario(duration_s=args.duration)
    run(Scenario(duration_s=0.1))  # warm imports
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        r = run(sc)
        best = min(best, time.perf_counter() - t0)
    print(f"single run: {r.sim_s:.1f} s simulated in {best:.3f} s wall -> {r.sim_s / best:.0f} sim-s per wall-s"
          " (target >= 100)")
    side = int(np.sqrt(args.batch))
    values = grid({"plant.temperature_c": np.linspace(20, 100, side),
                   "plant.load_torque_nm": np.linspace(0.0, 0.025, args.batch // side)})
    b = values["plant.temperature_c"].size
    t0 = time.perf_counter()
    _, metrics = run_batch(sc, values)
    wall = time.perf_counter() - t0
    print(f"batch of {b}: {b * args.duration:.0f} s simulated in {wall:.2f} s wall (metrics included) -> "
          f"{b * args.duration / wall:.0f} sim-s per wall-s in aggregate (target >= 5000)")
    worst = max(m["rms_error_rad"] for m in metrics)
    print(f"worst RMS error over the batch: {worst:.4g} rad")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
