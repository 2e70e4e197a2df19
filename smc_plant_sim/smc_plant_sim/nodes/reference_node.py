"""The reference node (executable ``reference``): the trajectory as a stamped preview.

Design (so that the controller uses the reference AT the time of the sample it steps on, whatever the message
timing): every ``publish_period_s`` the node publishes on ``/reference`` the trajectory sampled on a fixed grid
(``sample_period_s``) from ``history_s`` before now to ``horizon_s`` after now, each sample carrying the
reference and its derivatives (r, r', r'', r''' per controlled joint; :mod:`smc_plant_sim.preview_cache` computes the
samples and the window, this module wires them to topics, clock and parameters). The controller evaluates that
preview at the stamp of each ``/joint_states`` sample (:meth:`smc_msgs_py.conversions.Preview.at`): the reference
it uses does not depend on when the preview arrived, only on the state's stamp. A late preview is harmless as long as
the previous one still covers the present (``horizon_s`` is 10 publish periods by default).

Experiment time origin: a ROS time, carried by every preview (``origin_sec``, ``origin_nanosec``), so that
t_s = stamp - origin on every node and in the bag. With ``start_time_ns`` > 0 it is that time (a start stamp
shared by parameter: given at start, or set once while the node runs and no origin is fixed yet; ``smc run``
does that when its monitor has seen every node and the recorder subscribed to every topic). With 0 and
``auto_start`` (default) the node waits until ``wait_subscribers`` subscriptions to ``/reference`` exist (the
controller; a launch file with the recorder says 2) and a ``/joint_states`` sample has arrived, then sets the
origin to that sample's stamp plus ``start_delay_s``. No preview is published before the origin is fixed.
Before the origin (t_s < 0) the reference holds r(0) with zero derivatives, so the controller settles on the
start position first and the bag holds that pre-roll.

Parameters: ``trajectory`` (read-only) and every field of its parameter set (changeable while running: the
trajectory is built once per change, by :class:`~smc_msgs_py.ros_params.ParameterHost`'s check, and the next
preview carries the new samples); ``plant`` (read-only) gives the number of
controlled joints.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import NS_PER_S, stamp_ns
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.preview import make_preview_msg
from smc_msgs_py.ros_params import ParameterHost, declare_specs
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.preview_cache import PreviewCache, grid_times
from smc_plant_sim.reference_schema import NODE_SPECS, build_trajectory, reference_parameter_specs
from smc_plant_sim.registry import plant_class

__all__ = ["ReferenceNode", "main"]

_REFERENCE = topics.relative(topics.REFERENCE)
_JOINT_STATES = topics.relative(topics.JOINT_STATES)


class ReferenceNode(Node):
    """``reference``: see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.REFERENCE_NODE)
        head = declare_specs(self, {"trajectory": NODE_SPECS["trajectory"]})
        self.trajectory_name = str(head["trajectory"])
        specs, self._field_names = reference_parameter_specs(self.trajectory_name)
        self._params = ParameterHost(self, specs, self._build, self._apply, values=head)
        values = self._params.values
        self.n_joints = len(plant_class(str(values["plant"])).controlled_joints)
        self.dt_s = float(values["sample_period_s"])
        self.trajectory = build_trajectory(self.trajectory_name, self._fields(values), self.n_joints)
        self.cache = PreviewCache(self.trajectory, self.dt_s)
        self.origin_ns: int | None = int(values["start_time_ns"]) or None
        self._now_clock = self.get_clock()
        self.previews = 0
        self.lockstep = bool(values["lockstep"])
        self._pub = self.create_publisher(Float64MultiArray, _REFERENCE, qos.publish_profile(self.lockstep, slow=True))
        self._state_sub = None
        if self.lockstep:
            self._setup_lockstep(values)
        elif self.origin_ns is None and bool(values["auto_start"]):
            self._state_sub = self.create_subscription(JointState, _JOINT_STATES, self._on_state,
                                                       qos.LOOP_READ)
        self._timer = self.create_timer(float(values["publish_period_s"]), self._publish)
        warn_unknown_overrides(self)
        if self.origin_ns is not None:
            how = f"{self.origin_ns} ns"
        elif self._state_sub is not None:
            how = (f"automatic: first state after {values['wait_subscribers']} subscriber(s) + "
                   f"{values['start_delay_s']:g} s")
        else:
            how = "waiting for start_time_ns to be set"
        self.get_logger().info(
            f"trajectory {self.trajectory_name} ({self.trajectory.duration_s:g} s, {self.n_joints} joint(s)); "
            f"origin {how}; preview -{values['history_s']:g}..+{values['horizon_s']:g} s every "
            f"{values['publish_period_s']:g} s"
        )

    def _fields(self, values: dict[str, Any]) -> dict[str, Any]:
        return {k: values[k] for k in self._field_names}

    def _start_delay_ns(self) -> int:
        return round(float(self._params.values["start_delay_s"]) * NS_PER_S)

    def _on_state(self, msg: JointState) -> None:
        if self.origin_ns is not None:
            return
        if self.count_subscribers(_REFERENCE) < int(self._params.values["wait_subscribers"]):
            return
        self._fix_origin(stamp_ns(msg.header.stamp) + self._start_delay_ns())

    def _fix_origin(self, origin_ns: int) -> None:
        self.origin_ns = origin_ns
        self.get_logger().info(f"experiment time origin {self.origin_ns} ns (ROS time)")
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None
        self._publish()

    # -- lockstep ------------------------------------------------------------------------------------------
    def _setup_lockstep(self, values: dict[str, Any]) -> None:
        """Lockstep mode: sim time; previews at the multiples of ``publish_period_s`` of sim time, each one
        computed at its grid time (:func:`~smc_plant_sim.preview_cache.grid_times`). The plant waits for the
        first preview before its first sample, so the automatic origin cannot wait for a state: with
        ``auto_start`` it is fixed, on a wall-clock check every 0.1 s, once the sim clock runs and
        ``wait_subscribers`` subscriptions exist (now + ``start_delay_s``)."""
        self.set_parameters([Parameter("use_sim_time", value=True)])
        self._ls_period_ns = max(1, round(float(values["publish_period_s"]) * NS_PER_S))
        self._ls_last_ns: int | None = None
        self._ls_auto = self.origin_ns is None and bool(values["auto_start"])
        self._ls_timer = self.create_timer(0.1, self._ls_wall_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _ls_wall_tick(self) -> None:
        now_ns = int(self._now_clock.now().nanoseconds)
        if now_ns <= 0:
            return
        if self.origin_ns is None:
            if self._ls_auto and self.count_subscribers(_REFERENCE) >= int(self._params.values["wait_subscribers"]):
                self._fix_origin(now_ns + self._start_delay_ns())
        elif self._ls_last_ns is None:
            self._publish()  # the sim-time timer may not have fired yet: the plant waits for this first preview

    # -- publishing -----------------------------------------------------------------------------------------
    def _publish(self) -> None:
        if self.origin_ns is None:
            return
        now_ns = int(self._now_clock.now().nanoseconds)
        if not self.lockstep:
            self._publish_at(now_ns)
        elif now_ns > 0:
            for g in grid_times(now_ns, self._ls_period_ns, self._ls_last_ns):
                self._publish_at(g)
                self._ls_last_ns = g

    def _publish_at(self, now_ns: int) -> None:
        """Publish the preview of a publication at ROS time ``now_ns``."""
        assert self.origin_ns is not None
        values = self._params.values
        t_first_s, samples = self.cache.preview((now_ns - self.origin_ns) * 1.0e-9, float(values["history_s"]),
                                                float(values["horizon_s"]))
        self._pub.publish(make_preview_msg(self.origin_ns, t_first_s, self.dt_s, samples))
        self.previews += 1

    # -- parameters ---------------------------------------------------------------------------------------
    def _build(self, values: dict[str, Any], changed: tuple[str, ...]) -> PreviewCache | None:
        """Check a change once: the start time cannot move a fixed origin; a changed trajectory is built here
        (its cache, to be put in force by :meth:`_apply`), or the ParameterError of its parameter set refuses it."""
        start = values["start_time_ns"]
        if "start_time_ns" in changed and self.origin_ns is not None and start != self.origin_ns:
            raise ParameterError(f"{self.get_name()}.start_time_ns: the origin is fixed already ({self.origin_ns} ns)")
        if not any(name in self._field_names for name in changed):
            return None
        return PreviewCache(build_trajectory(self.trajectory_name, self._fields(values), self.n_joints), self.dt_s)

    def _apply(self, cache: PreviewCache | None, values: dict[str, Any], changed: tuple[str, ...]) -> None:
        start = int(values["start_time_ns"])
        if self.origin_ns is None and start > 0:
            self._fix_origin(start)
        if cache is not None:
            self.trajectory, self.cache = cache.trajectory, cache
            self.get_logger().info("trajectory parameters changed: previews carry the new samples from now on")
            self._publish()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    sys.exit(main())
