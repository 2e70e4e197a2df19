"""Joints by name, as ros2_control does: the controller's ``joints`` from any ``/joint_states``.

Without ROS: :class:`~smc_msgs_py.conversions.JointSelector` takes the named joints' positions from a sample of
any number of joints in any order and refuses one lacking a joint; the list-of-strings parameter kind (``joints``,
``joint_names``) is checked, written and read back as ROS writes a string array; the size bound of a sample read
accepts a broadcaster's multi-joint sample and still refuses a huge one.

With ROS (real processes, a domain of the test's own): a stand-in for ros2_control's joint_state_broadcaster (a
plain rclpy node in this process) publishes three joints at 500 Hz, the controlled one in the middle, the
positions of a real plant process (renamed ``egr_valve`` by its ``joint_names``; its own ``/joint_states`` remapped
away). The controller (``joints:=[egr_valve]``) tracks the reference, and its ``~/commands``, remapped to
``/forward_command_controller/commands``, reach that topic as a plain ``Float64MultiArray`` of one value, which
the plant (``command_topic``) applies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_msgs_py.param_specs import check_value, format_value, parse_text
from smc_msgs_py.schema import ParameterError

FORWARD_COMMANDS = "/forward_command_controller/commands"
PLANT_STATES = "/sim/joint_states"
JOINTS = ["shoulder_pan_joint", "egr_valve", "wrist_joint"]
"""The stand-in broadcaster's joints: the plant's in the middle."""
RATE_HZ = 500.0
RUN_S = 6.0
SETTLE_S = 1.0
MAX_RMS_ERROR_RAD = 0.15
"""The tracking bound over the run after SETTLE_S (rad). The EGR benchmark's steps dominate the RMS: the offline
closed loop at a 2 ms period with a period of delay gives 0.070 rad over t = 1 to 5.5 s (``smc sim --plant egr
--trajectory egr_benchmark --duration 5.5 --dt 0.002 --delay 1``), a valve that stays shut 1.03 rad."""


@dataclass
class Stamp:
    sec: int = 1
    nanosec: int = 5


@dataclass
class Header:
    stamp: Stamp = field(default_factory=Stamp)


@dataclass
class Js:
    name: list[str]
    position: list[float]
    velocity: list[float] = field(default_factory=list)
    effort: list[float] = field(default_factory=list)
    header: Header = field(default_factory=Header)


def test_the_joints_are_selected_by_name_among_others_in_any_order() -> None:
    from smc_msgs_py.conversions import JointSelector, JointStateError

    sel = JointSelector(("load", "motor"))
    assert sel.parse(Js(["load", "motor"], [0.1, 0.2])) == (1_000_000_005, (0.1, 0.2))
    assert sel.parse(Js(["a", "motor", "b", "load"], [1.0, 2.0, 3.0, 4.0], [0.0] * 4)) == (1_000_000_005, (4.0, 2.0))
    # the same list of names again (where each joint sits is kept), then another one
    assert sel.parse(Js(["a", "motor", "b", "load"], [5.0, 6.0, 7.0, 8.0]))[1] == (8.0, 6.0)
    assert sel.parse(Js(["motor", "load"], [9.0, 10.0]))[1] == (10.0, 9.0)
    # other joints' values are not used: a NaN there is no fault
    assert sel.parse(Js(["x", "load", "motor"], [math.nan, 1.0, 2.0]))[1] == (1.0, 2.0)
    for bad, reason in [
        (Js(["a", "motor", "b"], [1.0, 2.0, 3.0]), "wrong_names"),           # lacks load
        (Js(["load", "motor", "load"], [1.0, 2.0, 3.0]), "wrong_names"),     # names load twice
        (Js(["a", "load", "motor"], [1.0, 2.0]), "wrong_length"),            # positions do not match the names
        (Js(["a", "load", "motor"], [1.0, 2.0, 3.0], [0.0]), "wrong_length"),
        (Js(["a", "load", "motor"], [1.0, math.inf, 3.0]), "non_finite"),
    ]:
        with pytest.raises(JointStateError) as err:
            sel.parse(bad)
        assert err.value.reason == reason, (bad, err.value)
    with pytest.raises(JointStateError, match="lacks 'load'"):
        sel.parse(Js(["motor"], [1.0]))


def test_a_list_of_strings_parameter_is_checked_written_and_read_back() -> None:
    from rcl_interfaces.msg import ParameterType

    from smc_control.controller_schema import controller_parameter_specs
    from smc_msgs_py.ros_params import descriptor, ros_type, ros_value
    from smc_plant_sim.plant_schema import plant_parameter_specs

    specs, _ = controller_parameter_specs("sea")
    joints = specs["joints"]
    assert joints.default == ("load", "motor") and joints.read_only
    assert plant_parameter_specs("spherical")[0]["joint_names"].default == ("alpha", "beta", "gamma")
    assert check_value(joints, ["m1", "m2"]) == ("m1", "m2")
    for bad, text in [(["m1"], r"1 item\(s\); expected 2 strings"), (["m1", "m1"], "listed more than once"),
                      (["m1", ""], "empty string"), ("m1", "expected 2 strings"), (["m1", 3], "is not a string")]:
        with pytest.raises(ParameterError, match=text):
            check_value(joints, bad, "controller.joints")
    assert format_value(joints, ("a b", "true")) == "['a b', 'true']"
    assert parse_text(joints, format_value(joints, ("a b", "true"))) == ("a b", "true")
    assert parse_text(joints, "[load, motor]") == ("load", "motor")
    with pytest.raises(ParameterError, match="cannot be read as a list"):
        parse_text(joints, "load")
    assert ros_type(joints) == ParameterType.PARAMETER_STRING_ARRAY
    assert ros_value(joints, ("a", "b")) == ["a", "b"]
    assert descriptor(joints).read_only and "2 strings" in descriptor(joints).description


def test_the_size_bound_takes_a_broadcasters_sample_and_refuses_a_huge_one() -> None:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from smc_control.controller_schema import DEFAULT_JOINT_STATE_MAX_JOINTS
    from smc_control.nodes.controller_node import joint_state_max_bytes

    bound = joint_state_max_bytes(("valve",), DEFAULT_JOINT_STATE_MAX_JOINTS)
    n = 60  # a dual-arm robot with hands, names of 40 characters, a frame id
    names = [f"robot_left_arm_with_a_long_joint_name_{i:02d}" for i in range(n - 1)] + ["valve"]
    big_robot = JointState(name=names, position=[0.0] * n, velocity=[0.0] * n, effort=[0.0] * n)
    big_robot.header.frame_id = "base_link"
    assert len(serialize_message(big_robot)) <= bound
    flood = JointState(name=["valve"] * 100_000, position=[0.0] * 100_000)
    assert len(serialize_message(flood)) > bound
    assert bound < 20_000, bound  # what a sample read may cost stays small


# -- with ROS ---------------------------------------------------------------------------------------------------


def _spin_until(mon: Any, done: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        mon.spin(0.05)


class StandInBroadcaster:
    """A joint_state_broadcaster's ``/joint_states``: :data:`JOINTS` at :data:`RATE_HZ`, stamped with its own
    clock when it publishes, the middle one the plant's latest position, the others moving on their own."""

    def __init__(self, mon: Any) -> None:
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from smc_msgs_py import qos

        self.node = Node("joint_state_broadcaster", context=mon.context)
        self.plant: list[Any] = []
        self.node.create_subscription(JointState, PLANT_STATES, self._on_plant, qos.LOOP_READ)
        self.pub = self.node.create_publisher(JointState, "/joint_states", 10)  # the broadcaster's QoS
        self.msg = JointState(name=list(JOINTS))
        self.sent = 0
        self.node.create_timer(1.0 / RATE_HZ, self._publish)
        mon.executor.add_node(self.node)

    def _on_plant(self, msg: Any) -> None:
        self.plant[:] = [msg]

    def _publish(self) -> None:
        if not self.plant:
            return
        plant = self.plant[0]
        now = self.node.get_clock().now().nanoseconds
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        t = now * 1e-9
        self.msg.position = [math.sin(t), float(plant.position[0]), 0.3]
        self.msg.velocity = [math.cos(t), float(plant.velocity[0]), 0.0]
        self.msg.effort = [0.0, float(plant.effort[0]), 0.0]
        self.pub.publish(self.msg)
        self.sent += 1


def test_a_controller_takes_its_joint_from_a_broadcaster_and_commands_a_forward_command_controller(
        tmp_path: Path, fresh_domain_id: int) -> None:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.monitor import _Monitor
    from smc_control.runtime.processes import start_node, stop_processes
    from smc_msgs_py import qos, topics
    from smc_msgs_py.conversions import read_record

    def start(name: str, module: str, *args: str) -> Any:
        return start_node(name, module, run_dir=tmp_path, domain_id=fresh_domain_id, extra_args=list(args))

    procs = [
        start("plant", "smc_plant_sim.nodes.plant_node", "-r", f"/joint_states:={PLANT_STATES}",
              "-p", "joint_names:=[egr_valve]", "-p", f"command_topic:={FORWARD_COMMANDS}",
              "-p", "max_command_age_s:=0.05"),
        start("controller", "smc_control.nodes.controller_node", "-r", f"~/commands:={FORWARD_COMMANDS}",
              "-p", "joints:=[egr_valve]", "-p", f"period_s:={1.0 / RATE_HZ}"),
        start("reference", "smc_plant_sim.nodes.reference_node"),
    ]
    mon = _Monitor(fresh_domain_id)
    try:
        jsb = StandInBroadcaster(mon)
        commands: list[Any] = []
        states: list[Any] = []
        faults: list[Any] = []
        plant_samples: list[Any] = []
        node = mon.node
        node.create_subscription(Float64MultiArray, FORWARD_COMMANDS, commands.append, 100)  # reliable, as theirs
        node.create_subscription(Float64MultiArray, topics.CONTROLLER_STATE, states.append, qos.RECORD)
        node.create_subscription(Float64MultiArray, "/controller/input_faults", faults.append, qos.RECORD)
        node.create_subscription(JointState, PLANT_STATES, lambda m: plant_samples[:1] or plant_samples.append(m),
                                 qos.LOOP_READ)
        _spin_until(mon, lambda: faults and jsb.sent > 0, 90.0, "the nodes")
        _spin_until(mon, lambda: len(states) > 0, 30.0, "the first command")
        mon.spin(RUN_S)
    finally:
        mon.close()
        stop_processes(procs)
    wrong = read_record(faults[-1])["joint_states:wrong_names"][0]
    rec = {k: np.concatenate([read_record(m)[k] for m in states]) for k in ("t_s", "position_rad", "reference_rad")}
    after = rec["t_s"] > SETTLE_S
    err = rec["position_rad"][after] - rec["reference_rad"][after]
    rms = float(np.sqrt(np.mean(err**2)))
    span = float(np.ptp(rec["reference_rad"][after]))
    rate = len(states) / (rec["t_s"][-1] - rec["t_s"][0])
    what = (f"{jsb.sent} broadcaster samples, {len(commands)} commands on {FORWARD_COMMANDS}, "
            f"{len(states)} records ({rate:.0f} Hz), {wrong:.0f} wrong_names; RMS error {rms:.4f} rad over "
            f"{rec['t_s'][-1] - SETTLE_S:.1f} s with the reference moving {span:.3f} rad")
    print(what)
    assert wrong == 0.0, what
    assert plant_samples and list(plant_samples[0].name) == ["egr_valve"], what  # the plant's joint_names
    # a plain array, one value per input: what a forward command controller takes as it is
    assert all(isinstance(m, Float64MultiArray) and len(m.data) == 1 and math.isfinite(m.data[0]) for m in commands)
    assert len(commands) >= 0.3 * RATE_HZ * RUN_S, what
    assert np.all(np.diff(rec["t_s"]) > 0.0) and span > 0.1, what
    assert rms < MAX_RMS_ERROR_RAD, what
