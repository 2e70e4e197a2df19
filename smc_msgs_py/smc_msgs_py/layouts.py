"""What each index of the project's ``std_msgs/Float64MultiArray`` messages means.

Three kinds of layout, all documented here and decoded by :mod:`smc_msgs_py.conversions`:

**Commands** (``/controller/commands``): ``data`` holds one value per plant input, in the plant's input unit;
``layout.dim`` has one dimension whose ``label`` names that unit (``"volts"`` or ``"newton_metres"``,
:data:`COMMAND_UNIT_LABELS`), ``size`` = number of inputs, ``stride`` = size. A plant refuses a command whose label
is not its own unit. The project's controller adds a second dimension that names the sample its command answers:
``label`` = :data:`COMMAND_STAMP_PREFIX` + the sample's ``/joint_states`` stamp in integer ns (19 digits, zero
padded: ``stamp_ns=1734567890123456789``), ``size`` = ``stride`` = 1 (the layout stays a valid M x 1 array, and
``data`` stays exactly one value per input, as a ros2_control forward command controller reads it). The plant
refuses a command that answers a sample older than its ``max_command_age_s``; a command without that dimension
(``ros2 topic pub``, rqt) ages from its arrival.

**Records** (``/controller/state``, ``/plant/diagnostics``): named fields laid end to end. Each ``layout.dim``
entry is one field: ``label`` = the field name, ``size`` = its number of components, ``stride`` = the field's
offset into ``data`` (a documented use of ``stride``: the array is a record, not a tensor). ``data_offset`` is 0.
Fields are fixed for a run, except the law's gains, which come last and follow the law in force (decode each
message by its own layout; a reader that takes the first message's labels, such as ``smc_control.bags``, is right
for every field before the gains). Booleans are 0.0/1.0; "none yet" is NaN.

**Reference preview** (``/reference``): a 3-D array of samples ahead of time,
``data[PREVIEW_HEADER_SIZE + (i * J + j) * D + k]`` = the k-th derivative (rad/s^k) of controlled joint j at
experiment time ``t_first_s + i * dt_s``; dims are (``"samples"``, N), (``"joints"``, J), (``"derivatives"``, D)
with row-major strides. ``data_offset`` = :data:`PREVIEW_HEADER_SIZE`: the first values of ``data`` are a header,
:data:`PREVIEW_HEADER` = (origin_sec, origin_nanosec, t_first_s, dt_s): the experiment's time origin as a ROS
time (two exact integers) and the experiment time (s) of sample 0 and the sample period (s).

Experiment time: t_s = (ROS stamp - origin); the origin is chosen by the reference node (see
``smc_plant_sim.nodes.reference_node`` and ``docs/runtime.md``). Nothing here imports ROS.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = [
    "COMMAND_STAMP_DIGITS",
    "COMMAND_STAMP_PREFIX",
    "COMMAND_UNIT_LABELS",
    "CONTROLLER_STATE_FIELDS",
    "DIAGNOSTIC_EVENTS",
    "GAIN_PREFIX",
    "PLANT_DIAGNOSTICS_FIELDS",
    "PREVIEW_DIM_LABELS",
    "PREVIEW_HEADER",
    "PREVIEW_HEADER_SIZE",
    "UNIT_LABEL_MODES",
    "Field",
    "RecordLayout",
    "controller_state_layout",
    "plant_diagnostics_layout",
]

COMMAND_UNIT_LABELS: dict[str, str] = {"voltage": "volts", "torque": "newton_metres"}
"""Plant input mode -> the label a command's dimension carries."""
UNIT_LABEL_MODES: dict[str, str] = {label: mode for mode, label in COMMAND_UNIT_LABELS.items()}
COMMAND_STAMP_PREFIX = "stamp_ns="
"""A command's second dimension is labelled with this and the stamp (ns) of the sample the command answers."""
COMMAND_STAMP_DIGITS = 19
"""Digits of that stamp, zero padded (a fixed width: the label's bytes keep their place in the wire form)."""

PREVIEW_HEADER: tuple[str, ...] = ("origin_sec", "origin_nanosec", "t_first_s", "dt_s")
PREVIEW_HEADER_SIZE = len(PREVIEW_HEADER)
PREVIEW_DIM_LABELS: tuple[str, str, str] = ("samples", "joints", "derivatives")

GAIN_PREFIX = "gain:"
"""Record fields named ``gain:<name>`` carry a law's reported gains, one component per controlled joint."""

DIAGNOSTIC_EVENTS: dict[str, int] = {"periodic": 0, "watchdog_tripped": 1, "commands_resumed": 2,
                                     "foreign_source": 3}
"""Values of the ``event`` field of ``/plant/diagnostics``."""


@dataclass(frozen=True)
class Field:
    """One named field of a record: ``size`` components in ``unit``."""

    name: str
    size: int
    unit: str = ""
    doc: str = ""


class RecordLayout:
    """Named fields laid end to end in one ``Float64MultiArray``.

    ``offsets[name]`` is where a field starts in ``data``; ``size`` is the record's length.
    """

    def __init__(self, fields: Iterable[Field]) -> None:
        self.fields: tuple[Field, ...] = tuple(fields)
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"record fields must be unique: {names}")
        self.offsets: dict[str, int] = {}
        self.sizes: dict[str, int] = {}
        offset = 0
        for f in self.fields:
            if f.size < 0:
                raise ValueError(f"field {f.name}: size {f.size} < 0")
            self.offsets[f.name] = offset
            self.sizes[f.name] = f.size
            offset += f.size
        self.size = offset

    def dims(self) -> list[tuple[str, int, int]]:
        """The layout as (label, size, stride = offset) triples, one per field."""
        return [(f.name, f.size, self.offsets[f.name]) for f in self.fields]

    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def slice(self, name: str) -> slice:
        start = self.offsets[name]
        return slice(start, start + self.sizes[name])

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"no field {name!r}; fields: {', '.join(self.names())}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RecordLayout) and self.fields == other.fields

    def __hash__(self) -> int:
        return hash(self.fields)


CONTROLLER_STATE_FIELDS: tuple[tuple[str, str, str, str], ...] = (
    # name, size ("1", "J" controlled joints, "M" plant inputs), unit, meaning
    ("stamp_s", "1", "s", "header stamp of the /joint_states sample stepped on (ROS time, Unix epoch)"),
    ("t_s", "1", "s", "experiment time of that sample: stamp - origin (negative during the pre-roll)"),
    ("dt_s", "1", "s", "period the law was stepped with: difference of consecutive sample stamps"),
    ("law_index", "1", "", "index of the law in force in smc_control.laws.LAWS (declaration order)"),
    ("law_switches", "1", "", "how many times the law or its configuration was replaced since start"),
    ("reference_ok", "1", "", "1 if the preview covered t_s, 0 if the reference was held (stale preview)"),
    ("position_rad", "J", "rad", "measured position of each controlled joint"),
    ("reference_rad", "J", "rad", "reference at t_s"),
    ("reference_rate_rad_s", "J", "rad/s", "first derivative of the reference at t_s"),
    ("velocity_estimate_rad_s", "J", "rad/s", "differentiator estimate of the joint velocity"),
    ("sliding", "J", "rad or rad/s", "sliding variable s (s1: rad, s2: rad/s)"),
    ("sliding_rate", "J", "rad/s or rad/s^2", "its derivative estimate ds/dt"),
    ("law_command", "J", "V or N m", "the law's saturated command, in the law's output_mode"),
    ("saturated", "J", "", "1 if the law's command was clipped to the output limits"),
    ("command", "M", "V or N m", "the command published on /controller/commands, in the plant's input unit"),
)
"""The fixed fields of ``/controller/state``, followed by ``gain:<name>`` fields (size J) of the law in force."""


def controller_state_layout(n_joints: int, n_inputs: int, gain_names: Sequence[str] = ()) -> RecordLayout:
    """The ``/controller/state`` record for J = ``n_joints`` controlled joints and M = ``n_inputs`` inputs."""
    sizes = {"1": 1, "J": n_joints, "M": n_inputs}
    fields = [Field(name, sizes[size], unit, doc) for name, size, unit, doc in CONTROLLER_STATE_FIELDS]
    fields += [Field(GAIN_PREFIX + g, n_joints, "", "gain reported by the law") for g in gain_names]
    return RecordLayout(fields)


PLANT_DIAGNOSTICS_FIELDS: tuple[tuple[str, str, str, str], ...] = (
    ("stamp_s", "1", "s", "the plant sample time the record describes (ROS time, Unix epoch)"),
    ("event", "1", "", "0 periodic, 1 watchdog tripped at this sample, 2 commands resumed, 3 a second command "
                       "source appeared (DIAGNOSTIC_EVENTS)"),
    ("watchdog_active", "1", "", "1 while the safe input is applied for lack of commands"),
    ("command_age_s", "1", "s", "time since the last accepted command (NaN before the first)"),
    ("command_timeout_s", "1", "s", "the watchdog's timeout"),
    ("steps", "1", "", "plant steps published since start"),
    ("steps_commanded", "1", "", "steps since the first accepted command"),
    ("steps_without_fresh_command", "1", "", "of those, steps for which no new command arrived in the period"),
    ("share_without_fresh_command", "1", "", "steps_without_fresh_command / steps_commanded (NaN before)"),
    ("commands_accepted", "1", "", "commands accepted since start"),
    ("commands_rejected", "1", "", "commands refused (wrong unit label, size, non-finite values, a stamp ahead of "
                                   "the plant's clock)"),
    ("commands_stale", "1", "", "well-formed commands refused because the sample they answer is older than "
                                "max_command_age_s at their arrival"),
    ("commands_superseded", "1", "", "commands that arrived and were replaced by a newer one before the plant's next "
                                     "tick (only the latest is read at a tick)"),
    ("max_command_age_s", "1", "s", "the oldest sample a command may answer (at its arrival) to be applied"),
    ("window_max_command_age_s", "1", "s", "oldest sample (at arrival) an accepted command answered since the "
                                           "previous periodic record; a plain command's age is 0 at its arrival "
                                           "(NaN: none accepted)"),
    ("mean_rate_hz", "1", "Hz", "mean step rate since the first step"),
    ("window_rate_hz", "1", "Hz", "step rate since the previous periodic record"),
    ("window_max_period_s", "1", "s", "longest time between two of the plant's own ticks since the previous "
                                      "periodic record"),
    ("ticks_missed", "1", "", "periods of the plant's clock that passed with no tick since start (its clock fell "
                              "more than 10 periods behind and resumed at the current phase: the plant integrated "
                              "across them, no sample was published)"),
    ("ticks_caught_up", "1", "", "ticks since start that ran a period or more after they were due (each as soon as "
                                 "possible after the one before, so the mean rate holds)"),
    ("applied_input", "M", "V or N m", "the input applied over the last step (the safe input when tripped)"),
    ("command_sources", "1", "", "publishers on the command input (more than 1: a fault, the safe input is applied)"),
)
"""The fields of ``/plant/diagnostics``; M = number of plant inputs."""


def plant_diagnostics_layout(n_inputs: int) -> RecordLayout:
    sizes = {"1": 1, "M": n_inputs}
    return RecordLayout(Field(name, sizes[size], unit, doc) for name, size, unit, doc in PLANT_DIAGNOSTICS_FIELDS)
