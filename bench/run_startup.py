"""The fixed costs of one ``smc run``, each against the way before, in the same run:

* the start gate: the node processes importing during the graph watch, against starting them after it
  (``ExperimentSpec.gated_start=False``, the order before);
* the end: the bag's check, the plant's timing and the metrics read with the bag opened once
  (``bags.held_open``, what ``smc run`` does now) against each read opening it again.

    ROS_DOMAIN_ID=<yours> .venv/bin/python bench/run_startup.py [--reps 3] [--duration 1] [--forms composed,separate]
                                                                [--finish-duration 12]

A benchmark (prints, asserts nothing). Each rep runs ``smc run --duration D`` (EGR benchmark, super-twisting on S2)
as a subprocess, once each way, alternating, and times from the process start to its ``experiment running`` line
(watch, node start-up, discovery, origin) and to its exit (the stop and the bag read back at the end too). Then the
reads at the end, on the bag of one more run of ``--finish-duration`` s, ``--reps`` times each way, alternating.
Prints the medians, each as a ratio against the old way, and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# `smc run` with the start order chosen: the spec of every run replaced before it runs
WRAPPER = ("import dataclasses, sys\n"
           "from smc_control.commands import run as run_cmd\n"
           "run = run_cmd.run_experiment\n"
           "run_cmd.run_experiment = lambda spec, **kw: run(dataclasses.replace(spec, gated_start={gated}), **kw)\n"
           "sys.exit(run_cmd.main(sys.argv[1:]))\n")


def one_run(gated: bool, form: str, duration_s: float, folder: Path, k: int) -> tuple[float, float]:
    """(seconds to ``experiment running``, seconds to exit) of one ``smc run``."""
    bag = folder / f"{form}_{'gated' if gated else 'after'}_{k}"
    argv = [sys.executable, "-c", WRAPPER.format(gated=gated), "--duration", str(duration_s), "--bag", str(bag),
            "--start-delay", "0.3", f"--{form}"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    t_running = float("nan")
    out = []
    for line in proc.stdout:
        out.append(line)
        if "experiment running" in line:
            t_running = time.perf_counter() - t0
    code = proc.wait()
    t_exit = time.perf_counter() - t0
    if code != 0:
        raise RuntimeError(f"smc run exit {code}:\n{''.join(out)}")
    return t_running, t_exit


def read_back(bag: Path, duration_s: float, held: bool) -> float:
    """Seconds to read back what ``smc run`` reads when it ends (check, plant timing, metrics)."""
    import contextlib
    import json

    from smc_control import bags
    from smc_control.analysis.align import load_run
    from smc_control.commands.run import REQUIRED_TOPICS
    from smc_control.runtime import results
    from smc_control.simulator import make_trajectory

    origin_ns = json.loads((bag.with_name(bag.name + "_run") / "metrics.json").read_text())["origin_ns"]
    segments = make_trajectory("egr_benchmark", {}, n_joints=1).segments()
    t0 = time.perf_counter()
    with bags.held_open(bag) if held else contextlib.nullcontext():
        assert bags.check_bag(bag, REQUIRED_TOPICS).ok
        results.plant_timing(bag, (0.0, duration_s), origin_ns)
        load_run(bag, segments=segments, t_max_s=duration_s).metrics()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--forms", default="composed,separate")
    ap.add_argument("--finish-duration", type=float, default=12.0)
    args = ap.parse_args()
    if "ROS_DOMAIN_ID" not in os.environ:
        sys.exit("bench/run_startup.py: set ROS_DOMAIN_ID to a domain of your own")
    print(f"load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="run_startup_") as tmp:
        for form in args.forms.split(","):
            times: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
            for k in range(args.reps):
                for gated in ((False, True) if k % 2 == 0 else (True, False)):
                    times[gated].append(one_run(gated, form, args.duration, Path(tmp), k))
            med = {g: (statistics.median(t[0] for t in v), statistics.median(t[1] for t in v))
                   for g, v in times.items()}
            for label, i in (("to 'experiment running'", 0), ("to exit", 1)):
                old, new = med[False][i], med[True][i]
                print(f"{form:<9} {label:<24} after the watch {old:6.2f} s, gated {new:6.2f} s: saved "
                      f"{old - new:5.2f} s, ratio {new / old:.3f} (medians of {args.reps})")
        one_run(True, "composed", args.finish_duration, Path(tmp), 999)
        bag = Path(tmp) / "composed_gated_999"
        read_back(bag, args.finish_duration, True)  # imports, file cache
        reads: dict[bool, list[float]] = {True: [], False: []}
        for k in range(args.reps):
            for held in ((False, True) if k % 2 == 0 else (True, False)):
                reads[held].append(read_back(bag, args.finish_duration, held))
        old, new = statistics.median(reads[False]), statistics.median(reads[True])
        print(f"the end of a {args.finish_duration:g} s run (check, timing, metrics): each read opening the bag "
              f"{old:.3f} s, opened once {new:.3f} s: saved {old - new:.3f} s, ratio {new / old:.3f} "
              f"(medians of {args.reps})")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
