"""Which scenario a recorded run ran: the experiment record, the node parameters, the files beside the bag.

:func:`scenario_of_run` gives what :func:`smc_control.analysis.align.load_run` calls the run's scenario (plant,
law, surface, trajectory and their parameters, the parameters by node). Sources, first found first: the bag's
``/smc_run/experiment`` record (what ``smc run`` ran, :mod:`smc_control.fault_plan`), its ``/parameter_events``,
the ``<bag>_run/params.yaml`` that ``smc run`` writes, a ``scenario.json`` in the bag folder, then the caller's
``--trajectory``. A ``--trajectory`` naming another trajectory than the bag's is refused
(:class:`ScenarioMismatchError`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control.bags import list_topics, read_messages
from smc_msgs_py import topics as tp
from smc_msgs_py.layouts import UNIT_LABEL_MODES
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.trajectory_base import Segment, Trajectory

__all__ = ["ScenarioMismatchError", "command_unit", "read_experiment", "read_parameters", "run_segments",
           "scenario_from_parameters", "scenario_of_run"]

PARAMETER_EVENTS = "/parameter_events"
SCENARIO_FILE = "scenario.json"
PARAMS_FILE = "params.yaml"
START_PARAMETERS = frozenset({"start_time_ns"})
"""Parameters a node sets once when the experiment starts (the reference node's origin): not run-time changes."""
_PARAM_HOLDERS = {"plant": "plant", "law": "controller", "surface": "controller", "trajectory": "reference"}
"""Scenario key -> the node whose parameter of that name is read first."""


class ScenarioMismatchError(ParameterError):
    """What the user said about a run (``--trajectory``) contradicts what its bag records."""


def _param_value(value: Any) -> Any:
    """A ``rcl_interfaces/ParameterValue`` as a Python value (type codes of ParameterType)."""
    kind = int(value.type)
    plain = {1: value.bool_value, 2: value.integer_value, 3: value.double_value, 4: value.string_value}
    if kind in plain:
        v = plain[kind]
        return bool(v) if kind == 1 else int(v) if kind == 2 else float(v) if kind == 3 else str(v)
    arrays = {5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
              8: "double_array_value", 9: "string_array_value"}
    if kind in arrays:
        return [x.item() if hasattr(x, "item") else x for x in getattr(value, arrays[kind])]
    return None


def read_parameters(path: str | Path, until_ns: int | None = None,
                    end_ns: int | None = None) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Parameters per node from ``/parameter_events`` (events up to ``until_ns``), and the later changes.

    Returns ({node: {name: value}}, ["node.name = value at t ns", ...]). A bag without the
    topic gives ({}, []). :data:`START_PARAMETERS` are start-up values whenever they come, and so is a
    parameter's declaration (``new_parameters``: a node that came up after the first sample, as under ``ros2
    launch``, states its values, it does not change them; the first declaration counts).
    Events logged after ``end_ns`` (another experiment's, in a bag of several) are left out.
    """
    path = Path(path)
    if PARAMETER_EVENTS not in list_topics(path):
        return {}, []
    nodes: dict[str, dict[str, Any]] = {}
    later: list[str] = []
    for t_ns, msg in read_messages(path, PARAMETER_EVENTS):
        if end_ns is not None and t_ns > end_ns:
            break
        node = str(msg.node).lstrip("/")
        values = nodes.setdefault(node, {})
        for p in msg.new_parameters:
            if until_ns is None or t_ns <= until_ns or str(p.name) not in values:
                values[str(p.name)] = _param_value(p.value)
        for p in msg.changed_parameters:
            value = _param_value(p.value)
            if until_ns is None or t_ns <= until_ns or str(p.name) in START_PARAMETERS:
                values[str(p.name)] = value
            else:
                later.append(f"{node}.{p.name} = {value!r} at log time {t_ns} ns")
    return nodes, later


def read_experiment(path: str | Path, namespace: str = "/", until_ns: int | None = None) -> dict[str, Any]:
    """The run's ``/smc_run/experiment`` record (plant, law, surface, trajectory, ``parameters`` by node, faults)
    of the bench in ``namespace``, ``{}`` when the bag has none or it is not readable. In a bag of several runs,
    ``until_ns`` takes the last record logged up to then (the run that was going on), else the first."""
    from smc_control.fault_plan import EXPERIMENT_TOPIC, decode

    topic = tp.in_namespace(EXPERIMENT_TOPIC, namespace)
    if topic not in list_topics(path):
        return {}
    found: dict[str, Any] = {}
    for t_ns, msg in read_messages(path, topic):
        if found and (until_ns is None or t_ns > until_ns):
            break
        try:
            found = decode(str(msg.data))
        except ValueError:
            continue
    return found


def _from_experiment(record: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario (as :func:`scenario_from_parameters` gives it) of an ``/smc_run/experiment`` record."""
    nodes = record.get("parameters")
    out = scenario_from_parameters(nodes) if isinstance(nodes, Mapping) else {}
    for key in ("plant", "law", "surface", "trajectory"):
        if isinstance(record.get(key), str) and record[key]:
            out[key] = record[key]
    return out


def _from_file(path: Path) -> dict[str, Any]:
    """A ``scenario.json`` in or beside the bag folder ({"plant": ..., "law": ..., ...}), if any."""
    for candidate in (path / SCENARIO_FILE, path.with_name(path.name + "." + SCENARIO_FILE)):
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(data, dict):
                return data
    return {}


def _from_params_file(path: Path) -> dict[str, dict[str, Any]]:
    """Node parameters from the ROS 2 parameters file ``smc run`` writes (``<bag>_run/params.yaml``)."""
    # `smc run --bag DIR` writes DIR_run/params.yaml; `smc demo` writes runs/<stamp>/{bag,params.yaml}
    found = [c for c in (path.with_name(path.name + "_run") / PARAMS_FILE, path.parent / PARAMS_FILE) if c.is_file()]
    if not found:
        return {}
    candidate = found[0]
    from ruamel.yaml import YAML

    try:
        data = YAML(typ="safe").load(candidate.read_text())
    except Exception:  # a file that is not YAML: ignored
        return {}
    nodes: dict[str, dict[str, Any]] = {}
    if isinstance(data, dict):
        for node, body in data.items():
            params = body.get("ros__parameters") if isinstance(body, dict) else None
            if isinstance(params, dict):
                nodes[str(node).lstrip("/")] = dict(params)
    return nodes


def scenario_from_parameters(nodes: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The run's scenario from node parameters.

    ``plant`` is read from the plant node first, ``law`` and ``surface`` from the controller,
    ``trajectory`` from the reference node (then from any node that has the name). The
    trajectory's parameters are the reference node's parameters that are fields of the
    trajectory's parameter set; the plant's, the plant node's; the law's, the controller's
    ``<law>.<gain>`` parameters.
    """
    out: dict[str, Any] = {}
    holder: dict[str, str] = {}
    for key, preferred in _PARAM_HOLDERS.items():
        order = [preferred] + [n for n in nodes if n != preferred]
        for node in order:
            value = nodes.get(node, {}).get(key)
            if isinstance(value, str) and value:
                out[key] = value
                holder[key] = node
                break
    if "trajectory" in out:
        try:
            from smc_msgs_py.schema import fields_of
            from smc_plant_sim.registry import trajectory_class

            names = {f.name for f in fields_of(trajectory_class(out["trajectory"]).params_type)}
        except Exception:  # a name the registry does not know: no parameters then
            names = set()
        params = nodes.get(holder["trajectory"], {})
        out["trajectory_params"] = {k: v for k, v in params.items() if k in names}
    if "plant" in out:
        out["plant_params"] = {k: v for k, v in nodes.get(holder["plant"], {}).items() if k != "plant"}
    if "law" in out:
        prefix = out["law"] + "."
        law_node = nodes.get(holder["law"], {})
        out["law_params"] = {k.removeprefix(prefix): v for k, v in law_node.items() if k.startswith(prefix)}
    return out


def _trajectory(scenario: Mapping[str, Any], n_joints: int) -> Trajectory | None:
    name = scenario.get("trajectory")
    if not name:
        return None
    from smc_plant_sim.registry import make_trajectory

    return make_trajectory(str(name), dict(scenario.get("trajectory_params") or {}), n_joints=n_joints)



def scenario_of_run(path: Path, namespace: str, first_recv_ns: int, end_ns: int | None, trajectory: str | None,
                    trajectory_params: Mapping[str, Any] | None, notes: list[str]) -> dict[str, Any]:
    """The run's scenario: the parameters in force when its first sample was received (``first_recv_ns``; events
    after ``end_ns`` are another experiment's), then a scenario file, then ``trajectory``/``trajectory_params``
    (the fallback when the bag does not say which trajectory ran). ``scenario["parameters"]`` holds the parameters
    by node. A later parameter change is noted in ``notes``."""
    nodes, later = read_parameters(path, until_ns=first_recv_ns, end_ns=end_ns)
    experiment = read_experiment(path, namespace, until_ns=first_recv_ns)
    if isinstance(experiment.get("parameters"), Mapping):
        nodes = {**{str(k): dict(v) for k, v in experiment["parameters"].items()}, **nodes}
    scenario = _from_experiment(experiment)
    for key, value in scenario_from_parameters(nodes).items():
        scenario.setdefault(key, value)
    if not scenario.get("trajectory"):
        for key, value in scenario_from_parameters(_from_params_file(path)).items():
            scenario.setdefault(key, value)
    for key, value in _from_file(path).items():
        scenario.setdefault(key, value)
    if later:
        notes.append(f"{len(later)} parameter change(s) during the run, first: {later[0]}")
    if trajectory and scenario.get("trajectory") and trajectory != scenario["trajectory"]:
        raise ScenarioMismatchError(f"--trajectory {trajectory}: bag {path} records trajectory "
                                    f"{scenario['trajectory']!r}")
    if trajectory and not scenario.get("trajectory"):
        scenario["trajectory"] = trajectory
        scenario["trajectory_params"] = dict(trajectory_params or {})
    scenario["parameters"] = nodes
    return scenario


def run_segments(scenario: Mapping[str, Any], t: NDArray[np.float64], n_joints: int,
                 notes: list[str]) -> list[Segment]:
    """The segments of the scenario's trajectory; without one, one 'smooth' segment per joint over ``t``."""
    traj = None
    try:
        traj = _trajectory(scenario, n_joints)
    except Exception as err:  # a name or value the registry refuses
        notes.append(f"trajectory {scenario.get('trajectory')!r} not usable ({err}): no per-step metrics")
    if traj is not None:
        return traj.segments()
    if scenario.get("trajectory") is None:
        notes.append("trajectory unknown (not in the bag; give --trajectory): no per-step metrics")
    return [Segment(float(t[0]), float(t[-1]) + 1e-9, "smooth", joint=j) for j in range(n_joints)]


def command_unit(labels: Sequence[str], scenario: Mapping[str, Any]) -> str:
    """The command's unit: from the command topic's layout labels, else the scenario's plant's input mode."""
    if labels and labels[0] in UNIT_LABEL_MODES:
        return UNIT_LABEL_MODES[labels[0]]
    if scenario.get("plant"):
        try:
            from smc_control.simulator import make_plant

            return str(make_plant(str(scenario["plant"])).input_mode)
        except Exception:  # unknown plant
            pass
    return "unknown"

