"""/proc readings of a node process and its descendants, shared by the ROS benchmarks (Linux only)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CLK_TCK", "cpu_seconds", "descendants", "node_priority", "rss_kb"]

CLK_TCK = os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    out = [pid]
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            children = Path(f"/proc/{pid}/task/{task}/children").read_text().split()
            for c in children:
                out += descendants(int(c))
    except OSError:
        pass
    return out


def cpu_seconds(pid: int) -> float:
    """utime + stime (s) of a process and its descendants (``/proc/<pid>/stat`` fields 14 and 15)."""
    total = 0
    for p in descendants(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / CLK_TCK


def rss_kb(pid: int) -> int:
    """VmRSS (kB) of ``pid`` and its descendants; 0 for a process that is gone."""
    total = 0
    for p in descendants(pid):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total


def node_priority(requested: int | None) -> None:
    """Give the benchmark's nodes the real-time priority `smc run` gives them, and say which."""
    from smc_control.commands.run import set_rt_priority

    set_rt_priority(requested)
    print(f"node priority: SCHED_FIFO {os.environ.get('SMC_RT_PRIORITY', '0')} (0 = default policy)", flush=True)
