"""The ``recorder`` node: every message of the chosen topics into a rosbag2 MCAP bag (the records by name).

Parameters (all read-only once the node runs): :mod:`smc_control.recorder_schema`; a bad value exits 2 with one
line, and a start-up override the node does not declare (``-p bag_pth:=...``, a params-file key) is ignored
with one warning naming it, as on every node of the project. The rules that need no ROS (the topics wanted, the
adaptive QoS, the profiles stored, the messages refused for their size, the fault records and the summary at
the close) are :mod:`smc_control.recording`; this node subscribes, writes and stops.

How it works and why (docs/recording.md, "The recorder node"): raw subscriptions, the delivered CDR bytes written as
they are, except the records and the command, written as their named types (:mod:`smc_control.bag_records`); a topic
subscribed once it has a publisher, re-subscribed with a weaker policy when a later publisher offers less; the log
time is the wall clock when the callback runs; ``rclpy.experimental.EventsExecutor`` driven by ``spin_once`` (its
``spin()`` hangs). SIGINT, SIGTERM and SIGHUP only raise a flag: the loop drains what still arrives (until 50 ms
without a message, at most 0.5 s; a second stop request cuts it short), writes what was refused on
:data:`FAULTS_TOPIC`, closes the bag and logs a per-topic summary. At the bag's budget it stops with
:data:`EXIT_BUDGET_REACHED`; a failed write to the storage (a full disk) stops it with :data:`EXIT_STORAGE_FAILED`,
the bag left for ``smc bag repair BAG``; each after one line on stderr.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rosbags.interfaces import Connection, Qos

from smc_control import bag_records, recorder_schema, recording
from smc_control.bag_writer import RawBagWriter
from smc_control.bags import BUDGET_REACHED_EXIT as EXIT_BUDGET_REACHED
from smc_control.bags import RECORDER_FAULTS_TOPIC as FAULTS_TOPIC
from smc_control.bags import STORAGE_FAILED_EXIT as EXIT_STORAGE_FAILED
from smc_control.bags import BagBudgetError, BagError, BagStorageError
from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.node_util import init_or_exit
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.realtime import apply_realtime_priority
from smc_msgs_py.ros_params import declare_specs
from smc_msgs_py.schema import ParameterError
from smc_msgs_py.supervision import StopFlag, die_with_supervisor, wait_for_go
from smc_msgs_py.topics import RECORDER_NODE

__all__ = ["EXIT_BUDGET_REACHED", "EXIT_STORAGE_FAILED", "FAULTS_TOPIC", "Recorder", "budget_line", "main",
           "subscription_qos"]

SPIN_TIMEOUT_S = 0.1
DRAIN_QUIET_S = 0.05
DRAIN_MAX_S = 0.5

def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """The subscription profile that matches every offered publisher profile and loses the least
    (:func:`smc_control.recording.adaptive_policies`), KEEP_LAST ``depth``."""
    reliability, durability = recording.adaptive_policies(offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy(reliability),
                      durability=DurabilityPolicy(durability))


def _message_class(msgtype: str) -> Any:
    """``pkg/msg/Name`` -> the generated Python class (needed by rclpy even for raw subscriptions)."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


@dataclass
class _Topic:
    msgtype: str
    connection: Connection
    subscription: Subscription
    qos: QoSProfile
    convert: bag_records.RecordConverter | None = None


class Recorder(Node):
    """Subscribes raw to the wanted topics as they appear and writes every message to the bag."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(RECORDER_NODE, **node_kwargs)
        values = declare_specs(self, recorder_schema.recorder_node_specs())
        # a string array has no spec kind: declared here, typed by its default (rclpy infers the type from a value)
        topics = self.declare_parameter("topics", [recorder_schema.ALL_TOPICS], ParameterDescriptor(
            description=recorder_schema.TOPICS_DOC, type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True)).value
        self._depth = int(values["queue_depth"])
        self.max_message_bytes = int(values["max_message_bytes"])
        self._named = values["record_types"] == "named"
        self.oversized = recording.Oversized(self.max_message_bytes, self.get_logger().warning)
        self.malformed = recording.Malformed(self.get_logger().warning)
        self._wanted = recording.wanted_topics(topics, self.resolve_topic_name)
        bag_path = values["bag_path"] or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.bag = RawBagWriter(Path(bag_path), on_near_budget=self._near_budget,
                                **recorder_schema.writer_options(values)).open()
        if self._named:  # the conversions' serializers built before the first record, not on it
            bag_records.prepare(self.bag.typestore)
        self.faults_topic = self.resolve_topic_name(FAULTS_TOPIC)
        self._topics: dict[str, _Topic] = {}
        self._skipped: set[str] = set()
        self._pub_counts: dict[str, int] = {}
        self._t_open_ns = time.time_ns()
        self._timer = self.create_timer(float(values["discovery_period_s"]), self.discover)
        self._flush_timer = self.create_timer(float(values["flush_period_s"]), self._flush)
        warn_unknown_overrides(self)
        self.discover()
        what = "every topic" if self._wanted is None else ", ".join(sorted(self._wanted))
        self.get_logger().info(f"recording {what} to {self.bag.path}")

    def _near_budget(self, written: int, limit: int) -> None:
        self.get_logger().warning(
            f"bag {self.bag.path} holds {written} bytes, {100.0 * written / limit:.0f} % of its budget "
            f"max_bag_bytes = {limit}: recording stops at it (smc run --param recorder.max_bag_bytes=BYTES raises it)")

    @property
    def recording(self) -> bool:
        """False once the storage failed or the bag reached its budget (the loop then stops)."""
        return self.bag.failure is None and self.bag.full is None

    def _flush(self) -> None:
        with contextlib.suppress(BagStorageError):  # kept in self.bag.failure; the loop stops on it
            self.bag.flush()

    def _wants(self, topic: str) -> bool:
        if self._wanted is None:
            return not topic_or_service_is_hidden(topic)
        return topic in self._wanted

    def discover(self) -> None:
        """Subscribe to wanted topics that gained publishers; weaken QoS where a new publisher needs it (the
        publishers' QoS is read when a topic's publisher count has changed since the last scan)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._skipped or not self._wants(topic):
                continue
            # counting a topic's publishers is cheap, reading their QoS is not: read only when the count changed
            count = self.count_publishers(topic)
            if count == self._pub_counts.get(topic, 0):
                continue
            described = self.get_publishers_info_by_topic(topic)
            if len(described) >= count:   # the graph may count a publisher before it describes it: ask again then
                self._pub_counts[topic] = count
            infos = [i for i in described if i.topic_type == types[0]]
            if not infos:
                continue
            want = subscription_qos([i.qos_profile for i in infos], self._depth)
            known = self._topics.get(topic)
            if known is None:
                self._add(topic, types, want, [recording.offered_qos(i.qos_profile) for i in infos])
            elif recording.weaker(want, known.qos):
                self.get_logger().warning(f"{topic}: a publisher offers less than subscribed for; re-subscribing")
                self.destroy_subscription(known.subscription)
                known.subscription = self._subscribe(topic, known.msgtype, known.connection, want, known.convert)
                known.qos = want

    def _add(self, topic: str, types: list[str], qos: QoSProfile, offered: list[Qos]) -> None:
        msgtype = types[0]
        if len(types) > 1:
            self.get_logger().warning(f"{topic} carries several types {types}; recording {msgtype} only")
        if not self.bag.knows(msgtype):
            self._skip(topic, f"type {msgtype} has no definition in the Jazzy typestore")
            return
        try:
            _message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            self._skip(topic, f"type {msgtype} is not importable here ({err})")
            return
        # the records and the command go into the bag as named types (smc_msgs), the rest as they came
        convert = bag_records.converter_for(topic, msgtype, self.bag.typestore) if self._named else None
        conn = self.bag.add_topic(topic, convert.msgtype if convert else msgtype, offered)
        self._topics[topic] = _Topic(msgtype, conn, self._subscribe(topic, msgtype, conn, qos, convert), qos, convert)

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _subscribe(self, topic: str, msgtype: str, conn: Connection, qos: QoSProfile,
                   convert: bag_records.RecordConverter | None = None) -> Subscription:
        write = self.bag.write
        now = time.time_ns
        ns = self.get_namespace()
        if topic == recorder_schema.PARAMETER_EVENTS and ns != "/":
            # /parameter_events is shared by every node of the domain: keep only this bench's nodes' events
            from rcl_interfaces.msg import ParameterEvent
            from rclpy.serialization import deserialize_message

            prefix = ns + "/"

            def on_event(data: bytes) -> None:
                t = now()
                if len(data) > self.max_message_bytes:
                    self.oversized.refuse(topic, len(data))
                elif str(deserialize_message(data, ParameterEvent).node).startswith(prefix):
                    with contextlib.suppress(BagStorageError, BagBudgetError):  # the loop stops on either
                        write(conn, t, data)

            return self.create_subscription(_message_class(msgtype), topic, on_event, qos, raw=True)

        on_message = recording.message_writer(write, now, conn, self.oversized, convert, self.malformed)
        return self.create_subscription(_message_class(msgtype), topic, on_message, qos, raw=True)

    def drain(self, executor: Any, stop: StopFlag) -> None:
        """After a stop request: keep taking what still arrives, until quiet or ``DRAIN_MAX_S``."""
        t_end = time.monotonic() + DRAIN_MAX_S
        last_n, t_last = self.bag.n_written, time.monotonic()
        first = stop.count
        while stop.count == first and time.monotonic() < t_end and time.monotonic() - t_last < DRAIN_QUIET_S:
            executor.spin_once(timeout_sec=DRAIN_QUIET_S / 2)
            if self.bag.n_written != last_n:
                last_n, t_last = self.bag.n_written, time.monotonic()

    def close(self) -> dict[str, int]:
        """Stop subscribing, record what was refused, close the bag, log the summary; returns the counts per topic."""
        for entry in self._topics.values():
            self.destroy_subscription(entry.subscription)
        if self.bag.failure is None and not self.bag.closed:
            records = recording.fault_records(self.bag, self.oversized, self.malformed)
            if records:
                with contextlib.suppress(BagError):  # a failed storage: the loop's one line says it
                    self.bag.write_records(self.faults_topic, [json.dumps(r, sort_keys=True) for r in records])
        failed = self.bag.failure is not None
        try:
            counts = self.bag.close()
        except BagStorageError:
            failed, counts = True, self.bag.counts()
        if failed:
            return counts
        span_s = max((time.time_ns() - self._t_open_ns) / 1e9, 1e-9)
        self.get_logger().info(recording.summary(self.bag, counts, span_s, self._wanted, self._skipped, self.oversized,
                                                 self.malformed))
        return counts


def budget_line(node: Recorder) -> str:
    """The one line a recorder stopped at its budget prints (after ``recorder: ``)."""
    return (f"{node.bag.full}: recording stopped, the bag closed whole; raise the budget with "
            f"--param recorder.max_bag_bytes=BYTES (now {node.bag.max_bytes})")


def spin_until_stopped(node: Recorder, executor: Any, stop: StopFlag, should_stop: Callable[[], bool]) -> None:
    """The recording loop: events executor with a bounded ``spin_once`` until a stop signal."""
    while stop.count == 0 and not should_stop() and node.recording:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    if node.recording:
        node.drain(executor, stop)


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``recorder`` executable; exit code 0 on a clean close, 2 if the bag cannot be made."""
    apply_defaults()
    die_with_supervisor()
    # above the loop's nodes: log times are receive times, and latency is measured from them
    apply_realtime_priority(boost=1)
    if not wait_for_go():  # smc run's start gate (supervision): not on the graph before the go
        return 0
    init_or_exit(args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag(escalate=False)
    stop.install()
    node: Recorder | None = None
    code = 0
    try:
        node = Recorder()
        executor = EventsExecutor()
        executor.add_node(node)
        spin_until_stopped(node, executor, stop, lambda: not rclpy.ok())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, BagError) as err:
        print(f"recorder: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()
            if node.bag.failure is not None:
                print(f"recorder: {node.bag.failure}", file=sys.stderr, flush=True)
                code = EXIT_STORAGE_FAILED
            elif node.bag.full is not None:
                print(f"recorder: {budget_line(node)}", file=sys.stderr, flush=True)
                code = EXIT_BUDGET_REACHED
            node.destroy_node()
        rclpy.try_shutdown()
        stop.stopped()
    return code


if __name__ == "__main__":
    sys.exit(main())
