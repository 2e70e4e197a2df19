"""The controller node's parameters (executable ``controller``): their specs, and the law they describe.

``plant``/``param_set`` (read-only: the nominal model and limits come from this plant's parameter set), ``law``
(every registered law that imports), the shared settings of :class:`~smc_control.laws.base.ControllerConfig`
(``surface``, ``lambda_per_s``, ``output_mode``, ``diff_order``, ``diff_lipschitz``, ``transfer_tau_s``,
``output_limit``), ``lock_safety`` (start-up only: :data:`SAFETY_PARAMETERS` become read-only), the stamp rules,
the gains of EVERY law under its name (``super_twisting.k1``, ``twisting.r1``, ...), so a law can be prepared
before switching to it, and the law's nominal model as ``model.NAME`` (read-only: every field of the plant's
parameter set, by default the ``param_set``'s values; the controller builds its model from them, so a model
mismatch is ``controller.model.resistance_ohm=...``). ``joints`` (read-only): the names on ``/joint_states`` of
the plant's joints, one per joint of the model in its order (by default the model's own names; the SEA's law reads
its motor joint too), selected by name from any sample, as a ros2_control controller's ``joints``; and
``joint_state_max_joints`` (read-only), the most joints a sample may name (the controller's own among them),
which bounds the size of a sample read at all. ``smc run`` and the offline tools check ``controller.NAME=VALUE``
against the same specs (:mod:`smc_control.parameters`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from smc_control.laws import LAWS, law_class
from smc_control.laws.base import ControllerConfig, Law
from smc_control.simulator import DEFAULT_DT_S, law_defaults, make_law, make_plant
from smc_msgs_py.param_specs import LOCK_SAFETY, node_spec, schema_specs
from smc_msgs_py.schema import FieldSpec, ParameterError, fields_of, from_mapping
from smc_plant_sim.plant_schema import base_params, joint_names_spec
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.registry import PLANTS, plant_class

__all__ = ["CONFIG_FIELDS", "DEFAULT_JOINT_STATE_MAX_JOINTS", "MODEL_PREFIX", "SAFETY_PARAMETERS", "STAMP_RULES",
           "available_laws", "build_law", "controller_parameter_specs", "node_specs"]

CONFIG_FIELDS = tuple(f.name for f in fields_of(ControllerConfig))

STAMP_RULES = ("gap_reset_s", "stamp_tolerance_s")

MODEL_PREFIX = "model"
"""The controller's nominal model parameters are ``model.NAME``, NAME a field of the plant's parameter set."""


def available_laws() -> dict[str, Any]:
    """Law classes of the registry that import (a law whose module is missing, or a plugin refused at load, is left
    out: said once on stderr; using its name gives the reason)."""
    out: dict[str, Any] = {}
    for name in LAWS:
        try:
            out[name] = law_class(name)
        except (ImportError, AttributeError):
            continue
        except ParameterError as err:
            if name not in _REFUSED:
                _REFUSED.add(name)
                print(f"smc: {err}; left out", file=sys.stderr)
    return out


_REFUSED: set[str] = set()


DEFAULT_JOINT_STATE_MAX_JOINTS = 128
"""The most joints a ``/joint_states`` sample may name by default: a robot's joint_state_broadcaster with every
joint of a dual-arm robot with hands (about 60) fits with room; a user with more sets ``joint_state_max_joints``."""

SAFETY_PARAMETERS = ("law", "output_limit")
"""What ``lock_safety`` (start-up only) makes read-only: which law drives the plant, and its output bound."""


def node_specs(laws: Sequence[str]) -> dict[str, FieldSpec]:
    return {
        "plant": node_spec("plant", "egr", choices=tuple(PLANTS), read_only=True, doc="plant the law is for"),
        "param_set": node_spec("param_set", "", read_only=True,
                               doc="named parameter set of the plant's nominal model ('' = its defaults)"),
        "law": node_spec("law", "super_twisting" if "super_twisting" in laws else laws[0], choices=tuple(laws),
                         doc="control law"),
        "lock_safety": LOCK_SAFETY,
        "period_s": node_spec("period_s", DEFAULT_DT_S, lo=1.0e-5, hi=1.0, unit="s", read_only=True,
                              doc="nominal control period given to the law (the plant's 1/rate_hz)"),
        "gap_reset_s": node_spec("gap_reset_s", 0.5, lo=1.0e-3, hi=60.0, unit="s",
                                 doc="a pause in /joint_states longer than this resets the law (plant restarted)"),
        "stamp_tolerance_s": node_spec("stamp_tolerance_s", 1.0, lo=0.0, hi=1.0e6, unit="s",
                                       doc="refuse /joint_states stamped further than this from the node's clock "
                                           "(0 = no check)"),
        "joint_state_max_joints": node_spec(
            "joint_state_max_joints", DEFAULT_JOINT_STATE_MAX_JOINTS, lo=1, hi=100_000, unit="joints", read_only=True,
            doc="the most joints a /joint_states sample may name, the controller's among them (a larger sample is "
                "refused unread: joint_states:oversized)"),
        "managed": node_spec("managed", False, read_only=True,
                             doc="start as an inactive lifecycle node that ros2 lifecycle set configures and "
                                 "activates, as ros2_control drives its controllers (inactive: no command, the "
                                 "plant's watchdog holds its safe input); false: active from the start"),
        "lockstep": node_spec("lockstep", False, read_only=True,
                              doc="deterministic sim-time mode: sim time, reliable loop reader, every sample answered "
                                  "once a preview covers it (docs/timing.md)"),
    }


def controller_parameter_specs(plant_name: str | None = None, surface: str | None = None,
                               param_set: str = "") -> tuple[dict[str, FieldSpec], dict[str, Any]]:
    """(every parameter of the controller node by ROS name, the law classes offered).

    Also what ``smc run`` checks ``--param controller.NAME=VALUE`` against. With a plant
    (and a surface) the defaults are the ones the offline simulator uses for them: the
    plant's ``controller_defaults`` and input unit for the shared settings, each law's
    ``surface_defaults`` for its gains (one source of defaults for both paths). The nominal
    model's ``model.NAME`` default to the plant's (default ``egr``) set ``param_set``.
    """
    laws = available_laws()
    specs = node_specs(tuple(laws))
    base_cfg = None
    if plant_name is not None:
        cls = plant_class(plant_name)
        values = dict(getattr(cls, "controller_defaults", {}))
        if surface is not None:
            values["surface"] = surface
        values["output_mode"] = make_plant(plant_name).input_mode
        base_cfg = from_mapping(ControllerConfig, values)
    specs.update(schema_specs(ControllerConfig, base=base_cfg))
    surf = base_cfg.surface if base_cfg is not None else ControllerConfig().surface
    for name, law_cls in laws.items():
        preset = law_defaults(law_cls, surf)
        base = from_mapping(law_cls.params_type, preset) if preset else None
        specs.update(schema_specs(law_cls.params_type, prefix=name, base=base))
    model_plant = plant_name or str(specs["plant"].default)
    specs["joints"] = joint_names_spec("joints", model_plant, "the plant's joints by name on /joint_states, one per "
                                       "joint of the model in its order (selected among any others)")
    specs.update(schema_specs(plant_class(model_plant).params_type, prefix=MODEL_PREFIX,
                              base=base_params(model_plant, param_set), read_only=True))
    return specs, laws


def build_law(values: dict[str, Any], plant: Plant, laws: dict[str, Any], period_s: float) -> Law:
    """The law the values describe, its nominal model built from the ``model.NAME`` values (ParameterError
    naming what is wrong)."""
    name = str(values["law"])
    if name not in laws:
        raise ParameterError(f"unknown law {name!r}; accepted: {', '.join(laws)}")
    cfg = from_mapping(ControllerConfig, {k: values[k] for k in CONFIG_FIELDS})
    gains = {f.name: values[f"{name}.{f.name}"] for f in fields_of(laws[name].params_type)}
    model = {f.name: values[f"{MODEL_PREFIX}.{f.name}"] for f in fields_of(plant_class(plant.name).params_type)}
    return make_law(name, plant=plant, config=cfg, overrides=gains, dt_s=period_s, model_overrides=model)
