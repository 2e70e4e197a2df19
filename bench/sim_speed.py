"""Benchmark: offline simulator speed as simulated seconds per wall second.

    .venv/bin/python bench/sim_speed.py [--batch 256,4096] [--workers N] [--duration 12]

One EGR benchmark run (super-twisting on S2, 12 s, best of 3), then, for each batch size,
a grid of temperature (20 to 100 degC) x load (0 to 25 mN m) scenarios run through
``run_batch`` with its metrics: the figure is every scenario's simulated time over the
wall time of the whole call (building, simulating, metrics). ``--workers`` fixes the
number of processes (default: ``run_batch``'s, one per core with at least 128 scenarios
each). Targets (issue 2): >= 100 for one run, >= 5000 in aggregate for a batch of at
least 256. Prints the machine's load average beside the figures.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from smc_control.batch import default_workers, grid, run_batch
from smc_control.simulator import Scenario, run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", default="256,4096", help="comma-separated batch sizes (each a square grid)")
    ap.add_argument("--workers", type=int, default=None, help="processes for the batch (default: one per core)")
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
    for size in (int(x) for x in args.batch.split(",")):
        side = int(np.sqrt(size))
        values = grid({"plant.temperature_c": np.linspace(20, 100, side),
                       "plant.load_torque_nm": np.linspace(0.0, 0.025, size // side)})
        b = values["plant.temperature_c"].size
        workers = args.workers if args.workers is not None else default_workers(b)
        t0 = time.perf_counter()
        _, metrics = run_batch(sc, values, workers=workers)
        wall = time.perf_counter() - t0
        worst = max(m["rms_error_rad"] for m in metrics)
        print(f"batch of {b} ({side} x {b // side}), {workers} process(es): {b * args.duration:.0f} s simulated in "
              f"{wall:.2f} s wall (metrics included) -> {b * args.duration / wall:.0f} sim-s per wall-s in aggregate"
              f" (target >= 5000); worst RMS error {worst:.4g} rad")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
