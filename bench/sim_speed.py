"""Benchmark: offline simulator speed as simulated seconds per wall second.

    .venv/bin/python bench/sim_speed.py [--batch 256,4096] [--workers N] [--duration 12] [--cold]
        [--peer-python /tmp/opensmc_venv/bin/python]
        [--plant dc_motor --law terminal_smc --trajectory sine --axis plant.load_torque_nm=0:0.05 ...]

One EGR benchmark run (super-twisting on S2, 12 s, warm: best of 3 ``run`` calls after a first one), then,
for each batch size, a grid of temperature (20 to 100 degC) x load (0 to 25 mN m) scenarios run through
``run_batch`` with its metrics: the figure is every scenario's simulated time over the wall time of the
whole call (building, simulating, metrics), warm (a batch of two short scenarios runs first: the batch
loop's compile is paid before). ``--workers`` fixes the number of numba threads (default:
one per core). ``--cold``: ``smc sim`` (the same run, as a user types it) in a new process with an empty
numba cache, compile included. ``--peer-python``: OpenSMC's loop (bench/opensmc_peer.py) timed in the same
bench run by that interpreter. Targets: >= 1000 sim-s per wall-s warm, cold ``smc sim`` within
10 s, >= 8000 in aggregate for a batch of 4096 on 2 cores. Prints the machine's load average beside the
figures.

``--plant``/``--law``/``--trajectory`` time another pair the same way (a plugin's, docs/extending.md), its batch
a grid over the two ``--axis NAME=LO:HI`` (default the EGR's temperature and load).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from smc_control.batch import default_workers, grid, run_batch
from smc_control.simulator import Scenario, run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", default="256,4096", help="comma-separated batch sizes (each a square grid)")
    ap.add_argument("--workers", type=int, default=None, help="numba threads for the batch (default: one per core)")
    ap.add_argument("--cold", action="store_true", help="time smc sim in a new process with an empty numba cache")
    ap.add_argument("--peer-python", default=None, help="an interpreter with opensmc installed: time its loop too")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--plant", default="egr")
    ap.add_argument("--law", default="super_twisting")
    ap.add_argument("--trajectory", default="egr_benchmark")
    ap.add_argument("--axis", action="append", default=[], metavar="NAME=LO:HI",
                    help="a batch axis (two of them; default plant.temperature_c=20:100, plant.load_torque_nm=0:0.025)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}")
    pair = {"plant": args.plant, "law": args.law, "trajectory": args.trajectory}
    axes = [(name, *map(float, span.split(":"))) for name, _, span in (a.partition("=") for a in args.axis)] or [
        ("plant.temperature_c", 20.0, 100.0), ("plant.load_torque_nm", 0.0, 0.025)]
    sc = Scenario(duration_s=args.duration, **pair)
    print(f"plant {args.plant}, law {args.law}, trajectory {args.trajectory}")
    run(Scenario(duration_s=0.1, **pair))  # warm imports
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        r = run(sc)
        best = min(best, time.perf_counter() - t0)
    print(f"single run: {r.sim_s:.1f} s simulated in {best:.4f} s wall -> {r.sim_s / best:.0f} sim-s per wall-s"
          " (target >= 1000)")
    if args.peer_python:
        peer = subprocess.run([args.peer_python, str(Path(__file__).with_name("opensmc_peer.py")), "--duration",
                               str(args.duration)], capture_output=True, text=True, check=False)
        print(peer.stdout.strip() or f"peer failed: {peer.stderr.strip()[-300:]}")
    if args.cold:
        with tempfile.TemporaryDirectory() as cache:
            smc = [sys.executable, "-m", "smc_control.cli", "sim", "--duration", str(args.duration)]
            t0 = time.perf_counter()
            subprocess.run(smc, env=dict(os.environ, NUMBA_CACHE_DIR=cache), capture_output=True, check=True)
            cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            subprocess.run(smc, env=dict(os.environ, NUMBA_CACHE_DIR=cache), capture_output=True, check=True)
            again = time.perf_counter() - t0
        print(f"smc sim (process start to exit): cold, empty numba cache {cold:.2f} s (target <= 10 s); "
              f"second run, cache filled {again:.2f} s")
    # the batch loop's compile (or its load from numba's cache) paid before timing, as the single run's
    (a_name, a_lo, a_hi), (b_name, b_lo, b_hi) = axes
    run_batch(Scenario(duration_s=0.1, **pair), grid({a_name: [a_lo, a_hi]}))
    for size in (int(x) for x in args.batch.split(",")):
        side = int(np.sqrt(size))
        values = grid({a_name: np.linspace(a_lo, a_hi, side), b_name: np.linspace(b_lo, b_hi, size // side)})
        b = values[a_name].size
        workers = args.workers if args.workers is not None else default_workers(b)
        t0 = time.perf_counter()
        _, metrics = run_batch(sc, values, workers=workers)
        wall = time.perf_counter() - t0
        worst = max(m["rms_error_rad"] for m in metrics)
        print(f"batch of {b} ({side} x {b // side}), {workers} thread(s): {b * args.duration:.0f} s simulated in "
              f"{wall:.2f} s wall (metrics included) -> {b * args.duration / wall:.0f} sim-s per wall-s in aggregate"
              f" (target >= 8000); worst RMS error {worst:.4g} rad")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
