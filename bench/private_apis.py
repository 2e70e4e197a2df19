"""What the product gets from the private APIs it relies on, with the installed rclpy and numba: one row each.

    .venv/bin/python bench/private_apis.py [--domain-id N]

A benchmark, not a test (tests/test_private_apis_ros.py and tests/test_kernels.py assert): it prints the rows
``| case | what happened | figure |`` of bench/fault_cases.py (``case_private_apis(domain, out)`` is its case
function). Each row runs the product's own function on a real object: a plant node process started with a
misspelt ``-p`` (its one warning), a ``LatestReader`` beside an executor spinning its node (messages taken raw,
callbacks run), a ``/clock`` of -5 s sent to a node with sim time (alive, one warning), the kernels' numba
options.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from smc_msgs_py.environment import apply_defaults

Row = tuple[str, str, str]
N_MESSAGES = 200


def _overrides_row(domain: int, out: Path) -> Row:
    from smc_control.runtime.processes import start_node, stop_processes

    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=out / "plant", domain_id=domain,
                       extra_args=["-p", "comand_timeout_s:=0.5"])
    deadline = time.monotonic() + 60.0
    while plant.alive() and time.monotonic() < deadline and "ignoring parameter" not in plant.log_path.read_text():
        time.sleep(0.2)
    codes = stop_processes([plant])
    lines = [line for line in plant.log_path.read_text(errors="replace").splitlines() if "ignoring parameter" in line]
    return ("Node._parameter_overrides", "plant node started with -p comand_timeout_s:=0.5 (misspelt)",
            f"{len(lines)} warning(s){': ' + lines[0].split(']: ')[-1] if lines else ''}; exit {codes['plant']}")


def _reader_and_clock_rows(domain: int) -> list[Row]:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py.rclpy_private import guard_clock_messages
    from smc_msgs_py.spinning import LatestReader

    guard_clock_messages()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    rows: list[Row] = []
    try:
        node = Node("private_apis", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)],
                    start_parameter_services=False)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        reader = LatestReader(node, Float64MultiArray, "private_apis_probe", qos)
        pub = node.create_publisher(Float64MultiArray, "private_apis_probe", qos)
        clock_pub = node.create_publisher(Clock, "/clock", 10)
        bad = Clock()
        bad.clock.sec = -5
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        taken, errors = 0, []
        for i in range(N_MESSAGES):
            pub.publish(Float64MultiArray(data=[float(i)]))
            clock_pub.publish(bad)
            try:
                ex.spin_once(timeout_sec=0.01)
            except Exception as err:  # the reader's callback (AssertionError) or rclpy's ValueError on /clock
                errors.append(f"{type(err).__name__}: {err}")
            taken += reader.take() is not None
        rows.append(("Node._subscriptions, Subscription.handle.take_message",
                     f"LatestReader beside an executor spinning its node, {N_MESSAGES} messages published",
                     f"{taken} taken raw, {sum('AssertionError' in e for e in errors)} run by the executor"))
        rows.append(("TimeSource.clock_callback, TimeSource._node_weak_ref",
                     f"{N_MESSAGES} /clock messages of -5 s to a node with use_sim_time",
                     f"{sum('ValueError' in e for e in errors)} raised in the executor; "
                     f"node alive: {rclpy.ok(context=ctx)}"))
        reader.destroy()
        ex.shutdown()
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    return rows


def _numba_row() -> Row:
    import importlib

    from numba.core import cpu
    from numba.core.registry import CPUDispatcher

    modules = ("smc_plant_sim.kernels.egr", "smc_plant_sim.kernels.sea", "smc_plant_sim.kernels.spherical",
               "smc_plant_sim.kernels.sensor", "smc_control.kernels", "smc_control.closed_loop")
    kernels = [k for m in modules for k in vars(importlib.import_module(m)).values() if isinstance(k, CPUDispatcher)]
    borrowed = [k for k in kernels if k.targetoptions.get("_nrt") is False]
    return ("numba _nrt", "the project's compiled kernels, as loaded",
            f"numba knows the option: {hasattr(cpu.CPUTargetOptions, '_nrt')}; {len(borrowed)} of {len(kernels)} "
            "kernels compiled without the runtime")


def case_private_apis(domain: int, out: Path) -> list[Row]:
    out.mkdir(parents=True, exist_ok=True)
    return [_overrides_row(domain, out), *_reader_and_clock_rows(domain), _numba_row()]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "141")))
    a = p.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    apply_defaults()
    print(f"load average before: {os.getloadavg()[0]:.2f}", file=sys.stderr)
    print("| case | what happened | figure |\n|---|---|---|")
    for row in case_private_apis(a.domain_id, Path(tempfile.mkdtemp(prefix="private_apis_"))):
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
