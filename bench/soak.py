"""Soak: the closed loop over ROS 2 for N minutes; memory of each process, timing per minute, recorder loss.

    .venv/bin/python bench/soak.py [--minutes 10] [--trajectory sine] [--out DIR] [--domain-id N]

A benchmark, not a test: it prints figures, nothing is asserted. The experiment is the project's runtime
(:class:`smc_control.runtime.experiment.Experiment`: plant, reference, controller, recorder as processes; EGR,
super-twisting on S2 by default, the trajectory given, ``duration_s`` = minutes * 60).

* Memory: VmRSS (``/proc/<pid>/status``, kB, summed over the node process and its descendants) of every node at
  the origin, after each minute, and at the end; the growth end - start per process.
* Timing per minute of experiment time, from the bag (:func:`smc_control.analysis.timing.loop_timing` on the
  ``/joint_states`` samples and ``/controller/commands`` of that minute; commands paired causally with the
  latest sample received before them): plant rate, period p50/p99/max, latency p50/p99, stale fraction (bag
  receive times), and the plant's own stale count (``steps_without_fresh_command`` difference over the minute).
* Recorder loss: ``/joint_states`` published (difference of the plant's ``steps`` counter between the first and
  last periodic ``/plant/diagnostics`` record of the minute) against recorded (bag samples with stamps between
  those two records), per minute and over the run.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from proc_stats import node_priority, rss_kb

from smc_control import bags
from smc_control.analysis.timing import loop_timing
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec
from smc_msgs_py import topics


def _minute_figures(js: bags.JointStateSeries, cmd_recv: np.ndarray, diag: dict[str, np.ndarray],
                    lo_ns: int, hi_ns: int) -> dict[str, Any]:
    sel = (js.t_stamp_ns >= lo_ns) & (js.t_stamp_ns < hi_ns)
    stamps, recv = js.t_stamp_ns[sel], js.t_recv_ns[sel]
    out: dict[str, Any] = {"samples": int(stamps.size)}
    if stamps.size > 2:
        c = cmd_recv[(cmd_recv >= recv[0]) & (cmd_recv <= recv[-1])]
        t = loop_timing(stamps, recv, c if c.size else None)
        out.update({k: t.get(k) for k in ("plant_rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms",
                                          "latency_p50_ms", "latency_p99_ms", "stale_command_fraction")})
    d_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    rows = np.nonzero((diag["event"][:, 0] == 0) & (d_ns >= lo_ns) & (d_ns < hi_ns))[0]
    if rows.size > 1:
        a, b = rows[0], rows[-1]
        published = int(diag["steps"][b, 0] - diag["steps"][a, 0])
        recorded = int(np.count_nonzero((js.t_stamp_ns > d_ns[a]) & (js.t_stamp_ns <= d_ns[b])))
        stale = diag["steps_without_fresh_command"][:, 0]
        steps = diag["steps_commanded"][:, 0]
        out.update({"published": published, "recorded": recorded,
                    "plant_stale_fraction": float((stale[b] - stale[a]) / max(steps[b] - steps[a], 1.0))})
    return out


def run(minutes: float, trajectory: str, out_dir: Path, domain_id: int | None) -> dict[str, Any]:
    duration_s = minutes * 60.0
    bag = out_dir / "bag"
    spec = ExperimentSpec(trajectory=trajectory, duration_s=duration_s, bag=bag, domain_id=domain_id)
    memory: list[tuple[float, dict[str, int]]] = []
    load_before = os.getloadavg()
    t_wall0 = time.monotonic()
    with Experiment(spec) as exp:
        origin = exp.wait_for_origin()
        pids = {name: p.pid for name, p in exp.procs.items()}
        exp.wait_until(0.0)
        memory.append((0.0, {n: rss_kb(p) for n, p in pids.items()}))
        t_next = 60.0
        while t_next < duration_s:
            exp.wait_until(t_next)
            memory.append((t_next, {n: rss_kb(p) for n, p in pids.items()}))
            print(f"  t = {t_next:6.0f} s  VmRSS kB: {memory[-1][1]}", flush=True)
            t_next += 60.0
        exp.wait_until(duration_s)
        memory.append((duration_s, {n: rss_kb(p) for n, p in pids.items()}))
        codes = exp.stop()
    wall_s = time.monotonic() - t_wall0
    t_read = time.monotonic()
    js = bags.read_joint_states(bag, topics.JOINT_STATES)
    cmd = bags.read_float_arrays(bag, topics.CONTROLLER_COMMANDS)
    diag = results.diagnostics(bag)
    read_s = time.monotonic() - t_read
    minutes_out = []
    edges = np.arange(0.0, duration_s + 1e-9, 60.0)
    if edges[-1] < duration_s:
        edges = np.append(edges, duration_s)
    for lo, hi in itertools.pairwise(edges):
        fig = _minute_figures(js, cmd.t_recv_ns, diag, origin + int(lo * 1e9), origin + int(hi * 1e9))
        minutes_out.append({"from_s": float(lo), "to_s": float(hi), **fig})
    whole = _minute_figures(js, cmd.t_recv_ns, diag, origin, origin + int(duration_s * 1e9))
    return {"minutes": minutes, "trajectory": trajectory, "memory": memory, "per_minute": minutes_out,
            "whole": whole, "exit_codes": codes, "wall_s": wall_s, "bag_read_s": read_s,
            "bag_mb": sum(f.stat().st_size for f in bag.iterdir()) / 1e6, "bag": str(bag),
            "loadavg_before": load_before, "loadavg_after": os.getloadavg()}


def _f(v: Any) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _print(r: dict[str, Any]) -> None:
    print(f"soak: {r['minutes']:g} min of EGR / super-twisting / S2 / {r['trajectory']}; wall {r['wall_s']:.0f} s; "
          f"load average before {r['loadavg_before']}, after {r['loadavg_after']}; exit codes {r['exit_codes']}")
    start, end = r["memory"][0][1], r["memory"][-1][1]
    print("memory VmRSS (kB): node: start -> end (growth)")
    for name in start:
        print(f"  {name:12s} {start[name]:8d} -> {end[name]:8d}  ({end[name] - start[name]:+d})")
    keys = ("samples", "plant_rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms", "latency_p50_ms",
            "latency_p99_ms", "stale_command_fraction", "plant_stale_fraction", "published", "recorded")
    print("per minute: " + " | ".join(keys))
    for m in r["per_minute"]:
        print(f"  {m['from_s']:5.0f}-{m['to_s']:<5.0f} " + " ".join(f"{_f(m.get(k)):>9}" for k in keys))
    w = r["whole"]
    lost = (w.get("published") or 0) - (w.get("recorded") or 0)
    print(f"whole run: {' '.join(f'{k}={_f(w.get(k))}' for k in keys)}")
    print(f"recorder loss: {lost} of {w.get('published')} /joint_states samples; bag {r['bag_mb']:.1f} MB "
          f"({r['bag']}), read back in {r['bag_read_s']:.1f} s")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--minutes", type=float, default=10.0, help="experiment time in minutes (default 10)")
    p.add_argument("--trajectory", default="sine", help="reference trajectory (default sine: never at rest)")
    p.add_argument("--out", type=Path, default=None, help="folder for the bag (default: a temporary one)")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the nodes, 0 = none (default: as smc run)")
    a = p.parse_args()
    node_priority(a.rt_priority)
    if a.minutes <= 0:
        p.error("--minutes must be > 0")
    out = a.out or Path(tempfile.mkdtemp(prefix="soak_"))
    _print(run(a.minutes, a.trajectory, out, a.domain_id))
    return 0


if __name__ == "__main__":
    sys.exit(main())
