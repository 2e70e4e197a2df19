"""The experiment's monitor: a small rclpy node that watches the bench's graph and records, and sets parameters.

It learns the experiment's origin from the reference node's first preview, keeps the plant's last diagnostics,
publishes what the run did (``/smc_run/experiment``, ``/smc_run/faults``, transient local so that the recorder
takes them when it subscribes late), tells whether another experiment's nodes are in the namespace
(:meth:`_Monitor.occupant`) and what the graph still lacks before the start (:meth:`_Monitor.missing`), and in
lockstep keeps the bench's sim time from its plant's /clock and finds a foreign publisher
(:meth:`_Monitor.foreign_publishers`). Parameters are set and read through
:class:`~smc_control.runtime.param_client.ParameterClient`.

The node lives in its own context (no global ``rclpy.init``), spun by an EventsExecutor with ``spin_once``
timeouts; rclpy is imported when a monitor is made, not with this module.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

from smc_control import fault_plan as fault_mod
from smc_control.runtime.errors import ExperimentError
from smc_control.runtime.spec import LOCKSTEP_START_NS, NODE_MODULES
from smc_msgs_py import topics
from smc_msgs_py.environment import transport_applied

__all__ = ["MONITOR_PREFIX", "UNKNOWN_NODE_NAME", "clock_topic"]

MONITOR_PREFIX = "smc_run_monitor_"


UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""What the graph names a publisher whose node it has not learnt yet (rmw)."""


def _describe_endpoint(info: Any) -> str:
    """``/ns/node (gid 01.0f....)`` of a graph endpoint."""
    gid = ".".join(f"{b:02x}" for b in bytes(info.endpoint_gid))
    return f"{topics.node_fqn(info.node_name, info.node_namespace)} (gid {gid})"


def clock_topic(namespace: str) -> str:
    """The lockstep clock of a bench: ``/clock`` in the root namespace, ``/NS/clock`` in a namespace (every node of
    the bench gets ``-r /clock:=/NS/clock``, so lockstep benches side by side on one domain keep their own time)."""
    return topics.in_namespace("/clock", namespace)


class _Monitor:
    """The experiment's own rclpy node: learns the origin, watches diagnostics, sets parameters."""

    def __init__(self, domain_id: int | None, sim_time: bool = False, namespace: str = "/",
                 description: str = "", transport: str | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        from smc_msgs_py import qos

        self.namespace = topics.check_namespace(namespace)
        self.context = Context()
        with transport_applied(transport):
            rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        from rclpy.parameter import Parameter

        # lockstep: the monitor's time is the bench's /clock as its plant publishes it (:meth:`_on_clock`), not a
        # TimeSource: a foreign /clock would move that one (or, negative, raise in its callback)
        self.sim_time = sim_time
        overrides: list[Parameter] = []
        # in the bench's namespace, named by its start time: two `smc run` started at once see each other
        self.node = Node(f"{MONITOR_PREFIX}{int(time.time() * 1e3) % 10**10:010d}_{os.getpid()}", context=self.context,
                         namespace=self.namespace,
                         cli_args=["--ros-args", "-r", f"/clock:={clock_topic(self.namespace)}"],
                         parameter_overrides=overrides,
                         start_parameter_services=False, enable_rosout=False)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.origin_ns: int | None = None
        self.previews_seen = 0
        self.last_diag: dict[str, Any] | None = None
        self.diag_events: list[dict[str, Any]] = []
        self._param_clients: dict[str, Any] = {}
        self.node.create_subscription(Float64MultiArray, self.topic(topics.REFERENCE), self._on_reference,
                                      qos.REFERENCE_READ)
        self.node.create_subscription(Float64MultiArray, self.topic(topics.PLANT_DIAGNOSTICS), self._on_diag,
                                      qos.RECORD)
        # what the run did, kept for late subscribers (the recorder subscribes once it sees the publisher)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._string = String
        self._experiment_pub = self.node.create_publisher(String, self.topic(fault_mod.EXPERIMENT_TOPIC), latched)
        self._fault_pub = self.node.create_publisher(String, self.topic(fault_mod.FAULTS_TOPIC), latched)
        if description:
            self._experiment_pub.publish(String(data=description))
        # lockstep: the bench's time as its plant publishes it (every value seen), and who publishes its samples
        self.clock_topic = clock_topic(self.namespace)
        self.clock_end_ns: int | None = None
        """Lockstep: the last sim time the bench's plant publishes (set by the experiment)."""
        self.clock_max_ns = 0
        self.clock_advanced_at = time.monotonic()
        self.clock_evidence = ""
        """Lockstep: the first /clock value the bench's plant cannot have sent ('' none yet)."""
        self.clock_evidence_at = 0.0
        self._pub_counts: dict[str, int] = {}
        self._foreign: dict[str, list[str]] = {}
        if sim_time:
            from rosgraph_msgs.msg import Clock

            self.node.create_subscription(Clock, self.clock_topic, self._on_clock,
                                          QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def topic(self, name: str) -> str:
        """A root-namespace topic name as it resolves in the bench's namespace."""
        return topics.in_namespace(name, self.namespace)

    def fqn(self, node: str) -> str:
        return topics.node_fqn(node, self.namespace)

    def nodes_in_namespace(self) -> list[str]:
        """Fully qualified names of the nodes the graph shows in the bench's namespace (this monitor excepted)."""
        own = self.node.get_name()
        ns = self.namespace
        return sorted(topics.node_fqn(name, node_ns) for name, node_ns in self.node.get_node_names_and_namespaces()
                      if node_ns == ns and name != own)

    def occupant(self, wait_s: float) -> list[str]:
        """The experiment nodes (plant, controller, reference, recorder) already in the bench's namespace, after
        watching the graph for ``wait_s`` (DDS discovery of the nodes already running)."""
        names = {self.fqn(n) for n in NODE_MODULES}
        deadline = time.monotonic() + wait_s

        def found() -> list[str]:
            # another experiment's nodes (an `smc run` of this machine that has not started its nodes yet holds the
            # bench's BenchLock; its monitor is no sign: a killed one shows in the graph until its lease ends)
            return [n for n in self.nodes_in_namespace() if n in names]

        while not found() and time.monotonic() < deadline:
            self.spin(0.05)
        if found():  # the rest of that experiment's nodes, to name them all (discovery shows them one by one)
            settle = time.monotonic() + 3.0
            while not names <= set(found()) and time.monotonic() < settle:
                self.spin(0.05)
        return found()

    def publish_fault(self, record: Mapping[str, Any]) -> None:
        self._fault_pub.publish(self._string(data=fault_mod.encode(dict(record))))

    def _on_reference(self, msg: Any) -> None:
        from smc_msgs_py.preview import PreviewError, read_preview

        self.previews_seen += 1
        with contextlib.suppress(PreviewError):
            self.origin_ns = read_preview(msg).origin_ns

    def _on_diag(self, msg: Any) -> None:
        from smc_msgs_py.conversions import read_record

        rec = {k: (v.tolist() if v.size != 1 else float(v[0])) for k, v in read_record(msg).items()}
        self.last_diag = rec
        if rec.get("event", 0.0) != 0.0:
            self.diag_events.append(rec)

    def _on_clock(self, msg: Any) -> None:
        """Lockstep: the bench's plant publishes its sim time from ``LOCKSTEP_START_NS`` to ``clock_end_ns``, never
        going back; any other value is another publisher's (kept as evidence until the graph names it)."""
        t = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        end = self.clock_end_ns
        if t < LOCKSTEP_START_NS or (end is not None and t > end) or t < self.clock_max_ns:
            if not self.clock_evidence:
                self.clock_evidence = (f"a /clock of {t * 1e-9:.9g} s while the bench's time was "
                                       f"{self.clock_max_ns * 1e-9:.9g} s (its plant publishes "
                                       f"{LOCKSTEP_START_NS * 1e-9:g} s to "
                                       f"{'the end' if end is None else f'{end * 1e-9:.9g} s'}, never going back)")
                self.clock_evidence_at = time.monotonic()
            return
        if t > self.clock_max_ns:
            self.clock_max_ns = t
            self.clock_advanced_at = time.monotonic()

    def foreign_publishers(self) -> list[str]:
        """Lockstep: every publisher on the bench's ``/joint_states`` and ``/clock`` but its plant's one, as
        ``NODE (gid G) on TOPIC``. The graph is asked to name them only when a topic's count of publishers
        changed (counting is cheap; naming is not)."""
        owner = (self.namespace, topics.PLANT_NODE)
        out = []
        for name in (self.topic(topics.JOINT_STATES), self.clock_topic):
            n = self.node.count_publishers(name)
            if self._pub_counts.get(name) != n:
                infos = self.node.get_publishers_info_by_topic(name)
                # a new endpoint's node is named a little after it shows (tens of ms): until then it is neither
                # the plant's nor foreign, and the graph is asked again next time
                known = [i for i in infos if i.node_name != UNKNOWN_NODE_NAME]
                own = [i for i in known if (i.node_namespace, i.node_name) == owner]
                others = [i for i in known if (i.node_namespace, i.node_name) != owner] + own[1:]
                self._foreign[name] = [_describe_endpoint(i) for i in others]
                self._pub_counts[name] = n if len(known) == len(infos) else -1
            out += [f"{who} on {name}" for who in self._foreign.get(name, [])]
        return out

    def missing(self, record: bool) -> list[str]:
        """What the graph still lacks before the experiment can start (empty when every node is up)."""
        publishers = {
            topics.JOINT_STATES: topics.PLANT_NODE,
            topics.PLANT_DIAGNOSTICS: topics.PLANT_NODE,
            topics.CONTROLLER_COMMANDS: topics.CONTROLLER_NODE,
            topics.CONTROLLER_STATE: topics.CONTROLLER_NODE,
            topics.REFERENCE: topics.REFERENCE_NODE,
        }
        subscribers: dict[str, list[str]] = {
            topics.JOINT_STATES: [topics.CONTROLLER_NODE],
            topics.REFERENCE: [topics.CONTROLLER_NODE],
            topics.CONTROLLER_COMMANDS: [topics.PLANT_NODE],
        }
        if record:
            for topic in (*topics.EXPERIMENT_TOPICS, *fault_mod.RUN_TOPICS):
                subscribers.setdefault(topic, []).append(topics.RECORDER_NODE)
        out = []
        ns = self.namespace
        for topic, node in publishers.items():
            name = self.topic(topic)
            have = {i.node_name for i in self.node.get_publishers_info_by_topic(name) if i.node_namespace == ns}
            if node not in have:
                out.append(f"{node} publishing {name}")
        for topic, nodes in subscribers.items():
            name = self.topic(topic)
            have = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name) if i.node_namespace == ns}
            out += [f"{node} subscribed to {name}" for node in nodes if node not in have]
        return out

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.02))

    def now_ns(self) -> int:
        """ROS time (ns); in lockstep the bench's sim time (the newest /clock of its plant)."""
        if self.sim_time:
            return self.clock_max_ns
        return int(self.node.get_clock().now().nanoseconds)

    def _parameters(self, node: str, timeout_s: float) -> Any:
        """The parameter client of ``node`` of the bench, its services ready (ExperimentError if they did not
        appear within ``timeout_s``)."""
        from rclpy.parameter_client import AsyncParameterClient

        from smc_control.runtime.param_client import ParameterClient

        client = self._param_clients.get(node)
        if client is None:
            client = ParameterClient(AsyncParameterClient(self.node, self.fqn(node)), self.executor)
            self._param_clients[node] = client
        if not client.ready(timeout_s):
            raise ExperimentError(f"the parameter services of {self.fqn(node)} did not appear within {timeout_s:g} s")
        return client

    def set_parameters(self, node: str, values: Mapping[str, Any], timeout_s: float = 5.0) -> list[tuple[bool, str]]:
        """Set parameters of ``node`` in one request; (successful, reason) per parameter. ExperimentError if the
        node did not answer within ``timeout_s``."""
        from rclpy.parameter import Parameter

        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        answer = self._parameters(node, timeout_s).set(msgs, timeout_s)
        if answer is None:
            raise ExperimentError(f"{self.fqn(node)}/set_parameters did not answer within {timeout_s:g} s")
        return [(bool(r.successful), str(r.reason)) for r in answer.results]

    def get_parameters(self, node: str, names: Sequence[str], timeout_s: float = 5.0) -> dict[str, Any]:
        """The values of ``names`` on ``node`` (None for one not set). ExperimentError if the node did not answer
        within ``timeout_s``."""
        from rclpy.parameter import parameter_value_to_python

        answer = self._parameters(node, timeout_s).get(names, timeout_s)
        if answer is None:
            raise ExperimentError(f"{self.fqn(node)}/get_parameters did not answer within {timeout_s:g} s")
        return {n: parameter_value_to_python(v) for n, v in zip(names, answer.values, strict=True)}

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()
