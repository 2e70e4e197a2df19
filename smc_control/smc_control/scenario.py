"""Build plants, trajectories and laws by name: the one factory the simulator, the CLI
and the ROS nodes share, so an offline run and a run through the nodes use the very
same core objects configured the same way.

Overrides are ``{name: value}`` mappings; values may be strings (command line, parsed by
the field's type) or typed values (ROS parameters). Unknown names and values out of
range raise :class:`~smc_msgs_py.schema.ParameterError` naming them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from smc_control.laws import law_class
from smc_control.laws.base import ControllerConfig, Law, LawContext
from smc_msgs_py.schema import ParameterError, ParamSet, from_mapping
from smc_plant_sim.plant_schema import base_params, build_plant
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.registry import make_trajectory, plant_class

__all__ = [
    "DEFAULT_DT_S",
    "law_defaults",
    "make_config",
    "make_law",
    "make_plant",
    "make_plant_params",
    "make_trajectory",
    "nominal_params",
]

DEFAULT_DT_S = 1.0e-3
PARAM_SET_KEY = "param_set"
NOMINAL_ATTR = "nominal_params"


def make_plant_params(plant_name: str, overrides: Mapping[str, Any] | None = None, *,
                      base: ParamSet | None = None) -> ParamSet:
    """A plant's parameter set: ``param_set=<name>`` picks a shipped set, the rest override it
    (or override ``base`` when no set is named; the class defaults without either)."""
    values = dict(overrides or {})
    if PARAM_SET_KEY in values:
        base = base_params(plant_name, str(values.pop(PARAM_SET_KEY)))
    return from_mapping(plant_class(plant_name).params_type, values, base=base)


def make_plant(name: str, overrides: Mapping[str, Any] | None = None, *, batch: int | None = None,
               seed: int = 0) -> Plant:
    """A plant by registry name with parameter overrides, built as the plant node builds it
    (:func:`smc_plant_sim.plant_schema.build_plant`).

    The plant carries its nominal parameter set as ``nominal_params``: the shipped set it
    starts from (``param_set``, or the class defaults), without the overrides. A law's model
    is built from it (:func:`make_law`), so the controller knows the nominal plant, never the
    simulated plant's conditions (temperature, load) or a deliberate mismatch.
    """
    values = dict(overrides or {})
    param_set = str(values.pop(PARAM_SET_KEY, ""))
    plant = build_plant(name, param_set, values, seed=seed, batch=batch)
    setattr(plant, NOMINAL_ATTR, base_params(name, param_set))  # Plant does not declare it (yet)
    return plant


def nominal_params(plant: Plant) -> ParamSet:
    """The nominal parameter set of ``plant`` (:func:`make_plant`'s ``nominal_params``); a plant built
    otherwise is its own nominal set."""
    nominal: ParamSet = getattr(plant, NOMINAL_ATTR, None) or plant.params
    return nominal


def make_config(plant: Plant, overrides: Mapping[str, Any] | None = None) -> ControllerConfig:
    """Shared controller settings; ``output_mode`` defaults to what the plant takes."""
    values = dict(getattr(plant, "controller_defaults", {}))
    values.update(overrides or {})
    values.setdefault("output_mode", plant.input_mode)
    return from_mapping(ControllerConfig, values)


def make_law(name: str, *, plant: Plant, config: ControllerConfig | Mapping[str, Any] | None = None,
             overrides: Mapping[str, Any] | None = None, dt_s: float = DEFAULT_DT_S,
             model_overrides: Mapping[str, Any] | None = None, batch: int | None = None) -> Law:
    """A law for ``plant``.

    The law's model is the plant's nominal parameter set (:func:`nominal_params`: the
    shipped set, without the simulated plant's temperature, load or other overrides);
    ``model_overrides`` (``model.NAME`` on the command line) change it, on top of that set.
    Output limits are the plant's input limits (converted when the law computes torque
    for a voltage plant: the controller converts through the motor model), tightened to
    ``[-output_limit, output_limit]`` when the configuration's ``output_limit`` > 0 (in the
    law's unit). The limits are in the law's context before
    the law is built: each law copies them into its kernel's parameters at construction.
    """
    cls = law_class(name)
    cfg = config if isinstance(config, ControllerConfig) else make_config(plant, config)
    model_params = make_plant_params(plant.name, model_overrides, base=nominal_params(plant))
    try:
        model = plant.nominal_model(input_mode=cfg.output_mode, params=model_params)  # type: ignore[arg-type]
    except NotImplementedError:
        model = None
    lo, hi = bounded_output_limits(law_output_limits(plant, cfg.output_mode), cfg.output_limit, cfg.output_mode)
    context = LawContext(n_joints=len(plant.controlled_joints), dt_s=dt_s, model=model, u_min=lo, u_max=hi,
                         config=cfg, joints=tuple(plant.controlled_joints))
    values = law_defaults(cls, cfg.surface)
    values.update(overrides or {})
    params = from_mapping(cls.params_type, values)
    law: Law = cls(params, context=context, batch=batch)
    return law


def law_defaults(cls: Any, surface: str) -> dict[str, Any]:
    """The gains a law starts from on ``surface`` where they differ from its ParamSet defaults."""
    return dict(getattr(cls, "surface_defaults", {}).get(surface, {}))


def bounded_output_limits(limits: tuple[float, float], output_limit: float, output_mode: str) -> tuple[float, float]:
    """``limits`` tightened to ``[-output_limit, output_limit]`` (0: unchanged); a bound beyond them is refused."""
    lo, hi = float(limits[0]), float(limits[1])
    limit = float(output_limit)
    supply = max(abs(lo), abs(hi))
    if not (math.isfinite(limit) and 0.0 <= limit <= supply):
        raise ParameterError(f"output_limit = {limit:g}: above the plant's own limit {supply:g} "
                             f"({output_mode}: the supply); accepted 0 to {supply:g}")
    if limit > 0.0:
        lo, hi = max(lo, -limit), min(hi, limit)
    return lo, hi


def law_output_limits(plant: Plant, output_mode: str) -> tuple[float, float]:
    """Limits of the law's command: the plant's input limits, or its torque capability."""
    if output_mode == plant.input_mode:
        return plant.input_limits
    torque_limits = getattr(plant, "torque_limits", None)
    if torque_limits is None:
        raise ParameterError(
            f"plant {plant.name} takes {plant.input_mode}; output_mode {output_mode!r} is not convertible"
        )
    lo, hi = torque_limits
    return float(lo), float(hi)
