"""The controller as a managed node, driven the way ros2_control drives its controllers.

Real processes in a domain of the test's own: a plant, a reference and a controller started with
``managed:=true``. Unconfigured and then inactive, the controller sends no command (the plant's watchdog holds its
safe input); ``configure`` and ``activate`` (the ``lifecycle_msgs/srv/ChangeState`` calls ``ros2 lifecycle set``
makes) start control; ``deactivate`` stops the commands and the plant's watchdog trips; ``activate`` again resumes
them from a reset law. (Without ``managed`` the controller activates itself: every other test of the nodes runs
it so.)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

CONFIGURE, ACTIVATE, DEACTIVATE = 1, 3, 4
"""``lifecycle_msgs/msg/Transition`` ids."""
QUIET_S = 1.5


def _call(mon: Any, client: Any, request: Any, timeout_s: float = 20.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while not client.service_is_ready():
        assert time.monotonic() < deadline, f"{client.srv_name} not available"
        mon.spin(0.05)
    future = client.call_async(request)
    while not future.done():
        assert time.monotonic() < deadline, f"{client.srv_name} did not answer"
        mon.spin(0.05)
    return future.result()


def _spin_for(mon: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        mon.spin(0.05)


def test_a_managed_controller_commands_only_while_active(tmp_path: Path, fresh_domain_id: int) -> None:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.monitor import _Monitor
    from smc_control.runtime.processes import start_node, stop_processes
    from smc_msgs_py import qos, topics
    from smc_msgs_py.conversions import read_record
    from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

    def start(name: str, module: str, *args: str) -> Any:
        return start_node(name, module, run_dir=tmp_path, domain_id=fresh_domain_id, extra_args=list(args))

    procs = [start("plant", "smc_plant_sim.nodes.plant_node"),
             start("controller", "smc_control.nodes.controller_node", "-p", "managed:=true"),
             start("reference", "smc_plant_sim.nodes.reference_node")]
    mon = _Monitor(fresh_domain_id)
    try:
        commands: list[float] = []
        events: list[int] = []
        node = mon.node
        node.create_subscription(Float64MultiArray, topics.CONTROLLER_COMMANDS,
                                 lambda m: commands.append(time.monotonic()), qos.LOOP_READ)

        def on_diag(msg: Any) -> None:
            events.extend(int(e) for e in read_record(msg)["event"])

        node.create_subscription(Float64MultiArray, topics.PLANT_DIAGNOSTICS, on_diag, qos.RECORD)
        change = node.create_client(ChangeState, "/controller/change_state")
        get = node.create_client(GetState, "/controller/get_state")
        assert _call(mon, get, GetState.Request()).current_state.label == "unconfigured"
        deadline = time.monotonic() + 60.0
        while not events:  # the plant is up and its watchdog holds the safe input: no command yet
            assert time.monotonic() < deadline, "no plant diagnostics"
            mon.spin(0.05)
        _spin_for(mon, QUIET_S)
        assert commands == [], f"{len(commands)} commands from an unconfigured controller"

        assert _call(mon, change, ChangeState.Request(transition=Transition(id=CONFIGURE))).success
        _spin_for(mon, QUIET_S)
        assert commands == [], f"{len(commands)} commands from an inactive controller"
        assert _call(mon, get, GetState.Request()).current_state.label == "inactive"

        assert _call(mon, change, ChangeState.Request(transition=Transition(id=ACTIVATE))).success
        deadline = time.monotonic() + 30.0
        while len(commands) < 500:
            assert time.monotonic() < deadline, f"only {len(commands)} commands once active"
            mon.spin(0.05)
        assert _call(mon, get, GetState.Request()).current_state.label == "active"

        events.clear()
        assert _call(mon, change, ChangeState.Request(transition=Transition(id=DEACTIVATE))).success
        stopped_at = time.monotonic()
        _spin_for(mon, QUIET_S)
        late = [t for t in commands if t > stopped_at + 0.2]
        assert late == [], f"{len(late)} commands after deactivate"
        assert DIAGNOSTIC_EVENTS["watchdog_tripped"] in events, events

        n = len(commands)
        assert _call(mon, change, ChangeState.Request(transition=Transition(id=ACTIVATE))).success
        deadline = time.monotonic() + 30.0
        while len(commands) < n + 500:
            assert time.monotonic() < deadline, "no commands after activating again"
            mon.spin(0.05)
    finally:
        mon.close()
        stop_processes(procs)

