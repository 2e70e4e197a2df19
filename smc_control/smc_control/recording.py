"""What the recorder node decides without ROS: the topics it records, the profiles it stores, what it refuses and
what it says at the close.

The node (:mod:`smc_control.nodes.recorder_node`) subscribes and writes; this module holds its rules in plain
values: which topics a ``topics`` parameter asks for (:func:`wanted_topics`), the policies a topic is subscribed
with (:func:`adaptive_policies`, :func:`weaker`), a discovered publisher's profile in rosbag2's
``offered_qos_profiles`` form (:func:`offered_qos`), the messages refused for their size (:class:`Oversized`),
the fault records written into the bag at the close (:func:`fault_records`) and the summary logged then
(:func:`summary`).

QoS follows rosbag2's adaptive rule: reliable if every publisher offers reliable, else best effort; transient
local if every publisher offers it, else volatile. If a later publisher offers less (best effort, volatile), the
node re-creates the subscription with the weaker policy so that it still matches. Policies are rmw's codes,
which rclpy's policy enums and rosbags' ``QosReliability``/``QosDurability`` share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosReliability

from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.recorder_schema import ALL_TOPICS, ALWAYS_RECORDED

__all__ = ["Oversized", "adaptive_policies", "fault_records", "offered_qos", "summary", "wanted_topics", "weaker"]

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


class Oversized:
    """Messages refused for being larger than ``max_message_bytes``, by topic; ``warn(text)`` is told of each
    topic's first."""

    def __init__(self, max_message_bytes: int, warn: Callable[[str], object]) -> None:
        self.max_message_bytes = int(max_message_bytes)
        self.by_topic: dict[str, list[int]] = {}
        """topic -> [count, largest size (bytes)]."""
        self._warn = warn

    def refuse(self, topic: str, size: int) -> None:
        """Count a message of ``size`` bytes on ``topic`` (never written)."""
        seen = self.by_topic.get(topic)
        if seen is None:
            self.by_topic[topic] = [1, size]
            self._warn(f"{topic}: refused a message of {size} bytes (max_message_bytes = {self.max_message_bytes}); "
                       "such messages are counted, not recorded")
        else:
            seen[0] += 1
            seen[1] = max(seen[1], size)


def fault_records(bag: RawBagWriter, oversized: Oversized) -> list[dict[str, Any]]:
    """What the recorder refused, as the records its faults topic gets at the close: the budget reached
    (``bag_budget_reached``), then one ``message_oversized`` per topic."""
    out: list[dict[str, Any]] = []
    if bag.full is not None:
        out.append({"fault": "bag_budget_reached", "max_bag_bytes": bag.max_bytes, "bag_bytes": bag.bytes_written,
                    "messages": bag.n_written, "wall_ns": bag.full_at_ns, "text": str(bag.full)})
    for topic, (count, largest) in sorted(oversized.by_topic.items()):
        out.append({"fault": "message_oversized", "topic": topic, "refused": count, "largest_bytes": largest,
                    "max_message_bytes": oversized.max_message_bytes})
    return out


def summary(bag: RawBagWriter, counts: Mapping[str, int], span_s: float, wanted: set[str] | None,
            skipped: Sequence[str] | set[str], oversized: Oversized) -> str:
    """The lines logged when the bag is closed: the counts per topic, the wanted topics never published, the
    oversized messages refused, and why the recording stopped if it did."""
    total = sum(counts.values())
    lines = [f"bag {bag.path} closed: {total} messages on {len(counts)} topics in {span_s:.1f} s"]
    lines += [f"  {t}: {n}" for t, n in sorted(counts.items())]
    if wanted is not None:
        lines += [f"  {t}: never published" for t in sorted(wanted - set(counts) - set(skipped))]
    lines += [f"  {t}: {n} oversized messages refused (largest {big} bytes > max_message_bytes = "
              f"{oversized.max_message_bytes})" for t, (n, big) in sorted(oversized.by_topic.items())]
    if bag.full is not None:
        lines.append(f"  recording stopped: {bag.full}")
    return "\n".join(lines)
