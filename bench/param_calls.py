"""Parameter calls against a running bench: how many are answered, and how long each takes.

    .venv/bin/python bench/param_calls.py [--domain-id N] [--calls 10]

A benchmark, not a test: it asserts nothing. It starts a real-time EGR bench (no bag), and once the origin is given:

- the experiment's monitor (its own node, already on the graph) sets the controller's ``lambda_per_s`` and reads it
  back ``--calls`` times (``Experiment.set_parameters`` / ``get_parameters``);
- ``smc param get controller lambda_per_s`` and ``smc param set controller lambda_per_s V`` run as new processes,
  ``--calls`` times each (each one discovers the graph anew: up to about 3 s with Fast DDS's defaults).

It prints one markdown row per kind, ``| calls | answered and right | median / max wall time |``, and the machine's
load average before and after.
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

from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec
from smc_msgs_py.environment import apply_defaults

SMC = [sys.executable, "-m", "smc_control.cli"]


def _row(what: str, ok: int, total: int, times_s: list[float]) -> str:
    t = np.asarray(times_s)
    return f"| {what} | {ok}/{total} | {np.median(t):.3f} s / {t.max():.3f} s |"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0) or 142)
    p.add_argument("--calls", type=int, default=10)
    args = p.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    apply_defaults()
    print(f"load before: {Path('/proc/loadavg').read_text().strip()}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="param_calls_") as tmp:
        spec = ExperimentSpec(bag=Path(tmp) / "bag", run_dir=Path(tmp) / "run", record=False,
                              duration_s=3600.0, domain_id=args.domain_id)
        with Experiment(spec) as exp:
            exp.wait_for_origin()
            ok, times = 0, []
            for k in range(args.calls):
                value = 40.0 + k
                t0 = time.monotonic()
                answer = exp.set_parameters("controller", {"lambda_per_s": value})
                back = exp.get_parameters("controller", ["lambda_per_s"])["lambda_per_s"]
                times.append(time.monotonic() - t0)
                ok += answer == [(True, "")] and back == value
            rows.append(_row("monitor: set + get", ok, args.calls, times))
            for verb in ("get", "set"):
                ok, times = 0, []
                for k in range(args.calls):
                    value = 60.0 + k
                    argv = ["param", verb, "controller", "lambda_per_s", *([str(value)] if verb == "set" else [])]
                    t0 = time.monotonic()
                    done = subprocess.run([*SMC, *argv], capture_output=True, text=True, timeout=120, check=False)
                    times.append(time.monotonic() - t0)
                    ok += done.returncode == 0
                    if done.returncode != 0:
                        print(f"smc {' '.join(argv)}: exit {done.returncode}: {done.stderr.strip()}")
                rows.append(_row(f"`smc param {verb}` (a new process)", ok, args.calls, times))
    print("| calls | answered and right | median / max wall time |\n|---|---|---|")
    print("\n".join(rows))
    print(f"load after: {Path('/proc/loadavg').read_text().strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
