"""What the recorder node decides without ROS: the topics it records, the profiles it stores, what it refuses and
what it says at the close.

The node (:mod:`smc_control.nodes.recorder_node`) subscribes and writes; this module holds its rules in plain
values: which topics a ``topics`` parameter asks for (:func:`wanted_topics`), the policies a topic is subscribed
with (:func:`adaptive_policies`, :func:`weaker`), a discovered publisher's profile in rosbag2's
``offered_qos_profiles`` form (:func:`offered_qos`), the messages refused for their size (:class:`Oversized`),
the messages on a record topic refused for not being its record (:class:`Malformed`: the recorder writes the
records as named types, :mod:`smc_control.bag_records`), the fault records written into the bag at the close
(:func:`fault_records`) and the summary logged then
(:func:`summary`).

QoS follows rosbag2's adaptive rule: reliable if every publisher offers reliable, else best effort; transient
local if every publisher offers it, else volatile. If a later publisher offers less (best effort, volatile), the
node re-creates the subscription with the weaker policy so that it still matches. Policies are rmw's codes,
which rclpy's policy enums and rosbags' ``QosReliability``/``QosDurability`` share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rosbags.interfaces import Connection, Qos, QosDurability, QosReliability

from smc_control.bag_records import RecordConverter, RecordError
from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.bags import BagBudgetError, BagStorageError
from smc_control.recorder_schema import ALL_TOPICS, ALWAYS_RECORDED

__all__ = ["Malformed", "Oversized", "adaptive_policies", "fault_records", "message_writer", "offered_qos", "summary",
           "wanted_topics", "weaker"]

RELIABLE, BEST_EFFORT = QosReliability.RELIABLE.value, QosReliability.BEST_EFFORT.value
TRANSIENT_LOCAL, VOLATILE = QosDurability.TRANSIENT_LOCAL.value, QosDurability.VOLATILE.value


def wanted_topics(names: Iterable[str] | None, resolve: Callable[[str], str]) -> set[str] | None:
    """The topics a ``topics`` parameter asks for, resolved (``resolve``: the node's name resolution) and with
    :data:`~smc_control.recorder_schema.ALWAYS_RECORDED`; None for every topic (``['*']`` or empty)."""
    asked = [t for t in (names or []) if t != ALL_TOPICS]
    if not asked:
        return None
    return {resolve(t) for t in asked} | set(ALWAYS_RECORDED)


def adaptive_policies(offered: Sequence[Any]) -> tuple[int, int]:
    """(reliability, durability) that match every offered publisher profile and lose the least; with no
    publisher known, reliable/volatile (matches any reliable publisher)."""
    reliable = all(int(p.reliability) == RELIABLE for p in offered)
    latched = bool(offered) and all(int(p.durability) == TRANSIENT_LOCAL for p in offered)
    return (RELIABLE if reliable else BEST_EFFORT), (TRANSIENT_LOCAL if latched else VOLATILE)


def weaker(want: Any, have: Any) -> bool:
    """Whether profile ``want`` drops a guarantee profile ``have`` asks for (then ``have`` may not match a
    publisher)."""
    w_rel, w_dur, h_rel, h_dur = (int(x) for x in (want.reliability, want.durability, have.reliability,
                                                   have.durability))
    return (w_rel != h_rel and w_rel == BEST_EFFORT) or (w_dur != h_dur and w_dur == VOLATILE)


def offered_qos(profile: Any) -> Qos:
    """A discovered publisher's profile (an rclpy ``QoSProfile``) in rosbag2's ``offered_qos_profiles`` form
    (rmw enum codes, ns durations)."""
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


class _Refusals:
    """Messages refused, by topic: ``by_topic[topic]`` = [count, a detail]; ``warn(text)`` is told of each topic's
    first."""

    def __init__(self, warn: Callable[[str], object]) -> None:
        self.by_topic: dict[str, list[Any]] = {}
        self._warn = warn

    def _count(self, topic: str, detail: Any, text: Callable[[], str]) -> list[Any]:
        seen = self.by_topic.get(topic)
        if seen is None:
            seen = self.by_topic[topic] = [0, detail]
            self._warn(text())
        seen[0] += 1
        return seen


class Malformed(_Refusals):
    """Messages on a record topic refused for not being the record (:class:`smc_control.bag_records.RecordError`):
    ``by_topic`` topic -> [count, why the first was refused]."""

    def refuse(self, topic: str, why: str) -> None:
        """Count a message of ``topic`` refused for ``why`` (never written)."""
        self._count(topic, why, lambda: f"{topic}: refused a message that is not its record ({why}); such messages "
                                        "are counted, not recorded")


class Oversized(_Refusals):
    """Messages refused for being larger than ``max_message_bytes``: ``by_topic`` topic -> [count, largest size
    (bytes)]."""

    def __init__(self, max_message_bytes: int, warn: Callable[[str], object]) -> None:
        super().__init__(warn)
        self.max_message_bytes = int(max_message_bytes)

    def refuse(self, topic: str, size: int) -> None:
        """Count a message of ``size`` bytes on ``topic`` (never written)."""
        seen = self._count(topic, size, lambda: f"{topic}: refused a message of {size} bytes (max_message_bytes = "
                                                f"{self.max_message_bytes}); such messages are counted, not recorded")
        seen[1] = max(seen[1], size)


def message_writer(write: Callable[[Connection, int, bytes], None], now: Callable[[], int], conn: Connection,
                   oversized: Oversized, convert: RecordConverter | None = None,
                   malformed: Malformed | None = None) -> Callable[[bytes], None]:
    """The callback of a topic's raw subscription: each delivered message, unless larger than
    ``max_message_bytes`` (counted in ``oversized``), written with ``write(conn, now(), bytes)``; with ``convert``
    (a record or the command: :func:`smc_control.bag_records.converter_for`) converted first, and one that is not
    its record counted in ``malformed``. A write the bag refuses (storage failed, budget reached) is dropped: the
    writer keeps why, and the node's loop stops on it."""
    limit, refuse, topic = oversized.max_message_bytes, oversized.refuse, conn.topic
    if convert is None:
        def on_message(data: bytes) -> None:
            if len(data) > limit:
                refuse(topic, len(data))
                return
            try:  # noqa: SIM105 (per message: a try costs nothing, a suppress() context an object)
                write(conn, now(), data)
            except (BagStorageError, BagBudgetError):
                pass
        return on_message
    refuse_record = (malformed or Malformed(lambda _: None)).refuse

    def on_record(data: bytes) -> None:
        t = now()
        if len(data) > limit:
            refuse(topic, len(data))
            return
        try:
            named = convert(data)
        except RecordError as err:
            refuse_record(topic, str(err))
            return
        try:  # noqa: SIM105 (as above)
            write(conn, t, named)
        except (BagStorageError, BagBudgetError):
            pass
    return on_record


def fault_records(bag: RawBagWriter, oversized: Oversized, malformed: Malformed | None = None) -> list[dict[str, Any]]:
    """What the recorder refused, as the records its faults topic gets at the close: the budget reached
    (``bag_budget_reached``), then one ``message_oversized`` per topic, then one ``record_malformed`` per topic."""
    out: list[dict[str, Any]] = []
    if bag.full is not None:
        out.append({"fault": "bag_budget_reached", "max_bag_bytes": bag.max_bytes, "bag_bytes": bag.bytes_written,
                    "messages": bag.n_written, "wall_ns": bag.full_at_ns, "text": str(bag.full)})
    for topic, (count, largest) in sorted(oversized.by_topic.items()):
        out.append({"fault": "message_oversized", "topic": topic, "refused": count, "largest_bytes": largest,
                    "max_message_bytes": oversized.max_message_bytes})
    for topic, (count, why) in sorted((malformed.by_topic if malformed else {}).items()):
        out.append({"fault": "record_malformed", "topic": topic, "refused": count, "first": why})
    return out


def summary(bag: RawBagWriter, counts: Mapping[str, int], span_s: float, wanted: set[str] | None,
            skipped: Sequence[str] | set[str], oversized: Oversized, malformed: Malformed | None = None) -> str:
    """The lines logged when the bag is closed: the counts per topic, the wanted topics never published, the
    oversized messages refused, and why the recording stopped if it did."""
    total = sum(counts.values())
    lines = [f"bag {bag.path} closed: {total} messages on {len(counts)} topics in {span_s:.1f} s"]
    lines += [f"  {t}: {n}" for t, n in sorted(counts.items())]
    if wanted is not None:
        lines += [f"  {t}: never published" for t in sorted(wanted - set(counts) - set(skipped))]
    lines += [f"  {t}: {n} oversized messages refused (largest {big} bytes > max_message_bytes = "
              f"{oversized.max_message_bytes})" for t, (n, big) in sorted(oversized.by_topic.items())]
    lines += [f"  {t}: {n} messages refused, not its record (the first: {why})"
              for t, (n, why) in sorted((malformed.by_topic if malformed else {}).items())]
    if bag.full is not None:
        lines.append(f"  recording stopped: {bag.full}")
    return "\n".join(lines)
