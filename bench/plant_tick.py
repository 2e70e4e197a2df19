"""Microseconds per tick of the plant node's real-time hot path, in process, without an executor.

    .venv/bin/python bench/plant_tick.py [--ticks 10000] [--reps 5] [--domain-id N]

A benchmark (prints, asserts nothing). One ``PlantNode`` (EGR, 1 kHz) is built and its tick called back to back:

* ``tick``: what the plant's clock runs each period with no command waiting (take the newest command: none;
  advance the plant one tick; publish ``/joint_states``; the watchdog);
* ``command + tick``: a stamped command handed to the loop as the reader hands it (bytes, arrival time), then the
  tick: the cost of a period in which the controller answered.

Each figure is the best of ``--reps`` runs of ``--ticks`` calls, beside the machine's load average. Nothing
subscribes, so ``publish`` costs what it costs with no reader matched.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

from smc_msgs_py.environment import apply_defaults


def best_us(fn: Callable[[], None], n: int, reps: int, setup: Callable[[], None] = lambda: None) -> float:
    best = float("inf")
    for _ in range(reps):
        setup()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=10000)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--domain-id", type=int, default=None)
    a = p.parse_args()
    if a.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    apply_defaults()
    import rclpy
    from rclpy.serialization import serialize_message

    from smc_msgs_py.conversions import make_command_msg, set_float_data
    from smc_plant_sim.nodes.plant_node import PlantNode

    # a watchdog and an age limit that the back-to-back calls never reach
    rclpy.init(args=["--ros-args", "-p", "command_timeout_s:=1.0", "-p", "max_command_age_s:=1.0"])
    node = PlantNode()
    try:
        loop, tick = node.loop, node._tick
        command: list[tuple[bytes, int]] = []

        def fresh() -> None:  # a command answering now: fresh for the whole run (well under the 1 s limits)
            now = node._now_ns()
            msg = make_command_msg("voltage", 1, now)
            set_float_data(msg, [1.0])
            command[:] = [(serialize_message(msg), now)]

        def answered() -> None:
            loop.receive(*command[0])
            tick()

        load0 = os.getloadavg()[0]
        idle = best_us(tick, a.ticks, a.reps)
        cmd = best_us(answered, a.ticks, a.reps, fresh)
        print(f"tick: {idle:.2f} us; command + tick: {cmd:.2f} us (best of {a.reps} x {a.ticks}; "
              f"load {load0:.2f} -> {os.getloadavg()[0]:.2f})")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
