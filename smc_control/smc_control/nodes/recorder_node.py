"""The ``recorder`` node: every message of the chosen topics, byte for byte, into a rosbag2 MCAP bag.

Parameters (all read-only once the node runs):

- ``bag_path`` (str): the bag folder to create; it must not exist yet. Empty: ``rosbag2_<date>-<time>`` in the
  working directory, as ``ros2 bag record`` names it.
- ``topics`` (string array): topics to record; ``['*']`` (the default) or empty records every topic discovered
  (hidden topics excepted). Relative names resolve in the node's namespace. ``/parameter_events`` is always recorded, so
  parameter changes are in the bag with their times; in a namespace, only the events of that namespace's nodes
  (a bench beside it on the domain does not leak into this bag).
- ``discovery_period_s`` (double, s): how often the graph is re-scanned, so publishers that start late are caught.
- ``queue_depth`` (int): history depth of each subscription (KEEP_LAST); 1000 is one second of a 1 kHz topic.
- ``storage`` (str): ``mcap`` (default, what Jazzy's rosbag2 writes) or ``sqlite3``.
- ``flush_period_s`` (double, s): at least this often the open MCAP chunk is closed and handed to the OS
  (sqlite3: the transaction committed), so a recorder killed with SIGKILL loses at most about this much of the
  recording; ``smc bag repair BAG`` makes such a bag readable (docs/recording.md). Default 1 s.
- ``max_bag_bytes`` (int, bytes): the bag's budget (default :data:`DEFAULT_MAX_BAG_BYTES`, 2 GiB: 27 minutes of
  the default ``smc run``, which writes about 1.3 MB/s). Counted as each message's payload plus the storage's
  47 bytes a message (:data:`smc_control.bags.MESSAGE_RECORD_BYTES`); one warning when the bag reaches 90 % of
  it; at it the recording stops: the message that would pass it and every later one are not written, the bag is
  closed whole (summary, ``metadata.yaml``), the stop is recorded on :data:`FAULTS_TOPIC` (``bag_budget_reached``)
  and the node exits with :data:`EXIT_BUDGET_REACHED` after one line on stderr naming the budget.
- ``max_message_bytes`` (int, bytes): the largest message recorded, on every topic (default
  :data:`DEFAULT_MAX_MESSAGE_BYTES`, 256 KiB: the project's largest message, a ``/parameter_events`` record of a
  node's declarations, is about 10 kB; a JointState of the loop is under 200 bytes). A larger one is refused
  before it is written, and counted by topic: one warning for a topic's first, and at the close one
  ``message_oversized`` record per topic on :data:`FAULTS_TOPIC` (count, largest size) and a line in the
  summary. So a foreign publisher of huge messages on a recorded topic cannot fill the disk.

A start-up override the node does not declare (``-p bag_pth:=...``, a params-file key) is ignored with one
warning naming it, as on every node of the project.

Choices made here:

- Subscriptions are ``raw=True`` and the delivered CDR bytes are written as they are: rclpy's
  ``serialize_message`` is never used (it returns buffers with a garbage tail for empty float64 arrays).
- A topic is subscribed once it has a publisher (its type is known only then). QoS follows rosbag2's adaptive
  rule: reliable if every publisher offers reliable, else best effort; transient local if every publisher offers
  it, else volatile; KEEP_LAST ``queue_depth``. If a later publisher offers less (best effort, volatile), the
  subscription is re-created with the weaker policy so that it still matches. The profiles offered by the
  publishers known when the topic is first subscribed are stored in the bag's ``offered_qos_profiles``.
- The log time of a message is the wall clock (``time.time_ns()``, Unix epoch, ns) when its callback runs: the
  events executor dispatches right away. rclpy's message-info callback would give the middleware's reception
  stamp, but the events executor of this rclpy fails on it ("SystemError: null argument").
- Executor: ``rclpy.experimental.EventsExecutor`` driven by ``spin_once(timeout_sec=...)`` (its ``spin()``
  hangs); measured to keep every message at 4 k msgs/s (docs/recording.md).
- SIGINT, SIGTERM and SIGHUP only raise a flag (rclpy's own signal handlers are off, so the context stays usable); the
  loop then drains what is still arriving (until 50 ms pass without a message, at most 0.5 s), closes the bag
  (``metadata.yaml`` with the counts) and logs a per-topic summary. A second stop request (a signal more than
  ``STOP_BURST_S`` after the first: the terminal's and launch's SIGINT of one Ctrl-C are one) cuts the drain short.
- :data:`FAULTS_TOPIC` (``~/faults``: ``/recorder/faults``, in a namespace ``/NS/recorder/faults``) is written by
  the recorder itself into its bag, only when something was refused (a normal bag has no such topic):
  ``std_msgs/msg/String``, one JSON object a message with a ``fault`` key (``bag_budget_reached``,
  ``message_oversized``); :func:`smc_control.bags.read_recorder_faults` reads them. These few hundred bytes may
  pass the budget.
- A write to the storage that fails (a full disk, an I/O error) stops the recording: one line on stderr says so
  and names ``smc bag repair BAG``, which restores what reached the disk; the bag is left as it is (no summary,
  no ``metadata.yaml``: writing them would fail the same way) and the recorder exits with
  :data:`EXIT_STORAGE_FAILED`.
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
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rosbags.interfaces import Connection, Qos

from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.bags import BUDGET_REACHED_EXIT as EXIT_BUDGET_REACHED
from smc_control.bags import RECORDER_FAULTS_TOPIC as FAULTS_TOPIC
from smc_control.bags import STORAGE_FAILED_EXIT as EXIT_STORAGE_FAILED
from smc_control.bags import BagBudgetError, BagError, BagStorageError
from smc_control.recorder_schema import (
    DEFAULT_MAX_BAG_BYTES,
    DEFAULT_MAX_MESSAGE_BYTES,
    MAX_BAG_BYTES_RANGE,
    MAX_MESSAGE_BYTES_RANGE,
)
from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.realtime import apply_realtime_priority
from smc_msgs_py.supervision import StopFlag, die_with_supervisor, wait_for_go
from smc_msgs_py.topics import RECORDER_NODE

__all__ = ["ALWAYS_RECORDED", "DEFAULT_MAX_BAG_BYTES", "DEFAULT_MAX_MESSAGE_BYTES", "EXIT_BUDGET_REACHED",
           "EXIT_STORAGE_FAILED", "FAULTS_TOPIC", "Recorder", "main", "offered_qos", "subscription_qos"]

PARAMETER_EVENTS = "/parameter_events"
ALL_TOPICS = "*"
"""The ``topics`` default: every topic discovered."""
ALWAYS_RECORDED = (PARAMETER_EVENTS,)
SPIN_TIMEOUT_S = 0.1
DRAIN_QUIET_S = 0.05
DRAIN_MAX_S = 0.5
NEAR_BUDGET = 0.9
"""Share of ``max_bag_bytes`` at which the recorder warns (once)."""


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """The subscription profile that matches every offered publisher profile and loses the least.

    Reliable only if all publishers are reliable; transient local only if all are; KEEP_LAST ``depth``.
    With no publisher known, reliable/volatile (matches any reliable publisher).
    """
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _weaker(want: QoSProfile, have: QoSProfile) -> bool:
    """Whether ``want`` drops a guarantee ``have`` asks for (then ``have`` may not match a publisher)."""
    return (want.reliability != have.reliability and want.reliability == ReliabilityPolicy.BEST_EFFORT) or (
        want.durability != have.durability and want.durability == DurabilityPolicy.VOLATILE
    )


def offered_qos(profile: QoSProfile) -> Qos:
    """A discovered publisher profile in rosbag2's ``offered_qos_profiles`` form (rmw enum codes, ns durations)."""
    return make_qos(
        reliability=int(profile.reliability),
        durability=int(profile.durability),
        history=int(profile.history),
        depth=int(profile.depth),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=int(profile.liveliness),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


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


class Recorder(Node):
    """Subscribes raw to the wanted topics as they appear and writes every message to the bag."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(RECORDER_NODE, **node_kwargs)
        ro = {"read_only": True}
        bag_path = self.declare_parameter(
            "bag_path", "", ParameterDescriptor(description="bag folder to create (must not exist)", **ro)
        ).value
        # a typed default: rclpy cannot declare an empty string array (it infers the type from the value)
        topics = self.declare_parameter(
            "topics",
            [ALL_TOPICS],
            ParameterDescriptor(description=f"topics to record (relative names resolve in the node's namespace); "
                                            f"[{ALL_TOPICS!r}] or empty = every topic discovered", **ro),
        ).value
        period_s = self.declare_parameter(
            "discovery_period_s",
            0.25,
            ParameterDescriptor(
                description="graph re-scan period (s)",
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)],
                **ro,
            ),
        ).value
        self._depth = self.declare_parameter(
            "queue_depth",
            1000,
            ParameterDescriptor(
                description="KEEP_LAST depth of each subscription (messages)",
                integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)],
                **ro,
            ),
        ).value
        storage = self.declare_parameter(
            "storage", "mcap", ParameterDescriptor(description="bag storage plugin: mcap or sqlite3", **ro)
        ).value
        flush_s = self.declare_parameter(
            "flush_period_s",
            1.0,
            ParameterDescriptor(
                description="close the open chunk at least this often (s): bounds the loss on SIGKILL",
                floating_point_range=[FloatingPointRange(from_value=0.05, to_value=3600.0)],
                **ro,
            ),
        ).value
        max_bag = self.declare_parameter(
            "max_bag_bytes",
            DEFAULT_MAX_BAG_BYTES,
            ParameterDescriptor(
                description="the bag's budget (bytes): warned at 90 %, recording stopped and the bag closed at it",
                integer_range=[IntegerRange(from_value=MAX_BAG_BYTES_RANGE[0], to_value=MAX_BAG_BYTES_RANGE[1],
                                            step=1)],
                **ro,
            ),
        ).value
        self.max_message_bytes = int(self.declare_parameter(
            "max_message_bytes",
            DEFAULT_MAX_MESSAGE_BYTES,
            ParameterDescriptor(
                description="largest message recorded (bytes, every topic): a larger one is refused and counted",
                integer_range=[IntegerRange(from_value=MAX_MESSAGE_BYTES_RANGE[0],
                                            to_value=MAX_MESSAGE_BYTES_RANGE[1], step=1)],
                **ro,
            ),
        ).value)
        if not bag_path:
            bag_path = time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self._wanted: set[str] | None = None
        topics = [t for t in (topics or []) if t != ALL_TOPICS]
        if topics:
            self._wanted = {self.resolve_topic_name(t) for t in topics} | set(ALWAYS_RECORDED)
        self.bag = RawBagWriter(Path(bag_path), storage=str(storage), max_bytes=int(max_bag),
                                near_fraction=NEAR_BUDGET, on_near_budget=self._near_budget).open()
        self.faults_topic = self.resolve_topic_name(FAULTS_TOPIC)
        self.refused: dict[str, list[int]] = {}
        """Oversized messages refused, by topic: [count, largest size (bytes)]."""
        self._topics: dict[str, _Topic] = {}
        self._skipped: set[str] = set()
        self._pub_counts: dict[str, int] = {}
        self._t_open_ns = time.time_ns()
        self._timer = self.create_timer(float(period_s), self.discover)
        self._flush_timer = self.create_timer(float(flush_s), self._flush)
        warn_unknown_overrides(self)
        self.discover()
        what = "every topic" if self._wanted is None else ", ".join(sorted(self._wanted))
        self.get_logger().info(f"recording {what} to {self.bag.path}")

    def _near_budget(self, written: int, limit: int) -> None:
        self.get_logger().warning(
            f"bag {self.bag.path} holds {written} bytes, {100.0 * written / limit:.0f} % of its budget "
            f"max_bag_bytes = {limit}: recording stops at it (smc run --param recorder.max_bag_bytes=BYTES raises it)")

    def _refuse(self, topic: str, size: int) -> None:
        """Count an oversized message (never written); the first of a topic is logged."""
        seen = self.refused.get(topic)
        if seen is None:
            self.refused[topic] = [1, size]
            self.get_logger().warning(
                f"{topic}: refused a message of {size} bytes (max_message_bytes = {self.max_message_bytes}); "
                "such messages are counted, not recorded")
        else:
            seen[0] += 1
            seen[1] = max(seen[1], size)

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
                self._add(topic, types, want, [offered_qos(i.qos_profile) for i in infos])
            elif _weaker(want, known.qos):
                self.get_logger().warning(f"{topic}: a publisher offers less than subscribed for; re-subscribing")
                self.destroy_subscription(known.subscription)
                known.subscription = self._subscribe(topic, known.msgtype, known.connection, want)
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
        conn = self.bag.add_topic(topic, msgtype, offered)
        self._topics[topic] = _Topic(msgtype, conn, self._subscribe(topic, msgtype, conn, qos), qos)

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _subscribe(self, topic: str, msgtype: str, conn: Connection, qos: QoSProfile) -> Subscription:
        write = self.bag.write
        now = time.time_ns
        ns = self.get_namespace()
        if topic == PARAMETER_EVENTS and ns != "/":
            # /parameter_events is shared by every node of the domain: keep only this bench's nodes' events
            from rcl_interfaces.msg import ParameterEvent
            from rclpy.serialization import deserialize_message

            prefix = ns + "/"

            def on_event(data: bytes) -> None:
                t = now()
                if len(data) > self.max_message_bytes:
                    self._refuse(topic, len(data))
                elif str(deserialize_message(data, ParameterEvent).node).startswith(prefix):
                    with contextlib.suppress(BagStorageError, BagBudgetError):  # the loop stops on either
                        write(conn, t, data)

            return self.create_subscription(_message_class(msgtype), topic, on_event, qos, raw=True)

        limit = self.max_message_bytes
        refuse = self._refuse

        def on_message(data: bytes) -> None:
            if len(data) > limit:
                refuse(topic, len(data))
                return
            try:  # noqa: SIM105 (per message: a try costs nothing, a suppress() context an object)
                write(conn, now(), data)
            except (BagStorageError, BagBudgetError):
                pass  # kept in self.bag.failure / self.bag.full; the loop stops on it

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

    def fault_records(self) -> list[dict[str, Any]]:
        """What the recorder refused, as the records :data:`FAULTS_TOPIC` gets at the close."""
        out: list[dict[str, Any]] = []
        if self.bag.full is not None:
            out.append({"fault": "bag_budget_reached", "max_bag_bytes": self.bag.max_bytes,
                        "bag_bytes": self.bag.bytes_written, "messages": self.bag.n_written,
                        "wall_ns": self.bag.full_at_ns, "text": str(self.bag.full)})
        for topic, (count, largest) in sorted(self.refused.items()):
            out.append({"fault": "message_oversized", "topic": topic, "refused": count, "largest_bytes": largest,
                        "max_message_bytes": self.max_message_bytes})
        return out

    def close(self) -> dict[str, int]:
        """Stop subscribing, record what was refused, close the bag, log the summary; returns the counts per topic."""
        for entry in self._topics.values():
            self.destroy_subscription(entry.subscription)
        if self.bag.failure is None and not self.bag.closed:
            records = self.fault_records()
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
        total = sum(counts.values())
        lines = [f"bag {self.bag.path} closed: {total} messages on {len(counts)} topics in {span_s:.1f} s"]
        lines += [f"  {t}: {n}" for t, n in sorted(counts.items())]
        if self._wanted is not None:
            lines += [f"  {t}: never published" for t in sorted(self._wanted - set(counts) - self._skipped)]
        lines += [f"  {t}: {n} oversized messages refused (largest {big} bytes > max_message_bytes = "
                  f"{self.max_message_bytes})" for t, (n, big) in sorted(self.refused.items())]
        if self.bag.full is not None:
            lines.append(f"  recording stopped: {self.bag.full}")
        self.get_logger().info("\n".join(lines))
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
    if not wait_for_go():  # smc run's start gate (node_util): not on the graph before the go
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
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
    except BagError as err:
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
