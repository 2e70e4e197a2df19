"""Benchmark: campaign throughput on Dask, scenarios per second for 1 and 2 local workers.

    .venv/bin/python bench/campaign_throughput.py [--scenarios 2000] [--batch-size 250] [--duration 12]
        [--workers 1,2]

The scenarios of an EGR super-twisting campaign (temperature, load, model resistance and sensor noise
sampled, seed 1) run through :class:`smc_control.executor.Executor` on a LocalCluster of each worker count,
the cluster started before the clock starts: the figure is scenarios over the wall time of
``Executor.run`` (shipping the batches, simulating, metrics, results back). Each count's figure is also
given as a ratio against 1 worker in the same run, and the results are checked equal across counts.
Prints the machine's load average beside the figures (the cores may be shared).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from smc_control.executor import Executor
from smc_control.sampling import parse_vary, sample
from smc_control.simulator import Scenario

VARY = ("plant.temperature_c=uniform(20,100)", "plant.load_torque_nm=uniform(0,0.025)",
        "model.resistance_20c_ohm=uniform(2.68,4.02)", "plant.noise_std_rad=uniform(0,1e-4)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", type=int, default=2000)
    ap.add_argument("--batch-size", type=int, default=250)
    ap.add_argument("--duration", type=float, default=12.0, help="simulated s per scenario (EGR benchmark: 12)")
    ap.add_argument("--workers", default="1,2", help="comma-separated local worker counts")
    args = ap.parse_args()
    values = sample([parse_vary(v) for v in VARY], args.scenarios, 1)
    sc = Scenario(duration_s=args.duration)
    print(f"{args.scenarios} scenarios of {args.duration:g} s, batches of {args.batch_size}, cores {os.cpu_count()}")
    base_rate = None
    reference = None
    for n in (int(w) for w in args.workers.split(",")):
        load0 = os.getloadavg()
        with Executor(workers=n) as ex:
            ex.run(sc, {k: v[:1] for k, v in values.items()}, batch_size=1)  # workers import the simulator
            out = ex.run(sc, values, batch_size=args.batch_size, seed=1)
        rate = args.scenarios / out.wall_s
        base_rate = base_rate or rate
        rms = np.array([m["rms_error_rad"] for m in out.metrics if m is not None])
        same = "" if reference is None else f", results {'equal' if np.array_equal(rms, reference) else 'DIFFER'}"
        reference = rms if reference is None else reference
        print(f"{n} workers: {out.wall_s:.1f} s, {rate:.1f} scenarios/s ({rate * args.duration:.0f} sim-s per wall-s), "
              f"x{rate / base_rate:.2f} against 1 worker{same}; load average {load0} -> {os.getloadavg()}")


if __name__ == "__main__":  # the local cluster's workers are spawned: they import this module
    main()
