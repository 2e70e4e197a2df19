"""QoS profiles of the project's topics, and why.

* Every publisher is **reliable, keep-last, volatile**. A reliable writer matches both reliable and best-effort
  readers, so any subscriber (the recorder, ``ros2 topic echo``, a test) can connect whatever it asks for.
* The loop's own readers (controller on ``/joint_states``, plant on ``/controller/commands``) are **best effort,
  depth 1**: the newest sample is the only one worth acting on, an old one is never queued behind it, and no
  acknowledgement traffic sits in the 1 kHz round trip (environment.md: p50 about 0.53 ms).
* The reference preview is read **reliable** with a few samples of depth: a lost preview would shorten the
  horizon the controller sees; a late one is still useful because every sample is stamped.
* A recorder should subscribe with :data:`RECORD` (reliable, deep): it keeps every message the writers'
  history still holds.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["LOCKSTEP_PUBLISH", "LOCKSTEP_READ", "LOCKSTEP_REFERENCE_READ", "LOOP_READ", "PUBLISH", "PUBLISH_DEPTH",
           "RECORD", "REFERENCE_READ", "SLOW_PUBLISH", "publish_profile", "reference_read"]

PUBLISH_DEPTH = 10

PUBLISH = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=PUBLISH_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Writers of the 1 kHz topics (joint states, commands, controller state)."""

SLOW_PUBLISH = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=PUBLISH_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Writers of the slow topics (reference preview, diagnostics)."""

LOOP_READ = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""Readers inside the control loop: newest sample only."""

REFERENCE_READ = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=4,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""The controller's reader of the reference preview."""

RECORD = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""A recorder's readers: reliable and deep enough for a second of 1 kHz traffic."""

LOCKSTEP_PUBLISH = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Writers of the experiment's topics in lockstep mode. A recorder's reader can match a writer some time after the
graph shows it subscribed (DDS discovery runs pairwise); a volatile writer then never sends it the first samples,
and two runs' bags differ by them. Transient local with 5 s of sim time of history hands a late reader what it
missed (the recorder's adaptive QoS asks for transient local when every writer offers it)."""


LOCKSTEP_READ = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""The loop's readers in lockstep mode (controller on ``/joint_states``, plant on the controller's commands and
state). Reliable: a lost sample or answer would stall the handshake (only one sample is ever in flight, so nothing
queues). Transient local, like the writers: discovery runs pairwise, so a reader can match its writer after the
first sample was sent; a volatile reader would never get it, the plant would wait for the answer until its
timeout and the run would start one period late."""

LOCKSTEP_REFERENCE_READ = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=REFERENCE_READ.depth,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""The reference reader in lockstep mode: transient local, so that a controller matched late still gets the first
preview (sim time stands still until the first sample is answered, so no later preview would come)."""


def reference_read(lockstep: bool) -> QoSProfile:
    """A reader profile of the reference preview: :data:`LOCKSTEP_REFERENCE_READ` in lockstep, else
    :data:`REFERENCE_READ`."""
    return LOCKSTEP_REFERENCE_READ if lockstep else REFERENCE_READ


def publish_profile(lockstep: bool, slow: bool = False) -> QoSProfile:
    """The writer profile of an experiment topic: :data:`LOCKSTEP_PUBLISH` in lockstep, else :data:`PUBLISH`
    (:data:`SLOW_PUBLISH` for the slow topics)."""
    if lockstep:
        return LOCKSTEP_PUBLISH
    return SLOW_PUBLISH if slow else PUBLISH
