"""What an experiment runs (:class:`ExperimentSpec`) and the checks made before any process starts.

Parameters: each node gets a parameters file (``<run>/params.yaml``) with the experiment's choices and the
user's ``NODE.NAME=VALUE`` overrides (:func:`parse_overrides`), every one checked beforehand against the node's
own schema (:func:`validate_overrides`: an unknown node, name or a bad value raises ParameterError listing what
is accepted). A user's parameters file (``smc run --params-file``) is checked the same way, as the nodes will read
it (:func:`read_user_params_file`), and the output folders are probed for writing (:func:`check_output_paths`).

Lockstep (docs/timing.md): the plant makes :func:`lockstep_steps` periods of :func:`lockstep_period_ns` from
``LOCKSTEP_START_NS`` and then holds.

No rclpy here: the checks run before any ROS process, and in tests that start none.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smc_control.fault_plan import FaultSpec
from smc_control.laws import LAWS
from smc_control.recorder_schema import recorder_node_specs, recorder_parameter_specs
from smc_msgs_py import topics
from smc_msgs_py.schema import FieldSpec, ParameterError
from smc_plant_sim.registry import PLANTS, TRAJECTORIES, Registry

__all__ = [
    "LIVE_MODULE",
    "LOCKSTEP_START_NS",
    "LOCKSTEP_TAIL_S",
    "NODE_MODULES",
    "ExperimentSpec",
    "check_live_address",
    "check_output_paths",
    "lockstep_period_ns",
    "lockstep_steps",
    "node_parameter_specs",
    "parse_overrides",
    "read_user_params_file",
    "unavailable_reason",
    "validate_overrides",
]

NODE_MODULES: dict[str, str] = {
    topics.RECORDER_NODE: "smc_control.nodes.recorder_node",
    topics.PLANT_NODE: "smc_plant_sim.nodes.plant_node",
    topics.CONTROLLER_NODE: "smc_control.nodes.controller_node",
    topics.REFERENCE_NODE: "smc_plant_sim.nodes.reference_node",
}
"""Start order: the recorder first (it must be subscribed before the origin), the reference last."""

LIVE_MODULE = "smc_control.nodes.live_node"
"""``smc run --live``: the live view (:mod:`smc_control.nodes.live_node`), a process beside the loop's, started and
stopped with it; no loop node waits for it, and the run goes on without a client or without it."""

LOCKSTEP_START_NS = 1_000_000_000
"""Sim time of the plant's first sample in lockstep (:data:`smc_plant_sim.loop.LOCKSTEP_START_NS`,
repeated here so that this module does not import rclpy at import time)."""

LOCKSTEP_TAIL_S = 0.1
"""Lockstep: sim time the plant runs past the experiment's duration before it holds (s)."""


@dataclass
class ExperimentSpec:
    """What to run. ``params`` holds user overrides ``{node: {name: text or value}}``."""

    plant: str = "egr"
    law: str = "super_twisting"
    surface: str = "s2"
    trajectory: str = "egr_benchmark"
    duration_s: float | None = None
    bag: Path = Path("bag")
    run_dir: Path | None = None
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    domain_id: int | None = None
    start_delay_s: float = 1.0
    origin_timeout_s: float = 90.0  # start-up of four Python processes: seconds when quiet, 30 s seen under load
    record: bool = True
    lockstep: bool = False
    """Deterministic sim-time mode (docs/timing.md): the plant publishes /clock and waits for each answer."""
    namespace: str = "/"
    """ROS namespace of every node of the bench (``-r __ns:=NS``); benches in other namespaces of the same domain
    do not mix with this one (docs/runtime.md)."""
    params_file: Path | None = None
    """A user's ROS parameters file (``smc run --params-file``): checked by :func:`read_user_params_file` (its
    values are in ``params``, under the ``--param`` entries) and passed to every node before the experiment's own
    file (whose values win: a ``--param`` entry, the recorder's bag)."""
    discovery_wait_s: float = 3.0
    """How long the monitor watches the graph for another experiment's nodes in ``namespace`` before starting
    (one period of Fast DDS's participant announcements)."""
    faults: tuple[FaultSpec, ...] = ()
    """Faults to inject (:mod:`smc_control.fault_plan`), at experiment times."""
    dds_transport: str | None = None
    """``SMC_DDS_TRANSPORT`` of the nodes and the monitor (:mod:`smc_msgs_py.environment`); None: ``udp`` when the
    experiment injects faults (a killed process stalls Fast DDS shared-memory writers, docs/safety.md), even if
    the environment says ``shm``; else the environment's (``udp`` unless set)."""
    gated_start: bool = True
    """The node processes start with the graph watch and wait at their start gate (the module docstring); False:
    they start after the watch (the order before; ``bench/run_startup.py`` compares the two)."""
    composed: bool = False
    """Every node in one process on one executor (:mod:`smc_control.nodes.bench_node`), as a component container
    holds them; else one process per node (needed to kill, stop or restart one node)."""
    live: tuple[str, int] | None = None
    """``smc run --live [HOST:]PORT``: (address, port) of the live view's WebSocket server (:data:`LIVE_MODULE`);
    None: no live view."""

    def resolved_run_dir(self) -> Path:
        """Where logs and params.yaml go: ``run_dir``, or ``<bag>_run`` next to the bag."""
        return self.run_dir if self.run_dir is not None else self.bag.with_name(self.bag.name + "_run")


def node_parameter_specs(spec: ExperimentSpec) -> dict[str, dict[str, FieldSpec]]:
    """Every parameter each node of the experiment declares, by node and name (:mod:`smc_control.parameters`)."""
    from smc_control.parameters import experiment_specs

    plant_set = str(spec.params.get(topics.PLANT_NODE, {}).get("param_set", ""))
    model_set = spec.params.get(topics.CONTROLLER_NODE, {}).get("param_set")
    return experiment_specs(spec.plant, spec.trajectory, surface=spec.surface, param_set=plant_set,
                            model_set=None if model_set is None else str(model_set))


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, str]]:
    """``["controller.super_twisting.k1=150", ...]`` -> ``{"controller": {"super_twisting.k1": "150"}}``; a NAME
    without a dot goes under ``""`` (:func:`validate_overrides` finds its node)."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, name = key.strip().partition(".")
        if not sep or not node or (dot and not name):
            raise ParameterError(f"--param {item!r}: expected NODE.NAME=VALUE (e.g. controller.lambda_per_s=50)")
        out.setdefault(node if dot else "", {})[name if dot else node] = value.strip()
    return out


RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""Parameters rclpy declares on every node itself."""

RECORDER_PARAMETERS = ("topics", *recorder_node_specs())


def read_user_params_file(spec: ExperimentSpec, path: Path) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """A user's parameters file checked against the experiment's nodes, as the nodes will read it.

    Returns (the values for the plant, controller and reference, to be checked with the experiment's other
    choices by :func:`validate_overrides`; warnings naming the keys a node does not declare, which the nodes
    ignore, as ROS does). ParameterError (one line) for a missing or unreadable file, broken YAML, a file that is
    no parameters file, and a node section that names no node of the experiment (a misspelt ``/plnt:``)."""
    from smc_msgs_py.params_file import read_params_file

    pf = read_params_file(path)
    ns = topics.check_namespace(spec.namespace)
    fqns = {name: topics.node_fqn(name, ns) for name in NODE_MODULES}
    unmatched = pf.unmatched_sections(fqns.values())
    if unmatched:
        raise ParameterError(f"parameters file {path}: section(s) {', '.join(unmatched)} name no node of the "
                             f"experiment ({', '.join(sorted(fqns.values()))})")
    specs = node_parameter_specs(spec)
    values: dict[str, dict[str, Any]] = {}
    warnings = []
    for name, fqn in fqns.items():
        given = pf.for_node(fqn)
        known = set(specs.get(name, RECORDER_PARAMETERS)) | set(RCLPY_PARAMETERS)
        unknown = sorted(k for k in given if k not in known and not k.startswith("qos_overrides."))
        if unknown:
            warnings.append(f"parameters file {path}: {fqn} ignores {', '.join(unknown)} (not parameters of "
                            "this node)")
        if name in specs:
            values[name] = {k: v for k, v in given.items() if k in specs[name]}
            for k, v in values[name].items():  # ROS does not convert: an integer for a double refuses start-up
                if specs[name][k].kind is float and isinstance(v, int) and not isinstance(v, bool):
                    raise ParameterError(f"parameters file {path}: {fqn}.{k} = {v} is an integer; the node declares "
                                         f"a double (write {v}.0)")
    return values, warnings


def _check_choice(kind: str, name: str, table: Registry) -> None:
    """The name is registered and its class imports (ParameterError listing the accepted names otherwise)."""
    try:
        table.load(name)
    except (ImportError, AttributeError) as err:
        raise ParameterError(f"{kind} {name!r} is not available in this build ({err})") from None


def validate_overrides(spec: ExperimentSpec) -> dict[str, dict[str, Any]]:
    """The typed parameters of every node, the experiment's choices and the user's overrides together.

    Raises :class:`ParameterError` for an unknown plant, law, trajectory, node or parameter name, a value of the
    wrong type or out of range, and for combinations the nodes would refuse (a law that cannot run on the
    surface, say): the core objects are built once here, as the nodes will build them. Start-up values may set
    read-only parameters (that is what read-only after start means). The controller's nominal model follows the
    plant's ``param_set`` unless ``controller.param_set`` is given.
    """
    from smc_control.controller_schema import available_laws, build_law
    from smc_control.parameters import checked, resolve
    from smc_control.simulator import make_plant, make_trajectory
    from smc_msgs_py.param_specs import check_value

    _check_choice("plant", spec.plant, PLANTS)
    _check_choice("law", spec.law, LAWS)
    _check_choice("trajectory", spec.trajectory, TRAJECTORIES)
    specs = node_parameter_specs(spec)
    specs[topics.RECORDER_NODE] = recorder_parameter_specs()
    law_choices = specs[topics.CONTROLLER_NODE]["law"].choices or ()
    if spec.law not in law_choices:
        raise ParameterError(f"law {spec.law!r} is not available in this build; accepted: {', '.join(law_choices)}")
    typed: dict[str, dict[str, Any]] = {
        topics.PLANT_NODE: {"plant": spec.plant},
        topics.CONTROLLER_NODE: {"plant": spec.plant, "law": spec.law, "surface": spec.surface},
        topics.REFERENCE_NODE: {"plant": spec.plant, "trajectory": spec.trajectory, "auto_start": False,
                                "start_delay_s": float(spec.start_delay_s)},
    }
    if spec.lockstep:
        if spec.faults:
            raise ParameterError("--fault needs a real-time run (not --lockstep): a lockstep plant waits for every "
                                 "answer, so a dead controller stops time instead of tripping the watchdog")
        for node_values in typed.values():
            node_values["lockstep"] = True
    for node, own in typed.items():  # the experiment's own choices
        for name, value in own.items():
            check_value(specs[node][name], value, f"{node}.{name}")
    for node, given in spec.params.items():  # the user's, each name resolved and each value checked once
        for name, value in given.items():
            owner, ros = resolve(specs, f"{node}.{name}" if node else name, "--param", spec.law)
            typed.setdefault(owner, {})[ros] = checked(specs[owner][ros], value, f"{owner}.{ros}")
    plant_set = typed[topics.PLANT_NODE].get("param_set", "")
    if plant_set:
        typed[topics.CONTROLLER_NODE].setdefault("param_set", plant_set)
    # combinations: build the core objects the nodes will build
    plant_vals = typed[topics.PLANT_NODE]
    plant_fields = {k: v for k, v in plant_vals.items() if k in _plant_fields(spec.plant)}
    if plant_vals.get("param_set"):
        plant_fields["param_set"] = plant_vals["param_set"]
    plant = make_plant(spec.plant, plant_fields)
    ctrl = {name: s.default for name, s in specs[topics.CONTROLLER_NODE].items()}
    ctrl.update(typed[topics.CONTROLLER_NODE])
    model_set = str(ctrl.get("param_set", ""))
    model_plant = make_plant(spec.plant, {"param_set": model_set} if model_set else {})
    build_law(ctrl, model_plant, available_laws(), float(ctrl["period_s"]))
    ref = typed[topics.REFERENCE_NODE]
    traj_fields = {k: v for k, v in ref.items() if k in _trajectory_fields(spec.trajectory)}
    make_trajectory(spec.trajectory, traj_fields, n_joints=len(plant.controlled_joints))
    check_live_address(spec)
    return typed


def check_live_address(spec: ExperimentSpec) -> None:
    """ParameterError (one line) unless the live view's address can be listened on (probed by binding it)."""
    import socket

    if spec.live is None:
        return
    host, port = spec.live
    try:
        with socket.create_server((host, port)):
            pass
    except OSError as err:
        raise ParameterError(f"--live {host}:{port}: cannot listen there ({err.strerror or err})") from None


def check_output_paths(spec: ExperimentSpec) -> None:
    """ParameterError (one line) unless the bag folder is new and its parent and the run folder are writable.

    Checked by writing and removing a probe file (as root, permission bits say little; a read-only or full file
    system only shows on a write). Creates the parent and run folders.
    """
    import tempfile

    folders = [spec.resolved_run_dir()]
    if spec.record:
        if spec.bag.exists() or spec.bag.is_symlink():
            raise ParameterError(f"--bag {spec.bag}: exists already; rosbag2 bags are never overwritten")
        folders.insert(0, spec.bag.parent)
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=folder, prefix=".smc_probe_")
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
                os.unlink(probe)
        except OSError as err:
            blocker = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()), None)
            why = f"{blocker} is a file, not a folder" if blocker is not None else (err.strerror or str(err))
            raise ParameterError(f"cannot write in {folder}: {why}") from None


def unavailable_reason(spec: ExperimentSpec | None = None) -> str:
    """Why the experiment ``spec`` (default: the EGR benchmark) cannot run here, '' if it can: what
    :func:`validate_overrides` refuses, or an import that fails (a build without a node's package)."""
    try:
        validate_overrides(spec if spec is not None else ExperimentSpec())
    except (ParameterError, ImportError) as err:
        return str(err)
    return ""


def lockstep_period_ns(params: Mapping[str, Mapping[str, Any]]) -> int:
    """The plant's period (ns) from the typed node parameters (its ``rate_hz``, default 1 kHz)."""
    return round(1.0e9 / float(params.get(topics.PLANT_NODE, {}).get("rate_hz", 1000.0)))


def lockstep_steps(spec: ExperimentSpec, params: Mapping[str, Mapping[str, Any]]) -> int:
    """Periods the plant makes in lockstep: the pre-roll (``start_delay_s``), the duration (default: the
    trajectory's) and ``LOCKSTEP_TAIL_S``, so that ``smc run``'s last wait (duration + its tail) is inside."""
    duration = spec.duration_s
    if duration is None:
        from smc_control.simulator import make_trajectory
        from smc_plant_sim.registry import plant_class

        ref = params.get(topics.REFERENCE_NODE, {})
        fields = {k: v for k, v in ref.items() if k in _trajectory_fields(spec.trajectory)}
        duration = make_trajectory(spec.trajectory, fields,
                                   n_joints=len(plant_class(spec.plant).controlled_joints)).duration_s
    total_s = float(spec.start_delay_s) + float(duration) + LOCKSTEP_TAIL_S
    return math.ceil(total_s * 1.0e9 / lockstep_period_ns(params))


def _plant_fields(plant: str) -> set[str]:
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import plant_class

    return {f.name for f in fields_of(plant_class(plant).params_type)}


def _trajectory_fields(trajectory: str) -> set[str]:
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import trajectory_class

    return {f.name for f in fields_of(trajectory_class(trajectory).params_type)}

