"""Microseconds per ``/joint_states`` sample in the controller node, in process (no executor, no DDS delivery).

    ROS_DOMAIN_ID=N .venv/bin/python bench/controller_sample_cost.py [--samples 500] [--reps 40]

A benchmark (prints, asserts nothing): a ``ControllerNode`` is built (the EGR default: super-twisting on S2),
given a reference preview, and then fed ``--samples`` serialized JointState messages through its raw
subscription callback (``_on_state_bytes``: size check, deserialization, stamp rules, reference, law step,
clipping, the command and the state record published). Stamps are 20 us apart from the node's clock, so every
sample is stepped. The figure is the best of ``--reps`` repetitions (many short ones: on a shared machine the
best of them is the one no other process interrupted), in us per sample of wall time and of the thread's CPU
time (which a preemption does not add to), beside the load average.
The same script runs against another checkout with ``PYTHONPATH`` set to its three package folders, so two
versions of the node can be compared in one run.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--reps", type=int, default=40)
    a = ap.parse_args()

    import rclpy
    from rclpy.serialization import serialize_message

    from smc_control.nodes.controller_node import ControllerNode
    from smc_msgs_py.conversions import make_joint_state_msg, make_preview_msg, set_joint_state

    rclpy.init()
    node = ControllerNode()
    try:
        now_ns = node.get_clock().now().nanoseconds
        samples = [((0.1 + 1e-4 * i, 0.0, 0.0, 0.0),) for i in range(4001)]
        node._on_reference(make_preview_msg(now_ns, -1.0, 1e-3, samples))
        js = make_joint_state_msg(("valve",))
        best = best_cpu = float("inf")
        for _ in range(a.reps):
            t0_ns = node.get_clock().now().nanoseconds
            wire = []
            for i in range(a.samples):
                set_joint_state(js, t0_ns + 20_000 * (i + 1), (0.1 + 1e-5 * i,), (0.0,), (0.0,))
                wire.append(serialize_message(js))
            t0, c0 = time.perf_counter(), time.thread_time()
            for data in wire:
                node._on_state_bytes(data)
            best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.thread_time() - c0)
        steps = getattr(node, "loop", node).steps
        print(f"load average {os.getloadavg()}; {steps} samples stepped of {a.reps * a.samples}; "
              f"best of {a.reps}: {best / a.samples * 1e6:.2f} us per sample (wall), "
              f"{best_cpu / a.samples * 1e6:.2f} us (this thread's CPU time)")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
