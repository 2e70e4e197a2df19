"""How a process's freed memory is kept or given back (glibc ``mallopt``): chosen by what the process does."""

from __future__ import annotations

__all__ = ["MALLOC_MMAP_THRESHOLD_BYTES", "MALLOC_TRIM_THRESHOLD_BYTES", "keep_freed_memory", "return_freed_memory"]

MALLOC_MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
"""Blocks up to this size come from the heap, never from a fresh mapping (glibc's ``M_MMAP_THRESHOLD``; 32 MiB
is the most it accepts on 64-bit)."""
MALLOC_TRIM_THRESHOLD_BYTES = 128 * 1024 * 1024
"""Free memory at the heap's top kept, up to this much, instead of given back (``M_TRIM_THRESHOLD``)."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3   # glibc's malloc.h


def keep_freed_memory() -> bool:
    """Keep the memory a large message took for the next one (glibc ``mallopt``; False where that is not glibc).

    Why (measured here; docs/safety.md, a flood of JointStates beside a composed bench): rclpy takes a raw message
    by copying it twice (rmw's buffer, then Python's ``bytes``), holding the GIL. With glibc's defaults each copy of
    a 3.6 MB message gets a fresh mapping (or a heap grown and trimmed again), and writing it faults in every page:
    a take beside a flood of 10^5-element JointStates cost a median 7 to 20 ms, the 1 kHz timer of the same process
    fell to 250 to 630 Hz (not under SCHED_FIFO, beside the flooding process). With the freed blocks kept (mappings
    only above 32 MiB, the heap trimmed only past 128 MiB free) the same take cost a median 0.8 to 4 ms and the
    timer ticked 810 to 840 Hz; a composed bench under SCHED_FIFO kept 1000 Hz (tests/test_big_joint_states.py). The
    price: a process keeps, after a burst of large messages, up to its largest use of the heap plus 128 MiB."""
    return _mallopt((_M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD_BYTES), (_M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD_BYTES))


def return_freed_memory() -> bool:
    """Give every large array back to the system when it is freed (glibc ``mallopt``: a fixed mmap threshold of
    128 KiB; False where that is not glibc): what a process that reads a long bag into arrays wants. glibc's
    default raises the threshold after the first large free (up to 32 MiB), so later arrays of a few MB come from
    the heap, which a read-back's mixture of sizes fragments and never trims: the analysis of a 10-minute bag
    (``smc analyze``, ``smc run``'s read-back) then peaked tens of MB higher."""
    return _mallopt((_M_MMAP_THRESHOLD, 128 * 1024))


def _mallopt(*settings: tuple[int, int]) -> bool:
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return all(bool(mallopt(option, value)) for option, value in settings)
