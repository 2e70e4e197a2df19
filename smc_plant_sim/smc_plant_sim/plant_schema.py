"""The plant node's parameters (executable ``plant``): their specs, and the plant they describe.

What ``smc run`` checks ``--param plant.NAME=VALUE`` against and what the node declares are the same specs
(:func:`plant_parameter_specs`). ``plant`` and ``param_set`` (read-only) choose the model; every field of the
plant's parameter set is a parameter with its schema's description and range. Fields that are run-time conditions
of the plant (``set_condition``: ``temperature_c``, ``load_torque_nm``, ...) can be changed while running; the
others are read-only after start (the plant precomputes from them). A condition the plant accepts but its
parameter set lacks (the SEA's ``load_torque_nm``) is a parameter of its own. ``joint_names`` (read-only): the
names the plant's joints have on ``/joint_states``, in the model's order (by default the model's own,
:func:`~smc_plant_sim.registry.plant_joints`); a controller selects its ``joints`` by these names.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from smc_msgs_py import topics
from smc_msgs_py.param_specs import LOCK_SAFETY, node_spec, schema_specs
from smc_msgs_py.schema import FieldSpec, ParameterError, ParamSet, fields_of, from_mapping
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.registry import PLANTS, plant_class, plant_joints

__all__ = ["CONDITION_CANDIDATES", "NODE_SPECS", "SAFETY_PARAMETERS", "base_params", "build_plant",
           "joint_names_spec", "plant_parameter_specs"]

CONDITION_CANDIDATES: dict[str, FieldSpec] = {
    "temperature_c": node_spec("temperature_c", 20.0, lo=-40.0, hi=150.0, unit="degC",
                               doc="winding temperature (run-time condition)"),
    "load_torque_nm": node_spec("load_torque_nm", 0.0, lo=-1.0e3, hi=1.0e3, unit="N m",
                                doc="external load torque (run-time condition)"),
}
"""Run-time conditions probed on every plant; the plant's own ``CONDITIONS`` are added to them."""

SAFETY_PARAMETERS = ("command_timeout_s", "max_command_age_s")
"""What ``lock_safety`` makes read-only (the safe input itself is the plant's ``safe_input()``, not a parameter)."""


def joint_names_spec(name: str, plant_name: str, doc: str) -> FieldSpec:
    """A read-only list of names, one per joint of the plant (default the model's own names, in its order)."""
    joints = plant_joints(plant_name)
    return node_spec(name, joints, lo=len(joints), hi=len(joints), read_only=True, doc=doc)


JOINT_NAMES_DOC = "the joints' names on /joint_states, one per joint of the model in its order"

NODE_SPECS: dict[str, FieldSpec] = {
    "plant": node_spec("plant", "egr", choices=tuple(PLANTS), read_only=True, doc="plant model"),
    "param_set": node_spec("param_set", "", read_only=True,
                           doc="named parameter set of the plant to start from ('' = its defaults)"),
    "rate_hz": node_spec("rate_hz", 1000.0, lo=1.0, hi=1.0e4, unit="Hz", read_only=True,
                         doc="rate of plant steps and /joint_states"),
    "command_timeout_s": node_spec("command_timeout_s", 0.05, lo=1.0e-3, hi=1.0, unit="s",
                                   doc="watchdog: apply the safe input when no command came for this long"),
    "max_command_age_s": node_spec("max_command_age_s", 0.005, lo=1.0e-4, hi=1.0, unit="s",
                                   doc="refuse a command answering a sample older than this at its arrival (a "
                                       "command without a stamp is 0 s old when it arrives)"),
    "lock_safety": LOCK_SAFETY,
    "diagnostics_rate_hz": node_spec("diagnostics_rate_hz", 10.0, lo=0.1, hi=1.0e3, unit="Hz",
                                     doc="rate of periodic /plant/diagnostics records"),
    "command_topic": node_spec("command_topic", topics.COMMAND_INPUT, read_only=True,
                               doc="the command input: a topic name resolved in the node's namespace (relative: "
                                   "controller/commands is the ~/commands of the controller beside it)"),
    "joint_names": joint_names_spec("joint_names", "egr", JOINT_NAMES_DOC),
    "seed": node_spec("seed", 0, lo=0, hi=2**31 - 1, read_only=True, doc="seed of the sensor noise"),
    "lockstep": node_spec("lockstep", False, read_only=True,
                          doc="deterministic sim-time mode: publish /clock and advance one period per answered "
                              "sample (docs/timing.md)"),
    "lockstep_steps": node_spec("lockstep_steps", 0, lo=0, hi=2**31 - 1, read_only=True,
                                doc="lockstep: periods to advance after the first sample, then hold (0 = no limit)"),
    "clock_period_s": node_spec("clock_period_s", 0.01, lo=1.0e-4, hi=1.0, unit="s", read_only=True,
                                doc="lockstep: publish /clock every this much sim time (at least every period; "
                                    "and at the last sample); the samples keep their exact stamps"),
}


def base_params(plant_name: str, param_set: str) -> ParamSet:
    """The plant's default parameter set, or the shipped set ``param_set`` (the class's ``param_sets``, or its
    module's ``<NAME>_PARAM_SETS``)."""
    cls = plant_class(plant_name)
    if not param_set:
        return cls.params_type()  # type: ignore[no-any-return]
    sets = dict(getattr(cls, "param_sets", None) or getattr(
        importlib.import_module(PLANTS[plant_name].partition(":")[0]), f"{plant_name.upper()}_PARAM_SETS", {}))
    if param_set not in sets:
        raise ParameterError(f"plant {plant_name}: unknown param_set {param_set!r}; accepted: {', '.join(sets)}")
    return sets[param_set]  # type: ignore[no-any-return]


def _conditions(cls: Any, base: ParamSet) -> tuple[set[str], dict[str, FieldSpec]]:
    """(fields of the parameter set that are run-time conditions, conditions that are not fields)."""
    field_names = {f.name for f in fields_of(cls.params_type)}
    candidates = dict(CONDITION_CANDIDATES)
    for name in getattr(cls, "CONDITIONS", ()):
        candidates.setdefault(name, node_spec(name, 0.0, doc="run-time condition"))
    scratch = cls(base)
    in_fields: set[str] = set()
    extra: dict[str, FieldSpec] = {}
    for name, spec in candidates.items():
        value = getattr(base, name) if name in field_names else spec.default
        try:
            scratch.set_condition(name, value)
        except (KeyError, ParameterError, NotImplementedError, ValueError):
            continue
        if name in field_names:
            in_fields.add(name)
        else:
            extra[name] = spec
    return in_fields, extra


def plant_parameter_specs(plant_name: str = "egr", param_set: str = "") -> tuple[dict[str, FieldSpec], set[str],
                                                                                 set[str]]:
    """Every parameter of a plant node: (specs by ROS name, names of schema fields, run-time condition names).

    Also what ``smc run`` checks ``--param plant.NAME=VALUE`` against before starting anything.
    """
    cls = plant_class(plant_name)
    base = base_params(plant_name, param_set)
    cond_fields, cond_extra = _conditions(cls, base)
    specs = dict(NODE_SPECS, joint_names=joint_names_spec("joint_names", plant_name, JOINT_NAMES_DOC))
    field_specs = schema_specs(cls.params_type, base=base, read_only=[
        f.name for f in fields_of(cls.params_type) if f.name not in cond_fields])
    clash = set(field_specs) & set(specs)
    if clash:
        raise ParameterError(f"plant {plant_name}: parameter names {sorted(clash)} clash with the node's own")
    specs.update(field_specs)
    specs.update(cond_extra)
    return specs, set(field_specs), cond_fields | set(cond_extra)


def build_plant(plant_name: str, param_set: str, values: Mapping[str, Any], seed: int = 0,
                batch: int | None = None) -> Plant:
    """The plant with ``values`` (schema fields over the set ``param_set``; validated as a whole, cross-field rules
    included): the node's plant, and the offline loop's (``batch``: (B,) arrays of values)."""
    cls = plant_class(plant_name)
    params = from_mapping(cls.params_type, values, base=base_params(plant_name, param_set))
    plant: Plant = cls(params, batch=batch, seed=seed)
    return plant
