"""The recorder node's parameters (executable ``recorder``), all read-only once the node runs.

- ``bag_path`` (str): the bag folder to create; it must not exist yet. Empty: ``rosbag2_<date>-<time>`` in the
  working directory, as ``ros2 bag record`` names it.
- ``topics`` (string array, :data:`TOPICS_DOC`): topics to record; ``['*']`` (the default) or empty records every
  topic discovered (hidden topics excepted). Relative names resolve in the node's namespace.
  ``/parameter_events`` is always recorded, so parameter changes are in the bag with their times; in a
  namespace, only the events of that namespace's nodes (a bench beside it on the domain does not leak into this
  bag). A string array has no :class:`~smc_msgs_py.schema.FieldSpec` kind: the node declares it itself.
- ``discovery_period_s`` (double, s): how often the graph is re-scanned, so publishers that start late are caught.
- ``queue_depth`` (int): history depth of each subscription (KEEP_LAST); 1000 is one second of a 1 kHz topic.
- ``storage`` (str): ``mcap`` (default, what Jazzy's rosbag2 writes) or ``sqlite3``.
- ``chunk_compression`` (str): ``zstd`` (default) or ``none``: the MCAP chunks' compression (docs/recording.md,
  "Bag size"). sqlite3 bags are not compressed.
- ``record_types`` (str): ``named`` (default) writes the records (``/controller/state``, ``/plant/diagnostics``,
  every ``~/input_faults``) and the command as the ``smc_msgs`` types of :mod:`smc_msgs_py.record_types`, every
  field by name in any tool that reads the bag (its schemas are in it); ``wire`` writes them as they were
  published (``std_msgs/Float64MultiArray``, the fields' names in the layout's labels), which ``ros2 bag play``
  republishes on a ROS install without an ``smc_msgs`` package (docs/recording.md, "Records in the bag").
- ``max_bag_size_bytes`` (int, bytes) and ``max_bag_duration_s`` (double, s): split the bag, as
  ``ros2 bag record --max-bag-size/--max-bag-duration`` do: a new storage file (``<bag>_1.mcap``, ...) once the
  current one holds this many bytes on disk (it passes it by at most one chunk) or spans this long; 0 (default):
  one file. ``metadata.yaml`` lists every file. MCAP only (with sqlite3 the node refuses to start).
- ``flush_period_s`` (double, s): at least this often the open MCAP chunk is closed and handed to the OS
  (sqlite3: the transaction committed), so a recorder killed with SIGKILL loses at most about this much of the
  recording; ``smc bag repair BAG`` makes such a bag readable (docs/recording.md). Default 1 s.
- ``max_bag_bytes`` (int, bytes): the bag's budget, every file of it together (default
  :data:`DEFAULT_MAX_BAG_BYTES`, 2 GiB: some 40 minutes of the default ``smc run``, which writes about 0.85 MB/s
  before compression with the records by name, 1.3 MB/s as published). Counted as each message's payload plus the
  storage's 47 bytes a message (:data:`smc_control.bags.MESSAGE_RECORD_BYTES`), before compression (a compressed
  bag's files take much less); one warning when the bag reaches :data:`NEAR_BUDGET` of it; at it the recording
  stops: the message that would pass it and every later one are not written, the bag is closed whole (summary,
  ``metadata.yaml``), the stop is recorded on the recorder's faults topic (``bag_budget_reached``) and the node
  exits with :data:`smc_control.bags.BUDGET_REACHED_EXIT` (4) after one line on stderr naming the budget.
- ``max_message_bytes`` (int, bytes): the largest message recorded, on every topic (default
  :data:`DEFAULT_MAX_MESSAGE_BYTES`, 256 KiB: the project's largest message, a ``/parameter_events`` record of a
  node's declarations, is about 10 kB; a JointState of the loop is under 200 bytes). A larger one is refused
  before it is written, and counted by topic: one warning for a topic's first, and at the close one
  ``message_oversized`` record per topic on the faults topic (count, largest size) and a line in the summary.
  So a foreign publisher of huge messages on a recorded topic cannot fill the disk.

``smc run --param recorder.NAME=VALUE`` sets :data:`RUN_PARAMETERS` (the others are the run's own).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from smc_msgs_py.param_specs import node_spec
from smc_msgs_py.schema import FieldSpec

__all__ = ["ALL_TOPICS", "ALWAYS_RECORDED", "DEFAULT_MAX_BAG_BYTES", "DEFAULT_MAX_MESSAGE_BYTES",
           "MAX_BAG_BYTES_RANGE", "MAX_MESSAGE_BYTES_RANGE", "NEAR_BUDGET", "PARAMETER_EVENTS", "RECORD_TYPES",
           "RUN_PARAMETERS",
           "TOPICS_DOC", "recorder_node_specs", "recorder_parameter_specs", "writer_options"]

DEFAULT_MAX_BAG_BYTES = 2 * 1024**3
MAX_BAG_BYTES_RANGE = (64 * 1024, 2**50)
DEFAULT_MAX_MESSAGE_BYTES = 256 * 1024
MAX_MESSAGE_BYTES_RANGE = (1024, 2**31 - 1)
NEAR_BUDGET = 0.9
"""Share of ``max_bag_bytes`` at which the recorder warns (once)."""

PARAMETER_EVENTS = "/parameter_events"
ALL_TOPICS = "*"
"""The ``topics`` default: every topic discovered."""
ALWAYS_RECORDED = (PARAMETER_EVENTS,)
TOPICS_DOC = (f"topics to record (relative names resolve in the node's namespace); [{ALL_TOPICS!r}] or empty = "
              "every topic discovered")

RUN_PARAMETERS = ("max_bag_bytes", "max_message_bytes", "chunk_compression", "max_bag_size_bytes",
                  "max_bag_duration_s", "record_types")
RECORD_TYPES = ("named", "wire")
"""``record_types``: the records and the command as named ``smc_msgs`` types, or as published."""


def recorder_node_specs() -> dict[str, FieldSpec]:
    """Every parameter of the recorder node but ``topics`` (a string array), by ROS name; all read-only."""
    specs = [
        node_spec("bag_path", "", read_only=True,
                  doc="bag folder to create (must not exist; '' = rosbag2_<date>-<time>)"),
        node_spec("discovery_period_s", 0.25, lo=0.01, hi=60.0, unit="s", read_only=True,
                  doc="graph re-scan period"),
        node_spec("queue_depth", 1000, lo=1, hi=100000, unit="messages", read_only=True,
                  doc="KEEP_LAST depth of each subscription"),
        node_spec("storage", "mcap", choices=("mcap", "sqlite3"), read_only=True, doc="bag storage plugin"),
        node_spec("chunk_compression", "zstd", choices=("zstd", "none"), read_only=True,
                  doc="MCAP chunk compression (sqlite3 bags are not compressed)"),
        node_spec("record_types", RECORD_TYPES[0], choices=RECORD_TYPES, read_only=True,
                  doc="records and command in the bag: named smc_msgs types, or as published (Float64MultiArray)"),
        node_spec("max_bag_size_bytes", 0, lo=0, hi=MAX_BAG_BYTES_RANGE[1], unit="bytes", read_only=True,
                  doc="split: a new storage file once the current one holds this much on disk (0 = one file)"),
        node_spec("max_bag_duration_s", 0.0, lo=0.0, hi=1.0e9, unit="s", read_only=True,
                  doc="split: a new storage file once the current one spans this long (0 = one file)"),
        node_spec("flush_period_s", 1.0, lo=0.05, hi=3600.0, unit="s", read_only=True,
                  doc="close the open chunk at least this often: bounds the loss on SIGKILL"),
        node_spec("max_bag_bytes", DEFAULT_MAX_BAG_BYTES, lo=MAX_BAG_BYTES_RANGE[0], hi=MAX_BAG_BYTES_RANGE[1],
                  unit="bytes", read_only=True,
                  doc="the bag's budget: warned at 90 %, recording stopped and the bag closed at it"),
        node_spec("max_message_bytes", DEFAULT_MAX_MESSAGE_BYTES, lo=MAX_MESSAGE_BYTES_RANGE[0],
                  hi=MAX_MESSAGE_BYTES_RANGE[1], unit="bytes", read_only=True,
                  doc="largest message recorded (every topic): a larger one is refused and counted"),
    ]
    return {s.name: s for s in specs}


def recorder_parameter_specs() -> dict[str, FieldSpec]:
    """The recorder's parameters ``smc run --param recorder.NAME=VALUE`` sets (the others are the run's own)."""
    specs = recorder_node_specs()
    return {name: specs[name] for name in RUN_PARAMETERS}


def writer_options(values: Mapping[str, Any]) -> dict[str, Any]:
    """The :class:`~smc_control.bag_writer.RawBagWriter` keywords the node's parameter values give (not the path
    nor the budget's warning)."""
    return {"storage": str(values["storage"]), "max_bytes": int(values["max_bag_bytes"]),
            "near_fraction": NEAR_BUDGET, "compression": str(values["chunk_compression"]),
            "max_file_bytes": int(values["max_bag_size_bytes"]),
            "max_file_duration_s": float(values["max_bag_duration_s"])}
