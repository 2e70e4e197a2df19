"""rclpy's floor for a 1 kHz loop on this machine: the least a plant/controller pair can cost in Python.

    .venv/bin/python bench/rclpy_floor.py [--duration 20] [--form separate|composed|both] [--domain-id N]

A benchmark, not a test: it prints figures; nothing is asserted. Two nodes and nothing else:

* ``floor_plant``: a 1 kHz timer publishing a ``sensor_msgs/JointState`` (one joint) on ``floor/joint_states``,
  subscribed to ``floor/commands``;
* ``floor_controller``: subscribed to the states, answering each with a ``std_msgs/Float64MultiArray``.

Both use ``rclpy.experimental.EventsExecutor`` (driven by ``spin_once(timeout_sec=...)``: its ``spin()`` does not
dispatch in this rclpy, docs/timing.md), best effort at depth 1, as the project's nodes do. Forms:

* ``separate``: one process per node, as ``ros2 run`` starts them;
* ``composed``: both nodes in one process on one executor, as a component container holds them.

The processes take the real-time priority the project's nodes take (``$SMC_RT_PRIORITY``, set by
``bench/loop_benchmark.py`` as ``smc run`` sets it). Figures per form: tick rate (Hz), the fraction of ticks
without a command answering the previous sample, CPU of every process (utime + stime over wall time; 1.0 = one
core) and their total. Every loop figure of the project
(``bench/loop_benchmark.py``) is meant to be read as a ratio to this floor, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any

from proc_stats import cpu_seconds

from smc_msgs_py.environment import apply_defaults

PERIOD_S = 1e-3


def _nodes(want: set[str]) -> tuple[list[Any], dict[str, int]]:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    counts = {"ticks": 0, "fresh": 0, "answered": 0}
    nodes: list[Any] = []
    if "plant" in want:
        plant = Node("floor_plant")
        pub = plant.create_publisher(JointState, "floor/joint_states", qos)
        state = JointState(name=["j0"], position=[0.0], velocity=[0.0], effort=[0.0])
        last = {"sent": -1, "got": -2}

        def on_command(msg: Float64MultiArray) -> None:
            last["got"] = int(msg.data[0]) if len(msg.data) else -2

        def tick() -> None:
            counts["ticks"] += 1
            counts["fresh"] += last["got"] == last["sent"]
            last["sent"] = counts["ticks"]
            state.header.stamp = plant.get_clock().now().to_msg()
            state.position[0] = float(last["sent"])
            pub.publish(state)

        plant.create_subscription(Float64MultiArray, "floor/commands", on_command, qos)
        plant.create_timer(PERIOD_S, tick)
        nodes.append(plant)
    if "controller" in want:
        ctrl = Node("floor_controller")
        cpub = ctrl.create_publisher(Float64MultiArray, "floor/commands", qos)
        out = Float64MultiArray(data=[0.0])

        def on_state(msg: JointState) -> None:
            counts["answered"] += 1
            out.data[0] = msg.position[0]
            cpub.publish(out)

        ctrl.create_subscription(JointState, "floor/joint_states", on_state, qos)
        nodes.append(ctrl)
    return nodes, counts


def role_main(roles: str, duration_s: float) -> int:
    """Run the named nodes (``plant``, ``controller`` or ``plant,controller``) for ``duration_s``; print JSON."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    from smc_msgs_py.realtime import apply_realtime_priority

    apply_realtime_priority()   # the priority the project's nodes get ($SMC_RT_PRIORITY), so the two compare
    rclpy.init()
    nodes, counts = _nodes(set(roles.split(",")))
    executor = EventsExecutor()
    for n in nodes:
        executor.add_node(n)
    t0 = time.monotonic()
    marks: list[tuple[float, int, int]] = []   # (time, ticks, fresh) at 1 s and at 1 s + duration
    for edge in (t0 + 1.0, t0 + 1.0 + duration_s):
        while time.monotonic() < edge:
            executor.spin_once(timeout_sec=0.05)
        marks.append((time.monotonic(), counts["ticks"], counts["fresh"]))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    (ta, ka, fa), (tb, kb, fb) = marks
    print(json.dumps({"ticks": kb - ka, "fresh": fb - fa, "window_s": tb - ta}), flush=True)
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure(form: str, duration_s: float, env: dict[str, str]) -> dict[str, Any]:
    """Start the form's processes, sample their CPU over the measured window, return the figures."""
    groups = ["plant", "controller"] if form == "separate" else ["plant,controller"]
    procs = {g: subprocess.Popen([sys.executable, __file__, "--role", g, "--duration", str(duration_s)],
                                 env=env, stdout=subprocess.PIPE, text=True) for g in groups}
    time.sleep(1.0)
    cpu0 = {g: cpu_seconds(p.pid) for g, p in procs.items()}
    w0 = time.monotonic()
    time.sleep(duration_s)
    wall = time.monotonic() - w0
    cpu = {g: (cpu_seconds(p.pid) - cpu0[g]) / wall for g, p in procs.items()}
    outs = {g: p.communicate(timeout=duration_s + 30)[0] for g, p in procs.items()}
    plant = json.loads(next(o for g, o in outs.items() if "plant" in g).strip().splitlines()[-1])
    return {
        "form": form,
        "rate_hz": plant["ticks"] / plant["window_s"],
        "without_fresh_command": 1.0 - plant["fresh"] / max(plant["ticks"], 1),
        "cpu_cores": cpu,
        "cpu_total_cores": sum(cpu.values()),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--duration", type=float, default=20.0, help="measured window per form (s, default 20)")
    p.add_argument("--form", choices=["separate", "composed", "both"], default="both")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--role", default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.role:
        return role_main(a.role, a.duration)
    env = dict(apply_defaults(dict(os.environ)))
    if a.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(a.domain_id)
    print(f"rclpy floor: load average before {os.getloadavg()}", flush=True)
    for form in (["separate", "composed"] if a.form == "both" else [a.form]):
        r = measure(form, a.duration, env)
        per = ", ".join(f"{k} {v:.3f}" for k, v in r["cpu_cores"].items())
        print(f"  {form:9s} rate {r['rate_hz']:.1f} Hz, without a fresh command "
              f"{100 * r['without_fresh_command']:.2f} %, cpu {r['cpu_total_cores']:.3f} cores ({per})", flush=True)
    print(f"  load average after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
