"""The parameters of an experiment, one name each: ``NODE.NAME``, as the node declares it.

NODE is ``controller``, ``plant`` or ``reference`` (and ``recorder`` for ``smc run``); NAME is exactly the ROS
parameter of that node (``controller.super_twisting.k1``, ``controller.diff_lipschitz``,
``controller.model.resistance_ohm``, ``plant.temperature_c``, ``reference.horizon_s``). A NAME without its node
is taken when exactly one node of the experiment declares it. Every command reaches the parameters through this
module: ``smc sim --param`` and ``--grid``, ``--params-file`` sections, ``smc campaign --vary``, ``smc tune``'s
search space and best.yaml, ``smc report``'s command lines, and ``smc run``'s checks before anything starts.

:func:`experiment_specs` gives the specs the nodes declare (the schema modules'), :func:`resolve` turns a name
into (node, ROS name), :func:`checked` parses and checks a value against its spec (once), and :func:`with_values`
and :func:`scenario_values` map the values the offline loop simulates to and from a
:class:`~smc_control.simulator.Scenario` (the core objects are then built by :mod:`smc_control.simulator`, which
the nodes' build functions use too). No rclpy here.
"""

from __future__ import annotations

import difflib
import functools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from smc_control.controller_schema import CONFIG_FIELDS, controller_parameter_specs
from smc_control.simulator import Scenario
from smc_msgs_py import topics
from smc_msgs_py.param_specs import check_value, parse_text
from smc_msgs_py.schema import FieldSpec, ParameterError
from smc_plant_sim import plant_schema, reference_schema

__all__ = ["BATCH_FIELDS", "NODES", "OFFLINE_FIELDS", "Specs", "batch_axis", "checked", "experiment_specs",
           "file_values", "offline_scenario", "resolve", "scenario_key", "scenario_values",
           "split_item", "with_values"]

CONTROLLER, PLANT, REFERENCE = topics.CONTROLLER_NODE, topics.PLANT_NODE, topics.REFERENCE_NODE
NODES = (PLANT, CONTROLLER, REFERENCE)
"""The nodes whose parameters the offline tools know."""

Specs = Mapping[str, Mapping[str, FieldSpec]]
"""Node -> ROS name -> spec."""

OFFLINE_FIELDS = ("plant_params", "law_params", "config", "model_params", "trajectory_params")
"""The fields of a :class:`~smc_control.simulator.Scenario` that hold parameter values."""

_OLD_SCOPES = {"law": None, "config": CONTROLLER, "model": CONTROLLER, "trajectory": REFERENCE}
"""Scopes the offline tools once took, for the refusal that names the new spelling."""


def experiment_specs(plant: str, trajectory: str, *, surface: str | None = None, param_set: str = "",
                     model_set: str | None = None) -> dict[str, dict[str, FieldSpec]]:
    """Every parameter the plant, controller and reference nodes of an experiment declare, by node and name
    (the specs the nodes declare themselves; ``param_set`` is the plant's, ``model_set`` the controller's nominal
    set, by default the plant's). The inner mappings are shared between calls: do not change them."""
    return dict(_specs(plant, trajectory, surface, param_set, param_set if model_set is None else model_set))


@functools.cache
def _specs(plant: str, trajectory: str, surface: str | None, param_set: str,
           model_set: str) -> dict[str, dict[str, FieldSpec]]:
    return {
        PLANT: plant_schema.plant_parameter_specs(plant, param_set)[0],
        CONTROLLER: controller_parameter_specs(plant, surface, model_set)[0],
        REFERENCE: reference_schema.reference_parameter_specs(trajectory)[0],
    }


def resolve(specs: Specs, name: str, option: str = "--param", law: str | None = None) -> tuple[str, str]:
    """(node, ROS name) of ``name``: ``NODE.NAME``, or a NAME exactly one node declares. ParameterError (one line)
    for an unknown name, a NAME several nodes declare (listing the qualified names) and an old scoped spelling
    (naming the new one; ``law`` gives the law's gains their names)."""
    node, dot, rest = name.partition(".")
    if dot and node in specs:
        if rest in specs[node]:
            return node, rest
        new = _new_spelling(specs, rest, law, node)
        raise ParameterError(f"{option} {name}: {node} has no parameter {rest!r}"
                             + (f"; write {new}" if new else _hint(specs, rest, node)))
    owners = [n for n, s in specs.items() if name in s]
    if len(owners) == 1:
        return owners[0], name
    if owners:
        raise ParameterError(f"{option} {name}: declared by {len(owners)} nodes; give one of "
                             + ", ".join(f"{n}.{name}" for n in owners))
    new = _new_spelling(specs, name, law)
    if new:
        raise ParameterError(f"{option} {name}: parameters are named as the nodes declare them; write {new}")
    if dot and node not in _law_names(specs) and node not in _OLD_SCOPES:
        raise ParameterError(f"{option} {name}: unknown node {node!r}; accepted: {', '.join(specs)} "
                             f"(or a NAME one node declares){_hint(specs, name)}")
    raise ParameterError(f"{option} {name}: unknown parameter (no node of the experiment declares it)"
                         f"{_hint(specs, name)}")


def _law_names(specs: Specs) -> tuple[str, ...]:
    law = specs.get(CONTROLLER, {}).get("law")
    return law.choices or () if law is not None else ()


def _new_spelling(specs: Specs, name: str, law: str | None, node: str | None = None) -> str:
    """The ``NODE.NAME`` of an old spelling (``law.k1``, ``config.X``, ``model.X``, ``trajectory.X``, a bare
    gain ``k1``, ``controller.k1``), or ''."""
    scope, dot, rest = name.partition(".")
    ctrl = specs.get(CONTROLLER, {})
    if dot and node is None and scope in _OLD_SCOPES:
        target = _OLD_SCOPES[scope] or CONTROLLER
        new = f"{law}.{rest}" if scope == "law" else f"model.{rest}" if scope == "model" else rest
        if new in specs.get(target, {}) and (scope != "law" or law):
            return f"{target}.{new}"
    if law is not None and f"{law}.{name}" in ctrl and node in (None, CONTROLLER):
        return f"{CONTROLLER}.{law}.{name}"
    return ""


def _hint(specs: Specs, name: str, node: str | None = None) -> str:
    """``; did you mean ...?`` with the declared names closest to ``name``."""
    qualified = [f"{n}.{k}" for n, s in specs.items() for k in s]
    tail = name.rpartition(".")[2]
    candidates = [q for q in qualified if q.rpartition(".")[2] == tail]
    if not candidates:
        candidates = difflib.get_close_matches(f"{node}.{name}" if node else name, qualified, n=3)
    return f"; did you mean {', '.join(candidates[:5])}?" if candidates else ""


def checked(spec: FieldSpec, value: Any, where: str) -> Any:
    """``value`` (command-line text, or a typed value of a parameters file or a batch) parsed by the spec's type
    and checked against its range; ParameterError naming ``where``."""
    return parse_text(spec, value, where) if isinstance(value, str) else check_value(spec, value, where)


def split_item(item: str, option: str) -> tuple[str, str]:
    """``NAME=VALUE`` -> (NAME, VALUE)."""
    name, sep, value = item.partition("=")
    if not sep or not name.strip():
        raise ParameterError(f"{option} {item!r}: expected NAME=VALUE (e.g. controller.lambda_per_s=50)")
    return name.strip(), value.strip()


def file_values(path: str | Path, namespace: str = "/", nodes: Sequence[str] = NODES) -> dict[str, dict[str, Any]]:
    """What a ROS parameters file gives each node (rcl's rules: every matching section, later ones winning);
    ParameterError for a section that names no node of the experiment (a misspelt ``/plnt:``)."""
    from smc_msgs_py.params_file import read_params_file

    pf = read_params_file(path)
    fqns = [topics.node_fqn(node, namespace) for node in (*nodes, topics.RECORDER_NODE)]
    unmatched = pf.unmatched_sections(fqns)
    if unmatched:
        raise ParameterError(f"parameters file {path}: section(s) {', '.join(unmatched)} name no node of the "
                             f"experiment ({', '.join(fqns)})")
    return {node: pf.for_node(fqn) for node, fqn in zip(nodes, fqns, strict=False)}


# -- the offline loop's view ----------------------------------------------------------------------------------


def scenario_key(law: str, node: str, name: str) -> tuple[str, str] | None:
    """Where the offline loop keeps ``node.name`` (a :class:`Scenario` field and the name in it; ``("seed", "")``
    for the plant's noise seed), or None for a setting of the node the loop does not simulate (its rates, stamp
    rules, the other laws' gains...)."""
    if node == CONTROLLER:
        head, dot, rest = name.partition(".")
        if name in CONFIG_FIELDS:
            return "config", name
        if name == "param_set":
            return "model_params", name
        if dot and head == "model":
            return "model_params", rest
        if dot and head == law:
            return "law_params", rest
        return None
    if node == PLANT:
        if name == "seed":
            return "seed", ""
        return ("plant_params", name) if name == "param_set" or name not in plant_schema.NODE_SPECS else None
    if node == REFERENCE:
        return None if name in reference_schema.NODE_SPECS else ("trajectory_params", name)
    return None


def with_values(base: Scenario, values: Mapping[str, Any], option: str = "parameter") -> Scenario:
    """``base`` with ``values`` (``NODE.NAME`` -> value, or a (B,) array for a batch) in their places;
    ParameterError for a name the offline loop does not simulate."""
    fields = {f: dict(getattr(base, f)) for f in OFFLINE_FIELDS}
    seed = base.seed
    for key, value in values.items():
        node, _, name = key.partition(".")
        where = scenario_key(base.law, node, name)
        if where is None:
            raise ParameterError(f"{option} {key}: not simulated offline ({_why(base.law, node, name)})")
        if where[0] == "seed":
            seed = int(value)
        else:
            fields[where[0]][where[1]] = value
    return replace(base, seed=seed, plant_params=fields["plant_params"], law_params=fields["law_params"],
                   config=fields["config"], model_params=fields["model_params"],
                   trajectory_params=fields["trajectory_params"])


def _why(law: str, node: str, name: str) -> str:
    head = name.partition(".")[0]
    if node not in NODES:
        return f"unknown node {node!r}; accepted: {', '.join(NODES)}"
    if node == CONTROLLER and head != name:
        return f"{head} is not the law simulated, --law {law}"
    if name in ("law", "trajectory", "plant"):
        return f"give --{name}"
    return f"a setting of the {node} node; smc run takes it"


def scenario_values(sc: Scenario) -> dict[str, Any]:
    """The parameter values of ``sc`` as ``NODE.NAME`` -> value (the inverse of :func:`with_values`)."""
    out: dict[str, Any] = {f"{PLANT}.{k}": v for k, v in sc.plant_params.items()}
    out.update({f"{CONTROLLER}.{k}": v for k, v in sc.config.items()})
    out.update({f"{CONTROLLER}.{sc.law}.{k}": v for k, v in sc.law_params.items()})
    out.update({f"{CONTROLLER}.{k if k == 'param_set' else 'model.' + k}": v for k, v in sc.model_params.items()})
    out.update({f"{REFERENCE}.{k}": v for k, v in sc.trajectory_params.items()})
    if sc.seed:
        out[f"{PLANT}.seed"] = sc.seed
    return out


def offline_scenario(specs: Specs, base: Scenario, from_file: Mapping[str, Mapping[str, Any]],
                     items: Iterable[tuple[str, Any]], option: str = "--param") -> Scenario:
    """``base`` with a parameters file's values (``from_file``: node -> {ROS name: value}; what the offline loop
    does not simulate is left out, as the other laws' gains) and then the (name, value) pairs of ``option``
    (refused if not simulated)."""
    values: dict[str, Any] = {}
    for node, given in from_file.items():
        for name, value in given.items():
            spec = specs.get(node, {}).get(name)
            if spec is not None and scenario_key(base.law, node, name) is not None:
                values[f"{node}.{name}"] = checked(spec, value, f"parameters file: {node}.{name}")
    for item, value in items:
        node, name = resolve(specs, item, option, base.law)
        if scenario_key(base.law, node, name) is None:
            raise ParameterError(f"{option} {node}.{name}: not simulated offline ({_why(base.law, node, name)})")
        values[f"{node}.{name}"] = checked(specs[node][name], value, f"{option} {node}.{name}")
    return with_values(base, values, option)


BATCH_FIELDS = ("plant_params", "law_params", "model_params")
"""What a batch axis may vary: the plant's parameters and conditions, the law's gains, the nominal model."""


def batch_axis(specs: Specs, sc: Scenario, name: str, option: str) -> tuple[str, FieldSpec]:
    """(``NODE.NAME``, spec) of a batch axis (``--grid``, ``--vary``, a tuned gain); ParameterError if unknown,
    not a number, not a batch axis, or already fixed by ``sc``."""
    node, ros = resolve(specs, name, option, sc.law)
    key, spec = f"{node}.{ros}", specs[node][ros]
    where = scenario_key(sc.law, node, ros)
    if where is None:
        raise ParameterError(f"{option} {name}: not simulated offline ({_why(sc.law, node, ros)})")
    if where[0] not in BATCH_FIELDS:
        raise ParameterError(f"{option} {name}: {key}: the surface, differentiator, reference and seed are not "
                             "batch axes (one for the whole batch); batch axes are the plant's parameters, the law's "
                             "gains and the controller's model.NAME")
    if key in scenario_values(sc):
        raise ParameterError(f"{option} {name}: {key} is given twice")
    if spec.kind not in (float, int) or spec.choices is not None:
        raise ParameterError(f"{option} {name}: a batch axis takes numbers; {key} is a {spec.kind.__name__}")
    return key, spec
