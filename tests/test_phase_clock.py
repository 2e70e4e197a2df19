"""The plant's clock (``spinning.PhaseClock``): ticks on the grid t0 + k * period, a late tick caught up, a long
stall skipped and counted. A fake time source makes every case exact; the plant's 1 kHz figures are in bench/."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from smc_msgs_py.spinning import MAX_CATCH_UP_PERIODS, PhaseClock

PERIOD_NS = 1_000_000


@pytest.fixture
def node(fresh_domain_id: int) -> Iterator[object]:
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain_id)
    n = Node("phase_clock_probe", context=ctx, start_parameter_services=False)
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown(context=ctx)


class FakeTime:
    def __init__(self) -> None:
        self.ns = 5_000_000_000

    def __call__(self) -> int:
        return self.ns


def _drain(clock: PhaseClock) -> int:
    """Call the clock as a spin loop does until no tick is due; the ticks run."""
    before = clock.ticks
    for _ in range(10 * MAX_CATCH_UP_PERIODS):
        n = clock.ticks
        clock.run_due()
        if clock.ticks == n:
            break
    return clock.ticks - before


def test_ticks_keep_their_phase_and_late_ones_are_caught_up(node: object) -> None:
    t = FakeTime()
    stamps: list[int] = []
    clock = PhaseClock(node, PERIOD_NS * 1e-9, lambda: stamps.append(t.ns), now_ns=t)
    t0 = t.ns
    assert _drain(clock) == 1                       # the first tick starts the grid
    t.ns = t0 + PERIOD_NS - 1
    assert _drain(clock) == 0                       # not due yet
    assert clock.due_in_s(t.ns) == pytest.approx(1e-9)
    t.ns = t0 + PERIOD_NS + 300_000                  # 0.3 ms late: on its grid point, not a catch-up
    assert _drain(clock) == 1 and clock.late == 0
    t.ns = t0 + 4 * PERIOD_NS + 200_000              # the ticks at 2 and 3 ms are a whole period or more late
    assert _drain(clock) == 3 and clock.late == 2    # 2, 3 caught up at once; 4 is on time
    assert clock.skipped == 0
    assert clock.next_ns == t0 + 5 * PERIOD_NS       # the phase is kept: the next tick at 5 ms, not 5.2
    # mean rate: one tick per elapsed period
    assert clock.ticks == (t.ns - t0) // PERIOD_NS + 1


def test_a_long_stall_is_skipped_and_counted(node: object) -> None:
    t = FakeTime()
    clock = PhaseClock(node, PERIOD_NS * 1e-9, lambda: None, now_ns=t)
    t0 = t.ns
    _drain(clock)
    t.ns = t0 + 500 * PERIOD_NS + 1                 # the process was stopped for half a second
    assert _drain(clock) == 1                        # one tick now, not 500 in a burst
    assert clock.skipped == 499 and clock.late == 0
    assert clock.next_ns == t0 + 501 * PERIOD_NS
    # every elapsed period is either ticked or counted as skipped
    assert clock.ticks + clock.skipped == (t.ns - t0) // PERIOD_NS + 1


def test_a_cancelled_clock_does_not_tick(node: object) -> None:
    t = FakeTime()
    ticks: list[int] = []
    clock = PhaseClock(node, PERIOD_NS * 1e-9, lambda: ticks.append(1), now_ns=t)
    _drain(clock)
    clock.cancel()
    t.ns += 3 * PERIOD_NS
    assert _drain(clock) == 0 and ticks == [1]


def test_the_cpu_latency_request_writes_zero_and_stays_open(tmp_path: object, monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    from pathlib import Path

    from smc_msgs_py import realtime

    device = Path(str(tmp_path)) / "cpu_dma_latency"
    device.write_bytes(b"")
    monkeypatch.setattr(realtime, "_cpu_latency_fd", None)
    assert realtime.hold_cpu_latency(str(device))
    fd = realtime._cpu_latency_fd
    assert fd is not None and os.fstat(fd).st_size == 4   # held open: the kernel keeps the request while it is
    assert device.read_bytes() == b"\0\0\0\0"             # 0 us, as a binary s32
    os.close(fd)
    monkeypatch.setattr(realtime, "_cpu_latency_fd", None)
    assert not realtime.hold_cpu_latency(str(Path(str(tmp_path)) / "missing"))   # refused: no error, not held
    assert realtime._cpu_latency_fd is None
