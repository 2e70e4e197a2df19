"""``use_sim_time`` on a running plant and controller: refused with the reason, and the clock stays as it started.

Stands for ``ros2 param set /plant use_sim_time true`` with no ``/clock`` on the graph: rclpy alone switched the
plant's clock at once, so it kept ticking on the wall clock and stamped its samples 0. Here the change is refused,
naming the parameter; ``use_sim_time`` stays false; ``/joint_states`` keeps wall-clock stamps; setting the value it
has already (``ros2 param load`` of a dump) is accepted. The same holds for the controller, whose stamp rules
compare samples with its clock.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from smc_control.runtime.monitor import _Monitor
from smc_control.runtime.processes import start_node, stop_processes
from smc_msgs_py import qos, topics


def test_use_sim_time_is_fixed_on_a_running_plant_and_controller(tmp_path: Path, fresh_domain_id: int) -> None:
    from sensor_msgs.msg import JointState

    from smc_msgs_py.conversions import stamp_ns

    nodes = (("plant", "smc_plant_sim.nodes.plant_node"), ("controller", "smc_control.nodes.controller_node"))
    procs = [start_node(n, m, run_dir=tmp_path, domain_id=fresh_domain_id) for n, m in nodes]
    mon = _Monitor(fresh_domain_id)
    try:
        states: list[Any] = []
        mon.node.create_subscription(JointState, topics.JOINT_STATES, states.append, qos.LOOP_READ)
        deadline = time.monotonic() + 90.0
        while not states:
            assert time.monotonic() < deadline, "no /joint_states from the plant"
            mon.spin(0.1)
        for node in ("plant", "controller"):
            answer = mon.set_parameters(node, {"use_sim_time": True}, timeout_s=60.0)
            assert len(answer) == 1 and not answer[0][0], (node, answer)
            assert f"{node}.use_sim_time is fixed while the node runs" in answer[0][1], (node, answer)
            assert mon.get_parameters(node, ["use_sim_time"], timeout_s=60.0) == {"use_sim_time": False}, node
            assert mon.set_parameters(node, {"use_sim_time": False}, timeout_s=60.0) == [(True, "")], node
        states.clear()
        mon.spin(0.5)
        assert len(states) > 10, "the plant stopped publishing"
        now = mon.now_ns()
        ages = [(now - stamp_ns(s.header.stamp)) * 1e-9 for s in states]
        print(f"after the refused change: {len(states)} samples, ages {min(ages):.3f} to {max(ages):.3f} s")
        assert all(-0.1 < a < 5.0 for a in ages), ages  # wall-clock stamps, none 0
    finally:
        mon.close()
        stop_processes(procs)
