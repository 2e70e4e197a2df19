"""An rclpy timer at 1 kHz against a loop that waits for its own deadlines: ticks per second and late ticks.

    .venv/bin/python bench/timer_probe.py [--duration 8] [--domain-id N]

A benchmark, not a test: it prints figures. One process, one node, nothing published, the nodes' real-time
priority (``$SMC_RT_PRIORITY``, as ``smc run`` sets it; 20 if unset and permitted). Two forms, one after the other:

* ``timer``: ``node.create_timer(1 ms)`` spun by ``EventsExecutor.spin_once`` (what the plant used before);
* ``deadline``: ``smc_msgs_py.spinning.PhaseClock`` driven by ``spin_nodes`` (what the plant uses now).

Figures: ticks per second, period p50/p99/max (ms) and the gaps of two periods or more.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from smc_msgs_py.environment import apply_defaults


def probe(form: str, duration_s: float) -> str:
    from rclpy.node import Node

    from smc_msgs_py.spinning import PhaseClock, make_executor, spin_nodes

    node = Node(f"timer_probe_{form}")
    ticks: list[int] = []
    if form == "timer":
        node.create_timer(1e-3, lambda: ticks.append(time.monotonic_ns()))
    else:
        PhaseClock(node, 1e-3, lambda: ticks.append(time.monotonic_ns()))
    ex = make_executor()
    ex.add_node(node)
    end = time.monotonic() + duration_s
    if form == "timer":
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    else:
        spin_nodes(ex, [node], lambda: time.monotonic() < end)
    ex.remove_node(node)
    node.destroy_node()
    d = np.diff(np.asarray(ticks)) * 1e-6
    return (f"{form:8s} {len(ticks) / duration_s:7.1f} ticks/s; period p50 {np.percentile(d, 50):.3f}, p99 "
            f"{np.percentile(d, 99):.3f}, max {d.max():.3f} ms; gaps of 2 periods or more {int(np.sum(d >= 2.0))}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--duration", type=float, default=8.0, help="seconds per form (default 8)")
    p.add_argument("--domain-id", type=int, default=None)
    a = p.parse_args()
    apply_defaults()
    if a.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    from proc_stats import node_priority

    from smc_msgs_py.realtime import apply_realtime_priority

    node_priority(None)
    prio = apply_realtime_priority()
    print(f"timer probe: SCHED_FIFO {prio} (0 = default policy); load average {os.getloadavg()}")
    import rclpy

    rclpy.init()
    for form in ("timer", "deadline"):
        print("  " + probe(form, a.duration), flush=True)
    rclpy.try_shutdown()
    print(f"  load average after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
