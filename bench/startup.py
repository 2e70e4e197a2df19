"""Node start-up time: from process start to the node's "ready" log line (the last line of its constructor).

    ROS_DOMAIN_ID=<yours> .venv/bin/python bench/startup.py [--reps 3]

A benchmark (prints, asserts nothing). Starts the plant node and the controller node (EGR, default law) as
``ros2 run`` would (the executables under .venv/lib/<package>/), one at a time, best and median of ``--reps``
starts each, then stops each with SIGINT. Prints the load average beside the figures.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = {"plant": (ROOT / ".venv/lib/smc_plant_sim/plant", "plant egr at"),
         "controller": (ROOT / ".venv/lib/smc_control/controller", "law ")}


def start_once(exe: Path, marker: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", "plant:=egr"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            if marker in line:
                return time.perf_counter() - t0
        raise RuntimeError(f"{exe.name} ended before its ready line")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    if "ROS_DOMAIN_ID" not in os.environ:
        sys.exit("bench/startup.py: set ROS_DOMAIN_ID to a domain of your own")
    print(f"load average before: {os.getloadavg()}")
    for name, (exe, marker) in NODES.items():
        times = [start_once(exe, marker) for _ in range(args.reps)]
        print(f"{name:<11} start-up: best {min(times):.3f} s, median {statistics.median(times):.3f} s "
              f"({args.reps} starts)")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
