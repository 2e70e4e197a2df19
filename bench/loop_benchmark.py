"""The closed loop over ROS 2 (plant, reference, controller, recorder as processes) for N s: its timing figures.

    .venv/bin/python bench/loop_benchmark.py [--duration 60] [--load] [--lockstep] [--composed | --both]
                                             [--no-floor] [--out DIR] [--domain-id N]

A benchmark, not a test: it prints figures and the machine's load average; nothing is asserted. Figures, over
0 <= t_s <= duration (experiment time) of the EGR benchmark with super-twisting on S2:

* plant rate and period p50/p99/p99.9/max (ms) from the ``/joint_states`` header stamps;
* command latency p50/p99 (recorder receive time of a command minus the stamp of the sample it answers,
  :mod:`smc_control.analysis.timing`) and the stale-command fraction (the plant's own per-step count);
* CPU per process: utime + stime of each node process and its children (``/proc/<pid>/stat``) between the
  origin and the end, divided by the wall time between them (1.0 = one core);
* messages: ``/joint_states`` published (the difference of the plant's ``steps`` counter between its first and
  last periodic diagnostics records after the origin) against recorded between those two stamps; commands and
  controller records recorded (one of each per answered sample);
* ``os.getloadavg()`` before and after.

``--load`` starts one busy process per core (``while True: pass``) for the run and stops them (by pid) after.
``--lockstep`` runs the deterministic mode instead and reports its speed against real time. ``--composed`` runs
every node in one process (``smc run --composed``); ``--both`` runs the separate form, then the composed one.

``--headroom`` runs the whole set of loop targets in one invocation, each form after the other: the floor (both forms),
separate, composed, composed lockstep and composed with one busy process per core; then each target against its
figure (docs/timing.md).

The floor: unless ``--no-floor``, ``bench/rclpy_floor.py`` runs first in the same invocation (its separate and
composed forms, 20 s each, same load and priority), and every CPU figure is also given as a ratio to the floor
of the same form: what the project's nodes cost beyond the least two rclpy nodes can cost at 1 kHz.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from proc_stats import cpu_seconds, node_priority
from rclpy_floor import measure as measure_floor

from smc_control import bags
from smc_control.analysis.align import load_run
from smc_control.commands.analyze import run_summary
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec
from smc_msgs_py import topics
from smc_msgs_py.environment import apply_defaults


def start_load() -> list[subprocess.Popen[bytes]]:
    n = os.cpu_count() or 1
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop_load(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=5)


def run(duration_s: float, load: bool, lockstep: bool, out_dir: Path, domain_id: int | None,
        composed: bool = False) -> dict[str, Any]:
    bag = out_dir / "bag"
    spec = ExperimentSpec(duration_s=duration_s, bag=bag, lockstep=lockstep, domain_id=domain_id, composed=composed)
    load_before = os.getloadavg()
    loaders = start_load() if load else []
    cpu: dict[str, float] = {}
    try:
        with Experiment(spec) as exp:
            exp.wait_for_origin()
            pids = {name: p.pid for name, p in exp.procs.items()}
            cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
            wall0 = time.monotonic()
            exp.wait_until(duration_s)
            wall = time.monotonic() - wall0
            cpu = {name: (cpu_seconds(pid) - cpu0[name]) / wall for name, pid in pids.items()}
            exp.wait_until(duration_s + 0.05)
            exp.finish()
            origin = exp.origin_ns
            speed = exp.lockstep_sim_s / (exp.finished_wall_s - wall0) if lockstep and exp.finished_wall_s else None
    finally:
        if loaders:
            stop_load(loaders)
    load_after = os.getloadavg()
    summary = run_summary(load_run(bag), segments=False)
    js = bags.read_joint_states(bag, topics.JOINT_STATES)
    t = (js.t_stamp_ns - (origin or 0)) * 1e-9
    stamps = js.t_stamp_ns[(t >= 0.0) & (t <= duration_s)]
    periods_ms = np.diff(stamps) * 1e-6
    counts = {k: v.count for k, v in bags.list_topics(bag).items()}
    # published vs recorded between the first and the last periodic diagnostics record after the origin
    diag = results.diagnostics(bag)
    d_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    rows = np.nonzero((diag["event"][:, 0] == 0) & (d_ns >= (origin or 0)))[0]
    published = recorded = 0
    if rows.size > 1:
        a, b = rows[0], rows[-1]
        published = int(diag["steps"][b, 0] - diag["steps"][a, 0])
        recorded = int(np.count_nonzero((js.t_stamp_ns > d_ns[a]) & (js.t_stamp_ns <= d_ns[b])))
    timing = results.plant_timing(bag, (0.0, duration_s), origin)
    return {
        "mode": ("lockstep" if lockstep else "real time") + (", composed" if composed else ", separate")
                + (", loaded" if load else ", idle"),
        "composed": composed,
        "ticks_missed": timing.ticks_missed,
        "ticks_caught_up": timing.ticks_caught_up,
        "duration_s": duration_s,
        "plant_rate_hz": (stamps.size - 1) / ((stamps[-1] - stamps[0]) * 1e-9),
        "period_p50_ms": float(np.percentile(periods_ms, 50)),
        "period_p99_ms": float(np.percentile(periods_ms, 99)),
        "period_p99_9_ms": float(np.percentile(periods_ms, 99.9)),
        "period_max_ms": float(np.max(periods_ms)),
        "latency_p50_ms": summary.get("latency_p50_ms"),
        "latency_p99_ms": summary.get("latency_p99_ms"),
        "stale_command_fraction": summary.get("stale_command_fraction"),
        "cpu_cores": cpu,
        "cpu_total_cores": sum(cpu.values()),
        "joint_states_published": published,
        "joint_states_recorded": recorded,
        "messages_recorded": counts,
        "lockstep_speed_x_real_time": speed,
        "rms_error_rad": summary.get("rms_error_rad"),
        "loadavg_before": load_before,
        "loadavg_after": load_after,
    }


def _print(r: dict[str, Any]) -> None:
    def f(v: Any) -> str:
        return "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    print(f"loop benchmark: {r['mode']}, {r['duration_s']:g} s; load average before {r['loadavg_before']}, "
          f"after {r['loadavg_after']}")
    for k in ("plant_rate_hz", "period_p50_ms", "period_p99_ms", "period_p99_9_ms", "period_max_ms",
              "latency_p50_ms", "latency_p99_ms", "stale_command_fraction", "cpu_total_cores",
              "ticks_missed", "ticks_caught_up", "joint_states_published", "joint_states_recorded",
              "lockstep_speed_x_real_time", "rms_error_rad", "cpu_over_floor"):
        print(f"  {k:28s} {f(r.get(k))}")
    print("  cpu per process (cores):    " + ", ".join(f"{k} {v:.3f}" for k, v in r["cpu_cores"].items()))
    print("  messages recorded:          " + ", ".join(f"{k} {v}" for k, v in r["messages_recorded"].items()))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--duration", type=float, default=60.0, help="experiment time (s, default 60)")
    p.add_argument("--load", action="store_true", help="one busy process per core during the run")
    p.add_argument("--lockstep", action="store_true", help="the deterministic sim-time mode")
    form = p.add_mutually_exclusive_group()
    form.add_argument("--composed", action="store_true", help="every node in one process")
    form.add_argument("--both", action="store_true", help="separate processes, then composed")
    form.add_argument("--headroom", action="store_true",
                      help="the floor, separate, composed, composed lockstep, composed loaded; then the targets")
    p.add_argument("--no-floor", action="store_true", help="skip the rclpy floor probe")
    p.add_argument("--out", type=Path, default=None, help="folder for the bag (default: a temporary one)")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--rt-priority", type=int, default=None,
                   help="SCHED_FIFO priority of the nodes, 0 = none (default: as smc run)")
    a = p.parse_args()
    node_priority(a.rt_priority)
    out = a.out or Path(tempfile.mkdtemp(prefix="loop_bench_"))
    forms = [False, True] if a.both or a.headroom else [a.composed]
    floor: dict[bool, float] = {}
    if not a.no_floor:
        env = dict(apply_defaults(dict(os.environ)))
        if a.domain_id is not None:
            env["ROS_DOMAIN_ID"] = str(a.domain_id)
        loaders = start_load() if a.load else []
        try:
            for composed in forms:
                fl = measure_floor("composed" if composed else "separate", 20.0, env)
                floor[composed] = fl["cpu_total_cores"]
                print(f"floor ({fl['form']}): rate {fl['rate_hz']:.1f} Hz, cpu {fl['cpu_total_cores']:.3f} cores, "
                      f"without a fresh command {100 * fl['without_fresh_command']:.2f} %", flush=True)
        finally:
            stop_load(loaders)
    cases = [(c, a.lockstep, a.load) for c in forms]   # (composed, lockstep, load)
    if a.headroom:
        cases = [(False, False, False), (True, False, False), (True, True, False), (True, False, True)]
    done: dict[tuple[bool, bool, bool], dict[str, Any]] = {}
    for composed, lockstep, load in cases:
        bag_dir = out / "_".join(["composed" if composed else "separate"] + ["lockstep"] * lockstep + ["load"] * load)
        r = run(a.duration, load, lockstep, bag_dir, a.domain_id, composed)
        if composed in floor:
            r["cpu_over_floor"] = r["cpu_total_cores"] / floor[composed]
        _print(r)
        print(f"  bag: {bag_dir / 'bag'}")
        done[(composed, lockstep, load)] = r
    if a.headroom:
        _targets(done)
    return 0


def _targets(done: dict[tuple[bool, bool, bool], dict[str, Any]]) -> None:
    """Issue 15's targets against this run's figures."""
    sep, comp = done[(False, False, False)], done[(True, False, False)]
    lock, loaded = done[(True, True, False)], done[(True, False, True)]
    rows = [
        ("composed: mean rate within 0.5 % of 1000 Hz", f"{comp['plant_rate_hz']:.1f} Hz",
         abs(comp["plant_rate_hz"] - 1000.0) <= 5.0),
        ("composed: steps without a fresh command < 2 %", f"{100 * comp['stale_command_fraction']:.2f} %",
         comp["stale_command_fraction"] < 0.02),
        ("composed: period p99 <= 1.5 ms", f"{comp['period_p99_ms']:.3f} ms", comp["period_p99_ms"] <= 1.5),
        ("composed: total CPU <= 1.2 cores", f"{comp['cpu_total_cores']:.3f} cores", comp["cpu_total_cores"] <= 1.2),
        ("separate: total CPU <= 1.2 cores", f"{sep['cpu_total_cores']:.3f} cores", sep["cpu_total_cores"] <= 1.2),
        ("composed lockstep: >= 3x real time", f"{lock['lockstep_speed_x_real_time']:.2f} x",
         lock["lockstep_speed_x_real_time"] >= 3.0),
        ("composed, one busy process per core: rate within 1 %", f"{loaded['plant_rate_hz']:.1f} Hz",
         abs(loaded["plant_rate_hz"] - 1000.0) <= 10.0),
    ]
    print("targets:")
    for what, figure, ok in rows:
        print(f"  {what:56s} {figure:>14s}  {'met' if ok else 'MISSED'}")


if __name__ == "__main__":
    sys.exit(main())
