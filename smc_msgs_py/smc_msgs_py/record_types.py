"""The project's records as named ROS 2 message types, as the recorder writes them into a bag.

On the wire the records (``/controller/state``, ``/plant/diagnostics``, every node's ``~/input_faults``) are
``std_msgs/Float64MultiArray`` whose layout names the fields (:mod:`smc_msgs_py.layouts`), and the command is a
plain ``Float64MultiArray`` (the ros2_control convention). In a bag, where a user's tool (``ros2 bag``, Foxglove,
PlotJuggler, the ``mcap`` readers) should show every field by name, the recorder writes them as the message types
of a package ``smc_msgs`` whose ``.msg`` definitions are made here from the layouts' field tables (one source:
a field added to a layout is in the type too), and embeds the definitions in the bag (the MCAP schema records).
Nothing here serializes (``smc_control.bag_records`` does, with ``rosbags``); no ROS import.

The types (``python -m smc_msgs_py.record_types DIR`` writes their ``.msg`` files, for an interface package):

- ``smc_msgs/msg/ControllerState``: ``header.stamp`` is the ``/joint_states`` sample the step stepped on (the
  record's ``stamp_s``), then every other field of :data:`~smc_msgs_py.layouts.CONTROLLER_STATE_FIELDS` by name
  in its order (a field of one value ``float64``, one per joint or input ``float64[]``), then ``gains``: one
  ``smc_msgs/msg/Gain`` (``name``, one ``value`` per controlled joint) per ``gain:<name>`` field of the law in
  force (the gains follow the law, so they are name-value pairs, as ``diagnostic_msgs/KeyValue`` are).
- ``smc_msgs/msg/PlantDiagnostics``: ``header.stamp`` from ``stamp_s``, then the other fields of
  :data:`~smc_msgs_py.layouts.PLANT_DIAGNOSTICS_FIELDS`.
- ``smc_msgs/msg/InputFaults``: ``header.stamp`` from ``stamp_s``, ``total``, and ``faults``: one
  ``smc_msgs/msg/FaultCount`` (``reason``, ``count``) per reason the node counts (each node has its own).
- ``smc_msgs/msg/Command``: the command as it came (``layout`` and ``data``, exactly the ``Float64MultiArray``'s,
  so ``data[i]`` is one value per input as before), with ``header.stamp`` the sample it answers (the
  ``stamp_ns=...`` label of the project's commands; zero for a command without one, as ``ros2 topic pub`` sends).

Values stay float64 as on the wire: "none yet" is NaN, booleans 0.0/1.0, counts whole numbers.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from smc_msgs_py.layouts import CONTROLLER_STATE_FIELDS, PLANT_DIAGNOSTICS_FIELDS

__all__ = [
    "COMMAND_TYPE",
    "CONTROLLER_STATE_TYPE",
    "FAULT_COUNT_TYPE",
    "GAIN_TYPE",
    "INPUT_FAULTS_TYPE",
    "PACKAGE",
    "PLANT_DIAGNOSTICS_TYPE",
    "RECORD_TYPES",
    "STAMP_FIELD",
    "msg_definitions",
    "record_type_of_topic",
    "scalar_fields",
]

PACKAGE = "smc_msgs"
CONTROLLER_STATE_TYPE = f"{PACKAGE}/msg/ControllerState"
PLANT_DIAGNOSTICS_TYPE = f"{PACKAGE}/msg/PlantDiagnostics"
INPUT_FAULTS_TYPE = f"{PACKAGE}/msg/InputFaults"
COMMAND_TYPE = f"{PACKAGE}/msg/Command"
GAIN_TYPE = f"{PACKAGE}/msg/Gain"
FAULT_COUNT_TYPE = f"{PACKAGE}/msg/FaultCount"

STAMP_FIELD = "stamp_s"
"""The record field that becomes ``header.stamp`` (float s -> sec, nanosec; the float resolves about 0.24 us)."""

RECORD_TYPES: dict[str, str] = {
    "controller/state": CONTROLLER_STATE_TYPE,
    "plant/diagnostics": PLANT_DIAGNOSTICS_TYPE,
    "input_faults": INPUT_FAULTS_TYPE,
    "controller/commands": COMMAND_TYPE,
}
"""The end of a ``Float64MultiArray`` topic's name -> the type it is recorded as (in any namespace)."""


def record_type_of_topic(topic: str) -> str | None:
    """The type a ``Float64MultiArray`` topic is recorded as (None: as it is): by the end of its name."""
    for tail, msgtype in RECORD_TYPES.items():
        if topic == "/" + tail or topic.endswith("/" + tail):
            return msgtype
    return None


def scalar_fields(table: Sequence[tuple[str, str, str, str]]) -> dict[str, bool]:
    """A layout table's fields in order, except ``stamp_s``, each with whether it is one value (``float64``)."""
    return {name: size == "1" for name, size, _, _ in table if name != STAMP_FIELD}


def _comment(unit: str, doc: str, size: str) -> str:
    per = {"J": "one per controlled joint", "M": "one per plant input"}.get(size)
    parts = [f"[{unit}]" if unit else "", doc, f"({per})" if per else ""]
    return " ".join(p for p in parts if p)


def _record_msg(title: str, table: Sequence[tuple[str, str, str, str]], stamp_doc: str) -> str:
    lines = [f"# {title}", "", f"# stamp: {stamp_doc}", "std_msgs/Header header", ""]
    for name, size, unit, doc in table:
        if name == STAMP_FIELD:
            continue
        lines.append(f"{'float64' if size == '1' else 'float64[]'} {name}  # {_comment(unit, doc, size)}")
    return "\n".join(lines) + "\n"


def msg_definitions() -> dict[str, str]:
    """Every ``smc_msgs`` type (``pkg/msg/Name``) -> its ``.msg`` text, comments included."""
    state = _record_msg(
        "One step of the controller (/controller/state); J controlled joints, M plant inputs.",
        CONTROLLER_STATE_FIELDS,
        "the /joint_states sample stepped on: the sample this step's command answers (ROS time)")
    state += "\n# the gains the law in force reports, by name\nsmc_msgs/Gain[] gains\n"
    diagnostics = _record_msg(
        "The plant's watchdog and command freshness (/plant/diagnostics); M plant inputs.",
        PLANT_DIAGNOSTICS_FIELDS, "the plant sample time the record describes (ROS time)")
    faults = ("# A node's refused and clamped inputs (~/input_faults), counted by reason since start.\n\n"
              "# stamp: the node's clock when the counts were taken\nstd_msgs/Header header\n\n"
              "float64 total  # every fault so far\nsmc_msgs/FaultCount[] faults  # one per reason the node counts\n")
    command = ("# A command as the controller published it (a std_msgs/Float64MultiArray on the wire), with the\n"
               "# sample it answers.\n\n"
               "# stamp: the /joint_states sample the command answers; zero when the command names none\n"
               "std_msgs/Header header\n\n"
               "std_msgs/MultiArrayLayout layout  # as published: dim[0] names the unit\n"
               "float64[] data  # one value per plant input, in the plant's input unit\n")
    return {
        CONTROLLER_STATE_TYPE: state,
        PLANT_DIAGNOSTICS_TYPE: diagnostics,
        INPUT_FAULTS_TYPE: faults,
        COMMAND_TYPE: command,
        GAIN_TYPE: "# A gain a law reports: its name and one value per controlled joint.\n"
                   "string name\nfloat64[] value\n",
        FAULT_COUNT_TYPE: "# How many inputs a node refused or clamped for one reason (kind:reason).\n"
                          "string reason\nfloat64 count\n",
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m smc_msgs_py.record_types DIR``: write every type's ``.msg`` file into ``DIR`` (an interface
    package's ``msg/`` folder)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m smc_msgs_py.record_types DIR", file=sys.stderr)
        return 2
    folder = Path(args[0])
    folder.mkdir(parents=True, exist_ok=True)
    for msgtype, text in msg_definitions().items():
        (folder / f"{msgtype.rsplit('/', 1)[1]}.msg").write_text(text, "utf8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
