"""What a 1 kHz loop's process asks of Linux: a real-time scheduling priority and no deep CPU sleep states."""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

__all__ = ["CPU_LATENCY_DEVICE", "RT_PRIORITY_ENV", "apply_realtime_priority", "hold_cpu_latency"]

RT_PRIORITY_ENV = "SMC_RT_PRIORITY"
"""Environment variable: a SCHED_FIFO priority (1-99) for the node's process, 0 or unset = the default policy."""


def apply_realtime_priority(env: Mapping[str, str] | None = None, boost: int = 0) -> int:
    """Put this process under SCHED_FIFO at ``$SMC_RT_PRIORITY`` (before rclpy starts, so the DDS threads
    inherit it). What a control engineer does with ``chrt -f`` on a test bench: the 1 kHz loop's wake-ups no
    longer queue behind other processes. Linux keeps 5 % of each second for other tasks (sched_rt_runtime_us),
    so a runaway node cannot freeze the machine. ``boost`` raises it for a process that must not wait behind
    the loop (the recorder: its receive times are the bag's log times). Returns the priority in force
    (0 when unset or refused;
    a refusal is printed, not fatal)."""
    source = os.environ if env is None else env
    text = source.get(RT_PRIORITY_ENV, "").strip()
    if not text or text == "0":
        return 0
    try:
        prio = int(text)
        if not 1 <= prio <= 99:
            raise ValueError(text)
        prio = min(prio + boost, 99)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (ValueError, OSError, AttributeError) as err:
        print(f"{RT_PRIORITY_ENV}={text!r}: real-time priority not applied ({err})", file=sys.stderr)
        return 0
    hold_cpu_latency()
    return prio



CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
_cpu_latency_fd: int | None = None


def hold_cpu_latency(device: str = CPU_LATENCY_DEVICE) -> bool:
    """Ask the kernel for 0 us of CPU wake-up latency for as long as this process lives (Linux PM QoS: the file
    descriptor of ``/dev/cpu_dma_latency`` held open with 0 written to it; closed by the kernel when the process
    ends). What cyclictest and a real-time bench set-up do: without it the idle CPUs of this machine sleep in
    states that took a 1 kHz SCHED_FIFO loop's wake-ups 0.3 to 1 ms late on a fixed 10 ms phase (494 of 10000
    ticks more than 1.3 ms apart, period p99 1.86 ms, on an otherwise idle machine; with it 1 tick and 1.04 ms).
    It costs power while a bench runs. Taken with the real-time priority (root or CAP_SYS_NICE); refused
    silently elsewhere (returns whether it is held)."""
    global _cpu_latency_fd
    if _cpu_latency_fd is not None:
        return True
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError:
        return False
    try:
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    except OSError:
        os.close(fd)
        return False
    _cpu_latency_fd = fd
    return True
