"""The reference node (executable ``reference``): the trajectory as a stamped preview.

Design (so that the controller uses the reference AT the time of the sample it steps on, whatever the message
timing): every ``publish_period_s`` the node publishes on ``/reference`` the trajectory sampled on a fixed grid
(``sample_period_s``) from ``history_s`` before now to ``horizon_s`` after now, each sample carrying the
reference and its derivatives (r, r', r'', r''' per controlled joint). The controller evaluates that preview at
the stamp of each ``/joint_states`` sample (:meth:`smc_msgs_py.conversions.Preview.at`): the reference it uses
does not depend on when the preview arrived, only on the state's stamp. A late preview is harmless as long as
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
trajectory is rebuilt and the next preview carries the new samples); ``plant`` (read-only) gives the number of
controlled joints.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import NS_PER_S, stamp_ns
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.param_specs import changed_values
from smc_msgs_py.preview import make_preview_msg
from smc_msgs_py.ros_params import declare_specs, own_changes, validation_result
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.reference_schema import NODE_SPECS, build_trajectory, reference_parameter_specs
from smc_plant_sim.registry import plant_class
from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["PreviewCache", "ReferenceNode", "main"]

_REFERENCE = topics.relative(topics.REFERENCE)
_JOINT_STATES = topics.relative(topics.JOINT_STATES)

class PreviewCache:
    """Trajectory samples on the grid t_k = k * dt_s (k may be negative: the pre-roll), computed once each.

    ``array(k0, k1)`` returns samples k0..k1 (inclusive) as an array (samples, joints, 4) of the reference and its
    first three derivatives; ``window`` the same as tuples. For t_k < 0 the sample at 0 is held with zero
    derivatives. The samples are kept in one array from the oldest asked for on (older ones are dropped): a
    preview of 251 samples cost 0.5 ms of Python per publication as tuples, on the 20 ms grid the plant ticks on
    (late ticks in a composed bench).
    """

    def __init__(self, trajectory: Trajectory, dt_s: float, n_derivatives: int = 4) -> None:
        self.trajectory = trajectory
        self.dt_s = dt_s
        self.n_derivatives = n_derivatives
        self._hold = self._eval(np.zeros(1))[0]
        self._hold[:, 1:] = 0.0
        self._base = 0                                   # k of row 0
        self._rows = np.empty((0, *self._hold.shape))
        self._known = np.zeros(0, dtype=bool)

    def _eval(self, t_s: np.ndarray) -> np.ndarray:
        """(N, joints, n_derivatives) at the times ``t_s``: one :meth:`Trajectory.sample_array` call (columns past
        the trajectory's four are zero)."""
        r = self.trajectory.sample_array(t_s)
        d = self.n_derivatives
        out = np.zeros((r.shape[0], r.shape[1], d))
        out[:, :, :min(d, r.shape[2])] = r[:, :, :d]
        return out

    def array(self, k0: int, k1: int) -> np.ndarray:
        """Samples k0..k1 as an array (k1 - k0 + 1, joints, derivatives)."""
        lo = max(k0, 0)
        if lo > self._base:   # nothing before k0 is asked for again: drop it
            drop = min(lo - self._base, self._rows.shape[0])
            self._rows, self._known = self._rows[drop:], self._known[drop:]
            self._base = lo if not self._rows.shape[0] else self._base + drop
        need = k1 + 1 - self._base - self._rows.shape[0]
        if need > 0:          # room for the new samples (twice what is missing: fewer copies)
            self._rows = np.concatenate([self._rows, np.empty((2 * need, *self._hold.shape))])
            self._known = np.concatenate([self._known, np.zeros(2 * need, dtype=bool)])
        i0, i1 = lo - self._base, k1 + 1 - self._base
        missing = np.flatnonzero(~self._known[i0:max(i0, i1)]) + i0
        if missing.size:
            self._rows[missing] = self._eval((self._base + missing) * self.dt_s)
            self._known[missing] = True
        rows = self._rows[i0:max(i0, i1)]
        before = min(k1 + 1, 0) - k0                     # pre-roll samples: the hold
        if before <= 0:
            return rows
        return np.concatenate([np.broadcast_to(self._hold, (before, *self._hold.shape)), rows])

    def window(self, k0: int, k1: int) -> list[tuple[tuple[float, ...], ...]]:
        """:meth:`array` as a list of samples, each a tuple per joint of (r, r', r'', r''')."""
        return [tuple(tuple(float(x) for x in joint) for joint in row) for row in self.array(k0, k1)]


class ReferenceNode(Node):
    """``reference``: see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.REFERENCE_NODE)
        head = declare_specs(self, {"trajectory": NODE_SPECS["trajectory"]})
        self.trajectory_name = str(head["trajectory"])
        specs, self._field_names = reference_parameter_specs(self.trajectory_name)
        values = {**head, **declare_specs(self, {k: v for k, v in specs.items() if k != "trajectory"})}
        self._specs = specs
        self._values = values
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
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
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

    def _on_state(self, msg: JointState) -> None:
        if self.origin_ns is not None:
            return
        if self.count_subscribers(_REFERENCE) < int(self._values["wait_subscribers"]):
            return
        self._fix_origin(stamp_ns(msg.header.stamp) + round(float(self._values["start_delay_s"]) * NS_PER_S))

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
        computed at its grid time (missed grid times are caught up), so the bag's previews do not depend on when
        this node happens to see /clock. The plant waits for the first preview before its first sample, so the
        automatic origin cannot wait for a state: with ``auto_start`` it is fixed, on a wall-clock check every
        0.1 s, once the sim clock runs and ``wait_subscribers`` subscriptions exist (now + ``start_delay_s``)."""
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
            if self._ls_auto and self.count_subscribers(_REFERENCE) >= int(self._values["wait_subscribers"]):
                self._fix_origin(now_ns + round(float(self._values["start_delay_s"]) * NS_PER_S))
        elif self._ls_last_ns is None:
            self._publish()  # the sim-time timer may not have fired yet: the plant waits for this first preview

    def _publish_lockstep(self) -> None:
        now_ns = int(self._now_clock.now().nanoseconds)
        if now_ns <= 0 or self.origin_ns is None:
            return
        p = self._ls_period_ns
        grid = now_ns - now_ns % p
        first = grid if self._ls_last_ns is None else self._ls_last_ns + p
        for g in range(first, grid + 1, p):
            self._pub.publish(self._preview_msg(g))
            self.previews += 1
            self._ls_last_ns = g

    def _preview_msg(self, now_ns: int) -> Any:
        """The preview message a publication at ROS time ``now_ns`` carries."""
        assert self.origin_ns is not None
        t_now = (now_ns - self.origin_ns) * 1.0e-9
        dt = self.dt_s
        k0 = math.floor((t_now - float(self._values["history_s"])) / dt)
        k1 = math.ceil((t_now + float(self._values["horizon_s"])) / dt)
        return make_preview_msg(self.origin_ns, k0 * dt, dt, self.cache.array(k0, k1))

    def _publish(self) -> None:
        if self.lockstep:
            self._publish_lockstep()
            return
        if self.origin_ns is None:
            return
        now_ns = int(self._now_clock.now().nanoseconds)
        t_now = (now_ns - self.origin_ns) * 1.0e-9
        dt = self.dt_s
        k0 = math.floor((t_now - float(self._values["history_s"])) / dt)
        k1 = math.ceil((t_now + float(self._values["horizon_s"])) / dt)
        samples = self.cache.array(k0, k1)
        self._pub.publish(make_preview_msg(self.origin_ns, k0 * dt, dt, samples))
        self.previews += 1

    # -- parameters ---------------------------------------------------------------------------------------
    def _candidate(self, params: Sequence[Parameter]) -> dict[str, Any]:
        values = changed_values(self.get_name(), self._specs, self._values, {p.name: p.value for p in params})
        if any(p.name in self._field_names for p in params):
            build_trajectory(self.trajectory_name, self._fields(values), self.n_joints)
        start = values["start_time_ns"]
        if any(p.name == "start_time_ns" for p in params) and self.origin_ns is not None and start != self.origin_ns:
            raise ParameterError(f"{self.get_name()}.start_time_ns: the origin is fixed already ({self.origin_ns} ns)")
        return values

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        return validation_result(self._candidate, own_changes(self._specs, self._values, params))

    def _apply(self, params: list[Parameter]) -> None:
        params = own_changes(self._specs, self._values, params)
        if not params:
            return
        values = self._candidate(params)
        self._values = values
        start = int(values["start_time_ns"])
        if self.origin_ns is None and start > 0:
            self._fix_origin(start)
        if any(p.name in self._field_names for p in params):
            self.trajectory = build_trajectory(self.trajectory_name, self._fields(values), self.n_joints)
            self.cache = PreviewCache(self.trajectory, self.dt_s)
            self.get_logger().info("trajectory parameters changed: previews carry the new samples from now on")
            self._publish()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    sys.exit(main())
