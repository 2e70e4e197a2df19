"""``bench``: an experiment's nodes in one process on one executor, as a ROS 2 component container holds them.

    ros2 run smc_control bench --ros-args --params-file params.yaml [-r __ns:=/bench1]
    python -m smc_control.nodes.bench_node [--nodes plant,reference,controller,recorder] --ros-args ...

The nodes are the very classes the separate executables run (:class:`~smc_plant_sim.nodes.plant_node.PlantNode`,
:class:`~smc_plant_sim.nodes.reference_node.ReferenceNode`, :class:`~smc_control.nodes.controller_node.ControllerNode`,
:class:`~smc_control.nodes.recorder_node.Recorder`), with the same names, topics, parameters and bags. They share
one rclpy context, one DDS participant and one ``EventsExecutor``: a message between them never leaves the
process, and the machine runs one Python interpreter instead of four (docs/timing.md has the figures).

What is lost by composing: a node cannot be killed, stopped or restarted alone (fault injection needs the
separate processes, ``smc run --separate``), and a node that fails at start-up ends the whole process.

Stop (SIGINT, SIGTERM, SIGHUP; SIGTERM also when the supervising ``smc run`` dies): the loop stops first (every
node's timers cancelled: no new sample, preview or diagnostics record), then the recorder drains what is still
arriving and closes the bag, as ``smc run`` stops the separate processes (the loop's nodes, then the recorder).
Exit codes as the separate nodes: 0 on a clean stop, 2 for a parameter or bag refused at start-up (one line on
stderr), 3 when the bag's storage failed (a full disk: the recorder's one line names ``smc bag repair``), 4 when
the bag reached its budget (the recorder's ``max_bag_bytes``: the whole process stops, the bag closed whole, one
line naming the budget).
"""

from __future__ import annotations

import argparse
import gc
import sys
from collections.abc import Callable, Sequence
from typing import Any

from smc_msgs_py import topics

__all__ = ["COMPOSED_ORDER", "main"]

COMPOSED_ORDER: tuple[str, ...] = (topics.RECORDER_NODE, topics.PLANT_NODE, topics.CONTROLLER_NODE,
                                   topics.REFERENCE_NODE)
"""Build order (the recorder first, so it is subscribed before the others publish); destruction is the reverse,
the recorder last."""


def _makers() -> dict[str, Callable[[], Any]]:
    from smc_control.nodes.controller_node import ControllerNode
    from smc_control.nodes.recorder_node import Recorder
    from smc_plant_sim.nodes.plant_node import PlantNode
    from smc_plant_sim.nodes.reference_node import ReferenceNode

    return {topics.RECORDER_NODE: Recorder, topics.PLANT_NODE: PlantNode, topics.CONTROLLER_NODE: ControllerNode,
            topics.REFERENCE_NODE: ReferenceNode}


def _parse(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(node names, the rest for rclpy): ``--nodes a,b`` before ``--ros-args``."""
    p = argparse.ArgumentParser(prog="bench", description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--nodes", default=",".join(COMPOSED_ORDER),
                   help=f"nodes to compose, comma-separated (default {','.join(COMPOSED_ORDER)})")
    own, rest = p.parse_known_args(list(argv))
    names = [n for n in own.nodes.split(",") if n]
    unknown = sorted(set(names) - set(COMPOSED_ORDER))
    if unknown or not names:
        p.error(f"--nodes {own.nodes!r}: accepted {', '.join(COMPOSED_ORDER)}")
    return [n for n in COMPOSED_ORDER if n in names], rest


def main(args: Sequence[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from smc_control.bags import BagError
    from smc_control.nodes.recorder_node import EXIT_BUDGET_REACHED, EXIT_STORAGE_FAILED, budget_line
    from smc_msgs_py.environment import apply_defaults
    from smc_msgs_py.memory import keep_freed_memory
    from smc_msgs_py.node_util import init_or_exit
    from smc_msgs_py.rclpy_private import guard_clock_messages
    from smc_msgs_py.realtime import apply_realtime_priority
    from smc_msgs_py.schema import ParameterError
    from smc_msgs_py.spinning import make_executor, spin_nodes
    from smc_msgs_py.supervision import StopFlag, die_with_supervisor, wait_for_go

    names, rest = _parse(sys.argv[1:] if args is None else args)
    makers = _makers()
    apply_defaults()
    die_with_supervisor()
    apply_realtime_priority()
    keep_freed_memory()   # a large message's memory kept for the next (memory): no page faults per take
    if not wait_for_go():  # smc run's start gate (supervision): every import done, not on the graph before the go
        return 0
    guard_clock_messages()
    stop = StopFlag(escalate=False)
    stop.install()
    init_or_exit([sys.argv[0], *rest], signal_handler_options=SignalHandlerOptions.NO)
    built: list[tuple[str, Any]] = []
    executor = make_executor()
    code = 0
    try:
        for name in names:
            node = makers[name]()
            built.append((name, node))
            executor.add_node(node)
        gc.collect()
        gc.freeze()   # as run_node: a full collection during the loop scans only what the loop made
        recorder = dict(built).get(topics.RECORDER_NODE)
        spin_nodes(executor, [node for _, node in built],
                   lambda: rclpy.ok() and stop.count == 0 and (recorder is None or recorder.recording))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, BagError) as err:
        print(f"bench: {err}", file=sys.stderr)
        code = 2
    finally:
        # The loop stops first: every timer cancelled (the plant's ticks, the reference's previews), so nothing
        # new is published; then the recorder drains what is in flight, with every node still alive (the events
        # executor may still dispatch to a node removed from it), closes the bag; then every node is destroyed.
        recorder = dict(built).get(topics.RECORDER_NODE)   # again: the build may have failed half-way
        for _, node in built:
            for timer in node.timers:
                timer.cancel()
            for clock in getattr(node, "phase_clocks", ()):
                clock.cancel()
        if recorder is not None:
            if code == 0 and rclpy.ok() and recorder.recording:
                recorder.drain(executor, stop)
            recorder.close()
            if recorder.bag.failure is not None:   # the disk is full: one line, and how to get the bag back
                print(f"recorder: {recorder.bag.failure}", file=sys.stderr, flush=True)
                code = EXIT_STORAGE_FAILED
            elif recorder.bag.full is not None:   # the budget: one line, and how to raise it
                print(f"recorder: {budget_line(recorder)}", file=sys.stderr, flush=True)
                code = EXIT_BUDGET_REACHED
        for _, node in reversed(built):
            node.destroy_node()
        rclpy.try_shutdown()
        stop.stopped()
    return code


if __name__ == "__main__":
    sys.exit(main())
